"""Exact event-driven reference backend for the paper's mass-point model (and a rotating sphere).

No time stepping: flight, resting contact and sliding are advanced in closed form between
events, and every event time is a root of a closed-form function found with a rigorous search.

Contact search (never misses a contact, grazing ones included). The gap h(s) = y_p(s) - y_s(s)
has h'' = a_p - a_s with a_p = -g - k v_p and -a_s = ay ω² sin θ, so on [s, ∞)

    lo - ay ω²  <=  h''  <=  hi + ay ω²,   lo = min(a_p(s), 0), hi = max(a_p(s), 0)

(with drag a_p relaxes monotonically to 0; without drag lo = hi = -g). The quadratic lower
bound L(Δ) = h + h'Δ - M_lo Δ²/2 proves h > 0 up to its first root, which is the next sample
(conservative advancement). As soon as the quadratic upper bound U(Δ) = h + h'Δ + M_up Δ²/2
has a root Δu, h(s + Δu) <= 0 and h is strictly decreasing (or concave) on [s, s + Δu], so the
bracket holds exactly one root, which a safeguarded Newton iteration polishes to ``XTOL``.
While the particle is above the top of the plate stroke (y_p > ay) the search jumps to the
time it descends to ay (y_p is unimodal), so a long flight costs O(1) evaluations.

Inelastic collapse. An impact whose rebound relative speed is below ``lock_velocity`` while
the plate pushes (N = m(g + a_sy + k v_sy) > 0) puts the particle in contact mode: it moves
with the plate normally; tangentially it sticks while |m(a_sx + k v_sx)| <= μN and slides under
kinetic friction μN otherwise (closed form for the linear ODE with sinusoidal forcing). It
leaves when N falls to zero: a "release" event. After a release, or a rebound below the lock
speed while N <= 0, the gap provably stays positive until N returns to zero (h'' + k h' = -N/m
>= 0 with h(0) = h'(0) = 0), so the search starts there.

Phase bookkeeping: time is an integer number of plate cycles plus a phase θ in [0, 2π); every
segment works in local time from its start, so 1e5-impact runs do not drift.

Rotating sphere (``rotation=True``, I = c m r², Q = m r²/I = 1/c; docs/rotation.md). The state
gains ω r (ω > 0 clockwise with x right, y up). Flight: ω r decays at k_r = (4/3) Q k
(torque -πηD³ω). Impact: :func:`impact_law_spin` (slip u = v_x - ω r - v_sx; the friction
impulse moves u (1 + Q) times as fast as v_x; capped so u stops). Contact mode: rolling
(contact point moves with the plate) needs friction F/m = (a_sx + (k - k_r) v_x + k_r v_sx)/(1 + Q)
and lasts while |F| <= μN, a root search (kind ROLL) on the closed-form v_x(s) (rate λ);
sliding integrates v_x and ω r in closed form and ends at the root of u (kind SLIPR). Both
bound the searched function's second derivative from the linear ODE as SLIP does. Q = 0 runs
the mass-point code unchanged (bit-identical tables, tests/test_rotation.py).
"""
from __future__ import annotations

import math
import time as _time

import numpy as np
from numba import njit

from ..errors import InputError
from ..events import build_table
from ..physics import drag_integrals, impact_law
from ..params import Scene

TWO_PI = 2.0 * math.pi
#: Newton polishing tolerance on event times [s].
XTOL = 1e-13
#: Iteration cap of one root search; hitting it is counted in attrs["forced_roots"] (never seen).
MAX_ITER = 100000
#: Default lock speed as a fraction of the plate speed amplitude Aω (floor 1e-9 m/s).
LOCK_FRACTION = 1e-6

# end reasons
END_EVENTS, END_TIME, END_REST = 0, 1, 2
END_NAMES = ("n_bounces", "t_end", "at_rest")

# root-search kinds
GAP, SLIP, SLIPR, ROLL = 0, 1, 2, 3

# parameter vector layout; Q = m r²/I (0: mass point), R radius, KR rotational drag rate,
# LAM relaxation rate of v_x while rolling
G, K, AX, AY, W, E, MU, ULOCK, Q, R, KR, LAM = range(12)
#: sign of the spin columns (both backends)
SPIN_CONVENTION = ("omega > 0 clockwise seen with x right and y up (about -z): forward rolling "
                   "for v_x > 0; contact-point slip u = v_x - omega r - v_sx")
#: kernel output columns (the last two are the spin surface speed ω r before/after the event)
N_OUT = 15


@njit(cache=True, inline="always")
def _axis(s, y0, v0, acc, k):
    e1, e2 = drag_integrals(s, k)
    return y0 + v0 * e1 + acc * e2, v0 * math.exp(-k * s) + acc * e1


@njit(cache=True)
def _slide_coeffs(P, sigma):
    """Forcing of dvx/ds = -k vx + c0 + c1 sinθ + c2 cosθ while sliding with slip sign σ."""
    mu = P[MU]
    ay, w, k = P[AY], P[W], P[K]
    return -sigma * mu * P[G], sigma * mu * ay * w * w, -sigma * mu * k * ay * w


