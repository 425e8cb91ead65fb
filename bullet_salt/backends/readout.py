"""Compiled quantile read-out of the streaming statistics' fine histograms (numba).

:func:`quantiles` is :func:`bullet_salt.lattice.quantile_from_histogram` for the eight
quantities of one subset at once, with the same float operations in the same order, so it
returns the same doubles (``tests/test_stream.py``); it exists because the pure-Python
read-out of 16 quantities cost ~3 ms, a few per cent of a 1e5-event sweep task. It lives in
the engines layer so that numba stays there; :mod:`bullet_salt.stream` calls it.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import lattice as L

_ZERO = L.ZERO_BUCKET
_HUGE = L.HUGE_BUCKET
_M = L.MANTISSA_BITS
_MASK = (1 << _M) - 1
_E_FIRST = L.E_FIRST
_E_END = L.E_FIRST + (L.EXP_MAX - L.EXP_MIN)
_EXP_MIN, _EXP_MAX = L.EXP_MIN, L.EXP_MAX
_REL = L.RELATIVE_ERROR
#: buckets summed at a time while looking for a rank (most of a signed quantity's range is empty)
_SKIP = 256


@njit(cache=True, nogil=True)
def _bucket(v):
    """lattice.bucket_of of one finite value."""
    b = np.float64(v).view(np.int64)
    e = (b >> 52) & 0x7FF
    if e < _E_FIRST:
        return _ZERO
    if e >= _E_END:
        return _HUGE if b >= 0 else 0
    fine = ((e - _E_FIRST) << _M) | ((b >> (52 - _M)) & _MASK)
    return _ZERO + 1 + fine if b >= 0 else _ZERO - 1 - fine


@njit(cache=True, nogil=True)
def _bounds(j):
    """lattice.bucket_bounds."""
    if j == _ZERO:
        return -math.ldexp(1.0, _EXP_MIN), math.ldexp(1.0, _EXP_MIN)
    if j == 0:
        return -math.inf, -math.ldexp(1.0, _EXP_MAX)
    if j == _HUGE:
        return math.ldexp(1.0, _EXP_MAX), math.inf
    fine = j - _ZERO - 1 if j > _ZERO else _ZERO - 1 - j
    e = fine >> _M
    sub = fine & _MASK
    scale = math.ldexp(1.0, _EXP_MIN + e)
    lo = scale * (1.0 + sub * _REL)
    hi = scale * (1.0 + (sub + 1) * _REL)
    if j > _ZERO:
        return lo, hi
    return -hi, -lo


@njit(cache=True, nogil=True)
def _order_stats(h, first, end, n, vmin, vmax, ranks, out):
    """out[k] = the estimated ranks[k]-th smallest value (ranks ascending); returns the largest
    share of the n values in a bucket that was read."""
    rank_err = 0.0
    k = 0
    nr = len(ranks)
    while k < nr and ranks[k] <= 0:
        out[k] = vmin
        k += 1
    cum = 0
    b = first
    while k < nr:
        j = ranks[k]
        if j >= n - 1:
            out[k] = vmax
            k += 1
            continue
        while b + _SKIP <= end:               # skip whole blocks that end at or below rank j
            c = 0
            for s in range(h.shape[0]):
                row = h[s]
                for i in range(b, b + _SKIP):
                    c += row[i]
            if cum + c > j:
                break
            cum += c
            b += _SKIP
        while b <= end:                       # first bucket whose cumulative count exceeds j
            c = 0
            for s in range(h.shape[0]):
                c += h[s, b]
            if cum + c > j:
                break
            cum += c
            b += 1
        c = 0
        for s in range(h.shape[0]):
            c += h[s, b]
        rank_err = max(rank_err, c / n)
        lo, hi = _bounds(b)
        lo, hi = max(lo, vmin), min(hi, vmax)
        r = j - cum
        out[k] = min(max(lo + (r + 0.5) / c * (hi - lo), vmin), vmax)
        k += 1
    return rank_err


@njit(cache=True, nogil=True)
def quantiles(hist, n, vmin, vmax, qs, out):
    """Quantiles ``qs`` of each quantity (lattice.quantile_from_histogram, bit for bit).

    hist: int64 [classes, quantities, N_BUCKETS], the classes to merge; n: int64 [quantities]
    finite values; vmin, vmax: float64 [quantities] exact min and max; qs: float64 [k]; out:
    float64 [quantities, k] receives the quantiles (untouched where n = 0). Returns the rank
    error bound of each quantity (float64 [quantities], 0 where n = 0)."""
    nq = n.shape[0]
    err = np.zeros(nq)
    nk = len(qs)
    ranks = np.empty(2 * nk, dtype=np.int64)
    ts = np.empty(nk)
    vals = np.empty(2 * nk)
    for q in range(nq):
        m = n[q]
        if m == 0:
            continue
        for i in range(nk):
            pos = qs[i] * (m - 1)
            lo_i = min(int(math.floor(pos)), m - 1)
            ranks[2 * i] = lo_i
            ranks[2 * i + 1] = min(lo_i + 1, m - 1)
            ts[i] = pos - lo_i
        order = np.argsort(ranks, kind="mergesort")
        sr = ranks[order]
        sv = np.empty(2 * nk)
        err[q] = _order_stats(hist[:, q], _bucket(vmin[q]), _bucket(vmax[q]), m, vmin[q], vmax[q], sr, sv)
        vals[order] = sv
        for i in range(nk):
            a, b = vals[2 * i], vals[2 * i + 1]
            t = ts[i]
            d = b - a
            out[q, i] = b - d * (1.0 - t) if t >= 0.5 else a + d * t
    return err
