"""Summaries of float64 values on the float lattice: exact sums and fine histograms.

Both are integer arrays indexed by the bits of each value, so they merge by integer addition
(associative and commutative: partial results from several workers, chunks or orders give the
same array) and need no randomness. :mod:`bullet_salt.stats` uses the exact sum for every mean;
the streaming statistics (:mod:`bullet_salt.partial`) use both.

Exact sum (a superaccumulator). A finite double is ±M 2^(E' - 1075) with a 53-bit integer
significand M and E' = max(E, 1) for its biased exponent E. The accumulator is an int64 array
``[2, 2048]``: row 0 sums ±(M >> 26), row 1 sums ±(M & (2^26 - 1)), column E. Every entry is an
exact integer as long as fewer than 2^36 values are added; :func:`exact_total` turns it into
the correctly rounded double of the exact sum (Python's int true division rounds correctly),
so the mean Σv / n is the same double however the values were split or ordered.

Fine histogram. Bucket of a finite value: its sign, its exponent and the top ``MANTISSA_BITS``
(8) bits of its significand, for |v| in [2^EXP_MIN, 2^EXP_MAX) = [2^-64, 2^32); one bucket
holds every |v| < 2^-64 (zero included) and one at each end every |v| >= 2^32. Buckets are
numbered in increasing value. A bucket spans a relative width of 2^-8 = 0.39 % of its values,
so a quantile read from it (:func:`quantile_from_histogram`) is within that relative error
(1.1e-19 absolute near zero) of the exact one; the physical values of the event table (SI:
m, s, m/s, rad) all lie in the window.
"""
from __future__ import annotations

import math
import struct
from typing import Sequence

import numpy as np

__all__ = ["exact_accumulator", "exact_total", "exact_sum", "histogram", "bucket_of",
           "bucket_of_value", "bucket_bounds", "quantile_from_histogram", "RELATIVE_ERROR",
           "ABSOLUTE_ERROR_NEAR_ZERO", "N_BUCKETS"]

#: columns of the exact-sum accumulator (biased exponents 0..2047)
EXP_BINS = 2048
#: the significand split of the exact sum: high part M >> SPLIT_BITS, low part the rest
SPLIT_BITS = 26
#: values per numpy block of :func:`exact_accumulator` (keeps every float64 partial sum exact)
_BLOCK = 1 << 25
#: inputs up to this length are summed by math.fsum instead
_FSUM_MAX = 2000

#: significand bits kept by a histogram bucket (relative bucket width 2^-MANTISSA_BITS)
MANTISSA_BITS = 8
#: |v| range of the fine buckets: [2^EXP_MIN, 2^EXP_MAX)
EXP_MIN, EXP_MAX = -64, 32
#: fine buckets per sign
N_FINE = (EXP_MAX - EXP_MIN) << MANTISSA_BITS
#: bucket numbers: 0 = v <= -2^EXP_MAX; 1..N_FINE negative fine buckets (decreasing |v|);
#: ZERO_BUCKET = |v| < 2^EXP_MIN; then N_FINE positive fine buckets; HUGE_BUCKET = v >= 2^EXP_MAX
ZERO_BUCKET = N_FINE + 1
HUGE_BUCKET = 2 * N_FINE + 2
N_BUCKETS = 2 * N_FINE + 3
#: biased exponent of the first fine bucket
E_FIRST = EXP_MIN + 1023
RELATIVE_ERROR = 2.0 ** -MANTISSA_BITS
ABSOLUTE_ERROR_NEAR_ZERO = 2.0 ** (EXP_MIN + 1)


# --- exact sums ------------------------------------------------------------------------------