@njit(cache=True)
def _forced(s, th0, x0, v0, c0, c1, c2, k, w):
    """Exact solution of dv/ds = -k v + c0 + c1 sin θ + c2 cos θ, θ = th0 + w s. Returns (x, v, a)."""
    e1, e2 = drag_integrals(s, k)
    ek = math.exp(-k * s)
    det = k * k + w * w
    p = (k * c1 + w * c2) / det
    q = (k * c2 - w * c1) / det
    th = th0 + w * s
    sn, cs = math.sin(th), math.cos(th)
    sn0, cs0 = math.sin(th0), math.cos(th0)
    b0 = p * sn0 + q * cs0
    v = v0 * ek + c0 * e1 + p * sn + q * cs - b0 * ek
    x = x0 + v0 * e1 + c0 * e2 + (p * (cs0 - cs) + q * (sn - sn0)) / w - b0 * e1
    a = -k * v + c0 + c1 * sn + c2 * cs
    return x, v, a


@njit(cache=True)
def _eval(kind, s, P, th0, y0, v0, sigma, c0, c1, c2):
    """Function q(s) searched for its first root, its derivative, and bounds on q'' over [s, ∞).

    GAP: q = h = y_p - y_s (flight). SLIP: q = σ (v_x - v_sx) (sliding contact).
    Returns (q, q', q'', m_lo, m_up) with -m_lo <= q'' <= m_up on [s, ∞).
    """
    k, w, ay, ax = P[K], P[W], P[AY], P[AX]
    th = th0 + w * s
    if kind == GAP:
        y, v = _axis(s, y0, v0, -P[G], k)
        h = y - ay * math.sin(th)
        hd = v - ay * w * math.cos(th)
        ap = -P[G] - k * v
        if k == 0.0:
            lo = ap
            hi = ap
        else:
            lo = min(ap, 0.0)
            hi = max(ap, 0.0)
        aw2 = ay * w * w
        return h, hd, ap + aw2 * math.sin(th), aw2 - lo, hi + aw2
    if kind == SLIPR:
        return _eval_slipr(s, P, th0, y0, v0, sigma, c0, c1, c2)
    if kind == ROLL:
        return _eval_roll(s, P, th0, v0, sigma, c1, c2)
    # SLIP
    x, v, a = _forced(s, th0, 0.0, v0, c0, c1, c2, k, w)
    sn, cs = math.sin(th), math.cos(th)
    q = sigma * (v - ax * w * cs)
    qd = sigma * (a + ax * w * w * sn)
    q2 = sigma * (-k * a + c1 * w * cs - c2 * w * sn + ax * w * w * w * cs)
    r = math.hypot(c1, c2)
    a0 = abs(c0) + r
    vmax = max(abs(v), a0 / k) if k > 0.0 else 0.0
    m = k * (k * vmax + a0) + w * r + ax * w * w * w
    return q, qd, q2, m, m


@njit(cache=True, inline="always")
def _forced_bound(v, k, w, c0, c1, c2):
    """Bound on |v''| over [s, ∞) for dv/ds = -k v + c0 + c1 sin θ + c2 cos θ, given v = v(s)."""
    r = math.hypot(c1, c2)
    a0 = abs(c0) + r
    vmax = max(abs(v), a0 / k) if k > 0.0 else 0.0
    return k * (k * vmax + a0) + w * r


@njit(cache=True)
def _eval_slipr(s, P, th0, wr0, v0, sigma, c0, c1, c2):
    """SLIPR: q = σ (v_x - ω r - v_sx) of a rotating sphere sliding on the plate.

    v_x follows the slide ODE (rate k, forcing c); ω r follows rate k_r and forcing -Q c
    (the friction torque). Returns (q, q', q'', m, m) as ``_eval``.
    """
    k, w, ax, kr, qq = P[K], P[W], P[AX], P[KR], P[Q]
    th = th0 + w * s
    _x, v, a = _forced(s, th0, 0.0, v0, c0, c1, c2, k, w)
    d0, d1, d2 = -qq * c0, -qq * c1, -qq * c2
    _xr, vr, ar = _forced(s, th0, 0.0, wr0, d0, d1, d2, kr, w)
    sn, cs = math.sin(th), math.cos(th)
    q = sigma * (v - vr - ax * w * cs)
    qd = sigma * (a - ar + ax * w * w * sn)
    q2 = sigma * ((-k * a + c1 * w * cs - c2 * w * sn) - (-kr * ar + d1 * w * cs - d2 * w * sn)
                  + ax * w * w * w * cs)
    m = _forced_bound(v, k, w, c0, c1, c2) + _forced_bound(vr, kr, w, d0, d1, d2) + ax * w * w * w
    return q, qd, q2, m, m


