"""Riding the plate (contact mode) under nonlinear drag: the sticking and sliding segments and
their rigorous end searches (:func:`stick_search`, :func:`slide_search`).

A particle in contact moves with the plate normally (y = y_s, v_y = v_sy) and tangentially at
v_x; its speed is sp = sqrt(v_x² + v_sy²), its drag rate k f(sp). Per mass:

    normal force                 N  = g_n + a_sy + k f(sp) v_sy
    force to stick (v_x = v_sx)  Fs = a_sx - g_x + k f(sp) v_sx
    sliding, slip sign σ         dv_x/dt = g_x - k f(sp) v_x - σ μ N

None of the events (N = 0: release; μN ∓ Fs = 0: slip; v_x = v_sx: the slide stops) has a
closed form, and where the plate's velocity passes through 0 the drag's second derivative
is unbounded (|v|^0.687 v). Its first derivative is bounded (|f'(s)| s <= 0.103 (c s)^0.687):
each search steps by q/L, L a Lipschitz bound of the searched function q = min(...) over the
rest of the segment, so no event is skipped (conservative advancement), and finishes with a
Newton step once q/|q'| is below 1e-6 of the plate period. The slide is integrated with
DOP853 (:mod:`.dop853`, the flight's error control on (X, v_x)).
"""
from __future__ import annotations

import math

from numba import njit

from ..physics import SN_A, SN_B, TWO_PI
from .dop853 import A, B, C, E3, E5, MAX_FACTOR, MAX_STEPS, MIN_FACTOR, N_STAGES, RTOL, SAFETY
from .parameters import FATV, FATX, FAX, FAY, FC, FGN, FGX, FK, FMU, FPHX, FW
from .status import CAP, FOUND, MAX_ITER, NONE_BEFORE, XTOL

__all__ = ["STICK_RELEASE", "STICK_SLIP_BACK", "STICK_SLIP_FORWARD", "SLIDE_STOPS", "SLIDE_RELEASE",
           "SN_D", "NEWTON_FINISH", "stick_terms", "stick_lipschitz", "stick_search", "slide_accel",
           "slide_terms", "slide_bounds", "slide_step", "slide_advance", "slide_search"]

#: what ends a sticking segment (:func:`stick_search`): release (N = 0), slip with σ = -1
#: (the plate drags the particle back), slip with σ = +1
STICK_RELEASE, STICK_SLIP_BACK, STICK_SLIP_FORWARD = 0, 1, 2
#: what ends a sliding segment (:func:`slide_search`): the slip stops, release (N = 0)
SLIDE_STOPS, SLIDE_RELEASE = 0, 1
#: f'(s) s = SN_D (c s)^SN_B (the drag factor's derivative)
SN_D = SN_A * SN_B
#: Newton finish of the riding searches: the last step, in plate periods
NEWTON_FINISH = 1e-6


@njit(cache=True, inline="always")
def _plate_kin(F, th):
    """(v_sx, v_sy, a_sx, a_sy, j_sx, j_sy) of the plate at phase th (j: jerk)."""
    w, ax, ay = F[FW], F[FAX], F[FAY]
    tx = th + F[FPHX]
    sx, cx, sn, cs = math.sin(tx), math.cos(tx), math.sin(th), math.cos(th)
    w2 = w * w
    return ax * w * cx, ay * w * cs, -ax * w2 * sx, -ay * w2 * sn, -ax * w2 * w * cx, -ay * w2 * w * cs


@njit(cache=True, inline="always")
def _kf(F, sp):
    """k f(sp) and its derivative with respect to sp (0 at sp = 0)."""
    k, c = F[FK], F[FC]
    p = (c * sp) ** SN_B
    return k * (1.0 + SN_A * p), (k * SN_D * p / sp if sp > 0.0 else 0.0)


@njit(cache=True)
def stick_terms(F, th):
    """A particle sticking to the plate at phase th: (N, Fs, dN/dt, dFs/dt) per mass."""
    vsx, vsy, asx, asy, jsx, jsy = _plate_kin(F, th)
    sp = math.sqrt(vsx * vsx + vsy * vsy)
    kf, dkf = _kf(F, sp)
    dsp = (vsx * asx + vsy * asy) / sp if sp > 0.0 else 0.0
    n = F[FGN] + asy + kf * vsy
    fs = asx - F[FGX] + kf * vsx
    return n, fs, jsy + dkf * dsp * vsy + kf * asy, jsx + dkf * dsp * vsx + kf * asx


