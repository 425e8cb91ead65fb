"""MuJoCo probes: the engine's own state between events, which the event table does not show
(free flight far above the plate; stepping on a still plate, as the hard cases read it)."""
from __future__ import annotations

import mujoco
import numpy as np

from ... import errors
from ...errors import InputError
from ...params import Scene
from ...physics import flight_velocity
from ..stepping.probe import flight_trace
from .limits import check_setting
from .settings import DEFAULT_DT, DRAG_COUPLINGS, MujocoSettings, choose_units
from .world import MujocoWorld

__all__ = ["free_flight", "still_plate_steps"]


def still_plate_steps(scene: Scene, y0: float, vx0: float, n_steps: int, dt: float = DEFAULT_DT,
                      settings: MujocoSettings | None = None, friction_correction: bool = True):
    """Step one sphere on a still plate (``ax = ay = 0``) from (x = 0, bottom at ``y0``) [m]
    with velocity (``vx0``, 0) [m/s], driving the plate and treating contacts exactly as the
    backend's loop does (plate velocity offset -gravity_offset g dt/(1+e), the friction
    correction between ``mj_step1`` and ``mj_step2``, penetration recovery after the step).
    The event table says nothing between events; this probe reads MuJoCo's own state (hard
    cases: Coulomb sliding, energy on a still plate).

    Yields per step (t_n [s], x [m], y_bottom [m], vx [m/s], vy [m/s], in_contact) with the
    velocities carried from t_n - dt/2 to t_n by the exact flight law; ``in_contact``: the
    contact carried a positive normal force in the step that ended at t_n. A sphere started on
    the plate (``y0 <= 0``) starts in the backend's resting-contact state: ``recovery_residual``
    below the surface, normal velocity that of the plate given to the solver (a contact step
    with e = 0 leaves the relative normal velocity 0). Started with the free flight's
    velocity instead, the first solve sees a separating contact (no normal impulse) and
    MuJoCo's own friction reference throws the sphere up (its cone flaw, docs/mujoco.md)."""
    if scene.plate.ax != 0.0 or scene.plate.ay != 0.0:
        raise InputError("the MuJoCo probes need a still plate (ax = ay = 0)")
    settings = MujocoSettings() if settings is None else settings
    check_setting(scene, dt, "exact", settings, friction_correction)
    u = choose_units(scene, dt, settings)
    L, V = u.length, u.velocity
    w = MujocoWorld(scene, 1, dt, settings, u, "exact")
    g, k, h = w.g, w.k, 0.5 * w.dt
    m, d = w.model, w.data
    eps = settings.recovery_residual
    vz_off = settings.gravity_offset * g * w.dt / (1.0 + w.restitution)
    vxh, vyh = flight_velocity(-h, vx0 / V, 0.0, g, k)
    if y0 > 0.0:
        w.set_sphere(0, 0.0, y0 / L, vxh, vyh)
    else:
        w.set_sphere(0, 0.0, -eps, vxh, -vz_off)
    ja0 = np.empty(16)
    for n in range(1, n_steps + 1):
        w.plate_qpos[0] = (0.0, 0.0)
        w.plate_qvel[0] = (0.0, -vz_off)
        mujoco.mj_step1(m, d)
        ncon = d.ncon
        if ncon and friction_correction:
            w.correct_friction(ja0)
        mujoco.mj_step2(m, d)
        touching = False
        for j in range(ncon):
            a = d.contact.efc_address[j]
            touching |= bool(a >= 0 and d.efc_force[a] > 0.0)
            dj = d.contact.dist[j]
            if settings.penetration_recovery and dj < -eps:
                w.sphere_qpos[0, 2] -= dj + eps
        x, yb, vx, vy = w.sphere_state(0)
        vx, vy = flight_velocity(h, vx, vy, g, k)
        yield n * dt, x * L, yb * L, vx * V, vy * V, touching


def free_flight(scene: Scene, x: float, y: float, vx: float, vy: float, n_steps: int,
                dt: float = DEFAULT_DT, settings: MujocoSettings | None = None,
                drag_coupling: str = "exact") -> dict[str, np.ndarray]:
    """Fly one sphere for ``n_steps`` steps far above its plate; SI in and out.

    Starts at t = 0 at (x, y) [m] (sphere bottom) with velocity (vx, vy) [m/s]; returns arrays
    ``t, x, y, vx, vy`` at t_n = n dt, velocities carried from t_n - dt/2 to t_n with the exact
    flight law (the backend's reading of MuJoCo's staggered state)."""
    settings = MujocoSettings() if settings is None else settings
    errors.choice("drag_coupling", drag_coupling, DRAG_COUPLINGS)
    check_setting(scene, dt, drag_coupling, settings, impacts=False)
    u = choose_units(scene, dt, settings)
    L, V = u.length, u.velocity
    wd = MujocoWorld(scene, 1, dt, settings, u, drag_coupling)
    g, k, h = wd.g, wd.k, 0.5 * wd.dt
    wd.plate_qpos[0] = (0.0, y / L - 1e6)
    vxh, vyh = flight_velocity(-h, vx / V, vy / V, g, k)
    wd.set_sphere(0, x / L, y / L, vxh, vyh)
    m, d = wd.model, wd.data

    def read():
        xs, ys, vxs, vys = wd.sphere_state(0)
        return (xs, ys) + flight_velocity(h, vxs, vys, g, k)

    return flight_trace(n_steps, dt, u, read, lambda: mujoco.mj_step(m, d))