@njit(cache=True)
def _eval_roll(s, P, th0, v0, sigma, c1, c2):
    """ROLL: q = μ N/m - σ F/m, the friction margin of a sphere rolling on the plate.

    F/m = (a_sx + (k - k_r) v_x + k_r v_sx)/(1 + Q) is the friction that keeps the contact
    point on the plate; v_x follows dv/ds = -λ v + c1 sin θ + c2 cos θ. Returns as ``_eval``.
    """
    k, w, ax, ay, kr, qq, lam, mu = P[K], P[W], P[AX], P[AY], P[KR], P[Q], P[LAM], P[MU]
    th = th0 + w * s
    _x, v, a = _forced(s, th0, 0.0, v0, 0.0, c1, c2, lam, w)
    sn, cs = math.sin(th), math.cos(th)
    w2, w3 = w * w, w * w * w
    n0 = P[G] - ay * w2 * sn + k * ay * w * cs
    n1 = -ay * w3 * cs - k * ay * w2 * sn
    n2 = ay * w3 * w * sn - k * ay * w3 * cs
    dk = k - kr
    f0 = (-ax * w2 * sn + kr * ax * w * cs + dk * v) / (1.0 + qq)
    f1 = (-ax * w3 * cs - kr * ax * w2 * sn + dk * a) / (1.0 + qq)
    f2 = (ax * w3 * w * sn - kr * ax * w3 * cs + dk * (-lam * a + c1 * w * cs - c2 * w * sn)) / (1.0 + qq)
    m = mu * (ay * w3 * w + k * ay * w3) + (ax * w3 * w + kr * ax * w3
                                           + abs(dk) * _forced_bound(v, lam, w, 0.0, c1, c2)) / (1.0 + qq)
    return mu * n0 - sigma * f0, mu * n1 - sigma * f1, mu * n2 - sigma * f2, m, m


@njit(cache=True)
def impact_law_spin(vx1, vy1, wr1, vsx, vsy, e, mu, q):
    """Rebound (vx2, vy2, wr2) of a rotating sphere; wr = ω r (ω > 0 clockwise), q = m r²/I.

    Normal as Eq. (6). The slip of the contact point u = vx1 - wr1 - vsx changes by
    (1 + q) Δvx for a tangential velocity change Δvx = Jx/m, and ω r by -q Δvx; |Δvx| is
    μ (1 + e)(vsy - vy1) (Coulomb, μ Jy/m) capped at |u|/(1 + q) so the slip stops, never reverses.
    """
    vy2 = vsy - e * (vy1 - vsy)
    dv = mu * (1.0 + e) * (vsy - vy1)
    u = vx1 - wr1 - vsx
    cap = abs(u) / (1.0 + q)
    d = dv if dv < cap else cap
    if u > 0.0:
        d = -d
    elif u == 0.0:
        d = 0.0
    return vx1 + d, vy2, wr1 - q * d


@njit(cache=True)
def _roll_force(P, sn, cs, vx):
    """Friction per unit mass F/m that keeps a sphere rolling at phase (sn, cs) with speed vx."""
    ax, w, k, kr = P[AX], P[W], P[K], P[KR]
    return (-ax * w * w * sn + kr * ax * w * cs + (k - kr) * vx) / (1.0 + P[Q])


@njit(cache=True)
def _roll_or_slide(P, sn, cs, vx, nval):
    """Contact mode of a rotating sphere whose contact point moves with the plate.

    Returns (stick, σ): rolling if the friction it needs, |F| (:func:`_roll_force`), is at most
    μN; else sliding with slip sign σ (F > μN: the contact point falls behind, σ = -1).
    """
    f = _roll_force(P, sn, cs, vx)
    mn = P[MU] * nval
    if mn - f < 0.0:
        return False, -1.0
    if mn + f < 0.0:
        return False, 1.0
    return True, 1.0


@njit(cache=True)
def _first_root(kind, P, th0, y0, v0, sigma, c0, c1, c2, s_start, s_max):
    """First root of q in (s_start, s_max] given q(s_start) >= 0 and the bounds of ``_eval``.

    Returns (s_root, status): status 0 found, 1 none before s_max, 2 none ever, 3 iteration cap.
    """
    s = s_start
    aytop = P[AY]
    jumped = False
    for _ in range(MAX_ITER):
        q, qd, _q2, mlo, mup = _eval(kind, s, P, th0, y0, v0, sigma, c0, c1, c2)
        if q <= 0.0:
            # at the start a zero left with positive slope is rounding, not a root
            if s == s_start and qd > 0.0:
                q = 0.0
            elif qd < 0.0 or q < 0.0:
                return s, 0
        # envelope jump: above the plate stroke the particle cannot touch it
        if kind == GAP and not jumped:
            y = q + aytop * math.sin(th0 + P[W] * s)
            if y > aytop:
                jumped = True
                sj = _descend_to(P, y0, v0, s, aytop)
                if sj > s:
                    if sj >= s_max:
                        return s_max, 1
                    s = sj
                    continue
        # upper bound root: bracket with a unique root
        if q < 0.0:
            q = 0.0
        du = -1.0
        if mup > 0.0:
            if qd < 0.0:
                disc = qd * qd - 2.0 * mup * q
                if disc >= 0.0:
                    du = 2.0 * q / (-qd + math.sqrt(disc))
        elif mup == 0.0:
            if qd < 0.0:
                du = q / (-qd)
        else:
            disc = qd * qd - 2.0 * mup * q
            if qd < 0.0:
                du = 2.0 * q / (-qd + math.sqrt(disc))
            else:
                du = (qd + math.sqrt(disc)) / (-mup)
        # lower bound root: guaranteed-safe advance
        if mlo > 0.0:
            rt = math.sqrt(qd * qd + 2.0 * mlo * q)
            dl = (qd + rt) / mlo if qd >= 0.0 else 2.0 * q / (rt - qd)
        elif qd < 0.0:
            dl = q / (-qd)
        else:
            dl = math.inf
        if du >= 0.0:
            lo = s + dl if dl < du else s
            hi = s + du
            if lo > s_max:
                return s_max, 1
            return _polish(kind, P, th0, y0, v0, sigma, c0, c1, c2, s, lo, hi, s_max)
        if dl == math.inf:
            return s_max, 2
        if dl < 1e-15:
            dl = 1e-15
        s = s + dl
        if s > s_max:
            return s_max, 1
    return s, 3


