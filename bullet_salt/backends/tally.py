"""The compiled tally of event rows: the streaming statistics' one pass over a chunk (numba).

It lives in the engines layer so that numba stays there; :mod:`bullet_salt.stream` calls it.
A chunk is float64 rows in the reference kernel's layout (:data:`COLUMNS`; any backend's
table converts to it, :func:`bullet_salt.stream.table_rows`), of one particle, in time order.
Every row is tallied once, in the chunk that also holds its next row (or in the particle's
last chunk): the chunk protocol of :meth:`bullet_salt.backends.Backend.run_chunks`.

Per row the tally computes what :func:`bullet_salt.events.build_table` derives from the next
row (flight_time = t' - t, distance = x' - x, rise = height - y, mean_vx = distance /
flight_time) with the same float64 operations, selects the rows of :mod:`bullet_salt.stats`'s
subsets (flights, resolved bounces, impacts, resolved impacts) and adds each finite value to
its quantity's count, min, max, exact sum and fine histogram (:mod:`bullet_salt.lattice`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import lattice as L
from ..events import ROW_COLUMNS

#: row layout (the reference kernel's output columns 0..12)
COLUMNS = ROW_COLUMNS
#: count columns per subset: flights, backward, forward, impacts, impacts on a descending plate
N_BOUNCES, N_BACKWARD, N_FORWARD, N_IMPACTS, N_DOWN = range(5)
#: quantity order (stats.QUANTITIES)
HEIGHT, RISE, DISTANCE, FLIGHT_TIME, MEAN_VX, REBOUND_VX, INCIDENT_VY, PHASE = range(8)
#: columns of a resolved-bounce row (store = "resolved"): launch time and the eight quantities
RESOLVED_COLUMNS = ("t", "height", "rise", "distance", "flight_time", "mean_vx", "rebound_vx",
                    "incident_vy", "phase")

_M = L.MANTISSA_BITS
_MASK = (1 << _M) - 1
_E_FIRST = L.E_FIRST
_E_END = L.E_FIRST + (L.EXP_MAX - L.EXP_MIN)
_ZERO = L.ZERO_BUCKET
_HUGE = L.HUGE_BUCKET
_SPLIT = L.SPLIT_BITS
_LOW = (1 << L.SPLIT_BITS) - 1
_SIG = (1 << 52) - 1
_TWO_PI = 2.0 * math.pi


@njit(cache=True, nogil=True)
def _add_values(vals, k, s, q, nq, vmin, vmax, acc, hist):
    """Add the k staged values vals[:k] (finite or not) to quantity q of subset s."""
    n = 0
    lo, hi = vmin[s, q], vmax[s, q]
    a0 = acc[s, q, 0]
    a1 = acc[s, q, 1]
    h = hist[s, q]
    for i in range(k):
        v = vals[i]
        if not math.isfinite(v):
            continue
        n += 1
        if v < lo:
            lo = v
        if v > hi:
            hi = v
        b = np.float64(v).view(np.int64)
        e = (b >> 52) & 0x7FF
        m = b & _SIG
        if e != 0:
            m |= np.int64(1) << 52
        if b < 0:
            a0[e] -= m >> _SPLIT
            a1[e] -= m & _LOW
        else:
            a0[e] += m >> _SPLIT
            a1[e] += m & _LOW
        if e < _E_FIRST:
            j = _ZERO
        elif e >= _E_END:
            j = _HUGE if b >= 0 else 0
        else:
            fine = ((e - _E_FIRST) << _M) | ((b >> (52 - _M)) & _MASK)
            j = _ZERO + 1 + fine if b >= 0 else _ZERO - 1 - fine
        h[j] += 1
    nq[s, q] += n
    vmin[s, q], vmax[s, q] = lo, hi


@njit(cache=True, nogil=True)
def tally(rows, final, prev_resolved, min_ft, min_rise, tie, counts, nq, vmin, vmax, acc, hist,
          res_out):
    """Tally one chunk of one particle (module docstring); returns (prev_resolved, n_res).

    rows: float64 [m, >= 13] (:data:`COLUMNS`); final: the particle's last chunk (its last
    row is tallied too, as a row without a next event); prev_resolved: whether the row
    before rows[0] (the previous chunk's) is a resolved flight. min_ft [s], min_rise [m]:
    the :class:`bullet_salt.stats.Resolution`; tie [m]: ``DISTANCE_TIE``. Subset 0 is
    "resolved", 1 "all". counts int64 [2, 5]; nq int64 [2, 8]; vmin, vmax float64 [2, 8];
    acc int64 [2, 8, 2, 2048]; hist int64 [2, 8, N_BUCKETS]. res_out: float64 [k, 9]
    receives up to k resolved bounces (:data:`RESOLVED_COLUMNS`; k = 0: none kept); n_res is
    the number written. Returns the resolved-flight flag of the last row tallied.

    Two passes: the rows' values are staged per (subset, quantity), then each staged list
    goes through one tight loop (the arrays it updates stay in cache).
    """
    m = rows.shape[0]
    last = m if final else m - 1
    n_res = 0
    cap = res_out.shape[0]
    vals = np.empty((2, 8, max(last, 1)))
    k = np.zeros((2, 8), dtype=np.int64)
    for i in range(last):
        r = rows[i]
        if r[0] == 0.0:                                   # an impact ends the previous interval
            inc = -r[6]
            ph = (r[2] + math.pi) % _TWO_PI
            down = r[10] < 0.0
            for s in range(2):
                if s == 0 and not prev_resolved:
                    continue
                counts[s, N_IMPACTS] += 1
                if down:
                    counts[s, N_DOWN] += 1
                vals[s, INCIDENT_VY, k[s, INCIDENT_VY]] = inc
                k[s, INCIDENT_VY] += 1
                vals[s, PHASE, k[s, PHASE]] = ph
                k[s, PHASE] += 1
        resolved = False
        if i + 1 < m and r[11] <= 0.5:                    # a free flight to the next row
            nx = rows[i + 1]
            ft = nx[1] - r[1]
            if math.isfinite(ft):
                dist = nx[3] - r[3]
                h = r[12]
                rise = h - r[4]
                mvx = dist / ft
                rb = r[7]
                back = dist < -tie
                fwd = dist > tie
                resolved = ft >= min_ft and rise >= min_rise
                for s in range(2):
                    if s == 0 and not resolved:
                        continue
                    counts[s, N_BOUNCES] += 1
                    if back:
                        counts[s, N_BACKWARD] += 1
                    if fwd:
                        counts[s, N_FORWARD] += 1
                    j = k[s, HEIGHT]                      # the six flight quantities share a count
                    vals[s, HEIGHT, j] = h
                    vals[s, RISE, j] = rise
                    vals[s, DISTANCE, j] = dist
                    vals[s, FLIGHT_TIME, j] = ft
                    vals[s, MEAN_VX, j] = mvx
                    vals[s, REBOUND_VX, j] = rb
                    k[s, HEIGHT] = j + 1
                if resolved and n_res < cap:
                    o = res_out[n_res]
                    o[0] = r[1]; o[1] = h; o[2] = rise; o[3] = dist; o[4] = ft; o[5] = mvx
                    o[6] = rb; o[7] = -nx[6] if nx[0] == 0.0 else math.nan
                    o[8] = (nx[2] + math.pi) % _TWO_PI if nx[0] == 0.0 else math.nan
                    n_res += 1
        prev_resolved = resolved
    for s in range(2):
        for q in range(8):
            kk = k[s, HEIGHT] if q < INCIDENT_VY else k[s, q]
            _add_values(vals[s, q], kk, s, q, nq, vmin, vmax, acc, hist)
    return prev_resolved, n_res
