"""The engines' still-plate probes: what a backend's event table cannot show.

The table says nothing about a sphere between events (sliding, penetration, its true energy),
so these probes step the engine on a still plate themselves, driving the plate exactly as the
backend's fixed stepping does (each engine's ``still_plate_steps``). This is the one module of
the studies that imports the engine modules directly (docs/architecture.md): lazily, so that
loading the suite loads no engine, and MuJoCo stays an optional extra. SI units.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ...params import Scene
from ...simulate import simulate
from .records import CaseRun, CheckFailed
from .start import initial_state

__all__ = ["PROBES", "bullet_slide", "bullet_still_bounces", "slide_trace"]


def _still_world_steps(scene: Scene, y0: float, vx0: float, n_steps: int, dt: float):
    """PyBullet's probe: :func:`bullet_salt.backends.bullet.still_plate_steps`; yields per step
    (t_n [s], x [m], y_bottom [m], vx [m/s], vy [m/s], in_contact)."""
    # lazy: the engine only for its own still-plate probe
    from ...backends.bullet import still_plate_steps
    return still_plate_steps(scene, y0, vx0, n_steps, dt)


def _mujoco_still_steps(scene: Scene, y0: float, vx0: float, n_steps: int, dt: float):
    """MuJoCo's probe: :func:`bullet_salt.backends.mujoco.still_plate_steps` (the backend's own
    plate driving, friction correction and penetration recovery), same yields as
    :func:`_still_world_steps`."""
    # lazy: MuJoCo is an optional extra
    from ...backends.mujoco import still_plate_steps
    return still_plate_steps(scene, y0, vx0, n_steps, dt)


#: the still-plate probe of each time-stepping engine
PROBES = {"bullet": _still_world_steps, "mujoco": _mujoco_still_steps}


def _probe(backend: str):
    if backend not in PROBES:
        raise CheckFailed(f"no still-plate probe for backend {backend!r} (probes: {', '.join(PROBES)})")
    return PROBES[backend]


def bullet_slide(scene: Scene, v0: float, times: np.ndarray, dt: float,
                 backend: str = "bullet") -> tuple[np.ndarray, np.ndarray]:
    """The engine's (x, vx) at ``times`` [s] of a sphere started on a still plate with
    vx = v0 [m/s].

    Parameters
    ----------
    scene : Scene
        A scene with a still plate.
    v0 : float
        The sphere's initial velocity [m/s] along the plate.
    times : array_like
        Times [s] since the start, each rounded to a whole number (>= 1) of steps.
    dt : float
        The engine's step [s].
    backend : str
        Whose probe (:data:`PROBES`); PyBullet by default.

    Returns
    -------
    x, vx : ndarray
        The sphere's position [m] and velocity [m/s] at each time.

    Raises
    ------
    CheckFailed
        If ``backend`` has no still-plate probe.
    """
    steps = np.maximum(np.rint(np.asarray(times) / dt).astype(int), 1)
    want = {int(s): i for i, s in enumerate(steps)}
    x = np.empty(len(steps))
    v = np.empty(len(steps))
    for n, (_, xs, _, vx, _, _) in enumerate(_probe(backend)(scene, 0.0, v0, int(steps.max()), dt), 1):
        if n in want:
            x[want[n]], v[want[n]] = xs, vx
    return x, v


def bullet_still_bounces(scene: Scene, h0: float, n_bounces: int, dt: float,
                         backend: str = "bullet") -> dict[str, Any]:
    """Drop a sphere from rest at height h0 [m] on a still plate and measure the engine's own
    state.

    Parameters
    ----------
    scene : Scene
        A scene with a still plate.
    h0 : float
        The drop height [m] of the sphere's bottom above the plate.
    n_bounces : int
        How many bounces to record.
    dt, backend
        The engine's step [s] and whose probe, as for :func:`bullet_slide`.

    Returns
    -------
    dict
        ``energy``: specific energy g y + v²/2 [J/kg] of each flight after a bounce (exact
        invariant of the engine's drag-free flight, read one step after the contact ends), and
        ``max_penetration``: the deepest sphere bottom below the plate top at a step [m].

    Raises
    ------
    CheckFailed
        As :func:`bullet_slide`.
    """
    g = scene.gravity
    t_bounce = 2.0 * math.sqrt(2.0 * h0 / g)
    n_steps = int((n_bounces + 1.5) * t_bounce / dt)
    energy, pen, was = [], 0.0, False
    for _, _, y, vx, vy, touching in _probe(backend)(scene, h0, 0.0, n_steps, dt):
        pen = max(pen, -y)
        if was and not touching:
            energy.append(g * y + 0.5 * (vx * vx + vy * vy))
            if len(energy) == n_bounces:
                break
        was = touching
    return {"energy": np.array(energy), "max_penetration": pen}


def slide_trace(run: CaseRun, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, vx) of the run's backend at ``times`` [s] for the case's start on a still plate: the
    reference's final state of runs ending at each time, an engine's probe
    (:func:`bullet_slide`) at the plan's dt."""
    state, _ = initial_state(run.case)
    if run.backend == "reference":
        xs, vs = [], []
        for t in times:
            df = simulate(run.scene, n_bounces=10, t_end=float(t), initial_state=state)
            fin = df.attrs["final_state"][0]
            xs.append(fin["x"])
            vs.append(fin["vx"])
        return np.array(xs), np.array(vs)
    dt = run.plan.options.get("dt", 1e-5)
    return bullet_slide(run.scene, state["vx"][0], np.asarray(times), dt, run.backend)
