"""The reference kernel's segments in closed form (Stokes drag): small pure functions over the
parameter vector ``P`` (:mod:`.parameters`) and plain floats, each returning a tuple whose
fields its docstring names. :func:`.kernel.run_particle` calls them as its event state
machine: flight -> impact (and chatter) -> flight, or -> contact (stick / slide, or roll / slide
for the rotating sphere) -> release -> flight.

Phase bookkeeping: time is an integer number of plate cycles ``cyc`` plus a phase θ in
[0, 2π) (:func:`advance_phase`); every segment works in local time s from its start.

A contact segment returns ``(end, cyc, th, x, vx, wr, cmax, stick, sigma, released, nzero,
capped, forced)``: ``end`` GO_ON, or the kernel's END_TIME (t_end reached on the plate, at
the returned state) or END_REST (no event can follow); then the state at the segment's end,
the contact mode that follows (``stick``, slip sign ``sigma``) or ``released`` (N reached 0:
a release row follows), the count of consecutive zero-length segments, and how many root
searches hit their iteration cap (``capped``) and forced steps out of a degenerate
transition (``forced``) it took (the kernel's counters).

The Schiller-Naumann segments are :mod:`.nonlinear` (out of line).
"""
from __future__ import annotations

import math

from numba import njit

from ...physics import apex_time, flight_axis, impact_law, impact_law_spin
from .contact import CAP, FOUND, GAP, ROLL, SLIP, SLIPR, XTOL, first_root, forced_solution, next_down
from .nonlinear import sn_factor, sn_stick_or_slide
from .parameters import AX, AY, G, GX, K, KR, LAM, MU, PHX, Q, ULOCK, W
from .plate import advance_phase, friction_holds, normal_terms, plate_at, plate_max
from .records import END_REST, END_TIME, GO_ON

__all__ = ["FLY", "FLY_FREE", "RIDE", "RIDE_SUMMED", "stick_margins",
           "free_start", "flight",
           "impact", "after_impact", "at_accumulation", "contact_mode", "stick_or_slide",
           "roll_force", "roll_or_slide", "slide_coeffs", "slide_end", "release_time", "stick",
           "slide", "roll", "slide_sphere"]

#: what follows an impact (:func:`after_impact`): a free flight; a free flight from
#: h = h' = 0 with N <= 0 (searched from where N rises through 0); contact from the impact;
#: contact from the accumulation point of the chatter sequence summed there
FLY, FLY_FREE, RIDE, RIDE_SUMMED = range(4)


# --- flight and impact ----------------------------------------------------------------------------

@njit(cache=True, inline="always")
def free_start(P, th):
    """Time after a release (or a rebound below the lock speed with N <= 0) at phase θ from
    which the gap search starts: h'' + k h' = -N/m >= 0 with h(0) = h'(0) = 0 keeps the gap
    positive until N rises through 0 again (-N falls through 0); 0 if it never does."""
    g, na, nb = normal_terms(P)
    dth = next_down(-g, -na, -nb, th, True)
    return dth / P[W] if dth != math.inf else 0.0


@njit(cache=True, inline="always")
def flight(P, th, x, y, vx, vy, s0, s_max, cmax):
    """A Stokes flight from phase θ, position (x, y), velocity (vx, vy): the gap search from
    s0 (:func:`.contact.first_root`) and the running highest y with the flight's apex if it
    comes first.

    Returns (status, s, x, y, vx, vy, cmax): the search's status, the time s of the contact
    (s_max if none before it), the state there (at s_max if none) and the highest y.
    """
    g, k, gx = P[G], P[K], P[GX] + 0.0
    s_hit, status = first_root(GAP, P, th, y, vy, 0.0, 0.0, 0.0, 0.0, s0, s_max)
    if vy > 0.0:
        ua = apex_time(vy, g, k)
        if ua < s_hit:
            yap = flight_axis(ua, y, vy, -g, k)[0]
            if yap > cmax:
                cmax = yap
    x1, vx1 = flight_axis(s_hit, x, vx, gx, k)
    y1, vy1 = flight_axis(s_hit, y, vy, -g, k)
    return status, s_hit, x1, y1, vx1, vy1, cmax


