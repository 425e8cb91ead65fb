"""The reference kernel: :func:`run_particle`, one particle's event loop (numba).

The loop is the event state machine; every segment is a small function of :mod:`.segments`
(closed form, Stokes drag) or :mod:`.nonlinear` (Schiller-Naumann drag), inlined by numba
except the nonlinear ones:

    in flight:   flight -> impact -> after_impact (and the chatter sum):
                                                    FLY / FLY_FREE      -> in flight
                                                    RIDE / RIDE_SUMMED  -> in contact
    in contact:  stick | slide (mass point), roll | slide_sphere (rotating sphere)
                 -> the next contact mode, or released -> a release row -> in flight

Every row is written by :func:`_record` (layout :mod:`.records`); a row's ``height`` (the
highest y of the interval it starts) stays open (NaN) until the next event closes it. The
arrays' layouts, the end reasons and the counters are named in :mod:`.records`, the parameter
vector in :mod:`.parameters`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import config as numba_config
from numba import njit
from numba.extending import intrinsic
from numba.np.arrayobj import populate_array

from ...physics import flight_axis
from ...scatter import chatter_key, restitution_draw
from .chatter import NOT_SUMMABLE, ORDER, SUMMED, collapse, summable
from .contact import CAP, NEVER, NONE_BEFORE, TWO_PI
from .nonlinear import sn_contact, sn_flight, sn_normal, sn_release_wait
from .parameters import AY, E, G, GX, K, KR, LAW, PHASE0, Q, SCHILLER_NAUMANN, SPREAD, W
from .plate import advance_phase, normal_terms, plate_at
from .records import (CAPPED_ROOTS, CHATTER_EXPLICIT, CHATTER_SUMMED, CONTACT, END_CHUNK,
                      END_EVENTS, END_REST, END_TIME, FIN_CONTACT, FIN_T, FIN_VX, FIN_VY, FIN_WR,
                      FIN_X, FIN_Y, FLAG_CONTACT, FLAG_FREE, FLAG_STICK, FORCED_STEPS, F_CMAX,
                      F_HSN, F_SIGMA, F_TH, F_VX, F_VY, F_WR, F_X, F_Y, HEIGHT, IMPACT, I_CYC,
                      I_FLAGS, I_NEV, I_NIMP, I_NREC, I_NZERO, I_RESUME, KIND, PHASE, RELEASE,
                      S_T, S_VX, S_VY, S_WR, S_X, S_Y, T, VSX, VSY, VX_IN, VX_OUT, VY_IN, VY_OUT,
                      WR_IN, WR_OUT, X, Y)
from .segments import (FLY, FLY_FREE, RIDE, RIDE_SUMMED, after_impact, at_accumulation,
                       contact_mode, flight, free_start, impact, release_time, roll, slide,
                       slide_sphere, stick, stick_margins)

__all__ = ["run_particle"]


@intrinsic
def _borrowed_view(typingctx, arr):
    """A view of ``arr`` that owns nothing (no meminfo): numba does not reference-count it.

    The loop's helpers are inlined, and numba counts every array an inlined helper receives
    as a new reference: an atomic increment and decrement around each call, about 8 % of the
    loop (docs/reference.md, "The split kernel"). :func:`run_particle` works on borrowed views
    of its arguments, which its caller holds for the whole call; no view outlives the call
    (the kernel returns scalars). Never borrow an array the kernel allocates itself. With
    numba's JIT disabled (``NUMBA_DISABLE_JIT=1``) :data:`_borrowed` is the identity."""
    def codegen(context, builder, sig, args):
        src = context.make_array(sig.args[0])(context, builder, args[0])
        dst = context.make_array(sig.return_type)(context, builder)
        populate_array(dst, data=src.data, shape=src.shape, strides=src.strides,
                       itemsize=src.itemsize, meminfo=None)
        return dst._getvalue()
    return arr(arr), codegen


#: the borrowed view of an array (:func:`_borrowed_view`), or the array itself without the JIT
_borrowed = (lambda arr: arr) if numba_config.DISABLE_JIT else _borrowed_view