def exact_accumulator(values) -> np.ndarray:
    """The exact-sum accumulator (int64 ``[2, EXP_BINS]``) of finite float64 ``values``.

    Vectorised: the high part of each value is the value with its low SPLIT_BITS significand
    bits cleared, the low part the (exact) rest; per exponent column, float64 sums of at most
    2^25 such parts are exact (they are multiples of the column's unit below 2^52 of it)."""
    v = np.ascontiguousarray(values, dtype=np.float64).ravel()
    acc = np.zeros((2, EXP_BINS), dtype=np.int64)
    if not len(v):
        return acc
    unit = np.maximum(np.arange(EXP_BINS), 1) - 1075       # log2 of each column's lowest bit
    for start in range(0, len(v), _BLOCK):
        blk = v[start:start + _BLOCK]
        b = blk.view(np.int64)
        e = (b >> 52) & 0x7FF
        if e.max() > EXP_BINS - 2 - 2 * SPLIT_BITS:   # |v| > 2^971: sums could overflow
            return _exact_accumulator_int(v)
        hi = (b & ~np.int64((1 << SPLIT_BITS) - 1)).view(np.float64)
        lo = blk - hi
        e0 = int(e.min())
        cols = slice(e0, int(e.max()) + 1)
        e -= e0
        u = unit[cols]
        acc[0, cols] += np.ldexp(np.bincount(e, weights=hi), -(u + SPLIT_BITS)).astype(np.int64)
        acc[1, cols] += np.ldexp(np.bincount(e, weights=lo), -u).astype(np.int64)
    return acc


def _exact_accumulator_int(v: np.ndarray) -> np.ndarray:
    """:func:`exact_accumulator` in integer arithmetic (any finite magnitude)."""
    acc = np.zeros((2, EXP_BINS), dtype=np.int64)
    for start in range(0, len(v), _BLOCK):
        b = v[start:start + _BLOCK].view(np.int64)
        e = (b >> 52) & 0x7FF
        m = (b & ((1 << 52) - 1)) | ((e != 0).astype(np.int64) << 52)
        neg = b < 0
        hi, lo = m >> SPLIT_BITS, m & ((1 << SPLIT_BITS) - 1)
        # float64 weights: |partial sums| < 2^25 * 2^27 = 2^52, exact
        acc[0] += np.bincount(e, weights=np.where(neg, -hi, hi), minlength=EXP_BINS).astype(np.int64)
        acc[1] += np.bincount(e, weights=np.where(neg, -lo, lo), minlength=EXP_BINS).astype(np.int64)
    return acc


def exact_total(acc: np.ndarray) -> float:
    """The correctly rounded double of the exact sum held by ``acc`` (round half to even)."""
    idx = np.flatnonzero(acc[0] | acc[1])
    if not len(idx):
        return 0.0
    total, shift = 0, 0
    for e, h, l in zip(reversed(idx.tolist()), reversed(acc[0, idx].tolist()), reversed(acc[1, idx].tolist())):
        e = max(e, 1) - 1                   # the column's unit is 2^(e - 1074)
        if total:
            total <<= shift - e
        total += (h << SPLIT_BITS) + l
        shift = e
    total <<= shift
    try:
        return total / (1 << 1074)
    except OverflowError:
        return math.inf if total > 0 else -math.inf


