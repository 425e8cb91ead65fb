"""Rigorous first-root search of closed-form functions: the reference's contact search.

The function q(s) searched (its kind) is the plate gap of a free flight (``GAP``), or, for a
particle in contact with the plate, the slip of a sliding mass point (``SLIP``), the
contact-point slip of a sliding rotating sphere (``SLIPR``) or the friction margin of a rolling
one (``ROLL``). :func:`evaluate` returns q, q' and bounds on q'' over [s, ∞); :func:`first_root`
finds the first root after a start time and never misses one, grazing contacts included, and
says how the search ended (``FOUND``, ``NONE_BEFORE``, ``NEVER``, ``CAP``).

The one part of the reference another engine uses: PyBullet's event stepping places each
impact with :func:`next_contact` (the Python entry point) on the parameter vector
:func:`params_vector` (re-exported here from :mod:`.parameters`, so that this module is the
whole of that dependency; docs/architecture.md).

Why the gap search never misses a contact, grazing ones included. The gap h(s) = y_p(s) - y_s(s)
has h'' = a_p - a_s with a_p = -g - k v_p and -a_s = ay ω² sin θ, so on [s, ∞)

    lo - ay ω²  <=  h''  <=  hi + ay ω²,   lo = min(a_p(s), 0), hi = max(a_p(s), 0)

(with drag a_p relaxes monotonically to 0; without drag lo = hi = -g). The quadratic lower
bound L(Δ) = h + h'Δ - M_lo Δ²/2 proves h > 0 up to its first root, which is the next sample
(conservative advancement). As soon as the quadratic upper bound U(Δ) = h + h'Δ + M_up Δ²/2
has a root Δu, h(s + Δu) <= 0 and h is strictly decreasing (or concave) on [s, s + Δu], so the
bracket holds exactly one root, which a safeguarded Halley iteration polishes to ``XTOL``.
While the particle is above the top of the plate stroke (y_p > ay) the search jumps to the
time it descends to ay (y_p is unimodal), so a long flight costs O(1) evaluations.

Also here, because the searches evaluate them: :func:`forced_solution` (the closed-form slide
and roll), :func:`next_down` (the next falling zero of c + a sin θ + b cos θ: release and
stick-slip boundaries).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...nonlinear_flight.status import CAP, FOUND, MAX_ITER, NEVER, NONE_BEFORE, XTOL, bracketed_step
from ...physics import apex_time, drag_integrals, flight_axis
from .parameters import AX, AY, G, K, KR, LAM, MU, PHX, Q, W, params_vector

__all__ = ["GAP", "SLIP", "SLIPR", "ROLL", "FOUND", "NONE_BEFORE", "NEVER", "CAP", "XTOL",
           "MAX_ITER", "TWO_PI", "forced_solution", "forced_bound", "evaluate", "eval_slipr",
           "eval_roll", "first_root", "polish", "descend_to", "next_down", "next_contact",
           "params_vector"]

TWO_PI = 2.0 * math.pi
#: XTOL: Newton polishing tolerance on event times [s] (1e-13); MAX_ITER: the iteration cap of
#: one root search (100000; hitting it is counted in attrs["forced_roots"], never seen); and
#: the statuses FOUND, NONE_BEFORE, NEVER, CAP: one definition for this search and the
#: nonlinear flight's (:mod:`bullet_salt.nonlinear_flight.status`).

#: root-search kinds: the gap of a flight, the slip of a sliding mass point, the contact-point
#: slip of a sliding sphere, the friction margin of a rolling sphere
GAP, SLIP, SLIPR, ROLL = 0, 1, 2, 3


@njit(cache=True)
def forced_solution(s, th0, x0, v0, c0, c1, c2, k, w):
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


@njit(cache=True, inline="always")
def forced_bound(v, k, w, c0, c1, c2):
    """Bound on |v''| over [s, ∞) for dv/ds = -k v + c0 + c1 sin θ + c2 cos θ, given v = v(s)."""
    r = math.hypot(c1, c2)
    a0 = abs(c0) + r
    vmax = max(abs(v), a0 / k) if k > 0.0 else 0.0
    return k * (k * vmax + a0) + w * r


@njit(cache=True)
def evaluate(kind, s, P, th0, y0, v0, sigma, c0, c1, c2):
    """Function q(s) searched for its first root, its derivative, and bounds on q'' over [s, ∞).

    GAP: q = h = y_p - y_s (flight). SLIP: q = σ (v_x - v_sx) (sliding contact; v_sx =
    ax ω cos(θ + φ_x), the slide's forcing c0 + c1 sin θ + c2 cos θ with the normal phase θ).
    Returns (q, q', q'', m_lo, m_up) with -m_lo <= q'' <= m_up on [s, ∞); P: :func:`params_vector`.
    """
    k, w, ay, ax = P[K], P[W], P[AY], P[AX]
    th = th0 + w * s
    if kind == GAP:
        y, v = flight_axis(s, y0, v0, -P[G], k)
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
        return eval_slipr(s, P, th0, y0, v0, sigma, c0, c1, c2)
    if kind == ROLL:
        return eval_roll(s, P, th0, v0, sigma, c1, c2)
    # SLIP: the forcing is in the normal phase θ, the plate's x stroke leads by φ_x
    x, v, a = forced_solution(s, th0, 0.0, v0, c0, c1, c2, k, w)
    sn, cs = math.sin(th), math.cos(th)
    phx = P[PHX]
    snx, csx = (sn, cs) if phx == 0.0 else (math.sin(th + phx), math.cos(th + phx))
    q = sigma * (v - ax * w * csx)
    qd = sigma * (a + ax * w * w * snx)
    q2 = sigma * (-k * a + c1 * w * cs - c2 * w * sn + ax * w * w * w * csx)
    r = math.hypot(c1, c2)
    a0 = abs(c0) + r
    vmax = max(abs(v), a0 / k) if k > 0.0 else 0.0
    m = k * (k * vmax + a0) + w * r + ax * w * w * w
    return q, qd, q2, m, m


@njit(cache=True)
def eval_slipr(s, P, th0, wr0, v0, sigma, c0, c1, c2):
    """SLIPR: q = σ (v_x - ω r - v_sx) of a rotating sphere sliding on the plate.

    v_x follows the slide ODE (rate k, forcing c); ω r follows rate k_r and forcing -Q c
    (the friction torque). Returns (q, q', q'', m, m) as ``evaluate``.
    """
    k, w, ax, kr, qq = P[K], P[W], P[AX], P[KR], P[Q]
    th = th0 + w * s
    _x, v, a = forced_solution(s, th0, 0.0, v0, c0, c1, c2, k, w)
    d0, d1, d2 = -qq * c0, -qq * c1, -qq * c2
    _xr, vr, ar = forced_solution(s, th0, 0.0, wr0, d0, d1, d2, kr, w)
    sn, cs = math.sin(th), math.cos(th)
    q = sigma * (v - vr - ax * w * cs)
    qd = sigma * (a - ar + ax * w * w * sn)
    q2 = sigma * ((-k * a + c1 * w * cs - c2 * w * sn) - (-kr * ar + d1 * w * cs - d2 * w * sn)
                  + ax * w * w * w * cs)
    m = forced_bound(v, k, w, c0, c1, c2) + forced_bound(vr, kr, w, d0, d1, d2) + ax * w * w * w
    return q, qd, q2, m, m


@njit(cache=True)
def eval_roll(s, P, th0, v0, sigma, c1, c2):
    """ROLL: q = μ N/m - σ F/m, the friction margin of a sphere rolling on the plate.

    F/m = (a_sx + (k - k_r) v_x + k_r v_sx)/(1 + Q) is the friction that keeps the contact
    point on the plate; v_x follows dv/ds = -λ v + c1 sin θ + c2 cos θ. Returns as ``evaluate``.
    """
    k, w, ax, ay, kr, qq, lam, mu = P[K], P[W], P[AX], P[AY], P[KR], P[Q], P[LAM], P[MU]
    th = th0 + w * s
    _x, v, a = forced_solution(s, th0, 0.0, v0, 0.0, c1, c2, lam, w)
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
                                           + abs(dk) * forced_bound(v, lam, w, 0.0, c1, c2)) / (1.0 + qq)
    return mu * n0 - sigma * f0, mu * n1 - sigma * f1, mu * n2 - sigma * f2, m, m


@njit(cache=True)
def first_root(kind, P, th0, y0, v0, sigma, c0, c1, c2, s_start, s_max):
    """First root of q in (s_start, s_max] given q(s_start) >= 0 and the bounds of ``evaluate``.

    Returns (s_root, status): status FOUND (s_root the root), NONE_BEFORE (none in
    (s_start, s_max]; s_root = s_max), NEVER (the bounds prove there is none at all; s_root =
    s_max) or CAP (MAX_ITER iterations without a decision; s_root where it stopped).
    """
    s = s_start
    aytop = P[AY]
    jumped = False
    for _ in range(MAX_ITER):
        q, qd, _q2, mlo, mup = evaluate(kind, s, P, th0, y0, v0, sigma, c0, c1, c2)
        if q <= 0.0:
            # at the start a zero left with positive slope is rounding, not a root
            if s == s_start and qd > 0.0:
                q = 0.0
            elif qd < 0.0 or q < 0.0:
                return s, FOUND
        # envelope jump: above the plate stroke the particle cannot touch it
        if kind == GAP and not jumped:
            y = q + aytop * math.sin(th0 + P[W] * s)
            if y > aytop:
                jumped = True
                sj = descend_to(P, y0, v0, s, aytop)
                if sj > s:
                    if sj >= s_max:
                        return s_max, NONE_BEFORE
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
                return s_max, NONE_BEFORE
            return polish(kind, P, th0, y0, v0, sigma, c0, c1, c2, s, lo, hi, s_max)
        if dl == math.inf:
            return s_max, NEVER
        if dl < 1e-15:
            dl = 1e-15
        s = s + dl
        if s > s_max:
            return s_max, NONE_BEFORE
    return s, CAP


@njit(cache=True)
def polish(kind, P, th0, y0, v0, sigma, c0, c1, c2, s0, lo, hi, s_max):
    """Root of q on a bracket [lo, hi] with q(lo) >= 0 >= q(hi) and exactly one root there.

    Halley steps from hi, kept inside the shrinking bracket (bisection otherwise), until the
    step is below ``XTOL``.
    """
    x = hi
    for _ in range(200):
        q, qd, q2, _a, _b = evaluate(kind, x, P, th0, y0, v0, sigma, c0, c1, c2)
        if q == 0.0:
            break
        if q > 0.0:
            lo = x
        else:
            hi = x
        xn, done = bracketed_step(x, q, qd, q2, lo, hi)
        if done:
            x = xn
            break
        x = xn
    if x > s_max:
        return s_max, NONE_BEFORE
    return x, FOUND


@njit(cache=True)
def descend_to(P, y0, v0, s, level):
    """A time after s at which y_p is still >= level, as late as cheaply known (y_p(s) > level).

    From the apex (y_a, u_a) the particle falls no faster than without drag, so
    y_p(u_a + u) >= y_a - g u²/2 and u = sqrt(2 (y_a - level)/g) is safe. y_p is unimodal in
    flight, so y_p > level on the whole jump.
    """
    g, k = P[G], P[K]
    y, v = flight_axis(s, y0, v0, -g, k)
    ua = 0.0
    if v > 0.0:
        ua = apex_time(v, g, k)
    ya = flight_axis(ua, y, v, -g, k)[0]
    if ya <= level or v < 0.0:
        if v < 0.0 and ya > level:
            # already falling: y(u) >= y + v u - g u²/2 (drag only slows the fall when |v| < g/k)
            if k == 0.0 or -v <= g / k:
                return s + 2.0 * (y - level) / (-v + math.sqrt(v * v + 2.0 * g * (y - level))) * (1.0 - 1e-12)
        return s
    return s + ua + math.sqrt(2.0 * (ya - level) / g) * (1.0 - 1e-12)


@njit(cache=True)
def next_down(c, a, b, th, strict=False):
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


def next_contact(P: np.ndarray, t: float, y: float, vy: float, omega: float, phase: float,
                 s_max: float, s_start: float = 0.0) -> float:
    """Time [s] from t until the exact flight (y, vy) [m, m/s] next touches the plate, or inf
    if not before ``s_max``: :func:`first_root` of the gap (SI), started ``s_start`` after t (a
    flight that leaves the plate at its own velocity is searched from where the normal force
    rises through 0 again, as the reference does after a release)."""
    th0 = (omega * t + phase) % TWO_PI
    s, status = first_root(GAP, P, th0, y, vy, 0.0, 0.0, 0.0, 0.0, s_start, s_max)
    return float(s) if status == FOUND else math.inf
