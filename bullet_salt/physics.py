"""Closed-form pieces of the paper's mass-point model, shared by both backends.

All functions are numba-compiled scalars (callable from Python too), SI units:
- plate kinematics x_s = ax sin θ, y_s = ay sin θ with θ = ωt + phase;
- free flight under gravity and Stokes drag (rate k = 1/τ, k = 0 without drag), exact;
- the impact law, Eqs. (6) and (10)-(12) of the paper.
"""
from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def drag_integrals(s, k):
    """E1 = (1 - e^{-ks})/k and E2 = (s - E1)/k, stable for every k >= 0 (k = 0 gives s, s²/2)."""
    x = k * s
    if x < 0.5:
        # Horner series: E1 = s Σ (-x)^n/(n+1)!, E2 = s² Σ (-x)^n/(n+2)!; terms to x^13.
        e1 = 0.0
        e2 = 0.0
        # c1[n] = 1/(n+1)!, so E1 uses c1[n] and E2 uses c1[n+1]
        c1 = (1.0, 1 / 2, 1 / 6, 1 / 24, 1 / 120, 1 / 720, 1 / 5040, 1 / 40320, 1 / 362880,
              1 / 3628800, 1 / 39916800, 1 / 479001600, 1 / 6227020800, 1 / 87178291200,
              1 / 1307674368000, 1 / 20922789888000)
        for n in range(13, -1, -1):
            e1 = e1 * (-x) + c1[n]
            e2 = e2 * (-x) + c1[n + 1]
        return s * e1, s * s * e2
    em = -math.expm1(-x)
    e1 = em / k
    return e1, (s - e1) / k


@njit(cache=True)
def flight_axis(s, y0, v0, acc, k):
    """Position and velocity after time s of dv/dt = acc - k v (exact). Returns (y, v)."""
    e1, e2 = drag_integrals(s, k)
    return y0 + v0 * e1 + acc * e2, v0 * math.exp(-k * s) + acc * e1


@njit(cache=True)
def flight(s, x0, y0, vx0, vy0, g, k):
    """Free flight of a mass point for time s: gravity -g in y, drag rate k. Returns (x, y, vx, vy)."""
    x, vx = flight_axis(s, x0, vx0, 0.0, k)
    y, vy = flight_axis(s, y0, vy0, -g, k)
    return x, y, vx, vy


@njit(cache=True)
def impact_law(vx1, vy1, vsx, vsy, e, mu):
    """Rebound velocity (vx2, vy2) of a mass point hitting the plate, Eqs. (6), (10)-(12).

    Normal: vy2 - vsy = -e (vy1 - vsy). Tangential: the Coulomb impulse |Jx| = μ Jy opposes the
    slip u = vx1 - vsx and may stop it (Eq. 12: vx2 = vsx) but never reverse it.
    """
    vy2 = vsy - e * (vy1 - vsy)
    dv = mu * (1.0 + e) * (vsy - vy1)  # = μ Jy / m >= 0 for an approaching particle
    u = vx1 - vsx
    if u > 0.0:
        vx2 = vx1 - dv
        if vx2 < vsx:
            vx2 = vsx
    elif u < 0.0:
        vx2 = vx1 + dv
        if vx2 > vsx:
            vx2 = vsx
    else:
        vx2 = vx1
    return vx2, vy2


@njit(cache=True)
def plate_state(theta, ax, ay, w):
    """Plate (xs, ys, vsx, vsy, asx, asy) at phase θ, for amplitudes ax, ay and ω = w."""
    s = math.sin(theta)
    c = math.cos(theta)
    return ax * s, ay * s, ax * w * c, ay * w * c, -ax * w * w * s, -ay * w * w * s
