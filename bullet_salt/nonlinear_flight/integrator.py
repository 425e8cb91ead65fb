"""The free flight under Schiller-Naumann drag, integrated with error control.

The flight (plate coordinates; any consistent units)

    x' = v_x,  y' = v_y,  v_x' = g_x - k f(|v|) v_x,  v_y' = -g_n - k f(|v|) v_y,
    f(s) = 1 + 0.15 (c s)^0.687                            (:func:`bullet_salt.physics.drag_factor`)

has no closed form (the drag couples the two axes through |v|). It is integrated with DOP853
(:mod:`.dop853`) and Hairer's combined 5th/3rd order error estimator: a step is accepted when
its error norm (RMS over the four components of error / scale) is <= 1, with scale_i = atol_i
+ RTOL max(|z_i|, |z_i new|), RTOL = 1e-13, positions integrated as displacements from the
flight's start (so the tolerance does not depend on where the particle is), atol = RTOL V_ref
(velocities) and RTOL V_ref²/g (displacements), V_ref the scene's speed scale
(:func:`.parameters.speed_scale`, :func:`.parameters.tolerances`). Every event search
evaluates the flight only at times it lands on exactly (no interpolation): :func:`advance`
lands on the time it is given. Measured against ``solve_ivp`` (DOP853 and Radau at rtol
1e-13) the flight's error is ~1e-15 relative, below the contact search's time tolerance
``XTOL`` = 1e-13 s by two orders of magnitude (tests/test_nonlinear_drag.py,
docs/assumptions.md).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..physics import SN_A, SN_B
from .dop853 import A, B, E3, E5, MAX_FACTOR, MAX_STEPS, MIN_FACTOR, N_STAGES, RTOL, SAFETY, work_array
from .parameters import FATV, FATX, FC, FGN, FGX, FK

__all__ = ["accel", "dop853_step", "first_step", "advance", "flight"]


@njit(cache=True, inline="always")
def accel(vx, vy, gx, gn, k, c):
    """Acceleration (a_x, a_y) of the flight at velocity (vx, vy)."""
    kf = k * (1.0 + SN_A * (c * math.sqrt(vx * vx + vy * vy)) ** SN_B)
    return gx - kf * vx, -gn - kf * vy


@njit(cache=True)
def dop853_step(X, Y, vx, vy, h, gx, gn, k, c, atx, atv, wk):
    """One DOP853 step of size h (either sign) from displacement (X, Y), velocity (vx, vy).

    ``wk``: work array (12, 4) (stage velocities and accelerations). Returns
    (X1, Y1, vx1, vy1, err) with err the scaled error norm (the step is good when err <= 1).
    """
    for i in range(N_STAGES):
        ux, uy = vx, vy
        for j in range(i):
            a = A[i, j]
            if a != 0.0:
                ux += h * a * wk[j, 2]
                uy += h * a * wk[j, 3]
        wk[i, 0], wk[i, 1] = ux, uy
        wk[i, 2], wk[i, 3] = accel(ux, uy, gx, gn, k, c)
    dX = dY = dvx = dvy = 0.0
    e50 = e51 = e52 = e53 = e30 = e31 = e32 = e33 = 0.0
    for i in range(N_STAGES):
        b, c5, c3 = B[i], E5[i], E3[i]
        k0, k1, k2, k3 = wk[i, 0], wk[i, 1], wk[i, 2], wk[i, 3]
        dX += b * k0
        dY += b * k1
        dvx += b * k2
        dvy += b * k3
        e50 += c5 * k0
        e51 += c5 * k1
        e52 += c5 * k2
        e53 += c5 * k3
        e30 += c3 * k0
        e31 += c3 * k1
        e32 += c3 * k2
        e33 += c3 * k3
    X1, Y1, vx1, vy1 = X + h * dX, Y + h * dY, vx + h * dvx, vy + h * dvy
    sc0 = atx + RTOL * max(abs(X), abs(X1))
    sc1 = atx + RTOL * max(abs(Y), abs(Y1))
    sc2 = atv + RTOL * max(abs(vx), abs(vx1))
    sc3 = atv + RTOL * max(abs(vy), abs(vy1))
    n5 = (e50 / sc0) ** 2 + (e51 / sc1) ** 2 + (e52 / sc2) ** 2 + (e53 / sc3) ** 2
    n3 = (e30 / sc0) ** 2 + (e31 / sc1) ** 2 + (e32 / sc2) ** 2 + (e33 / sc3) ** 2
    if n5 == 0.0 and n3 == 0.0:
        return X1, Y1, vx1, vy1, 0.0
    return X1, Y1, vx1, vy1, abs(h) * n5 / math.sqrt((n5 + 0.01 * n3) * 4.0)


@njit(cache=True)
def first_step(vx, vy, gx, gn, k, c):
    """A first step size [time] for a flight from (vx, vy): a fraction of the shorter of the
    drag's relaxation time 1/(k f) and the time |v|/g over which gravity turns the velocity
    (the controller corrects it)."""
    sp = math.sqrt(vx * vx + vy * vy)
    g = math.hypot(gx, gn)
    t1 = 1.0 / (k * (1.0 + SN_A * (c * sp) ** SN_B)) if k > 0.0 else math.inf
    t2 = (sp + 1e-300) / g
    return 0.3 * min(t1, max(t2, 1e-3 * t1))


@njit(cache=True)
def advance(X, Y, vx, vy, s, h, gx, gn, k, c, atx, atv, wk):
    """Integrate the flight over time s (either sign), landing exactly on s.

    ``h``: the step size to try first (|h|; 0: :func:`first_step`). Returns (X, Y, vx, vy,
    h_next, n_steps) with h_next the controller's proposal for the next step (> 0), or
    n_steps = -1 if MAX_STEPS were not enough.
    """
    if s == 0.0:
        return X, Y, vx, vy, h, 0
    if h <= 0.0:
        h = first_step(vx, vy, gx, gn, k, c)
    sgn = 1.0 if s > 0.0 else -1.0
    done = 0.0
    rest = abs(s)
    n = 0
    while rest > 0.0:
        if n >= MAX_STEPS:
            return X, Y, vx, vy, h, -1
        last = h >= rest
        hs = rest if last else h
        X1, Y1, vx1, vy1, err = dop853_step(X, Y, vx, vy, sgn * hs, gx, gn, k, c, atx, atv, wk)
        n += 1
        if err <= 1.0:
            X, Y, vx, vy = X1, Y1, vx1, vy1
            fac = MAX_FACTOR if err == 0.0 else min(MAX_FACTOR, SAFETY * err ** (-1.0 / 8.0))
            if last:
                # the truncated last step says nothing new about the step size unless it grows
                h = max(h, hs * fac) if hs < h else hs * fac
                break
            done += hs
            rest = abs(s) - done
            h = hs * fac
        else:
            h = hs * max(MIN_FACTOR, SAFETY * err ** (-1.0 / 8.0))
    return X, Y, vx, vy, h, n


def flight(F: np.ndarray, s: float, x: float, y: float, vx: float, vy: float,
           wk: np.ndarray | None = None) -> tuple[float, float, float, float]:
    """State (x, y, vx, vy) after a flight of time s (either sign) from (x, y, vx, vy)."""
    X, Y, vx1, vy1, _h, n = advance(0.0, 0.0, float(vx), float(vy), float(s), 0.0, F[FGX], F[FGN],
                                    F[FK], F[FC], F[FATX], F[FATV], work_array() if wk is None else wk)
    if n < 0:
        raise RuntimeError("nonlinear flight: step limit reached")
    return x + X, y + Y, vx1, vy1
