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
same formulas and operation order).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .. import lattice as L
from ..events import ROW_COLUMNS

#: row layout (the reference kernel's output columns 0..12)
COLUMNS = ROW_COLUMNS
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
_FINITE_FIRST, _FINITE_END = 1, 11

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


@njit(cache=True, nogil=True)
def _check_row(r, spins, mon, mon_counts):
    """The monitor's row checks of one row (plausibility.row_violations: same formulas)."""
    bad = False
    for c in range(_FINITE_FIRST, _FINITE_END):
        if not math.isfinite(r[c]):
            bad = True
    if spins and not (math.isfinite(r[13]) and math.isfinite(r[14])):
        bad = True
    if bad:
        mon_counts[NON_FINITE] += 1
        return
    vy_in, vy_out, vsy = r[6], r[8], r[10]
    tol = mon[MON_ROUNDOFF] * (mon[MON_AW] + abs(vy_in) + abs(vsy)) + mon[MON_TOL]
    if r[0] == 0.0 and abs(vy_out - vsy) > mon[MON_EMAX] * abs(vy_in - vsy) + tol:
        mon_counts[GAIN] += 1
    depth, ay = mon[MON_DEPTH], mon[MON_AY]
    if r[4] < ay - depth and r[4] < ay * math.sin(r[2]) - depth:
        mon_counts[BELOW] += 1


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

    Two passes per block of BLOCK rows: the rows' values are staged per (class, quantity),
    then each staged list goes through one tight loop (the arrays it updates stay in cache).
    """
    m = rows.shape[0]
    last = m if final else m - 1
    n_res = 0
    cap = res_out.shape[0]
    k = np.zeros((2, 8), dtype=np.int64)
    check = not math.isnan(mon[MON_DEPTH])
    spins = rows.shape[1] >= 15
    for i in range(last):
        if i % BLOCK == 0 and i > 0:                      # flush the staged block
            _flush(vals, k, nq, vmin, vmax, acc, hist)
        r = rows[i]
        if check:
            _check_row(r, spins, mon, mon_counts)
        if r[0] == 0.0:                                   # an impact ends the previous interval
            s = 0 if prev_resolved else 1
            counts[s, N_IMPACTS] += 1
            if r[10] < 0.0:
                counts[s, N_DOWN] += 1
            vals[s, INCIDENT_VY, k[s, INCIDENT_VY]] = -r[6]
            k[s, INCIDENT_VY] += 1
            vals[s, PHASE, k[s, PHASE]] = (r[2] + math.pi) % _TWO_PI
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
                resolved = ft >= min_ft and rise >= min_rise
                s = 0 if resolved else 1
                counts[s, N_BOUNCES] += 1
                if dist < -tie:
                    counts[s, N_BACKWARD] += 1
                if dist > tie:
                    counts[s, N_FORWARD] += 1
                j = k[s, HEIGHT]                          # the six flight quantities share a count
                vals[s, HEIGHT, j] = h
                vals[s, RISE, j] = rise
                vals[s, DISTANCE, j] = dist
                vals[s, FLIGHT_TIME, j] = ft
                vals[s, MEAN_VX, j] = mvx
                vals[s, REBOUND_VX, j] = r[7]
                k[s, HEIGHT] = j + 1
                if resolved and n_res < cap:
                    o = res_out[n_res]
                    o[0] = r[1]; o[1] = h; o[2] = rise; o[3] = dist; o[4] = ft; o[5] = mvx
                    o[6] = r[7]; o[7] = -nx[6] if nx[0] == 0.0 else math.nan
                    o[8] = (nx[2] + math.pi) % _TWO_PI if nx[0] == 0.0 else math.nan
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
    spins = rows.shape[1] >= 15
    for i in range(last):
        if i % BLOCK == 0 and i > 0:
            _flush(vals, k, nq, vmin, vmax, acc, hist)
        r = rows[i]
        if check:
            _check_row(r, spins, mon, mon_counts)
        h = math.nan
        fm_all = False
        fm_res = False
        if i + 1 < m:
            h = r[12]
            if r[11] <= 0.5 and math.isfinite(rows[i + 1, 1] - r[1]):
                fm_all = True
                fm_res = rows[i + 1, 1] - r[1] >= min_ft and h - r[4] >= min_rise
        first = lstate[0] == 0.0
        impact = r[0] == 0.0
        for s in range(2):
            o = 1 + 6 * s
            im = impact and (s == 1 or prev_resolved)
            fm = fm_res if s == 0 else fm_all
            if im:
                counts[s, N_IMPACTS] += 1
                if r[10] < 0.0:
                    counts[s, N_DOWN] += 1
                vals[s, INCIDENT_VY, k[s, INCIDENT_VY]] = -r[6]
                k[s, INCIDENT_VY] += 1
                vals[s, PHASE, k[s, PHASE]] = (r[2] + math.pi) % _TWO_PI
                k[s, PHASE] += 1
                if lstate[o] != 0.0:                      # this landing closes the open bounce
                    dist = r[3] - lstate[o + 1]
                    dur = r[1] - lstate[o + 2]
                    hmax = lstate[o + 5]
                    rise = hmax - lstate[o + 3]
                    mvx = dist / dur
                    counts[s, N_BOUNCES] += 1
                    if dist < -tie:
                        counts[s, N_BACKWARD] += 1
                    if dist > tie:
                        counts[s, N_FORWARD] += 1
                    j = k[s, HEIGHT]
                    vals[s, HEIGHT, j] = hmax
                    vals[s, RISE, j] = rise
                    vals[s, DISTANCE, j] = dist
                    vals[s, FLIGHT_TIME, j] = dur
                    vals[s, MEAN_VX, j] = mvx
                    vals[s, REBOUND_VX, j] = lstate[o + 4]
                    k[s, HEIGHT] = j + 1
                    if s == 0 and n_res < cap:
                        out = res_out[n_res]
                        out[0] = lstate[o + 2]; out[1] = hmax; out[2] = rise; out[3] = dist
                        out[4] = dur; out[5] = mvx; out[6] = lstate[o + 4]; out[7] = -r[6]
                        out[8] = (r[2] + math.pi) % _TWO_PI
                        n_res += 1
            if im or (first and fm):                      # a bounce opens here
                lstate[o] = 1.0
                lstate[o + 1] = r[3]
                lstate[o + 2] = r[1]
                lstate[o + 3] = r[4]
                lstate[o + 4] = r[7]
                lstate[o + 5] = h
            elif lstate[o] != 0.0:
                hm = lstate[o + 5]
                if not math.isnan(hm) and (math.isnan(h) or h > hm):
                    lstate[o + 5] = h
        prev_resolved = fm_res
        lstate[0] += 1.0
    _flush(vals, k, nq, vmin, vmax, acc, hist)
    return prev_resolved, n_res
