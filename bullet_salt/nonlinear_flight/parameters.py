"""The parameter vector ``F`` every compiled function of the nonlinear flight reads, and its
tolerances.

``F`` = [g_x, g_n, k, c, v_t, atol_x, atol_v, ay, ω, ax, φ_x, μ] (layout ``FGX ... FMU``; any
consistent units): gravity (g_x, -g_n) in plate coordinates, the Stokes rate k, the Reynolds
number per unit speed c (0: the Stokes flight, integrated), the terminal speed v_t under the
full gravity (k v_t f(v_t) = g), the absolute tolerances of displacements and velocities, the
plate's normal amplitude ay and angular frequency ω (the contact search) and its tangential
amplitude ax, phase lead φ_x and the friction μ (riding the plate). Built by
:func:`flight_params` / :func:`scene_flight_params`.

Tolerances: atol = RTOL V_ref (velocities) and RTOL V_ref²/g (displacements), V_ref the
scene's speed scale (:func:`speed_scale`), so the error control does not depend on the units.
"""
from __future__ import annotations

import math

import numpy as np

from ..physics import gravity_components, terminal_speed
from .dop853 import RTOL

__all__ = ["FGX", "FGN", "FK", "FC", "FVT", "FATX", "FATV", "FAY", "FW", "FAX", "FPHX", "FMU",
           "speed_scale", "tolerances", "flight_params", "scene_flight_params"]

#: layout of the parameter vector F
FGX, FGN, FK, FC, FVT, FATX, FATV, FAY, FW, FAX, FPHX, FMU = range(12)


def speed_scale(speed_amplitude: float, gravity: float, diameter: float) -> float:
    """V_ref of the tolerances: the plate speed amplitude Aω, or the speed sqrt(g D) of a fall
    over one diameter if that is larger (a still plate)."""
    return max(speed_amplitude, math.sqrt(gravity * diameter))


def tolerances(gravity: float, v_ref: float) -> tuple[float, float]:
    """(atol of displacements, atol of velocities) of flights whose speeds are of order
    ``v_ref`` under ``gravity`` (any consistent units): RTOL v_ref²/g, RTOL v_ref."""
    return RTOL * v_ref * v_ref / gravity, RTOL * v_ref


def flight_params(gx: float, gn: float, k: float, c: float, ay: float, w: float,
                  v_ref: float, g: float | None = None, ax: float = 0.0, phx: float = 0.0,
                  mu: float = 0.0) -> np.ndarray:
    """F for gravity (gx, -gn), Stokes rate k, Re per speed c, a plate of normal amplitude ay
    and angular frequency w (the contact search), speeds of order v_ref (the tolerances);
    ``g`` the full gravity (default hypot(gx, gn)) for the terminal speed; the plate's
    tangential amplitude ax, its phase lead phx and the friction μ (riding the plate)."""
    g = math.hypot(gx, gn) if g is None else g
    atx, atv = tolerances(g, v_ref)
    return np.array([gx, gn, k, c, terminal_speed(g, k, c), atx, atv, ay, w, ax, phx, mu],
                    dtype=np.float64)


def scene_flight_params(scene) -> np.ndarray:
    """F of a :class:`bullet_salt.Scene` in SI (c = 0 for a Stokes scene: this package's
    functions then integrate the Stokes flight, which the tests compare with the closed form)."""
    p, q, fl = scene.plate, scene.particle, scene.fluid
    gx, gn = gravity_components(scene.gravity, p.inclination)
    c = fl.reynolds_per_speed(q.diameter) if fl.nonlinear else 0.0
    return flight_params(gx, gn, scene.kdrag, c, p.ay, p.omega,
                         speed_scale(p.speed_amplitude, scene.gravity, q.diameter), scene.gravity,
                         p.ax, p.phase_x, q.friction)