@njit(cache=True, inline="always")
def impact(P, th, s_hit, vx1, vy1, wr, ei):
    """The impact at phase θ after a flight of duration s_hit with restitution ``ei``
    (Eqs. 6, 10-12; the rotating sphere's law if P[Q] > 0, its ω r decayed over the flight).

    Returns (sn, cs, csx, y_s, v_sx, v_sy, vx2, vy2, wr_in, wr_out): the plate
    (:func:`plate_at`), the rebound velocity and ω r before and after.
    """
    sn, cs, csx, ys, vsx, vsy = plate_at(P, th)
    qq = P[Q]
    if qq > 0.0:
        wr_in = wr * math.exp(-P[KR] * s_hit)
        vx2, vy2, wr_out = impact_law_spin(vx1, vy1, wr_in, vsx, vsy, ei, P[MU], qq)
    else:
        wr_in = wr_out = wr
        vx2, vy2 = impact_law(vx1, vy1, vsx, vsy, ei, P[MU])
    return sn, cs, csx, ys, vsx, vsy, vx2, vy2, wr_in, wr_out


@njit(cache=True, inline="always")
def after_impact(P, sn_law, vx2, vy1, vy2, vsy, ei, nval):
    """What follows an impact (incident v_y vy1, rebound (vx2, vy2), plate v_sy, restitution
    ei, normal force per mass ``nval``), before any chatter sum.

    A rebound above the lock speed P[ULOCK] flies (FLY). Below it, with N <= 0, the gap
    provably stays positive until N returns to zero (FLY_FREE); with N > 0 the particle
    rides the plate (RIDE), and if its relative rebound speed u0 is > 0 a chatter sequence
    starts: the kernel sums it (:func:`.chatter.collapse`) to its accumulation point
    (RIDE_SUMMED), or, if it cannot be, simulates it on (FLY); if t_end falls inside it, the
    particle rides from the impact (RIDE). The kernel calls the sum itself: called from an
    inlined helper, its work arrays would be reference-counted on every impact.

    Returns (after, u0, keff): FLY, FLY_FREE or RIDE; the rebound's relative normal speed
    (0 if no sequence starts) and the sequence's drag rate.
    """
    if not vy2 - vsy <= P[ULOCK]:
        return FLY, 0.0, 0.0
    if not nval > 0.0:
        return FLY_FREE, 0.0, 0.0
    u0 = ei * (vsy - vy1)        # the rebound's relative speed, no cancellation
    if u0 <= 0.0:
        return RIDE, 0.0, 0.0
    keff = P[K] if not sn_law else P[K] * sn_factor(P, math.hypot(vx2, vsy))
    return RIDE, u0, keff


@njit(cache=True, inline="always")
def at_accumulation(P, cyc, th, x, cmax, s_c, xr_c, w_c):
    """The state at the accumulation point of a chatter sequence summed from phase θ, x
    (duration s_c, displacement relative to the plate xr_c, slip w_c there): on the plate,
    moving with it normally.

    Returns (cyc, th, x, y, vx, vy, cmax, sn, cs, csx, vsx) there.
    """
    ax, ay, w, phx = P[AX], P[AY], P[W], P[PHX]
    th_a = th
    cyc, th = advance_phase(cyc, th, w * s_c)
    sn, cs = math.sin(th), math.cos(th)
    if phx == 0.0:
        csx = cs
        x = x + xr_c + ax * (sn - math.sin(th_a))
    else:
        csx = math.cos(th + phx)
        x = x + xr_c + ax * (math.sin(th + phx) - math.sin(th_a + phx))
    vsx = ax * w * csx
    cmax = plate_max(cmax, ay, th_a, w * s_c, th, False)
    return cyc, th, x, ay * sn, vsx + w_c, ay * w * cs, cmax, sn, cs, csx, vsx


# --- contact modes --------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def stick_or_slide(mu, nval, ax, w, k, sn, cs, sigma, gx):
    """Contact mode of a mass point moving with the plate at phase (sn, cs) of the plate's x
    stroke (θ + φ_x) under normal force per mass ``nval``: (True, sigma) if friction μN can
    supply the tangential force m(a_sx + k v_sx - g_x) that keeps it there, else (False, slip
    sign σ) of the slide that starts."""
    freq = -ax * w * w * sn + k * ax * w * cs
    if gx != 0.0:
        freq -= gx
    return friction_holds(mu * nval, freq, sigma)


@njit(cache=True)
def roll_force(P, sn, cs, vx):
    """Friction per unit mass F/m that keeps a sphere rolling at phase (sn, cs) with speed vx."""
    ax, w, k, kr = P[AX], P[W], P[K], P[KR]
    return (-ax * w * w * sn + kr * ax * w * cs + (k - kr) * vx) / (1.0 + P[Q])


@njit(cache=True)
def roll_or_slide(P, sn, cs, vx, nval):
    """Contact mode of a rotating sphere whose contact point moves with the plate.

    Returns (stick, σ): rolling if the friction it needs, |F| (:func:`roll_force`), is at most
    μN; else sliding with slip sign σ (F > μN: the contact point falls behind, σ = -1).
    """
    return friction_holds(P[MU] * nval, roll_force(P, sn, cs, vx), 1.0)