@njit(cache=True, inline="always")
def _close_row(out, nrow, cmax):
    """The previous row's flight has ended: store its highest y."""
    if nrow > 0:
        out[nrow - 1, 12] = cmax


@njit(cache=True, inline="always")
def _emit(out, nrow, cmax, kind, t, th, x, y, vx_in, vy_in, vx_out, vy_out, vsx, vsy, contact,
          wr_in, wr_out):
    """Close the previous row and write event row ``nrow`` (layout: ``run_particle``); returns
    the next row index."""
    _close_row(out, nrow, cmax)
    o = out[nrow]
    o[0] = kind; o[1] = t; o[2] = th; o[3] = x; o[4] = y
    o[5] = vx_in; o[6] = vy_in; o[7] = vx_out; o[8] = vy_out; o[9] = vsx; o[10] = vsy
    o[11] = contact; o[13] = wr_in; o[14] = wr_out
    return nrow + 1


@njit(cache=True)
def _slide_search(kind, P, th, y0, vx, sigma, c0, c1, c2, lim, nzero, counters):
    """End of a sliding contact segment: the first slip zero before ``lim`` (status 0) or lim.

    Returns (s, status, nzero, forced). A degenerate slip onset (friction margin and slip slope
    both ~0, the slip grows only at second order) gives repeated zero-length segments: after
    the third in a row the particle slides 10 XTOL on (at most to ``lim``) and ``forced`` is
    set, so the caller decides again from the slip sign (counted in ``counters[2]``).
    """
    s, status = _first_root(kind, P, th, y0, vx, sigma, c0, c1, c2, 0.0, lim)
    if status == 3:
        counters[1] += 1
    if status != 0:
        return lim, status, 0, False
    if s == 0.0:
        nzero += 1
        if nzero > 2:
            counters[2] += 1
            return min(10.0 * XTOL, lim), status, nzero, True
        return s, status, nzero, False
    return s, status, 0, False


@njit(cache=True)
def _polish(kind, P, th0, y0, v0, sigma, c0, c1, c2, s0, lo, hi, s_max):
    """Root of q on a bracket [lo, hi] with q(lo) >= 0 >= q(hi) and exactly one root there.

    Halley steps from hi, kept inside the shrinking bracket (bisection otherwise), until the
    step is below ``XTOL``.
    """
    x = hi
    for _ in range(200):
        q, qd, q2, _a, _b = _eval(kind, x, P, th0, y0, v0, sigma, c0, c1, c2)
        if q == 0.0:
            break
        if q > 0.0:
            lo = x
        else:
            hi = x
        xn = 0.5 * (lo + hi)
        if qd != 0.0:
            dx = q / qd
            den = 1.0 - 0.5 * dx * q2 / qd
            if den > 0.5:
                dx = dx / den
            xh = x - dx
            if lo <= xh <= hi:
                xn = xh
        if abs(xn - x) <= XTOL or hi - lo <= XTOL:
            x = xn
            break
        x = xn
    if x > s_max:
        return s_max, 1
    return x, 0


@njit(cache=True)
def _descend_to(P, y0, v0, s, level):
    """A time after s at which y_p is still >= level, as late as cheaply known (y_p(s) > level).

    From the apex (y_a, u_a) the particle falls no faster than without drag, so
    y_p(u_a + u) >= y_a - g u²/2 and u = sqrt(2 (y_a - level)/g) is safe. y_p is unimodal in
    flight, so y_p > level on the whole jump.
    """
    g, k = P[G], P[K]
    y, v = _axis(s, y0, v0, -g, k)
    ua = 0.0
    if v > 0.0:
        ua = math.log1p(k * v / g) / k if k > 0.0 else v / g
    ya = _axis(ua, y, v, -g, k)[0]
    if ya <= level or v < 0.0:
        if v < 0.0 and ya > level:
            # already falling: y(u) >= y + v u - g u²/2 (drag only slows the fall when |v| < g/k)
            if k == 0.0 or -v <= g / k:
                return s + 2.0 * (y - level) / (-v + math.sqrt(v * v + 2.0 * g * (y - level))) * (1.0 - 1e-12)
        return s
    return s + ua + math.sqrt(2.0 * (ya - level) / g) * (1.0 - 1e-12)