def exact_sum(values) -> float:
    """Σ values, correctly rounded (finite values only; the same double for any order).

    Short inputs go through ``math.fsum`` (also correctly rounded, cheaper below ~2000 values)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if len(v) <= _FSUM_MAX:
        return math.fsum(v.tolist())
    return exact_total(exact_accumulator(v))


# --- fine histograms -------------------------------------------------------------------------

def bucket_of(values) -> np.ndarray:
    """Bucket number (int64) of each finite float64 value (layout: module docstring)."""
    v = np.ascontiguousarray(values, dtype=np.float64).ravel()
    b = v.view(np.int64)
    e = (b >> 52) & 0x7FF
    fine = ((e - E_FIRST) << MANTISSA_BITS) | ((b >> (52 - MANTISSA_BITS)) & ((1 << MANTISSA_BITS) - 1))
    out = np.where(b >= 0, ZERO_BUCKET + 1 + fine, ZERO_BUCKET - 1 - fine)
    out = np.where(e < E_FIRST, ZERO_BUCKET, out)
    out = np.where(e >= E_FIRST + (EXP_MAX - EXP_MIN), np.where(b >= 0, HUGE_BUCKET, 0), out)
    return out.astype(np.int64)


def bucket_of_value(v: float) -> int:
    """:func:`bucket_of` of one finite float (pure Python: ~1 µs against ~25 µs through numpy;
    the streaming read-out calls it twice per quantity)."""
    (b,) = struct.unpack("<q", struct.pack("<d", v))
    e = (b >> 52) & 0x7FF
    if e < E_FIRST:
        return ZERO_BUCKET
    if e >= E_FIRST + (EXP_MAX - EXP_MIN):
        return HUGE_BUCKET if b >= 0 else 0
    fine = ((e - E_FIRST) << MANTISSA_BITS) | ((b >> (52 - MANTISSA_BITS)) & ((1 << MANTISSA_BITS) - 1))
    return ZERO_BUCKET + 1 + fine if b >= 0 else ZERO_BUCKET - 1 - fine


def histogram(values) -> np.ndarray:
    """Counts per bucket (int64 ``[N_BUCKETS]``) of finite float64 ``values``."""
    return np.bincount(bucket_of(values), minlength=N_BUCKETS).astype(np.int64)


def bucket_bounds(j: int) -> tuple[float, float]:
    """Value range of bucket ``j``: [lo, hi) for v >= 0, (lo, hi] below zero (the end
    buckets reach ±inf)."""
    if j == ZERO_BUCKET:
        return -2.0 ** EXP_MIN, 2.0 ** EXP_MIN
    if j == 0:
        return -math.inf, -2.0 ** EXP_MAX
    if j == HUGE_BUCKET:
        return 2.0 ** EXP_MAX, math.inf
    fine = j - ZERO_BUCKET - 1 if j > ZERO_BUCKET else ZERO_BUCKET - 1 - j
    e, sub = divmod(fine, 1 << MANTISSA_BITS)
    scale = 2.0 ** (EXP_MIN + e)
    lo = scale * (1.0 + sub * RELATIVE_ERROR)
    hi = scale * (1.0 + (sub + 1) * RELATIVE_ERROR)
    return (lo, hi) if j > ZERO_BUCKET else (-hi, -lo)


def quantile_from_histogram(hist: np.ndarray, n: int, vmin: float, vmax: float,
                            qs: Sequence[float], offset: int = 0) -> tuple[list[float], float]:
    """Quantiles ``qs`` of the ``n`` values counted in ``hist`` (exact min ``vmin``, max ``vmax``;
    ``hist[i]`` counts bucket ``offset + i``: a slice that holds the buckets of vmin..vmax will do).

    np.quantile's "linear" method on estimated order statistics: the j-th smallest value is
    placed uniformly inside its bucket ((r + 1/2) / count of the way, clamped to [vmin, vmax];
    j = 0 and n - 1 are vmin and vmax exactly). Each estimate shares its bucket with the exact
    order statistic, so the error is below one bucket width (:data:`RELATIVE_ERROR` of the
    value). Returns (quantiles, rank error bound): the largest share of the n values held by a
    bucket that was read, i.e. the exact quantile's rank is within that of the estimate's.
    """
    first, end = bucket_of_value(vmin), bucket_of_value(vmax)
    used = hist[first - offset:end - offset + 1]       # the buckets of vmin .. vmax hold every value
    cum = np.cumsum(used)
    rank_err = 0.0

    def order_stat(j: int) -> float:
        nonlocal rank_err
        if j <= 0:
            return vmin
        if j >= n - 1:
            return vmax
        b = int(np.searchsorted(cum, j, side="right"))
        c = int(used[b])
        rank_err = max(rank_err, c / n)
        lo, hi = bucket_bounds(first + b)
        lo, hi = max(lo, vmin), min(hi, vmax)
        r = j - (int(cum[b]) - c)
        return min(max(lo + (r + 0.5) / c * (hi - lo), vmin), vmax)

    out = []
    for q in qs:
        pos = q * (n - 1)
        lo_i = min(int(math.floor(pos)), n - 1)
        hi_i = min(lo_i + 1, n - 1)
        t = pos - lo_i
        a, b = order_stat(lo_i), order_stat(hi_i)
        d = b - a
        out.append(b - d * (1.0 - t) if t >= 0.5 else a + d * t)
    return out, rank_err
