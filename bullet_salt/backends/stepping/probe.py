"""What the engines' probes share: recording one body's state on the grid, in SI.

The event table says nothing between events; the probes (``free_flight``, ``still_plate_steps``
of each engine) step a one-body world themselves and read the engine's own state every step.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .units import Units

__all__ = ["flight_trace"]


def flight_trace(n_steps: int, dt: float, units: Units,
                 read: Callable[[], tuple[float, float, float, float]],
                 step: Callable[[], object]) -> dict[str, np.ndarray]:
    """Arrays ``t, x, y, vx, vy`` [s, m, m/s] at t_n = n dt (n = 0..n_steps; ``dt`` [s]):
    ``read()`` gives the body's (x, y, vx, vy) at the grid time in internal units (velocities
    already carried from t_n - dt/2 to t_n), ``step()`` advances the engine by one step."""
    L, V = units.length, units.velocity
    out = {c: np.empty(n_steps + 1) for c in ("t", "x", "y", "vx", "vy")}
    for nstep in range(n_steps + 1):
        xs, ys, vxs, vys = read()
        out["t"][nstep] = nstep * dt
        out["x"][nstep], out["y"][nstep] = xs * L, ys * L
        out["vx"][nstep], out["vy"][nstep] = vxs * V, vys * V
        step()
    return out
