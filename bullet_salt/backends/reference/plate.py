"""Phase bookkeeping, the plate's state and the Coulomb test of a contact mode, shared by every
segment of the reference kernel (:mod:`.segments`, :mod:`.nonlinear`).

Time is an integer number of plate cycles ``cyc`` plus a phase θ in [0, 2π)
(:func:`advance_phase`): every segment works in local time from its start, so 1e5-impact runs
do not drift. The plate moves as x_s = ax sin(θ + φ_x), y_s = ay sin θ.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .contact import TWO_PI
from .parameters import AX, AY, G, K, PHX, W

__all__ = ["advance_phase", "plate_at", "plate_max", "normal_terms", "friction_holds"]


@njit(cache=True)
def advance_phase(cyc, th, ds_phase):
    """(cyc, θ) advanced by the phase ds_phase >= 0, θ kept in [0, 2π)."""
    th = th + ds_phase
    n = math.floor(th / TWO_PI)
    th -= n * TWO_PI
    if th >= TWO_PI:
        th -= TWO_PI
        n += 1
    if th < 0.0:
        th = 0.0
    return cyc + np.int64(n), th


@njit(cache=True, inline="always")
def plate_at(P, th):
    """The plate at normal phase θ: (sin θ, cos θ, cos(θ + φ_x), y_s, v_sx, v_sy)."""
    ax, ay, w, phx = P[AX], P[AY], P[W], P[PHX]
    sn, cs = math.sin(th), math.cos(th)
    csx = cs if phx == 0.0 else math.cos(th + phx)
    return sn, cs, csx, ay * sn, ax * w * csx, ay * w * cs


@njit(cache=True, inline="always")
def plate_max(cmax, ay, th_a, dth, th_b, wrapped):
    """Running maximum of y updated with the plate's over a contact segment from phase th_a to
    th_b = th_a + dth: ay if the segment passes the crest θ = π/2 (mod 2π), else its end.
    ``wrapped`` also counts a crest found from the other side of the phase wrap (the sticking
    segment's test; rounding can make the two tests differ)."""
    if ((0.5 * math.pi - th_a) % TWO_PI) <= dth or (
            wrapped and ((th_a - 0.5 * math.pi) % TWO_PI) + dth >= TWO_PI):
        cmax = max(cmax, ay)
    return max(cmax, ay * math.sin(th_b))


@njit(cache=True, inline="always")
def normal_terms(P):
    """(g_n, a, b) of the normal force per mass of a particle moving with the plate,
    N/m = g_n + a_sy + k v_sy = g_n + a sin θ + b cos θ."""
    ay, w = P[AY], P[W]
    return P[G], -ay * w * w, P[K] * ay * w


@njit(cache=True, inline="always")
def friction_holds(mn, f, sigma):
    """Coulomb's test of a contact mode: friction up to ``mn`` = μN/m can supply the force per
    mass ``f`` the mode needs. Returns (True, sigma) if it can, else (False, the slip sign σ of
    the slide that starts: -1 if f > μN/m, +1 if f < -μN/m)."""
    if mn - f < 0.0:
        return False, -1.0
    if mn + f < 0.0:
        return False, 1.0
    return True, sigma