@njit(cache=True)
def stick_lipschitz(F):
    """Bound L on |d/dt| of N, μN - Fs and μN + Fs for a sticking particle (any phase)."""
    w, ax, ay, k, c, mu = F[FW], F[FAX], F[FAY], F[FK], F[FC], F[FMU]
    amp = math.hypot(ax, ay)
    smax, amax = w * amp, w * w * amp
    fmax = 1.0 + SN_A * (c * smax) ** SN_B
    g1 = k * SN_D * (c * smax) ** SN_B * amax          # |f'(S) S' v| <= SN_D (c S)^B |a_s|
    ln = ay * w ** 3 + g1 + k * fmax * ay * w * w
    lf = ax * w ** 3 + g1 + k * fmax * ax * w * w
    return max(ln, mu * ln + lf)


@njit(cache=True)
def stick_search(F, th0, s_max):
    """End of a sticking segment from phase th0: the first root in (0, s_max] of
    q = min(N, μN - Fs, μN + Fs). Returns (s, code, status): code STICK_RELEASE (N),
    STICK_SLIP_BACK (μN - Fs: the plate drags it back, σ = -1) or STICK_SLIP_FORWARD
    (σ = +1); status FOUND, NONE_BEFORE or CAP (s where it stopped)."""
    mu, w = F[FMU], F[FW]
    lip = stick_lipschitz(F)
    finish = NEWTON_FINISH * TWO_PI / w
    s = 0.0
    for _ in range(MAX_ITER):
        n, fs, dn, dfs = stick_terms(F, th0 + w * s)
        q, dq, code = n, dn, STICK_RELEASE
        if mu * n - fs < q:
            q, dq, code = mu * n - fs, mu * dn - dfs, STICK_SLIP_BACK
        if mu * n + fs < q:
            q, dq, code = mu * n + fs, mu * dn + dfs, STICK_SLIP_FORWARD
        if s == 0.0 and q == 0.0 and abs(dq) <= lip * XTOL:
            dq = 0.0                           # a margin that starts at 0, flat to round-off
        if q < 0.0 or (q == 0.0 and dq < 0.0):   # (as the Stokes search: q = 0 with q' >= 0 goes on)
            return s, code, FOUND
        if dq < 0.0 and q < -dq * finish:
            s += q / -dq
            if s > s_max:
                return s_max, code, NONE_BEFORE
            return s, code, FOUND
        if lip == 0.0:                       # a still plate: every margin is constant, q > 0
            return s_max, code, NONE_BEFORE
        s += max(q / lip, XTOL)              # safe; an XTOL step may overshoot by < XTOL
        if s > s_max:
            return s_max, code, NONE_BEFORE
    return s, STICK_RELEASE, CAP


@njit(cache=True, inline="always")
def slide_accel(F, th, vx, sigma):
    """dv_x/dt of a particle sliding at v_x with slip sign σ, and N, at phase th."""
    vsx, vsy, asx, asy, jsx, jsy = _plate_kin(F, th)
    sp = math.sqrt(vx * vx + vsy * vsy)
    kf = F[FK] * (1.0 + SN_A * (F[FC] * sp) ** SN_B)
    n = F[FGN] + asy + kf * vsy
    return F[FGX] - kf * vx - sigma * F[FMU] * n, n


@njit(cache=True)
def slide_terms(F, th, vx, sigma):
    """Sliding at phase th: (q1, q2, dq1, dq2) with q1 = σ (v_x - v_sx) ω (the slip, scaled to
    an acceleration) and q2 = N."""
    w = F[FW]
    vsx, vsy, asx, asy, jsx, jsy = _plate_kin(F, th)
    sp = math.sqrt(vx * vx + vsy * vsy)
    kf, dkf = _kf(F, sp)
    n = F[FGN] + asy + kf * vsy
    a = F[FGX] - kf * vx - sigma * F[FMU] * n
    dsp = (vx * a + vsy * asy) / sp if sp > 0.0 else 0.0
    return sigma * (vx - vsx) * w, n, sigma * (a - asx) * w, jsy + dkf * dsp * vsy + kf * asy