@njit(cache=True)
def _next_down(c, a, b, th, strict=False):
    """Phase advance Δθ >= 0 to the next downward zero of f(θ) = c + a sinθ + b cosθ.

    0 if f(th) < 0 already (unless ``strict``: then the next falling zero is returned even if
    rounding makes f(th) slightly negative at a rising zero); inf if f never becomes negative.
    """
    f = c + a * math.sin(th) + b * math.cos(th)
    if f < 0.0 and not strict:
        return 0.0
    r = math.hypot(a, b)
    if r <= abs(c):
        return math.inf if c >= 0.0 else 0.0
    psi = math.atan2(b, a)
    target = math.pi + math.asin(c / r) - psi  # θ + ψ = π + asin(c/r) is the falling zero
    d = (target - th) % TWO_PI
    return d


@njit(cache=True)
def _advance_phase(cyc, th, ds_phase):
    th = th + ds_phase
    n = math.floor(th / TWO_PI)
    th -= n * TWO_PI
    if th >= TWO_PI:
        th -= TWO_PI
        n += 1
    if th < 0.0:
        th = 0.0
    return cyc + np.int64(n), th


@njit(cache=True)
def run_particle(P, phase0, t0, x0, y0, vx0, vy0, wr0, n_rows, t_end, skip, out, counters, fin):
    """Simulate one particle; write up to ``n_rows`` events into ``out`` (rows × ``N_OUT``).

    out columns: kind, t, phase, x, y, vx_in, vy_in, vx_out, vy_out, vsx, vsy, contact, height,
    wr_in, wr_out (wr = ω r, the spin's surface speed; 0 for the mass point, P[Q] = 0).
    Returns (rows written, end reason). ``counters[1]`` counts root searches that hit the
    iteration cap, ``counters[2]`` forced steps out of degenerate roll/slide transitions.
    ``fin`` receives the state at the last event (or at t_end / at rest):
    [t, x, y, vx, vy, in_contact, wr].
    """
    g, k, ax, ay, w, e, mu, ulock = P[G], P[K], P[AX], P[AY], P[W], P[E], P[MU], P[ULOCK]
    qq, kr = P[Q], P[KR]
    rot = qq > 0.0
    wr = wr0
    nzero = 0  # consecutive zero-length rotating contact segments
    full = w * t0 + phase0
    cyc = np.int64(math.floor(full / TWO_PI))
    th = full - cyc * TWO_PI
    cyc, th = _advance_phase(cyc, th, 0.0)
    x, y, vx, vy = x0, y0, vx0, vy0
    nrow = 0
    nev = 0
    in_contact = False
    start_free = False  # flight starting at h = h' = 0 with N <= 0: jump to N's next zero
    stick = True
    sigma = 0.0
    cmax = -math.inf  # running max of y for the pending row
    # constants of N/m = g + a_sy + k v_sy = g - ay w² sinθ + k ay w cosθ
    na, nb = -ay * w * w, k * ay * w
    while True:
        t_now = (cyc * TWO_PI + th - phase0) / w
        fin[0] = t_now; fin[1] = x; fin[2] = y; fin[3] = vx; fin[4] = vy
        fin[5] = 1.0 if in_contact else 0.0
        fin[6] = wr
        s_max = math.inf if t_end < 0.0 else t_end - t_now
        if s_max <= 0.0:
            return nrow, END_TIME
        if not in_contact:
            s0 = 0.0
            if start_free:
                # h'' + k h' = -N/m >= 0 until N rises through 0 again (-N falls through 0)
                dth = _next_down(-g, -na, -nb, th, True)
                s0 = dth / w if dth != math.inf else 0.0
                start_free = False
            s_hit, status = _first_root(GAP, P, th, y, vy, 0.0, 0.0, 0.0, 0.0, s0, s_max)
            if status == 3:
                counters[1] += 1
            # highest point of this flight
            if vy > 0.0:
                ua = math.log1p(k * vy / g) / k if k > 0.0 else vy / g
                if ua < s_hit:
                    yap = _axis(ua, y, vy, -g, k)[0]
                    if yap > cmax:
                        cmax = yap
            if y > cmax:
                cmax = y
            if status == 1 or status == 2:
                if t_end >= 0.0:
                    sx = s_max
                    fin[0] = t_end
                    fin[1], fin[3] = _axis(sx, x, vx, 0.0, k)
                    fin[2], fin[4] = _axis(sx, y, vy, -g, k)
                    fin[6] = wr * math.exp(-kr * sx)
                    return nrow, END_TIME
                return nrow, END_REST
            x, vx1 = _axis(s_hit, x, vx, 0.0, k)
            y, vy1 = _axis(s_hit, y, vy, -g, k)
            cyc, th = _advance_phase(cyc, th, w * s_hit)
            sn, cs = math.sin(th), math.cos(th)
            ys, vsx, vsy = ay * sn, ax * w * cs, ay * w * cs
            y = ys
            if y > cmax:
                cmax = y
            if rot:
                wr = wr * math.exp(-kr * s_hit)
                wr1 = wr
                vx2, vy2, wr = impact_law_spin(vx1, vy1, wr1, vsx, vsy, e, mu, qq)
            else:
                wr1 = wr
                vx2, vy2 = impact_law(vx1, vy1, vsx, vsy, e, mu)
            urel = vy2 - vsy
            nval = g + na * sn + nb * cs
            contact = False
            if urel <= ulock:
                if nval > 0.0:
                    contact = True
                    vy2 = vsy
                else:
                    start_free = True
            if nev >= skip:
                if nrow >= n_rows:
                    _close_row(out, nrow, cmax)
                    return nrow, END_EVENTS
                nrow = _emit(out, nrow, cmax, 0.0, (cyc * TWO_PI + th - phase0) / w, th, x, y,
                             vx1, vy1, vx2, vy2, vsx, vsy, 1.0 if contact else 0.0, wr1, wr)
            nev += 1
            cmax = y
            vx, vy = vx2, vy2
            if contact and rot:
                in_contact = True
                u = vx - wr - vsx
                stick = u == 0.0
                sigma = 1.0 if u > 0.0 else -1.0
                if stick:
                    stick, sigma = _roll_or_slide(P, sn, cs, vx, nval)
                continue
            if contact:
                in_contact = True
                u = vx - vsx
                stick = u == 0.0
                sigma = 1.0 if u > 0.0 else -1.0
                if stick:
                    # sticking possible only if friction can hold it
                    fp = mu * nval - (-ax * w * w * sn + k * ax * w * cs)
                    fm = mu * nval + (-ax * w * w * sn + k * ax * w * cs)
                    if fp < 0.0:
                        stick = False; sigma = -1.0
                    elif fm < 0.0:
                        stick = False; sigma = 1.0
            continue
        # ---- contact mode: y = y_s, v_y = v_sy; tangential stick / slide ----
        dth_rel = _next_down(g, na, nb, th)
        s_rel = dth_rel / w if dth_rel != math.inf else math.inf
        if s_rel == math.inf and t_end < 0.0:
            # the plate always pushes: no event can ever follow, the particle stays on it
            fin[5] = 1.0
            return nrow, END_REST
        if rot:
            lim = min(s_rel, s_max)
            th_a = th
            if stick:
                c1r, c2r = -ax * w * w / (1.0 + qq), kr * ax * w / (1.0 + qq)
                sp, stp = _first_root(ROLL, P, th, 0.0, vx, 1.0, 0.0, c1r, c2r, 0.0, lim)
                sm, stm = _first_root(ROLL, P, th, 0.0, vx, -1.0, 0.0, c1r, c2r, 0.0, lim)
                if stp == 3 or stm == 3:
                    counters[1] += 1
                sp = sp if stp == 0 else math.inf
                sm = sm if stm == 0 else math.inf
                s_seg = min(sp, sm, lim)
                if s_seg == math.inf:  # rolls forever, never slips nor leaves
                    fin[5] = 1.0
                    return nrow, END_REST
                x, vx, _a = _forced(s_seg, th, x, vx, 0.0, c1r, c2r, P[LAM], w)
                cyc, th = _advance_phase(cyc, th, w * s_seg)
                wr = vx - ax * w * math.cos(th)
                ended = lim <= min(sp, sm)  # no slip first: release (ties too) or t_end
                if not ended:
                    stick = False
                    sigma = -1.0 if sp <= sm else 1.0
            else:
                c0, c1, c2 = _slide_coeffs(P, sigma)
                s_seg, status, nzero, forced = _slide_search(SLIPR, P, th, wr, vx, sigma, c0, c1, c2,
                                                             lim, nzero, counters)
                if status != 0 and lim == math.inf:  # slides forever, never rolls nor leaves
                    fin[5] = 1.0
                    return nrow, END_REST
                forced = forced and s_seg < s_rel
                x, vxn, _a = _forced(s_seg, th, x, vx, c0, c1, c2, k, w)
                _xr, wr, _ar = _forced(s_seg, th, 0.0, wr, -qq * c0, -qq * c1, -qq * c2, kr, w)
                vx = vxn
                cyc, th = _advance_phase(cyc, th, w * s_seg)
                ended = not forced and not (status == 0 and s_seg < s_rel)
                if forced:
                    u = vx - wr - ax * w * math.cos(th)
                    if u != 0.0:
                        sigma = 1.0 if u > 0.0 else -1.0
                    else:
                        sn, cs = math.sin(th), math.cos(th)
                        stick, sigma = _roll_or_slide(P, sn, cs, vx, g + na * sn + nb * cs)
                elif not ended:
                    sn, cs = math.sin(th), math.cos(th)
                    wr = vx - ax * w * cs
                    stick, sigma = _roll_or_slide(P, sn, cs, vx, g + na * sn + nb * cs)
            if ((0.5 * math.pi - th_a) % TWO_PI) <= w * s_seg:
                cmax = max(cmax, ay)
            cmax = max(cmax, ay * math.sin(th))
            if ended and s_seg == s_max and s_max < s_rel:
                fin[0] = t_end; fin[1] = x; fin[2] = ay * math.sin(th); fin[3] = vx
                fin[4] = ay * w * math.cos(th); fin[5] = 1.0; fin[6] = wr
                return nrow, END_TIME
            released = ended
        elif stick:
            c_p = (mu * g, -mu * ay * w * w + ax * w * w, mu * k * ay * w - k * ax * w)
            c_m = (mu * g, -mu * ay * w * w - ax * w * w, mu * k * ay * w + k * ax * w)
            dp = _next_down(c_p[0], c_p[1], c_p[2], th)
            dm = _next_down(c_m[0], c_m[1], c_m[2], th)
            d = min(dp, dm)
            s_slip = d / w if d != math.inf else math.inf
            s_seg = min(s_slip, s_rel)
            if s_seg > s_max:
                s_seg = s_max
            if s_seg == math.inf:
                fin[5] = 1.0
                return nrow, END_REST
            th_a = th
            cyc, th = _advance_phase(cyc, th, w * s_seg)
            x = x + ax * (math.sin(th) - math.sin(th_a))
            vx = ax * w * math.cos(th)
            # max plate height over the segment
            if ((th_a - 0.5 * math.pi) % TWO_PI) + w * s_seg >= TWO_PI or (
                    (0.5 * math.pi - th_a) % TWO_PI) <= w * s_seg:
                cmax = max(cmax, ay)
            cmax = max(cmax, ay * math.sin(th))
            if s_seg == s_max and s_max < min(s_slip, s_rel):
                fin[0] = t_end; fin[1] = x; fin[2] = ay * math.sin(th); fin[3] = vx
                fin[4] = ay * w * math.cos(th); fin[5] = 1.0
                return nrow, END_TIME
            if s_rel <= s_slip:
                released = True
            else:
                released = False
                stick = False
                sigma = -1.0 if dp <= dm else 1.0
        else:
            c0, c1, c2 = _slide_coeffs(P, sigma)
            lim = min(s_rel, s_max)
            s_w, status, nzero, forced = _slide_search(SLIP, P, th, 0.0, vx, sigma, c0, c1, c2, lim,
                                                       nzero, counters)
            if status != 0 and lim == math.inf:  # slides forever, never sticks nor leaves
                fin[5] = 1.0
                return nrow, END_REST
            th_a = th
            xn, vxn, _a = _forced(s_w, th, x, vx, c0, c1, c2, k, w)
            cyc, th = _advance_phase(cyc, th, w * s_w)
            x, vx = xn, vxn
            if ((0.5 * math.pi - th_a) % TWO_PI) <= w * s_w:
                cmax = max(cmax, ay)
            cmax = max(cmax, ay * math.sin(th))
            if status != 0 and s_w == s_max and s_max < s_rel:
                fin[0] = t_end; fin[1] = x; fin[2] = ay * math.sin(th); fin[3] = vx
                fin[4] = ay * w * math.cos(th); fin[5] = 1.0
                return nrow, END_TIME
            if forced and s_w < s_rel and vx != ax * w * math.cos(th):
                released = False
                sigma = 1.0 if vx > ax * w * math.cos(th) else -1.0
            elif status == 0 and s_w < s_rel:
                released = False
                sn, cs = math.sin(th), math.cos(th)
                vx = ax * w * cs
                nval = g + na * sn + nb * cs
                freq = -ax * w * w * sn + k * ax * w * cs
                if mu * nval - freq < 0.0:
                    sigma = -1.0
                elif mu * nval + freq < 0.0:
                    sigma = 1.0
                else:
                    stick = True
            else:
                released = True
        if released:
            sn, cs = math.sin(th), math.cos(th)
            ys, vsx, vsy = ay * sn, ax * w * cs, ay * w * cs
            y = ys
            vy = vsy
            if nev >= skip:
                if nrow >= n_rows:
                    _close_row(out, nrow, cmax)
                    return nrow, END_EVENTS
                nrow = _emit(out, nrow, cmax, 1.0, (cyc * TWO_PI + th - phase0) / w, th, x, y,
                             vx, vy, vx, vy, vsx, vsy, 0.0, wr, wr)
            nev += 1
            cmax = y
            in_contact = False
            start_free = True
            stick = True