@njit(cache=True, inline="always")
def contact_mode(P, sn_law, th, sn, cs, csx, vx, wr, vsx, nval):
    """The contact mode a particle starts in on the plate at phase θ (sn, cs = sin θ, cos θ;
    csx = cos(θ + φ_x); plate v_sx), tangential velocity vx, ω r wr, normal force per mass
    ``nval``: (stick, σ). It sticks (rolls) if its (contact point's) slip is 0 and friction
    can hold it; else it slides with the slip's sign σ."""
    if P[Q] > 0.0:
        u = vx - wr - vsx
        stick = u == 0.0
        sigma = 1.0 if u > 0.0 else -1.0
        if stick:
            stick, sigma = roll_or_slide(P, sn, cs, vx, nval)
        return stick, sigma
    u = vx - vsx
    stick = u == 0.0
    sigma = 1.0 if u > 0.0 else -1.0
    if stick and sn_law:
        stick, sigma = sn_stick_or_slide(P, th, sigma)
    elif stick:  # sticking possible only if friction can hold it
        phx = P[PHX]
        snx = sn if phx == 0.0 else math.sin(th + phx)
        stick, sigma = stick_or_slide(P[MU], nval, P[AX], P[W], P[K], snx, csx, sigma, P[GX] + 0.0)
    return stick, sigma


@njit(cache=True)
def slide_coeffs(P, sigma):
    """Forcing of dvx/ds = -k vx + c0 + c1 sinθ + c2 cosθ while sliding with slip sign σ
    (kinetic friction -σ μ N/m, N/m = g_n - ay ω² sinθ + k ay ω cosθ, and on an inclined
    plate the tangential gravity g_x)."""
    mu = P[MU]
    ay, w, k, gx = P[AY], P[W], P[K], P[GX]
    c0 = -sigma * mu * P[G] if gx == 0.0 else gx - sigma * mu * P[G]
    return c0, sigma * mu * ay * w * w, -sigma * mu * k * ay * w


@njit(cache=True)
def slide_end(kind, P, th, y0, vx, sigma, c0, c1, c2, lim, nzero):
    """End of a sliding contact segment: the first slip zero before ``lim`` (status FOUND) or lim.

    Returns (s, status, nzero, forced). A degenerate slip onset (friction margin and slip slope
    both ~0, the slip grows only at second order) gives repeated zero-length segments: after
    the third in a row the particle slides 10 XTOL on (at most to ``lim``) and ``forced`` is
    set, so the caller decides again from the slip sign.
    """
    s, status = first_root(kind, P, th, y0, vx, sigma, c0, c1, c2, 0.0, lim)
    if status != FOUND:
        return lim, status, 0, False
    if s == 0.0:
        nzero += 1
        if nzero > 2:
            return min(10.0 * XTOL, lim), status, nzero, True
        return s, status, nzero, False
    return s, status, 0, False


@njit(cache=True, inline="always")
def stick_margins(P):
    """The friction margins μN ∓ m(a_sx + k v_sx - g_x) of a sticking particle (Stokes drag) as
    (c, a, b) of c + a sin θ + b cos θ each, φ_x folded into the sinusoids of the normal
    phase θ: (margin of slipping back, σ = -1; margin of slipping forward, σ = +1)."""
    g, k, ax, ay, w, mu = P[G], P[K], P[AX], P[AY], P[W], P[MU]
    gx, phx = P[GX] + 0.0, P[PHX]
    if phx == 0.0 and gx == 0.0:
        c_p = (mu * g, -mu * ay * w * w + ax * w * w, mu * k * ay * w - k * ax * w)
        c_m = (mu * g, -mu * ay * w * w - ax * w * w, mu * k * ay * w + k * ax * w)
    else:
        cphx, sphx = math.cos(phx), math.sin(phx)
        fa = -ax * w * w * cphx - k * ax * w * sphx
        fb = -ax * w * w * sphx + k * ax * w * cphx
        c_p = (mu * g + gx, -mu * ay * w * w - fa, mu * k * ay * w - fb)
        c_m = (mu * g - gx, -mu * ay * w * w + fa, mu * k * ay * w + fb)
    return c_p, c_m


@njit(cache=True, inline="always")
def release_time(P, th):
    """Time from phase θ until N falls to 0 for a particle moving with the plate normally
    (closed form; inf if the plate always pushes)."""
    g, na, nb = normal_terms(P)
    dth_rel = next_down(g, na, nb, th)
    return dth_rel / P[W] if dth_rel != math.inf else math.inf