@njit(cache=True)
def slide_bounds(F, vx0):
    """Bounds over a slide from v_x = vx0: (M1, L2) with |q1''| <= M1 and |q2'| <= L2
    (:func:`slide_terms`; inf if no bound exists).

    |v_x| never exceeds max(|vx0|, (|g_x| + μ N_max)/k) (d|v_x|/dt <= |g_x| + μN - k|v_x|),
    with f(V) <= 1.15 + 0.15 c V bounding N_max linearly in that speed. The slip's second
    derivative is bounded (the drag's first derivative is: |f'(sp) sp' v_x| <= 0.103 (c sp)^0.687
    |a_p|), so the slip search uses the quadratic lower bound like the Stokes SLIP search; N's
    second derivative is not (where the plate's velocity vanishes), so N uses L2."""
    w, ax, ay, k, c, mu, gx, gn = F[FW], F[FAX], F[FAY], F[FK], F[FC], F[FMU], F[FGX], F[FGN]
    beta = 0.15 * mu * c * ay * w
    if beta >= 1.0 or k <= 0.0:
        return math.inf, math.inf
    alpha = (abs(gx) + mu * (gn + ay * w * w + k * ay * w * (1.15 + 0.15 * c * ay * w))) / k
    vxm = max(abs(vx0), alpha / (1.0 - beta))
    v = vxm + ay * w
    fv = 1.0 + SN_A * (c * v) ** SN_B
    nmax = gn + ay * w * w + k * fv * ay * w
    amax = abs(gx) + k * fv * v + mu * nmax                 # |dv_x/dt|
    ap = amax + ay * w * w                                  # |d(v_x, v_sy)/dt|
    dfv = SN_D * (c * v) ** SN_B * ap                       # |f'(sp) sp' v| for |v| <= sp
    l2 = ay * w ** 3 + k * (dfv + fv * ay * w * w)
    m1 = w * (k * (dfv + fv * amax) + mu * l2 + ax * w ** 3)
    return m1, l2


@njit(cache=True)
def slide_step(F, th0, s, X, vx, h, sigma, wk):
    """One DOP853 step of size h of the slide (displacement X, velocity v_x) from time s after
    phase th0. Returns (X1, vx1, err) with err the scaled error norm."""
    w, atx, atv = F[FW], F[FATX], F[FATV]
    for i in range(N_STAGES):
        u = vx
        for j in range(i):
            a = A[i, j]
            if a != 0.0:
                u += h * a * wk[j, 1]
        wk[i, 0] = u
        wk[i, 1] = slide_accel(F, th0 + w * (s + C[i] * h), u, sigma)[0]
    dX = dv = 0.0
    e5x = e5v = e3x = e3v = 0.0
    for i in range(N_STAGES):
        dX += B[i] * wk[i, 0]
        dv += B[i] * wk[i, 1]
        e5x += E5[i] * wk[i, 0]
        e5v += E5[i] * wk[i, 1]
        e3x += E3[i] * wk[i, 0]
        e3v += E3[i] * wk[i, 1]
    X1, vx1 = X + h * dX, vx + h * dv
    sc0 = atx + RTOL * max(abs(X), abs(X1))
    sc1 = atv + RTOL * max(abs(vx), abs(vx1))
    n5 = (e5x / sc0) ** 2 + (e5v / sc1) ** 2
    n3 = (e3x / sc0) ** 2 + (e3v / sc1) ** 2
    if n5 == 0.0 and n3 == 0.0:
        return X1, vx1, 0.0
    return X1, vx1, abs(h) * n5 / math.sqrt((n5 + 0.01 * n3) * 2.0)