# --- rows, final state, saved state -------------------------------------------------------------

@njit(cache=True, inline="always")
def _close_row(out, nrow, cmax):
    """The previous row's flight has ended: store its highest y."""
    if nrow > 0:
        out[nrow - 1, HEIGHT] = cmax


@njit(cache=True, inline="always")
def _emit(out, nrow, cmax, kind, t, th, x, y, vx_in, vy_in, vx_out, vy_out, vsx, vsy, contact,
          wr_in, wr_out):
    """Close the previous row and write event row ``nrow``; returns the next row index."""
    _close_row(out, nrow, cmax)
    out[nrow, KIND] = kind; out[nrow, T] = t; out[nrow, PHASE] = th; out[nrow, X] = x
    out[nrow, Y] = y; out[nrow, VX_IN] = vx_in; out[nrow, VY_IN] = vy_in
    out[nrow, VX_OUT] = vx_out; out[nrow, VY_OUT] = vy_out; out[nrow, VSX] = vsx
    out[nrow, VSY] = vsy; out[nrow, CONTACT] = contact; out[nrow, HEIGHT] = math.nan
    out[nrow, WR_IN] = wr_in; out[nrow, WR_OUT] = wr_out
    return nrow + 1


@njit(cache=True, inline="always")
def _record(out, nrow, nrec, nev, n_rows, skip, cmax, kind, t, th, x, y, vx_in, vy_in, vx_out,
            vy_out, vsx, vsy, contact, wr_in, wr_out):
    """Count an event and write its row unless it is in the skipped transient.

    Returns (nrow, nrec, nev, done): ``done`` if the run had recorded all ``n_rows`` rows
    already (this event only closed the last row's flight)."""
    if nev >= skip:
        if nrec == n_rows:
            _close_row(out, nrow, cmax)
            return nrow, nrec, nev, True
        nrec += 1
        nrow = _emit(out, nrow, cmax, kind, t, th, x, y, vx_in, vy_in, vx_out, vy_out, vsx, vsy,
                     contact, wr_in, wr_out)
    return nrow, nrec, nev + 1, False


@njit(cache=True, inline="always")
def _finish_in_flight(fin, t_end, s, x, y, vx, vy, wr, g, k, kr, gx):
    """t_end is reached in flight, s after the last event: the final state (g: g_n, gx: the
    tangential gravity)."""
    fin[FIN_T] = t_end
    fin[FIN_X], fin[FIN_VX] = flight_axis(s, x, vx, gx, k)
    fin[FIN_Y], fin[FIN_VY] = flight_axis(s, y, vy, -g, k)
    fin[FIN_WR] = wr * math.exp(-kr * s)


@njit(cache=True, inline="always")
def _finish_on_plate(fin, t_end, x, vx, wr, ay, w, th):
    """t_end is reached in contact, at plate phase th: the final state (on the plate, moving
    with it normally)."""
    fin[FIN_T] = t_end; fin[FIN_X] = x; fin[FIN_Y] = ay * math.sin(th); fin[FIN_VX] = vx
    fin[FIN_VY] = ay * w * math.cos(th); fin[FIN_CONTACT] = 1.0; fin[FIN_WR] = wr


@njit(cache=True, inline="always")
def _save(istate, fstate, cyc, nev, nrec, nzero, nimp, in_contact, start_free, stick_, th, x,
          y, vx, vy, wr, sigma, cmax, hsn):
    """Store the loop state (a chunk is full)."""
    istate[I_RESUME] = 1
    istate[I_CYC], istate[I_NEV], istate[I_NREC], istate[I_NZERO] = cyc, nev, nrec, nzero
    istate[I_NIMP] = nimp
    istate[I_FLAGS] = ((FLAG_CONTACT if in_contact else 0) | (FLAG_FREE if start_free else 0)
                       | (FLAG_STICK if stick_ else 0))
    fstate[F_TH], fstate[F_X], fstate[F_Y], fstate[F_VX], fstate[F_VY] = th, x, y, vx, vy
    fstate[F_WR], fstate[F_SIGMA], fstate[F_CMAX], fstate[F_HSN] = wr, sigma, cmax, hsn


