"""Exact event-driven reference backend for the paper's mass-point model.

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
"""
from __future__ import annotations

import math
import time as _time

import numpy as np
from numba import njit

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
GAP, SLIP = 0, 1

# parameter vector layout
G, K, AX, AY, W, E, MU, ULOCK = range(8)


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
def run_particle(P, phase0, t0, x0, y0, vx0, vy0, n_rows, t_end, skip, out, counters, fin):
    """Simulate one particle; write up to ``n_rows`` events into ``out`` (rows × 13).

    out columns: kind, t, phase, x, y, vx_in, vy_in, vx_out, vy_out, vsx, vsy, contact, height.
    Returns (rows written, end reason). ``counters[1]`` counts root searches that hit the
    iteration cap. ``fin`` receives the state at the last event (or at t_end / at rest):
    [t, x, y, vx, vy, in_contact].
    """
    g, k, ax, ay, w, e, mu, ulock = P[G], P[K], P[AX], P[AY], P[W], P[E], P[MU], P[ULOCK]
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
            # emit impact
            if nev >= skip:
                if nrow > 0:
                    out[nrow - 1, 12] = cmax
                if nrow >= n_rows:
                    return nrow, END_EVENTS
                tt = (cyc * TWO_PI + th - phase0) / w
                o = out[nrow]
                o[0] = 0.0; o[1] = tt; o[2] = th; o[3] = x; o[4] = y
                o[5] = vx1; o[6] = vy1; o[7] = vx2; o[8] = vy2; o[9] = vsx; o[10] = vsy
                o[11] = 1.0 if contact else 0.0
                nrow += 1
            nev += 1
            cmax = y
            vx, vy = vx2, vy2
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
        if stick:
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
            s_w, status = _first_root(SLIP, P, th, 0.0, vx, sigma, c0, c1, c2, 0.0, lim)
            if status == 3:
                counters[1] += 1
            if status != 0:
                if lim == math.inf:  # slides forever, never sticks nor leaves
                    fin[5] = 1.0
                    return nrow, END_REST
                s_w = lim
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
            if status == 0 and s_w < s_rel:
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
                if nrow > 0:
                    out[nrow - 1, 12] = cmax
                if nrow >= n_rows:
                    return nrow, END_EVENTS
                tt = (cyc * TWO_PI + th - phase0) / w
                o = out[nrow]
                o[0] = 1.0; o[1] = tt; o[2] = th; o[3] = x; o[4] = y
                o[5] = vx; o[6] = vy; o[7] = vx; o[8] = vy; o[9] = vsx; o[10] = vsy
                o[11] = 0.0
                nrow += 1
            nev += 1
            cmax = y
            in_contact = False
            start_free = True
            stick = True


def params_vector(scene: Scene, lock_velocity: float | None = None) -> np.ndarray:
    """The kernel's parameter vector [g, k, ax, ay, ω, e, μ, lock speed]."""
    p, q = scene.plate, scene.particle
    if lock_velocity is None:
        lock_velocity = max(LOCK_FRACTION * p.speed_amplitude, 1e-9)
    return np.array([scene.gravity, scene.kdrag, p.ax, p.ay, p.omega, q.restitution, q.friction,
                     float(lock_velocity)], dtype=np.float64)


def run(scene: Scene, starts, n_bounces: int, t_end: float | None, skip: int,
        lock_velocity: float | None = None):
    """Run the exact reference for every start row; see :func:`bullet_salt.simulate.simulate`.

    ``lock_velocity`` [m/s]: rebound relative normal speed below which an impact ends the
    chatter sequence and the particle rests on the plate (default 1e-6 Aω, floor 1e-9 m/s).
    """
    if lock_velocity is not None and (not math.isfinite(lock_velocity) or lock_velocity < 0):
        raise ValueError(f"lock_velocity must be a finite speed >= 0 m/s, got {lock_velocity!r}")
    P = params_vector(scene, lock_velocity)
    te = -1.0 if t_end is None else float(t_end)
    cols: list[np.ndarray] = []
    pids: list[np.ndarray] = []
    ends: list[str] = []
    finals: list[dict] = []
    counters = np.zeros(3, dtype=np.int64)
    fin = np.zeros(6)
    t_start = _time.perf_counter()
    for i, row in enumerate(starts.itertuples(index=False)):
        out = np.full((n_bounces, 13), np.nan)
        n, reason = run_particle(P, scene.plate.phase, float(row.t), float(row.x), float(row.y),
                                 float(row.vx), float(row.vy), n_bounces, te, skip, out, counters, fin)
        finals.append(dict(zip(("t", "x", "y", "vx", "vy"), map(float, fin[:5])), in_contact=bool(fin[5])))
        cols.append(out[:n])
        pids.append(np.full(n, i, dtype=np.int64))
        ends.append(END_NAMES[reason])
    wall = _time.perf_counter() - t_start
    arr = np.concatenate(cols) if cols else np.empty((0, 13))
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
        "wall_time_s": wall,
    }
    return build_table(data, attrs)
