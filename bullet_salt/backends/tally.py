"""The compiled tally of event rows: the streaming statistics' one pass over a chunk (numba).

It lives in the engines layer so that numba stays there; :mod:`bullet_salt.stream` calls it.
A chunk is float64 rows in the reference kernel's layout (:data:`COLUMNS`; any backend's
table converts to it, :func:`bullet_salt.events.table_rows`), of one particle, in time order.
Every row is tallied once, in the chunk that also holds its next row (or in the particle's
last chunk): the chunk protocol of :meth:`bullet_salt.backends.Backend.run_chunks`.

Per row the tally computes what :func:`bullet_salt.events.build_table` derives from the next
row (flight_time = t' - t, distance = x' - x, rise = height - y, mean_vx = distance /
flight_time) with the same float64 operations, sorts the rows into the classes of
:mod:`bullet_salt.stats`'s subsets and adds each finite value to its quantity's count, min,
max, exact sum and fine histogram (:mod:`bullet_salt.lattice`). The classes are disjoint
(class 0: resolved bounces and the impacts that end them; class 1: every other flight and
impact), so each value is added once; "all" is the merge of both classes. The same pass runs
the plausibility monitor's row checks (:func:`bullet_salt.plausibility.row_violations`, the
same formulas and operation order). :func:`quantiles` reads the quantiles back out of the fine
histograms (:meth:`bullet_salt.stream.PartialStatistics.result`).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import lattice as L
from ..events import KINDS, ROW_COLUMNS

__all__ = ["tally", "tally_landing", "landing_state", "quantiles", "scratch", "COLUMNS",
           "RESOLVED_COLUMNS"]

#: row layout (the reference kernel's output columns 0..12)
COLUMNS = ROW_COLUMNS
#: the columns the tally reads, by name
C_KIND, C_T, C_PHASE, C_X, C_Y, C_VY_IN, C_VX_OUT, C_VY_OUT, C_VSY, C_CONTACT, C_HEIGHT = (
    COLUMNS.index(c) for c in ("kind_code", "t", "phase", "x", "y", "vy_in", "vx_out", "vy_out",
                               "vsy", "contact", "height"))
#: the reference's ω r before / after the event, after them (checked finite when present)
C_WR_IN, C_WR_OUT = len(COLUMNS), len(COLUMNS) + 1
#: kind_code of an impact
IMPACT = float(KINDS.index("impact"))
#: count columns per class: flights, backward, forward, impacts, impacts on a descending plate
N_BOUNCES, N_BACKWARD, N_FORWARD, N_IMPACTS, N_DOWN = range(5)
#: quantity order (stats.QUANTITIES)
HEIGHT, RISE, DISTANCE, FLIGHT_TIME, MEAN_VX, REBOUND_VX, INCIDENT_VY, PHASE = range(8)
#: columns of a resolved-bounce row (store = "resolved"): launch time and the eight quantities
RESOLVED_COLUMNS = ("t", "height", "rise", "distance", "flight_time", "mean_vx", "rebound_vx",
                    "incident_vy", "phase")
#: the monitor parameters (float64 vector): roundoff, Aω [m/s], e_max, rebound tolerance
#: [m/s], depth [m], ay [m]; and its counts' order (plausibility.CHECKS)
MON_ROUNDOFF, MON_AW, MON_EMAX, MON_TOL, MON_DEPTH, MON_AY = range(6)
GAIN, NON_FINITE, BELOW = range(3)
#: row columns the monitor needs finite (plausibility.FINITE_COLUMNS: t .. vsy)
_FINITE_FIRST, _FINITE_END = C_T, C_VSY + 1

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


#: rows staged at a time: the staging buffer (2 x 8 x BLOCK float64, 512 kB) stays in cache
BLOCK = 4096


def scratch() -> np.ndarray:
    """The staging buffer of :func:`tally` (one per thread; reused for every chunk)."""
    return np.empty((2, 8, BLOCK))


@njit(cache=True, nogil=True, inline="always")
def _phase(p):
    """(p + pi) % 2 pi, the same double; the modulo only when p + pi is outside [0, 4 pi)
    (on [2 pi, 4 pi) the remainder x - 2 pi is exact, Sterbenz)."""
    x = p + math.pi
    if x >= 0.0 and x < 2.0 * _TWO_PI:
        return x - _TWO_PI if x >= _TWO_PI else x
    return x % _TWO_PI


@njit(cache=True, nogil=True)
def _check_rows(rows, start, end, spins, mon, mon_counts):
    """The monitor's row checks of rows[start:end] (plausibility.row_violations: same formulas)."""
    roundoff, aw, emax, rtol = mon[MON_ROUNDOFF], mon[MON_AW], mon[MON_EMAX], mon[MON_TOL]
    depth, ay = mon[MON_DEPTH], mon[MON_AY]
    n_bad = n_gain = n_below = 0
    for i in range(start, end):
        z = 0.0                                       # x - x: NaN exactly when x is not finite
        for c in range(_FINITE_FIRST, _FINITE_END):
            z += rows[i, c] - rows[i, c]
        if spins:
            z += (rows[i, C_WR_IN] - rows[i, C_WR_IN]) + (rows[i, C_WR_OUT] - rows[i, C_WR_OUT])
        if z != z:
            n_bad += 1
            continue
        vy_in, vy_out, vsy = rows[i, C_VY_IN], rows[i, C_VY_OUT], rows[i, C_VSY]
        tol = roundoff * (aw + abs(vy_in) + abs(vsy)) + rtol
        if rows[i, C_KIND] == IMPACT and abs(vy_out - vsy) > emax * abs(vy_in - vsy) + tol:
            n_gain += 1
        y = rows[i, C_Y]
        if y < ay - depth and y < ay * math.sin(rows[i, C_PHASE]) - depth:
            n_below += 1
    mon_counts[NON_FINITE] += n_bad
    mon_counts[GAIN] += n_gain
    mon_counts[BELOW] += n_below


