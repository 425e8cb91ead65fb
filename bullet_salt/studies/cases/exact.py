"""The mass-point model's exact answers the hard-case checks hold a backend to: the phase where
the normal force on a riding particle vanishes, Coulomb sliding on a still plate (stop time and
trace), the transport velocity of an event table, and phase differences wrapped to [-π, π].

Closed forms from :mod:`bullet_salt.physics`; SI units. A quantity the scene cannot produce
(N never vanishes, no two impacts) raises :class:`CheckFailed`.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ...params import Scene
from ...physics import flight_axis, release_phases
from .records import CheckFailed

__all__ = ["wrap_phase", "normal_force_zero_phase", "coulomb_stop_time", "coulomb_slide",
           "transport_velocity"]


def wrap_phase(d: np.ndarray) -> np.ndarray:
    """Phase differences wrapped to [-π, π]."""
    return np.angle(np.exp(1j * np.asarray(d, dtype=float)))


def normal_force_zero_phase(scene: Scene) -> float:
    """Phase θ in [0, 2π) where N/m = g - ay ω² sin θ + k ay ω cos θ falls through zero.

    Parameters
    ----------
    scene : Scene
        Its plate (ay, ω), gravity and drag rate k.

    Returns
    -------
    float
        The phase [rad].

    Raises
    ------
    CheckFailed
        If N never reaches zero (the plate cannot throw the particle).
    """
    p = scene.plate
    phases = release_phases(scene.gravity, scene.kdrag, p.ay, p.omega)
    if phases is None:
        raise CheckFailed(f"N never reaches zero (Γ = {p.gamma(scene.gravity):.3g} with drag)")
    return phases[0]


def coulomb_stop_time(scene: Scene, v0: float) -> float:
    """Time [s] a mass point sliding at v0 [m/s] on a still plate takes to stop (friction + drag);
    infinite for μ = 0."""
    mu, g, k = scene.particle.friction, scene.gravity, scene.kdrag
    if mu == 0.0:
        return math.inf
    if k == 0.0:
        return abs(v0) / (mu * g)
    return math.log1p(k * abs(v0) / (mu * g)) / k


def coulomb_slide(scene: Scene, v0: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact (x, vx) at times t [s] of a mass point sliding on a still plate from x = 0 with
    velocity v0 under kinetic friction μ m g and Stokes drag: dv/dt = -k v - μ g sign v, until
    it stops (then it stays): the exact flight law with the constant deceleration μ g.

    Parameters
    ----------
    scene : Scene
        Its particle's friction μ, gravity and drag rate k.
    v0 : float
        Initial velocity [m/s] along the plate.
    t : array_like
        Times [s] since the start.

    Returns
    -------
    x, vx : ndarray
        Position [m] and velocity [m/s] at each time.
    """
    mu, g, k = scene.particle.friction, scene.gravity, scene.kdrag
    sgn = math.copysign(1.0, v0)
    t_stop = coulomb_stop_time(scene, v0)
    x = np.empty(len(t))
    v = np.empty(len(t))
    for i, ti in enumerate(np.asarray(t, dtype=float)):
        xi, vi = flight_axis(min(ti, t_stop), 0.0, abs(v0), -mu * g, k)
        x[i], v[i] = sgn * xi, 0.0 if ti >= t_stop else sgn * vi
    return x, v


def transport_velocity(df: pd.DataFrame, t0: float = 0.0) -> float:
    """Mean x velocity [m/s] over the impacts after ``t0``: per particle from its first impact to
    the last impact at the same plate phase (to 1e-9 rad: whole cycles of an exactly periodic
    orbit, as the reference's), else to its last impact; Σ displacement / Σ time.

    Parameters
    ----------
    df : DataFrame
        An event table (:data:`bullet_salt.events.EVENT_SCHEMA`).
    t0 : float
        Only impacts at t >= t0 [s] count.

    Returns
    -------
    float
        The transport velocity [m/s].

    Raises
    ------
    CheckFailed
        If no particle has two impacts after ``t0``.
    """
    disp = span = 0.0
    for _, g in df[(df["kind"] == "impact") & (df["t"] >= t0)].groupby("particle"):
        if len(g) < 2:
            continue
        ph = g["phase"].to_numpy()
        same = np.flatnonzero(np.abs(wrap_phase(ph - ph[0])) < 1e-9)
        j = same[-1] if len(same) > 1 else len(g) - 1
        disp += float(g["x"].iloc[j] - g["x"].iloc[0])
        span += float(g["t"].iloc[j] - g["t"].iloc[0])
    if span <= 0.0:
        raise CheckFailed("no two impacts to measure a transport velocity")
    return disp / span