@njit(cache=True, inline="always")
def stick(P, c_p, c_m, cyc, th, x, vx, wr, cmax, sigma, nzero, s_rel, s_max):
    """A mass point sticking to the plate from phase θ until it slips (the margins
    :func:`stick_margins`), is released (after s_rel) or t_end (after s_max): closed form.
    Returns the contact segment's tuple (module docstring)."""
    ax, ay, w, phx = P[AX], P[AY], P[W], P[PHX]
    dp = next_down(c_p[0], c_p[1], c_p[2], th)
    dm = next_down(c_m[0], c_m[1], c_m[2], th)
    d = min(dp, dm)
    s_slip = d / w if d != math.inf else math.inf
    s_seg = min(s_slip, s_rel)
    if s_seg > s_max:
        s_seg = s_max
    if s_seg == math.inf:
        return END_REST, cyc, th, x, vx, wr, cmax, True, sigma, False, nzero, 0, 0
    th_a = th
    cyc, th = advance_phase(cyc, th, w * s_seg)
    if phx == 0.0:
        x = x + ax * (math.sin(th) - math.sin(th_a))
        vx = ax * w * math.cos(th)
    else:
        x = x + ax * (math.sin(th + phx) - math.sin(th_a + phx))
        vx = ax * w * math.cos(th + phx)
    cmax = plate_max(cmax, ay, th_a, w * s_seg, th, True)
    if s_seg == s_max and s_max < min(s_slip, s_rel):
        return END_TIME, cyc, th, x, vx, wr, cmax, True, sigma, False, nzero, 0, 0
    if s_rel <= s_slip:
        return GO_ON, cyc, th, x, vx, wr, cmax, True, sigma, True, nzero, 0, 0
    return GO_ON, cyc, th, x, vx, wr, cmax, False, -1.0 if dp <= dm else 1.0, False, nzero, 0, 0


@njit(cache=True, inline="always")
def slide(P, cyc, th, x, vx, wr, cmax, sigma, nzero, s_rel, s_max):
    """A mass point sliding on the plate with slip sign σ from phase θ until its slip stops
    (then it sticks, or slides the other way), it is released (after s_rel) or t_end (after
    s_max): the closed-form slide, its end by the rigorous SLIP search. Returns the contact
    segment's tuple (module docstring)."""
    ax, ay, w, k, phx = P[AX], P[AY], P[W], P[K], P[PHX]
    stuck = False
    c0, c1, c2 = slide_coeffs(P, sigma)
    lim = min(s_rel, s_max)
    s_w, status, nzero, forced = slide_end(SLIP, P, th, 0.0, vx, sigma, c0, c1, c2, lim, nzero)
    capped = 1 if status == CAP else 0
    nforced = 1 if forced else 0
    if status != FOUND and lim == math.inf:  # slides forever, never sticks nor leaves
        return END_REST, cyc, th, x, vx, wr, cmax, stuck, sigma, False, nzero, capped, nforced
    th_a = th
    xn, vxn, _a = forced_solution(s_w, th, x, vx, c0, c1, c2, k, w)
    cyc, th = advance_phase(cyc, th, w * s_w)
    x, vx = xn, vxn
    cmax = plate_max(cmax, ay, th_a, w * s_w, th, False)
    if status != FOUND and s_w == s_max and s_max < s_rel:
        return END_TIME, cyc, th, x, vx, wr, cmax, stuck, sigma, False, nzero, capped, nforced
    vsx_now = ax * w * (math.cos(th) if phx == 0.0 else math.cos(th + phx))
    if forced and s_w < s_rel and vx != vsx_now:
        sigma = 1.0 if vx > vsx_now else -1.0
    elif status == FOUND and s_w < s_rel:
        g, na, nb = normal_terms(P)
        sn, cs = math.sin(th), math.cos(th)
        snx, csx = (sn, cs) if phx == 0.0 else (math.sin(th + phx), math.cos(th + phx))
        vx = ax * w * csx
        stuck, sigma = stick_or_slide(P[MU], g + na * sn + nb * cs, ax, w, k, snx, csx, sigma,
                                      P[GX] + 0.0)
    else:
        return GO_ON, cyc, th, x, vx, wr, cmax, stuck, sigma, True, nzero, capped, nforced
    return GO_ON, cyc, th, x, vx, wr, cmax, stuck, sigma, False, nzero, capped, nforced