@njit(cache=True, nogil=True)
def _new_block(i, last, rows, check, spins, mon, mon_counts, vals, k, nq, vmin, vmax, acc, hist):
    """At row i, the start of a block: flush the previous block's staged values and run the
    monitor's checks on this block's rows (both tallies)."""
    if i > 0:
        _flush(vals, k, nq, vmin, vmax, acc, hist)
    if check:
        _check_rows(rows, i, min(i + BLOCK, last), spins, mon, mon_counts)


@njit(cache=True, nogil=True, error_model="numpy")
def tally(rows, final, prev_resolved, min_ft, min_rise, tie, counts, nq, vmin, vmax, acc, hist,
          res_out, vals, mon, mon_counts):
    """Tally one chunk of one particle (module docstring); returns (prev_resolved, n_res).

    rows: float64 [m, >= 13] (:data:`COLUMNS`; with >= 15 columns, 13 and 14 are checked
    finite too: the reference's ω r); final: the particle's last chunk (its last row is
    tallied too, as a row without a next event); prev_resolved: whether the row before
    rows[0] (the previous chunk's) is a resolved flight. min_ft [s], min_rise [m]: the
    :class:`bullet_salt.stats.Resolution`; tie [m]: ``DISTANCE_TIE``. Class 0: resolved
    bounces and the impacts ending them, class 1: the other flights and impacts. counts int64
    [2, 5]; nq int64 [2, 8]; vmin, vmax float64 [2, 8]; acc int64 [2, 8, 2, 2048]; hist int64
    [2, 8, N_BUCKETS]. res_out: float64 [k, 9] receives up to k resolved bounces
    (:data:`RESOLVED_COLUMNS`; k = 0: none kept), n_res of them. vals: :func:`scratch`.
    mon: monitor parameters (``MON_*``); mon_counts int64 [3] (``GAIN,
    NON_FINITE, BELOW``) gets the row checks' counts (mon[MON_DEPTH] = NaN: no checks).
    Returns the resolved-flight flag of the last row tallied.

    Per block of BLOCK rows: the monitor's checks (:func:`_check_rows`), then the rows' values
    are staged per (class, quantity), then each staged list goes through one tight loop (the
    arrays it updates stay in cache). Rows are read by index, not as row views (a view per row
    costs reference-count calls).
    """
    m = rows.shape[0]
    last = m if final else m - 1
    n_res = 0
    cap = res_out.shape[0]
    k = np.zeros((2, 8), dtype=np.int64)
    check = not math.isnan(mon[MON_DEPTH])
    spins = rows.shape[1] > C_WR_OUT
    for i in range(last):
        if i % BLOCK == 0:                                # once per block, not per row
            _new_block(i, last, rows, check, spins, mon, mon_counts, vals, k, nq, vmin, vmax, acc, hist)
        if rows[i, C_KIND] == IMPACT:                     # an impact ends the previous interval
            s = 0 if prev_resolved else 1
            counts[s, N_IMPACTS] += 1
            counts[s, N_DOWN] += rows[i, C_VSY] < 0.0
            vals[s, INCIDENT_VY, k[s, INCIDENT_VY]] = -rows[i, C_VY_IN]
            k[s, INCIDENT_VY] += 1
            vals[s, PHASE, k[s, PHASE]] = _phase(rows[i, C_PHASE])
            k[s, PHASE] += 1
        resolved = False
        if i + 1 < m and rows[i, C_CONTACT] <= 0.5:       # a free flight to the next row
            ft = rows[i + 1, C_T] - rows[i, C_T]
            if math.isfinite(ft):
                dist = rows[i + 1, C_X] - rows[i, C_X]
                h = rows[i, C_HEIGHT]
                rise = h - rows[i, C_Y]
                mvx = dist / ft
                resolved = ft >= min_ft and rise >= min_rise
                s = 0 if resolved else 1
                counts[s, N_BOUNCES] += 1
                counts[s, N_BACKWARD] += dist < -tie
                counts[s, N_FORWARD] += dist > tie
                j = k[s, HEIGHT]                          # the six flight quantities share a count
                vals[s, HEIGHT, j] = h
                vals[s, RISE, j] = rise
                vals[s, DISTANCE, j] = dist
                vals[s, FLIGHT_TIME, j] = ft
                vals[s, MEAN_VX, j] = mvx
                vals[s, REBOUND_VX, j] = rows[i, C_VX_OUT]
                k[s, HEIGHT] = j + 1
                if resolved and n_res < cap:
                    o, landed = n_res, rows[i + 1, C_KIND] == IMPACT
                    res_out[o, 0] = rows[i, C_T]; res_out[o, 1] = h; res_out[o, 2] = rise
                    res_out[o, 3] = dist; res_out[o, 4] = ft; res_out[o, 5] = mvx
                    res_out[o, 6] = rows[i, C_VX_OUT]
                    res_out[o, 7] = -rows[i + 1, C_VY_IN] if landed else math.nan
                    res_out[o, 8] = _phase(rows[i + 1, C_PHASE]) if landed else math.nan
                    n_res += 1
        prev_resolved = resolved
    _flush(vals, k, nq, vmin, vmax, acc, hist)
    return prev_resolved, n_res


