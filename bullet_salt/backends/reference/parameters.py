"""The reference kernel's parameter vector ``P``: its layout and :func:`params_vector`.

Every compiled function of the reference (the kernel, the contact search, the chatter sum)
reads the scene from one float64 vector, indexed by the names below (numba freezes them as
constants). The layout is the kernel's: the contact search and the chatter sum read it, and
so does PyBullet's event stepping through :mod:`.contact` (the one part of the reference
another engine uses).

Slots (SI): ``G`` the normal gravity g_n = g cos α (g on the paper's plate), ``K`` the Stokes
rate k = 1/τ, ``AX, AY`` the plate's amplitudes, ``W`` its angular frequency ω, ``E`` the
restitution e, ``MU`` the friction μ, ``ULOCK`` the lock speed (chatter below it is summed),
``Q`` = m r²/I (0: the mass point), ``R`` the radius, ``KR`` the rotational drag rate,
``LAM`` the relaxation rate of v_x while rolling, ``SPREAD`` the relative spread of e per
impact (0: constant); then the optional physics: ``GX`` the tangential gravity -g sin α,
``PHX`` the drive's phase_x, ``LAW`` the drag law (:data:`STOKES`, :data:`SCHILLER_NAUMANN`),
``CRE`` = ρ_f D/η (Re = CRE |v|), ``VT`` the terminal speed under the full g, ``ATOLX`` /
``ATOLV`` the nonlinear flight's absolute tolerances (:mod:`bullet_salt.nonlinear_flight`),
``PHASE0`` the plate's phase at t = 0 (θ = ω t + phase).
"""
from __future__ import annotations

import math

import numpy as np

from ...nonlinear_flight.parameters import speed_scale, tolerances
from ...params import Scene
from ...physics import gravity_components, rotation_rates, terminal_speed

__all__ = ["G", "K", "AX", "AY", "W", "E", "MU", "ULOCK", "Q", "R", "KR", "LAM", "SPREAD", "GX",
           "PHX", "LAW", "CRE", "VT", "ATOLX", "ATOLV", "PHASE0", "P_SIZE", "STOKES",
           "SCHILLER_NAUMANN", "LOCK_FRACTION", "params_vector"]

#: the slots of P (module docstring)
(G, K, AX, AY, W, E, MU, ULOCK, Q, R, KR, LAM, SPREAD, GX, PHX, LAW, CRE, VT, ATOLX, ATOLV,
 PHASE0, P_SIZE) = range(22)
#: drag-law codes of P[LAW]
STOKES, SCHILLER_NAUMANN = 0, 1
#: default lock speed as a fraction of the plate speed amplitude Aω (floor 1e-9 m/s)
LOCK_FRACTION = 1e-6


def params_vector(scene: Scene, lock_velocity: float | None = None,
                  inertia_factor: float = math.inf) -> np.ndarray:
    """The kernel's parameter vector of a scene (layout: the module docstring; SI).

    Parameters
    ----------
    scene : Scene
        The scene (plate, particle, fluid, gravity).
    lock_velocity : float, optional
        Rebound relative normal speed [m/s] below which a chatter sequence is summed; None:
        ``LOCK_FRACTION`` Aω, at least 1e-9 m/s.
    inertia_factor : float
        c of I = c m r²; the default inf is the paper's mass point (Q = 0).

    Returns
    -------
    numpy.ndarray
        float64 [P_SIZE]. On the paper's plate g_n = g and g_x = φ_x = 0 exactly.
    """
    p, q = scene.plate, scene.particle
    if lock_velocity is None:
        lock_velocity = max(LOCK_FRACTION * p.speed_amplitude, 1e-9)
    qq, kr, lam = rotation_rates(scene, inertia_factor)
    gx, gn = gravity_components(scene.gravity, p.inclination)
    law = SCHILLER_NAUMANN if scene.drag and scene.fluid.nonlinear else STOKES
    cre = scene.fluid.reynolds_per_speed(q.diameter)
    k = scene.kdrag
    vt = terminal_speed(scene.gravity, k, cre if law == SCHILLER_NAUMANN else 0.0)
    atx, atv = tolerances(scene.gravity, speed_scale(p.speed_amplitude, scene.gravity, q.diameter))
    P = np.empty(P_SIZE, dtype=np.float64)
    P[G], P[K], P[AX], P[AY], P[W] = gn, k, p.ax, p.ay, p.omega
    P[E], P[MU], P[ULOCK] = q.restitution, q.friction, float(lock_velocity)
    P[Q], P[R], P[KR], P[LAM], P[SPREAD] = qq, 0.5 * q.diameter, kr, lam, q.restitution_spread
    P[GX], P[PHX], P[LAW], P[CRE], P[VT] = gx, p.phase_x, law, cre, vt
    P[ATOLX], P[ATOLV], P[PHASE0] = atx, atv, p.phase
    return P