def rotation_rates(scene: Scene, inertia_factor: float) -> tuple[float, float, float]:
    """(Q, k_r, λ) of a sphere with I = c m r² (c = ``inertia_factor``; inf: mass point).

    Q = m r²/I = 1/c; rotational Stokes drag I dω/dt = -πηD³ω gives k_r = πηD³/I = (4/3) Q k
    [1/s] (τ_r = 1/k_r = (3c/4) τ, 0.3 τ for a solid sphere); while rolling on the plate v_x
    relaxes at λ = (Q k + k_r)/(1 + Q) [1/s].
    """
    qq = 0.0 if math.isinf(inertia_factor) else 1.0 / inertia_factor
    kr = 4.0 / 3.0 * qq * scene.kdrag
    return qq, kr, (qq * scene.kdrag + kr) / (1.0 + qq)


def params_vector(scene: Scene, lock_velocity: float | None = None,
                  inertia_factor: float = math.inf) -> np.ndarray:
    """The kernel's parameter vector [g, k, ax, ay, ω, e, μ, lock speed, Q, r, k_r, λ].

    ``inertia_factor`` c (I = c m r²); the default inf is the paper's mass point (Q = 0).
    """
    p, q = scene.plate, scene.particle
    if lock_velocity is None:
        lock_velocity = max(LOCK_FRACTION * p.speed_amplitude, 1e-9)
    qq, kr, lam = rotation_rates(scene, inertia_factor)
    return np.array([scene.gravity, scene.kdrag, p.ax, p.ay, p.omega, q.restitution, q.friction,
                     float(lock_velocity), qq, 0.5 * q.diameter, kr, lam], dtype=np.float64)