@njit(cache=True, nogil=True)
def run_particle(P, start, n_rows, t_end, skip, rkey, out, counters, fin, istate, fstate):
    """Simulate one particle; write its events into ``out``, resumably.

    Parameters
    ----------
    P : float64 array [P_SIZE]
        The scene (:func:`.parameters.params_vector`).
    start : float64 array [START_SIZE]
        The particle's start (``S_T`` .. ``S_WR``, :mod:`.records`): t0 [s], x, y [m],
        v_x, v_y [m/s], ω r [m/s] (0 for the mass point, P[Q] = 0).
    n_rows : int
        Events to record in all (-1: no cap).
    t_end : float
        End time [s] (-1: none).
    skip : int
        Events of the transient, not recorded.
    rkey : uint64
        The particle's scatter stream key (:func:`bullet_salt.scatter.stream_key`): impact j
        uses e_j = restitution_draw(rkey, j, e, P[SPREAD]) when P[SPREAD] > 0, else e (j
        counts impacts over all calls).
    out : float64 array [rows, N_OUT]
        Receives the rows (layout :mod:`.records`); a row's height is NaN until its flight
        ends (the next event).
    counters : int64 array [N_COUNTERS]
        Incremented (``CAPPED_ROOTS``, ``FORCED_STEPS``, ``CHATTER_SUMMED``,
        ``CHATTER_EXPLICIT``).
    fin : float64 array [FIN_SIZE]
        Receives the state at the last event, at t_end or at rest (``FIN_*``).
    istate, fstate : int64 array [I_SIZE], float64 array [F_SIZE]
        The saved loop state; ``istate[I_RESUME] = 0`` for a fresh start.

    Returns
    -------
    (rows written, end reason)
        END_EVENTS, END_TIME, END_REST, or END_CHUNK: ``out`` is full and more rows may come;
        the loop state is saved in ``istate``, ``fstate`` and the last row's height is still
        open. To resume, copy that row to ``out[0]`` and call again with the same arguments:
        the rows that follow are exactly those of one call with a large enough ``out``.

    Optional physics (the mass point only; docs/assumptions.md): ``g`` below is the normal
    gravity g_n = g cos α and ``gx`` = -g sin α acts in flight, sticking and sliding; the
    plate's x stroke leads by φ_x (every use of v_sx, a_sx, x_s); Schiller-Naumann drag
    (P[LAW]) integrates the flight and the riding with :mod:`bullet_salt.nonlinear_flight`.
    """
    # the arguments as views the helpers receive without reference counts (_borrowed)
    P, out, counters, fin = _borrowed(P), _borrowed(out), _borrowed(counters), _borrowed(fin)
    istate, fstate = _borrowed(istate), _borrowed(fstate)
    g, k, ay, w, e = P[G], P[K], P[AY], P[W], P[E]
    kr, spread, phase0 = P[KR], P[SPREAD], P[PHASE0]
    rot = P[Q] > 0.0
    cap = out.shape[0]
    gx = P[GX] + 0.0
    sn_law = P[LAW] == SCHILLER_NAUMANN
    c_p, c_m = stick_margins(P)
    _g, na, nb = normal_terms(P)
    if istate[I_RESUME] == 0:
        nimp = 0  # impacts so far (the scatter counter)
        wr = start[S_WR]
        nzero = 0  # consecutive zero-length contact segments
        full = w * start[S_T] + phase0
        cyc = np.int64(math.floor(full / TWO_PI))
        th = full - cyc * TWO_PI
        cyc, th = advance_phase(cyc, th, 0.0)
        x, y, vx, vy = start[S_X], start[S_Y], start[S_VX], start[S_VY]
        nrow = 0
        nev = 0
        nrec = 0  # rows recorded, all calls
        in_contact = False
        start_free = False  # flight starting at h = h' = 0 with N <= 0: jump to N's next zero
        stuck = True
        sigma = 0.0
        cmax = -math.inf  # running max of y for the pending row
        hsn = 0.0  # the nonlinear integrator's next step size (0: its own first guess)
    else:  # resume: out[0] is the previous call's last row, its height still open
        cyc, nev, nrec, nzero = istate[I_CYC], istate[I_NEV], istate[I_NREC], istate[I_NZERO]
        nimp, flags = istate[I_NIMP], istate[I_FLAGS]
        in_contact = (flags & FLAG_CONTACT) != 0
        start_free = (flags & FLAG_FREE) != 0
        stuck = (flags & FLAG_STICK) != 0
        th, x, y, vx, vy = fstate[F_TH], fstate[F_X], fstate[F_Y], fstate[F_VX], fstate[F_VY]
        wr, sigma, cmax, hsn = fstate[F_WR], fstate[F_SIGMA], fstate[F_CMAX], fstate[F_HSN]
        nrow = 1
    cn, cf, cb = np.empty(ORDER + 1), np.empty(ORDER + 1), np.empty(ORDER + 1)   # chatter.collapse
    while True:
        if nrow == cap and (n_rows < 0 or nrec < n_rows):   # full: save the loop state
            _save(istate, fstate, cyc, nev, nrec, nzero, nimp, in_contact, start_free, stuck, th,
                  x, y, vx, vy, wr, sigma, cmax, hsn)
            return nrow, END_CHUNK
        t_now = (cyc * TWO_PI + th - phase0) / w
        fin[FIN_T] = t_now; fin[FIN_X] = x; fin[FIN_Y] = y; fin[FIN_VX] = vx; fin[FIN_VY] = vy
        fin[FIN_CONTACT] = 1.0 if in_contact else 0.0
        fin[FIN_WR] = wr
        s_max = math.inf if t_end < 0.0 else t_end - t_now
        if s_max <= 0.0:
            return nrow, END_TIME
        if not in_contact:
            # ---- flight: the gap search to the next impact ----
            if sn_law:
                s0 = min(sn_release_wait(P, th, vx, vy), s_max) if start_free else 0.0
                status, s_hit, dX, dY, vx1, vy1, hsn, cmax = sn_flight(P, th, y, vx, vy, s0, s_max,
                                                                       hsn, cmax)
                x1, y1 = x + dX, y + dY
            else:
                s0 = free_start(P, th) if start_free else 0.0
                status, s_hit, x1, y1, vx1, vy1, cmax = flight(P, th, x, y, vx, vy, s0, s_max, cmax)
            start_free = False
            if status == CAP:
                counters[CAPPED_ROOTS] += 1
            if y > cmax:
                cmax = y
            if status == NONE_BEFORE or status == NEVER:
                if sn_law:
                    fin[FIN_T] = t_end; fin[FIN_X] = x1; fin[FIN_Y] = y1
                    fin[FIN_VX] = vx1; fin[FIN_VY] = vy1; fin[FIN_WR] = wr
                    return nrow, END_TIME
                if t_end >= 0.0:
                    _finish_in_flight(fin, t_end, s_max, x, y, vx, vy, wr, g, k, kr, gx)
                    return nrow, END_TIME
                return nrow, END_REST
            x = x1
            cyc, th = advance_phase(cyc, th, w * s_hit)
            # ---- impact, and the chatter sequence it may start ----
            ei = e if spread == 0.0 else restitution_draw(rkey, nimp, e, spread)
            nimp += 1
            sn, cs, csx, y, vsx, vsy, vx2, vy2, wr1, wr = impact(P, th, s_hit, vx1, vy1, wr, ei)
            if y > cmax:
                cmax = y
            nval = g + na * sn + nb * cs if not sn_law else sn_normal(P, sn, cs, vx2)
            after, u0, keff = after_impact(P, sn_law, vx2, vy1, vy2, vsy, ei, nval)
            s_c = xr_c = w_c = wr_c = 0.0
            if u0 > 0.0:   # a chatter sequence starts: summed, or (not summable) flown
                chatter = NOT_SUMMABLE
                if summable(P, keff, th, u0, nval):
                    ckey = chatter_key(rkey, nimp - 1) if spread > 0.0 else rkey
                    chatter, s_c, xr_c, w_c, wr_c, _h = collapse(
                        P, keff, th, u0, vx2 - vsx, wr, ckey, s_max - s_hit, cn, cf, cb)
                if chatter == NOT_SUMMABLE:
                    after = FLY
                    counters[CHATTER_EXPLICIT] += 1
                else:
                    if chatter == SUMMED:
                        after = RIDE_SUMMED
                    counters[CHATTER_SUMMED] += 1
            if after == RIDE or after == RIDE_SUMMED:
                vy2 = vsy
            in_contact = after == RIDE or after == RIDE_SUMMED
            start_free = after == FLY_FREE
            nrow, nrec, nev, done = _record(
                out, nrow, nrec, nev, n_rows, skip, cmax, IMPACT, (cyc * TWO_PI + th - phase0) / w,
                th, x, y, vx1, vy1, vx2, vy2, vsx, vsy, 1.0 if in_contact else 0.0, wr1, wr)
            if done:
                return nrow, END_EVENTS
            cmax = y
            vx, vy = vx2, vy2
            if after == RIDE_SUMMED:
                # at the accumulation point: on the plate, moving with it normally
                cyc, th, x, y, vx, vy, cmax, sn, cs, csx, vsx = at_accumulation(
                    P, cyc, th, x, cmax, s_c, xr_c, w_c)
                wr = wr_c
                nval = g + na * sn + nb * cs if not sn_law else sn_normal(P, sn, cs, vx)
            if in_contact:
                stuck, sigma = contact_mode(P, sn_law, th, sn, cs, csx, vx, wr, vsx, nval)
            continue
        # ---- contact: y = y_s, v_y = v_sy; stick / slide (roll / slide), until released ----
        if sn_law:
            (end, cyc, th, x, vx, wr, cmax, stuck, sigma, released, nzero, capped, forced,
             hsn) = sn_contact(P, cyc, th, x, vx, wr, cmax, stuck, sigma, nzero, hsn, s_max)
        else:
            s_rel = release_time(P, th)
            if s_rel == math.inf and t_end < 0.0:
                # the plate always pushes: no event can ever follow, the particle stays on it
                fin[FIN_CONTACT] = 1.0
                return nrow, END_REST
            if rot and stuck:
                (end, cyc, th, x, vx, wr, cmax, stuck, sigma, released, nzero, capped,
                 forced) = roll(P, cyc, th, x, vx, wr, cmax, sigma, nzero, s_rel, s_max)
            elif rot:
                (end, cyc, th, x, vx, wr, cmax, stuck, sigma, released, nzero, capped,
                 forced) = slide_sphere(P, cyc, th, x, vx, wr, cmax, sigma, nzero, s_rel, s_max)
            elif stuck:
                (end, cyc, th, x, vx, wr, cmax, stuck, sigma, released, nzero, capped,
                 forced) = stick(P, c_p, c_m, cyc, th, x, vx, wr, cmax, sigma, nzero, s_rel, s_max)
            else:
                (end, cyc, th, x, vx, wr, cmax, stuck, sigma, released, nzero, capped,
                 forced) = slide(P, cyc, th, x, vx, wr, cmax, sigma, nzero, s_rel, s_max)
        if capped:
            counters[CAPPED_ROOTS] += capped
        if forced:
            counters[FORCED_STEPS] += forced
        if end == END_TIME:
            _finish_on_plate(fin, t_end, x, vx, wr, ay, w, th)
            return nrow, END_TIME
        if end == END_REST:
            fin[FIN_CONTACT] = 1.0
            return nrow, END_REST
        if released:
            # ---- release: N reached 0; the particle leaves with the plate's normal velocity ----
            _sn, _cs, _csx, y, vsx, vy = plate_at(P, th)
            nrow, nrec, nev, done = _record(
                out, nrow, nrec, nev, n_rows, skip, cmax, RELEASE, (cyc * TWO_PI + th - phase0) / w,
                th, x, y, vx, vy, vx, vy, vsx, vy, 0.0, wr, wr)
            if done:
                return nrow, END_EVENTS
            cmax = y
            in_contact = False
            start_free = True
            stuck = True
