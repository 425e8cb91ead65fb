"""The flight's rigorous contact search (:func:`gap_root`) and its apex (:func:`apex`).

The gap h = y_p - y_s has h'' = a_y + ay ω² sin θ, and a_y = -g_n - k f(|v|) v_y is bounded on
[s, ∞) from the state at s, because the drag is bounded and monotone in the speed:

- the speed never exceeds V = max(|v(s)|, v_t) (v_t: terminal speed under the full g,
  k v_t f(v_t) = g; d|v|/dt <= g - k f(|v|) |v|);
- v_y never exceeds U = max(v_y(s), 0) (v_y' < 0 wherever v_y >= 0);

so -g_n - k f(V) U <= a_y <= -g_n + k f(V) V (:func:`drag_bounds`). These replace the Stokes
bounds of :mod:`bullet_salt.backends.reference.contact` (same quadratic lower bound = safe
advance, upper bound = unique-root bracket, Halley polish to ``XTOL``); above the plate stroke
the search jumps to where the lower bound of y_p reaches the stroke's top. The flight is
evaluated only at times :func:`.integrator.advance` lands on exactly (docs/assumptions.md).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..physics import SN_A, SN_B, TWO_PI
from .dop853 import work_array
from .integrator import accel, advance
from .parameters import FATV, FATX, FAY, FC, FGN, FGX, FK, FVT, FW
from .status import CAP, FOUND, MAX_ITER, NONE_BEFORE, XTOL, bracketed_step

__all__ = ["drag_bounds", "gap_terms", "gap_root", "apex", "next_contact"]


@njit(cache=True, inline="always")
def drag_bounds(F, vx, vy):
    """(lo, hi): bounds of a_y over the rest of the flight from velocity (vx, vy) (module
    docstring)."""
    k, c, gn = F[FK], F[FC], F[FGN]
    sp = math.sqrt(vx * vx + vy * vy)
    vmax = max(sp, F[FVT])
    kf = k * (1.0 + SN_A * (c * vmax) ** SN_B)
    return -gn - kf * max(vy, 0.0), -gn + kf * vmax


@njit(cache=True)
def gap_terms(F, th0, y0, s, Y, vx, vy):
    """Gap q = h, q' and q'' at time s (state Y, vx, vy; y = y0 + Y) and the bounds
    -m_lo <= q'' <= m_up on [s, ∞). Returns (q, q', q'', m_lo, m_up)."""
    ay, w = F[FAY], F[FW]
    th = th0 + w * s
    sn, cs = math.sin(th), math.cos(th)
    ayv = accel(vx, vy, F[FGX], F[FGN], F[FK], F[FC])[1]
    lo, hi = drag_bounds(F, vx, vy)
    aw2 = ay * w * w
    return y0 + Y - ay * sn, vy - ay * w * cs, ayv + aw2 * sn, aw2 - lo, hi + aw2


@njit(cache=True)
def gap_root(F, th0, y0, vx0, vy0, s_start, s_max, h0, wk, st):
    """First root of the gap of the flight from (x = 0, y0, vx0, vy0) at s = 0 with the plate
    at phase th0 then, in (s_start, s_max], given h(s_start) >= 0.

    Returns the status (FOUND, NONE_BEFORE or CAP). ``st`` (float array, 6)
    receives [s, X, Y, vx, vy, h_next]: the time of the root (or s_max), the displacement and
    velocity there and the step size to try next. ``wk``: work array (12, 4).
    """
    gx, gn, k, c, atx, atv = F[FGX], F[FGN], F[FK], F[FC], F[FATX], F[FATV]
    ay = F[FAY]
    X, Y, vx, vy, h, nst = advance(0.0, 0.0, vx0, vy0, s_start, h0, gx, gn, k, c, atx, atv, wk)
    s = s_start
    jumps = 0
    for _ in range(MAX_ITER):
        q, qd, _q2, mlo, mup = gap_terms(F, th0, y0, s, Y, vx, vy)
        if q <= 0.0:
            if s == s_start and qd > 0.0:
                q = 0.0
            elif qd < 0.0 or q < 0.0:
                st[0], st[1], st[2], st[3], st[4], st[5] = s, X, Y, vx, vy, h
                return FOUND
        y = y0 + Y
        if y > ay and jumps < 16:
            # above the stroke: y_p(s + u) >= y + vy u + lo u²/2 stays above ay up to its root
            lo = drag_bounds(F, vx, vy)[0]
            d = y - ay
            u = (vy + math.sqrt(vy * vy - 2.0 * lo * d)) / (-lo) * (1.0 - 1e-12)
            jumps += 1
            if u > 1e-3 * (s - s_start + u):
                if s + u >= s_max:
                    X, Y, vx, vy, h, nst = advance(X, Y, vx, vy, s_max - s, h, gx, gn, k, c, atx, atv, wk)
                    st[0], st[1], st[2], st[3], st[4], st[5] = s_max, X, Y, vx, vy, h
                    return NONE_BEFORE
                X, Y, vx, vy, h, nst = advance(X, Y, vx, vy, u, h, gx, gn, k, c, atx, atv, wk)
                s = s + u
                continue
        if q < 0.0:
            q = 0.0
        # upper bound root: a bracket with a unique root (m_up > 0 always here)
        du = -1.0
        if qd < 0.0:
            disc = qd * qd - 2.0 * mup * q
            if disc >= 0.0:
                du = 2.0 * q / (-qd + math.sqrt(disc))
        # lower bound root: a safe advance (m_lo >= g_n > 0)
        rt = math.sqrt(qd * qd + 2.0 * mlo * q)
        dl = (qd + rt) / mlo if qd >= 0.0 else 2.0 * q / (rt - qd)
        if du >= 0.0:
            lo_b = s + dl if dl < du else s
            hi_b = s + du
            if lo_b > s_max:
                X, Y, vx, vy, h, nst = advance(X, Y, vx, vy, s_max - s, h, gx, gn, k, c, atx, atv, wk)
                st[0], st[1], st[2], st[3], st[4], st[5] = s_max, X, Y, vx, vy, h
                return NONE_BEFORE
            return _polish(F, th0, y0, s, X, Y, vx, vy, h, lo_b, hi_b, s_max, wk, st)
        if dl < 1e-15:
            dl = 1e-15
        if s + dl > s_max:
            X, Y, vx, vy, h, nst = advance(X, Y, vx, vy, s_max - s, h, gx, gn, k, c, atx, atv, wk)
            st[0], st[1], st[2], st[3], st[4], st[5] = s_max, X, Y, vx, vy, h
            return NONE_BEFORE
        X, Y, vx, vy, h, nst = advance(X, Y, vx, vy, dl, h, gx, gn, k, c, atx, atv, wk)
        s = s + dl
    st[0], st[1], st[2], st[3], st[4], st[5] = s, X, Y, vx, vy, h
    return CAP


@njit(cache=True)
def _polish(F, th0, y0, s0, X0, Y0, vx0, vy0, h, lo, hi, s_max, wk, st):
    """Root on the bracket [lo, hi] (one root, q(lo) >= 0 >= q(hi)) with the state known at
    s0 <= lo: Halley steps from hi kept inside the shrinking bracket (bisection otherwise),
    every evaluation integrated from the latest time with q > 0, until the step is below
    XTOL. Fills ``st`` as :func:`gap_root`; returns its status."""
    gx, gn, k, c, atx, atv = F[FGX], F[FGN], F[FK], F[FC], F[FATX], F[FATV]
    sb, Xb, Yb, vxb, vyb = s0, X0, Y0, vx0, vy0      # base state (latest time with q >= 0)
    x = hi
    for _ in range(200):
        X, Y, vx, vy, h, nst = advance(Xb, Yb, vxb, vyb, x - sb, h, gx, gn, k, c, atx, atv, wk)
        q, qd, q2, _a, _b = gap_terms(F, th0, y0, x, Y, vx, vy)
        if q == 0.0:
            break
        if q > 0.0:
            lo = x
            sb, Xb, Yb, vxb, vyb = x, X, Y, vx, vy
        else:
            hi = x
        xn, done = bracketed_step(x, q, qd, q2, lo, hi)
        if done:
            x = xn
            X, Y, vx, vy, h, nst = advance(Xb, Yb, vxb, vyb, x - sb, h, gx, gn, k, c, atx, atv, wk)
            break
        x = xn
    if x > s_max:
        X, Y, vx, vy, h, nst = advance(Xb, Yb, vxb, vyb, s_max - sb, h, gx, gn, k, c, atx, atv, wk)
        st[0], st[1], st[2], st[3], st[4], st[5] = s_max, X, Y, vx, vy, h
        return NONE_BEFORE
    st[0], st[1], st[2], st[3], st[4], st[5] = x, X, Y, vx, vy, h
    return FOUND


@njit(cache=True)
def apex(F, vx0, vy0, h0, wk, st):
    """Apex of a rising flight (vy0 > 0) from displacement 0: the root of v_y, which falls
    strictly (v_y' <= -g_n while v_y >= 0), by safeguarded Newton steps on [0, vy0/g_n] to
    XTOL. Fills ``st`` = [s, X, Y, vx, vy, h_next] at the apex."""
    gx, gn, k, c, atx, atv = F[FGX], F[FGN], F[FK], F[FC], F[FATX], F[FATV]
    lo, hi = 0.0, vy0 / gn
    sb, Xb, Yb, vxb, vyb = 0.0, 0.0, 0.0, vx0, vy0
    h = h0
    x = vy0 / (gn + k * (1.0 + SN_A * (c * math.hypot(vx0, vy0)) ** SN_B) * vy0)  # below the root
    X, Y, vx, vy = Xb, Yb, vxb, vyb
    for _ in range(200):
        X, Y, vx, vy, h, nst = advance(Xb, Yb, vxb, vyb, x - sb, h, gx, gn, k, c, atx, atv, wk)
        if vy > 0.0:
            lo = x
            sb, Xb, Yb, vxb, vyb = x, X, Y, vx, vy
        elif vy < 0.0:
            hi = x
        else:
            break
        ayv = accel(vx, vy, gx, gn, k, c)[1]
        xn = x - vy / ayv
        if not (lo <= xn <= hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) <= XTOL or hi - lo <= XTOL:
            x = xn
            X, Y, vx, vy, h, nst = advance(Xb, Yb, vxb, vyb, x - sb, h, gx, gn, k, c, atx, atv, wk)
            break
        x = xn
    st[0], st[1], st[2], st[3], st[4], st[5] = x, X, Y, vx, vy, h
    return FOUND


def next_contact(F: np.ndarray, t: float, y: float, vx: float, vy: float, omega: float,
                 phase: float, s_max: float, s_start: float = 0.0) -> tuple[float, tuple[float, ...]]:
    """Time [s] from t until the flight (y, vx, vy) [m, m/s] first touches the plate (inf if not
    before ``s_max``) and the flight's (X, Y, vx, vy) displacement and velocity then (SI;
    :func:`gap_root` started ``s_start`` after t)."""
    th0 = (omega * t + phase) % TWO_PI
    st = np.zeros(6)
    status = gap_root(F, th0, float(y), float(vx), float(vy), float(s_start), float(s_max), 0.0,
                      work_array(), st)
    return (float(st[0]) if status == FOUND else math.inf), tuple(map(float, st[1:5]))