@njit(cache=True)
def slide_advance(F, th0, s, X, vx, ds, h, sigma, wk):
    """Integrate the slide from time s over ds > 0 (landing on s + ds). Returns (X, vx, h_next,
    n_steps), n_steps = -1 if MAX_STEPS were not enough."""
    if ds <= 0.0:
        return X, vx, h, 0
    if h <= 0.0:
        h = 0.1 * TWO_PI / F[FW]
    done = 0.0
    n = 0
    while done < ds:
        if n >= MAX_STEPS:
            return X, vx, h, -1
        rest = ds - done
        last = h >= rest
        hs = rest if last else h
        X1, v1, err = slide_step(F, th0, s + done, X, vx, hs, sigma, wk)
        n += 1
        if err <= 1.0:
            X, vx = X1, v1
            fac = MAX_FACTOR if err == 0.0 else min(MAX_FACTOR, SAFETY * err ** (-1.0 / 8.0))
            if last:
                h = max(h, hs * fac) if hs < h else hs * fac
                break
            done += hs
            h = hs * fac
        else:
            h = hs * max(MIN_FACTOR, SAFETY * err ** (-1.0 / 8.0))
    return X, vx, h, n


@njit(cache=True)
def slide_search(F, th0, vx0, sigma, s_max, h0, wk, st):
    """End of a sliding segment from phase th0, velocity vx0, slip sign σ: the first root in
    (0, s_max] of q1 (the slip stops) or q2 (release, N = 0) (:func:`slide_terms`), each
    advanced safely by its own bound (:func:`slide_bounds`: the quadratic lower bound of q1,
    q2/L2). Returns the status (FOUND, NONE_BEFORE or CAP); ``st`` = [s, X, v_x, h_next,
    code] with code SLIDE_STOPS (v_x = v_sx) or SLIDE_RELEASE (N = 0)."""
    w = F[FW]
    m1, l2 = slide_bounds(F, vx0)
    finish = NEWTON_FINISH * TWO_PI / w
    s, X, vx, h = 0.0, 0.0, vx0, h0
    for _ in range(MAX_ITER):
        q1, q2, d1, d2 = slide_terms(F, th0 + w * s, vx, sigma)
        # a root: q < 0, or q = 0 falling (q = 0 with q' >= 0 goes on, as in the Stokes search).
        # A slide that starts where sticking ended has q1 = 0 and q1' = 0 (to round-off: the
        # slip grows at second order): a start slope within what q1'' <= M1 changes in XTOL is 0
        if s == 0.0 and q1 == 0.0 and abs(d1) <= m1 * XTOL:
            d1 = 0.0
        if q1 < 0.0 or (q1 == 0.0 and d1 < 0.0):
            st[0], st[1], st[2], st[3], st[4] = s, X, vx, h, SLIDE_STOPS
            return FOUND
        if q2 < 0.0 or (q2 == 0.0 and d2 < 0.0):
            st[0], st[1], st[2], st[3], st[4] = s, X, vx, h, SLIDE_RELEASE
            return FOUND
        q1 = max(q1, 0.0)
        q2 = max(q2, 0.0)
        rt = math.sqrt(d1 * d1 + 2.0 * m1 * q1)
        dl1 = (d1 + rt) / m1 if d1 >= 0.0 else 2.0 * q1 / (rt - d1)
        dl2 = q2 / l2 if l2 > 0.0 else math.inf     # l2 = 0: a still plate, N constant
        code = SLIDE_STOPS if dl1 <= dl2 else SLIDE_RELEASE
        q, dq = (q1, d1) if code == SLIDE_STOPS else (q2, d2)
        found = dq < 0.0 and q < -dq * finish
        step = q / -dq if found else max(min(dl1, dl2), XTOL)
        if s + step > s_max:
            X, vx, h, nst = slide_advance(F, th0, s, X, vx, s_max - s, h, sigma, wk)
            st[0], st[1], st[2], st[3], st[4] = s_max, X, vx, h, code
            return NONE_BEFORE
        X, vx, h, nst = slide_advance(F, th0, s, X, vx, step, h, sigma, wk)
        s += step
        if found:
            st[0], st[1], st[2], st[3], st[4] = s, X, vx, h, code
            return FOUND
    st[0], st[1], st[2], st[3], st[4] = s, X, vx, h, SLIDE_STOPS
    return CAP