@njit(cache=True, nogil=True)
def _flush(vals, k, nq, vmin, vmax, acc, hist):
    """Add every staged value and empty the stage."""
    for s in range(2):
        for q in range(8):          # the six flight quantities share the count k[s, HEIGHT]
            kk = k[s, HEIGHT] if q < INCIDENT_VY else k[s, q]
            _add_values(vals[s, q], kk, s, q, nq, vmin, vmax, acc, hist)
        for q in range(8):
            k[s, q] = 0


# --- the "landing" definition (stats.landing_bounces) -------------------------------------------

#: length of a particle's landing state (:func:`tally_landing`): rows tallied, then per subset
#: (resolved, all) an open bounce's [open, x, t, y, vx_out, highest y so far]
LANDING_STATE = 13


def landing_state() -> np.ndarray:
    """A particle's initial :func:`tally_landing` state (no row tallied, no bounce open)."""
    return np.zeros(LANDING_STATE)


@njit(cache=True, nogil=True, error_model="numpy")
def tally_landing(rows, final, prev_resolved, lstate, min_ft, min_rise, tie, counts, nq, vmin, vmax,
                  acc, hist, res_out, vals, mon, mon_counts):
    """:func:`tally` for the ``"landing"`` bounce definition; returns (prev_resolved, n_res).

    A bounce runs from one visible landing (an impact ending a visible flight: for subset 0
    "resolved" one of ``Resolution``, for subset 1 "all" any impact) to the particle's next one,
    or from the particle's first row when it starts a visible flight
    (:func:`bullet_salt.stats.landing_bounces`). Its quantities, with the table's float64
    operations (:func:`bullet_salt.stats.landing_values`): distance = x_e - x_s, flight_time
    = t_e - t_s, mean_vx = distance / flight_time, height = the highest row height in [s, e)
    (NaN if one is NaN, as ``np.maximum``), rise = height - y_s, rebound_vx = vx_out_s; incident
    vy and phase of every visible landing. Here index 0 / 1 of counts, nq, vmin, vmax, acc and
    hist is the *subset* (resolved / all; not disjoint classes): "all" is read from index 1.
    lstate: float64 [LANDING_STATE] (:func:`landing_state`), the particle's open bounces,
    carried from chunk to chunk. res_out receives the resolved bounces (launch time t_s and the
    eight quantities, incident vy and phase of the closing landing). Other arguments: :func:`tally`.
    """
    m = rows.shape[0]
    last = m if final else m - 1
    n_res = 0
    cap = res_out.shape[0]
    k = np.zeros((2, 8), dtype=np.int64)
    check = not math.isnan(mon[MON_DEPTH])
    spins = rows.shape[1] > C_WR_OUT
    for i in range(last):
        if i % BLOCK == 0:                                # once per block, not per row
            _new_block(i, last, rows, check, spins, mon, mon_counts, vals, k, nq, vmin, vmax, acc, hist)
        h = math.nan
        fm_all = False
        fm_res = False
        if i + 1 < m:
            h = rows[i, C_HEIGHT]
            if rows[i, C_CONTACT] <= 0.5 and math.isfinite(rows[i + 1, C_T] - rows[i, C_T]):
                fm_all = True
                fm_res = rows[i + 1, C_T] - rows[i, C_T] >= min_ft and h - rows[i, C_Y] >= min_rise
        first = lstate[0] == 0.0
        impact = rows[i, C_KIND] == IMPACT
        for s in range(2):
            o = 1 + 6 * s
            im = impact and (s == 1 or prev_resolved)
            fm = fm_res if s == 0 else fm_all
            if im:
                counts[s, N_IMPACTS] += 1
                counts[s, N_DOWN] += rows[i, C_VSY] < 0.0
                vals[s, INCIDENT_VY, k[s, INCIDENT_VY]] = -rows[i, C_VY_IN]
                k[s, INCIDENT_VY] += 1
                vals[s, PHASE, k[s, PHASE]] = _phase(rows[i, C_PHASE])
                k[s, PHASE] += 1
                if lstate[o] != 0.0:                      # this landing closes the open bounce
                    dist = rows[i, C_X] - lstate[o + 1]
                    dur = rows[i, C_T] - lstate[o + 2]
                    hmax = lstate[o + 5]
                    rise = hmax - lstate[o + 3]
                    mvx = dist / dur
                    counts[s, N_BOUNCES] += 1
                    counts[s, N_BACKWARD] += dist < -tie
                    counts[s, N_FORWARD] += dist > tie
                    j = k[s, HEIGHT]
                    vals[s, HEIGHT, j] = hmax
                    vals[s, RISE, j] = rise
                    vals[s, DISTANCE, j] = dist
                    vals[s, FLIGHT_TIME, j] = dur
                    vals[s, MEAN_VX, j] = mvx
                    vals[s, REBOUND_VX, j] = lstate[o + 4]
                    k[s, HEIGHT] = j + 1
                    if s == 0 and n_res < cap:
                        r = n_res
                        res_out[r, 0] = lstate[o + 2]; res_out[r, 1] = hmax; res_out[r, 2] = rise
                        res_out[r, 3] = dist; res_out[r, 4] = dur; res_out[r, 5] = mvx
                        res_out[r, 6] = lstate[o + 4]; res_out[r, 7] = -rows[i, C_VY_IN]
                        res_out[r, 8] = _phase(rows[i, C_PHASE])
                        n_res += 1
            if im or (first and fm):                      # a bounce opens here
                lstate[o] = 1.0
                lstate[o + 1] = rows[i, C_X]
                lstate[o + 2] = rows[i, C_T]
                lstate[o + 3] = rows[i, C_Y]
                lstate[o + 4] = rows[i, C_VX_OUT]
                lstate[o + 5] = h
            elif lstate[o] != 0.0:
                hm = lstate[o + 5]
                if not math.isnan(hm) and (math.isnan(h) or h > hm):
                    lstate[o + 5] = h
        prev_resolved = fm_res
        lstate[0] += 1.0
    _flush(vals, k, nq, vmin, vmax, acc, hist)
    return prev_resolved, n_res


# --- the quantile read-out (PartialStatistics.result) --------------------------------------------
# lattice.quantile_from_histogram for the eight quantities of one subset at once, with the same
# float operations in the same order, so it returns the same doubles (tests/test_stream.py); the
# pure-Python read-out of 16 quantities cost ~3 ms, a few per cent of a 1e5-event sweep task.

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
