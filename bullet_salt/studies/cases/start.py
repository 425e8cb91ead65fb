"""Where a hard case starts: an explicit state, a seeded random drop, or a grazing parabola.

The case file's ``start`` table (docs/hard_cases.md) becomes the ``initial_state`` and ``seed``
that :func:`bullet_salt.simulate` takes; the checks re-create the same start to compare with
the exact answer. SI units.
"""
from __future__ import annotations

import math

from ...params import Scene
from .records import HardCase

__all__ = ["TWO_PI", "grazing_start", "initial_state"]

TWO_PI = 2.0 * math.pi


def grazing_start(scene: Scene, depth: float, lead: float) -> dict[str, list[float]]:
    """Drag-free start whose apex is ``depth`` [m] below the plate crest exactly when the plate
    peaks (θ = π/2); the particle is placed ``lead`` [s] earlier on that parabola.

    Parameters
    ----------
    scene : Scene
        The case's scene (its plate and gravity).
    depth : float
        How far [m] the apex lies below the plate's crest (> 0: the particle grazes the plate).
    lead : float
        How long [s] before the plate's peak the particle starts on its parabola.

    Returns
    -------
    dict of str to list of float
        One particle's ``t``, ``x``, ``y``, ``vx``, ``vy`` for :func:`bullet_salt.simulate`'s
        ``initial_state``.
    """
    p, g = scene.plate, scene.gravity
    t_peak = ((math.pi / 2 - p.phase) % TWO_PI) / p.omega + p.period
    y_apex = p.ay - depth
    return {"t": [t_peak - lead], "x": [0.0], "y": [y_apex - 0.5 * g * lead ** 2], "vx": [0.0],
            "vy": [g * lead]}


def initial_state(case: HardCase) -> tuple[dict[str, list[float]] | None, int]:
    """(initial_state for :func:`bullet_salt.simulate` or None for a seeded random drop, seed).

    Parameters
    ----------
    case : HardCase
        The case whose ``start`` table is read: ``grazing_depth`` (and ``lead``, default
        1 ms) for :func:`grazing_start`, ``seed`` for a random drop, else the explicit ``t``,
        ``x``, ``y``, ``vx``, ``vy`` (missing ones 0).

    Returns
    -------
    state : dict of str to list of float, or None
        One particle's start, or None for the seeded drop.
    seed : int
        The drop's seed (0 for an explicit start).
    """
    s = case.start
    if "grazing_depth" in s:
        return grazing_start(case.scene, s["grazing_depth"], s.get("lead", 1e-3)), 0
    if "seed" in s:
        return None, int(s["seed"])
    return {k: [float(s.get(k, 0.0))] for k in ("t", "x", "y", "vx", "vy")}, 0