def check_rotation(rotation: bool, inertia_factor: float) -> float:
    """Validate the rotation options; returns the inertia factor c to use (inf: mass point)."""
    if not isinstance(rotation, (bool, np.bool_)):
        raise InputError(f"rotation must be true or false, got {rotation!r}")
    if (isinstance(inertia_factor, bool) or not isinstance(inertia_factor, (int, float))
            or math.isnan(inertia_factor) or inertia_factor <= 0):
        raise InputError(f"inertia_factor must be a number > 0 (I = c m r², inf: mass point), "
                         f"got {inertia_factor!r}")
    return float(inertia_factor) if rotation else math.inf


def initial_spins(starts, n: int, initial_spin) -> np.ndarray:
    """Initial spin ω [rad/s] per particle: ``starts['spin']`` if present, else ``initial_spin``
    (scalar or one value per particle), else 0."""
    if "spin" in getattr(starts, "columns", ()):
        spin = starts["spin"].to_numpy(dtype=float)
    elif initial_spin is None:
        spin = np.zeros(n)
    else:
        spin = np.broadcast_to(np.asarray(initial_spin, dtype=float), (n,)).copy()
    if not np.isfinite(spin).all():
        raise InputError("initial spin must be finite (rad/s)")
    return spin


def run(scene: Scene, starts, n_bounces: int, t_end: float | None, skip: int,
        lock_velocity: float | None = None, rotation: bool = False, inertia_factor: float = 0.4,
        initial_spin=None):
    """Run the exact reference for every start row; see :func:`bullet_salt.simulate.simulate`.

    ``lock_velocity`` [m/s]: rebound relative normal speed below which an impact ends the
    chatter sequence and the particle rests on the plate (default 1e-6 Aω, floor 1e-9 m/s).
    ``rotation``: a rotating sphere with I = c m r², c = ``inertia_factor`` (0.4: solid
    sphere) instead of the mass point; adds columns ``spin_in``, ``spin_out`` [rad/s]
    (ω > 0 clockwise with x right and y up, i.e. forward rolling for v_x > 0; docs/rotation.md).
    ``initial_spin`` [rad/s]: scalar or per particle (a ``spin`` column of the starts wins).
    """
    if lock_velocity is not None and (not math.isfinite(lock_velocity) or lock_velocity < 0):
        raise InputError(f"lock_velocity must be a finite speed >= 0 m/s, got {lock_velocity!r}")
    c = check_rotation(rotation, inertia_factor)
    P = params_vector(scene, lock_velocity, c)
    radius = 0.5 * scene.particle.diameter
    spins = initial_spins(starts, len(starts), initial_spin)
    if not rotation and np.any(spins != 0.0):
        raise InputError("an initial spin needs rotation=True (the mass point never rotates)")
    te = -1.0 if t_end is None else float(t_end)
    cols: list[np.ndarray] = []
    pids: list[np.ndarray] = []
    ends: list[str] = []
    finals: list[dict] = []
    counters = np.zeros(3, dtype=np.int64)
    fin = np.zeros(7)
    t_start = _time.perf_counter()
    for i, row in enumerate(starts.itertuples(index=False)):
        out = np.full((n_bounces, N_OUT), np.nan)
        n, reason = run_particle(P, scene.plate.phase, float(row.t), float(row.x), float(row.y),
                                 float(row.vx), float(row.vy), float(spins[i]) * radius, n_bounces,
                                 te, skip, out, counters, fin)
        final = dict(zip(("t", "x", "y", "vx", "vy"), map(float, fin[:5])), in_contact=bool(fin[5]))
        if rotation:
            final["spin"] = float(fin[6]) / radius
        finals.append(final)
        cols.append(out[:n])
        pids.append(np.full(n, i, dtype=np.int64))
        ends.append(END_NAMES[reason])
    wall = _time.perf_counter() - t_start
    arr = np.concatenate(cols) if cols else np.empty((0, N_OUT))
    data = {
        "particle": np.concatenate(pids) if pids else np.empty(0, dtype=np.int64),
        "kind_code": arr[:, 0].astype(np.int64),
        "t": arr[:, 1], "phase": arr[:, 2], "x": arr[:, 3], "y": arr[:, 4],
        "vx_in": arr[:, 5], "vy_in": arr[:, 6], "vx_out": arr[:, 7], "vy_out": arr[:, 8],
        "vsx": arr[:, 9], "vsy": arr[:, 10], "contact": arr[:, 11] > 0.5, "height": arr[:, 12],
    }
    attrs = {
        "solver": {"name": "reference", "method": "event-driven closed form",
                   "xtol_s": XTOL, "lock_velocity": float(P[ULOCK]), "max_iter": MAX_ITER},
        "ended_by": ends,
        "final_state": finals,
        "forced_roots": int(counters[1]),
        "forced_transition_steps": int(counters[2]),
        "rotation": {"enabled": bool(rotation), "inertia_factor": c if rotation else None,
                     "spin_convention": SPIN_CONVENTION},
        "wall_time_s": wall,
    }
    df = build_table(data, attrs)
    if rotation:
        df["spin_in"] = arr[:, 13] / radius
        df["spin_out"] = arr[:, 14] / radius
    return df
