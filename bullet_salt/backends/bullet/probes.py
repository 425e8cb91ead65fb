"""PyBullet probes: the engine's own state between events, which the event table does not show
(free flight far from the plate; stepping on a still plate, as the hard cases read it)."""
from __future__ import annotations

import numpy as np

from ... import errors
from ...errors import InputError
from ...params import Scene
from ..stepping.probe import flight_trace
from .settings import DEFAULT_DT, DRAG_COUPLINGS, BulletSettings, choose_units
from .fixed import plate_velocity_offset, plate_velocity_offset_x
from .world import BulletWorld

__all__ = ["free_flight", "still_plate_steps"]


def free_flight(scene: Scene, x: float, y: float, vx: float, vy: float, n_steps: int,
                dt: float = DEFAULT_DT, settings: BulletSettings | None = None,
                drag_coupling: str = "exact") -> dict[str, np.ndarray]:
    """Fly one sphere for ``n_steps`` steps far from the plate; SI in and out.

    Starts at t = 0 at (x, y) [m] (sphere bottom) with velocity (vx, vy) [m/s]; returns arrays
    ``t, x, y, vx, vy`` at t_n = n dt (n = 0..n_steps), velocities carried from t_n - dt/2 to
    t_n with the exact flight law (the backend's reading of Bullet's staggered state).
    """
    settings = BulletSettings() if settings is None else settings
    errors.choice("drag_coupling", drag_coupling, DRAG_COUPLINGS)
    u = choose_units(scene, dt, settings)
    L, V = u.length, u.velocity
    with BulletWorld(scene, 1, dt, settings, u, drag_coupling) as wd:
        k, h, law = wd.k, 0.5 * wd.dt, wd.flight
        drive_plate, step = wd.hot_calls()
        # the plate is parked far below at rest and falls freely; the sphere never reaches it
        drive_plate(0.0, y / L - 1e4 * (1 + wd.radius), 0.0, 0.0)
        vxh, vyh = law.velocity(-h, vx / V, vy / V)
        wd.set_sphere(0, x / L, y / L, vxh, vyh)
        force_drag = drag_coupling == "force" and k > 0

        def read():
            xs, ys, vxs, vys = wd.sphere_state(0)
            return (xs, ys) + law.velocity(h, vxs, vys)

        def advance():
            if force_drag:
                wd.apply_force_drag()
            if law.nonlinear:
                wd.apply_nonlinear_drag()
            step()

        return flight_trace(n_steps, dt, u, read, advance)


def still_plate_steps(scene: Scene, y0: float, vx0: float, n_steps: int, dt: float = DEFAULT_DT):
    """Step one sphere on a still plate (``ax = ay = 0``) from (x = 0, bottom at ``y0``) [m]
    with velocity (``vx0``, 0) [m/s], driving the plate exactly as fixed stepping does (pose
    reset every step, the plate damped like the sphere, its velocity the offsets
    :func:`~.world.plate_velocity_offset` and :func:`~.world.plate_velocity_offset_x`). The
    event table says nothing between events; this probe reads Bullet's own state (hard cases:
    Coulomb sliding, energy on a still plate).

    Yields per step (t_n [s], x [m], y_bottom [m], vx [m/s], vy [m/s], in_contact) with the
    velocities carried to t_n by the exact flight law (the backend's staggered reading);
    ``in_contact``: a touching contact with a positive normal impulse in the step that ended
    at t_n."""
    if scene.plate.ax != 0.0 or scene.plate.ay != 0.0:
        raise InputError("the Bullet probes need a still plate (ax = ay = 0)")
    st = BulletSettings()
    u = choose_units(scene, dt, st)
    L, V = u.length, u.velocity
    with BulletWorld(scene, 1, dt, st, u, damp_plate=True) as w:
        h, law = 0.5 * w.dt, w.flight          # the scene's flight (tilted gravity included)
        dz, dzx = plate_velocity_offset(w), plate_velocity_offset_x(w)
        drive_plate, step = w.hot_calls()
        vxh, vyh = law.velocity(-h, vx0 / V, 0.0)
        w.set_sphere(0, 0.0, y0 / L, vxh, vyh)
        for n in range(1, n_steps + 1):
            drive_plate(0.0, 0.0, dzx, dz)
            step()
            x, yb, vx, vy = w.sphere_state(0)
            vx, vy = law.velocity(h, vx, vy)
            yield n * dt, x * L, yb * L, vx * V, vy * V, w.touching(0)