@njit(cache=True, inline="always")
def roll(P, cyc, th, x, vx, wr, cmax, sigma, nzero, s_rel, s_max):
    """A rotating sphere rolling on the plate (its contact point moving with it) from phase θ
    until the friction it needs exceeds μN (the rigorous ROLL search on the closed-form
    v_x(s), rate λ; then it slides), it is released (after s_rel) or t_end (after s_max).
    Returns the contact segment's tuple (module docstring)."""
    ax, ay, w, qq, kr = P[AX], P[AY], P[W], P[Q], P[KR]
    lim = min(s_rel, s_max)
    th_a = th
    c1r, c2r = -ax * w * w / (1.0 + qq), kr * ax * w / (1.0 + qq)
    sp, stp = first_root(ROLL, P, th, 0.0, vx, 1.0, 0.0, c1r, c2r, 0.0, lim)
    sm, stm = first_root(ROLL, P, th, 0.0, vx, -1.0, 0.0, c1r, c2r, 0.0, lim)
    capped = 1 if stp == CAP or stm == CAP else 0
    sp = sp if stp == FOUND else math.inf
    sm = sm if stm == FOUND else math.inf
    s_seg = min(sp, sm, lim)
    if s_seg == math.inf:  # rolls forever, never slips nor leaves
        return END_REST, cyc, th, x, vx, wr, cmax, True, sigma, False, nzero, capped, 0
    x, vx, _a = forced_solution(s_seg, th, x, vx, 0.0, c1r, c2r, P[LAM], w)
    cyc, th = advance_phase(cyc, th, w * s_seg)
    wr = vx - ax * w * math.cos(th)
    ended = lim <= min(sp, sm)  # no slip first: release (ties too) or t_end
    rolling = True
    if not ended:
        rolling = False
        sigma = -1.0 if sp <= sm else 1.0
    cmax = plate_max(cmax, ay, th_a, w * s_seg, th, False)
    if ended and s_seg == s_max and s_max < s_rel:
        return END_TIME, cyc, th, x, vx, wr, cmax, rolling, sigma, False, nzero, capped, 0
    return GO_ON, cyc, th, x, vx, wr, cmax, rolling, sigma, ended, nzero, capped, 0


@njit(cache=True, inline="always")
def slide_sphere(P, cyc, th, x, vx, wr, cmax, sigma, nzero, s_rel, s_max):
    """A rotating sphere sliding on the plate with contact-point slip sign σ from phase θ:
    v_x and ω r in closed form (the friction torque moves ω r), until the slip stops (the
    rigorous SLIPR search; then it rolls or slides the other way), it is released (after
    s_rel) or t_end (after s_max). Returns the contact segment's tuple (module docstring)."""
    ax, ay, w, k, qq, kr = P[AX], P[AY], P[W], P[K], P[Q], P[KR]
    rolling = False
    lim = min(s_rel, s_max)
    th_a = th
    c0, c1, c2 = slide_coeffs(P, sigma)
    s_seg, status, nzero, forced = slide_end(SLIPR, P, th, wr, vx, sigma, c0, c1, c2, lim, nzero)
    capped = 1 if status == CAP else 0
    nforced = 1 if forced else 0
    if status != FOUND and lim == math.inf:  # slides forever, never rolls nor leaves
        return END_REST, cyc, th, x, vx, wr, cmax, rolling, sigma, False, nzero, capped, nforced
    forced = forced and s_seg < s_rel
    x, vxn, _a = forced_solution(s_seg, th, x, vx, c0, c1, c2, k, w)
    _xr, wr, _ar = forced_solution(s_seg, th, 0.0, wr, -qq * c0, -qq * c1, -qq * c2, kr, w)
    vx = vxn
    cyc, th = advance_phase(cyc, th, w * s_seg)
    ended = not forced and not (status == FOUND and s_seg < s_rel)
    if forced:
        u = vx - wr - ax * w * math.cos(th)
        if u != 0.0:
            sigma = 1.0 if u > 0.0 else -1.0
        else:
            g, na, nb = normal_terms(P)
            sn, cs = math.sin(th), math.cos(th)
            rolling, sigma = roll_or_slide(P, sn, cs, vx, g + na * sn + nb * cs)
    elif not ended:
        g, na, nb = normal_terms(P)
        sn, cs = math.sin(th), math.cos(th)
        wr = vx - ax * w * cs
        rolling, sigma = roll_or_slide(P, sn, cs, vx, g + na * sn + nb * cs)
    cmax = plate_max(cmax, ay, th_a, w * s_seg, th, False)
    if ended and s_seg == s_max and s_max < s_rel:
        return END_TIME, cyc, th, x, vx, wr, cmax, rolling, sigma, False, nzero, capped, nforced
    return GO_ON, cyc, th, x, vx, wr, cmax, rolling, sigma, ended, nzero, capped, nforced
