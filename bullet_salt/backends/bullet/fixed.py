"""PyBullet's fixed stepping (``stepping="fixed"``): the adapter that lets the shared recorder
(:class:`bullet_salt.backends.stepping.FixedStepRecorder`) step a :class:`~.world.BulletWorld`
(:class:`BulletStepping`: the rules of :class:`bullet_salt.backends.stepping.Engine`), the plate
velocity offsets of the drive, and :func:`run_fixed` (the recorder, then the plausibility
monitor's final-state check)."""
from __future__ import annotations

from typing import Any, Callable

import numpy as np
import pandas as pd
import pybullet as pb

from ...params import Scene
from ..stepping import (BodyState, Engine, FixedStepRecorder, ImpactReading, RestitutionScatter,
                        rows_to_si)
from .settings import (CP_BODY_B, CP_DISTANCE, CP_NORMAL_FORCE, CP_NORMAL_ON_B, CP_POSITION_ON_B, QUAT,
                       SPIN_AXIS, ZERO3)

__all__ = ["BulletStepping", "plate_velocity_offset", "plate_velocity_offset_x", "run_fixed"]


class BulletStepping(Engine):
    """:class:`~.world.BulletWorld`'s side of the recorder's contract: every method works on
    the world's own handles and bound pybullet calls (``cid``, ``plate``, ``spheres``,
    ``index``, ``settings``, ``units``; :meth:`~.world.BulletWorld.sphere_state` and the other
    sphere methods)."""

    # --- state (rule 3) -------------------------------------------------------------------
    def set_body(self, i: int, state: BodyState) -> None:
        """Place sphere i in ``state`` (its orientation stays the identity: a sphere's pose
        carries no physics, see :meth:`upright`)."""
        self.set_sphere(i, state.x, state.y, state.vx, state.vy, state.spin)

    def body_state(self, i: int) -> BodyState:
        """Sphere i's stored state (x, bottom height, vx, vz, 0, spin) now."""
        b = self.spheres[i]
        pos = pb.getBasePositionAndOrientation(b, physicsClientId=self.cid)[0]
        lin, ang = pb.getBaseVelocity(b, physicsClientId=self.cid)
        return BodyState(pos[0], pos[2] - self.radius, lin[0], lin[2], 0.0,
                         SPIN_AXIS * ang[1] if self.rotating else 0.0)

    def shift_body(self, i: int, dx: float) -> None:
        self.shift_sphere(i, dx)

    # --- drive, step, contacts, impacts (rules 4-7) ----------------------------------------
    def plate_velocity_offsets(self) -> tuple[float, float]:
        return plate_velocity_offset_x(self), plate_velocity_offset(self)

    def stepper(self, watched: set[int]) -> Callable[[float, float, float, float], bool]:
        """``advance(x, z, vx, vz)``: the plate reset (pose and velocity, as ``drive_plate``),
        then, for rotating spheres, the watched spheres put upright (:meth:`upright`) and, for
        the "force" coupling or Schiller-Naumann drag, their forces applied, then one
        ``stepSimulation``. Returns True (Bullet cannot tell cheaply whether a step had
        contacts: the recorder's watch decides)."""
        cid, plate, hz = self.cid, self.plate, self.plate_half_thickness
        rotating = self.rotating
        force_drag = self.drag_coupling == "force" and self.k > 0
        nonlinear = self.flight.nonlinear
        if not (rotating or force_drag or nonlinear):
            def advance(x, z, vx, vz, _pose=pb.resetBasePositionAndOrientation,
                        _vel=pb.resetBaseVelocity, _step=pb.stepSimulation, _q=QUAT, _z=ZERO3):
                _pose(plate, (x, 0.0, z - hz), _q, cid)
                _vel(plate, (vx, 0.0, vz), _z, cid)
                _step(cid)
                return True
            return advance
        upright, force, sn_drag = self.upright, self.apply_force_drag, self.apply_nonlinear_drag

        def advance_between(x, z, vx, vz, _pose=pb.resetBasePositionAndOrientation,
                            _vel=pb.resetBaseVelocity, _step=pb.stepSimulation, _q=QUAT, _z=ZERO3):
            _pose(plate, (x, 0.0, z - hz), _q, cid)
            _vel(plate, (vx, 0.0, vz), _z, cid)
            if rotating:
                upright(watched)
            if force_drag:
                force()
            if nonlinear:
                sn_drag()
            _step(cid)
            return True
        return advance_between

    def contact_query(self, monitor: dict[str, Any]) -> Callable[[float], dict[int, tuple]]:
        """``contacts(t)``: {sphere: contact point} of the contacts solved in the last step,
        touching (distance <= ``contact_processing_threshold``; unsolved points keep a stale
        impulse) with a positive normal impulse (one ``getContactPoints`` call for the batch;
        a sphere with several points keeps its last). A solved contact with the sphere centre
        below the plate box's mid-plane (depth beyond r + h) or a normal pushing the sphere
        down is counted into ``monitor`` as ``below_plate``: Bullet is pushing it through."""
        cid, plate, index = self.cid, self.plate, self.index
        cpt = self.settings.contact_processing_threshold
        deep = -(self.radius + self.plate_half_thickness)
        u = self.units

        def count_deep(i: int, t: float, cp: tuple) -> None:
            monitor["counts"]["below_plate"] += 1
            monitor["first"].setdefault(
                "below_plate", f"particle {i}, step at t = {t * u.time!r} s: contact distance "
                               f"{cp[CP_DISTANCE] * u.length!r} m, normal z {cp[CP_NORMAL_ON_B][2]!r}")

        def contacts(t, _get=pb.getContactPoints):
            now = {}
            for cp in _get(plate, -1, -2, -2, cid):
                if cp[CP_NORMAL_FORCE] > 0.0 and cp[CP_DISTANCE] <= cpt:
                    now[index[cp[CP_BODY_B]]] = cp
            for i, cp in now.items():
                if cp[CP_DISTANCE] < deep or cp[CP_NORMAL_ON_B][2] > 0.0:
                    count_deep(i, t, cp)
            return now

        return contacts

    def read_impact(self, i: int, cp: tuple) -> ImpactReading:
        """Sphere i's impact from its contact point ``cp``: the contact point on the sphere at
        the step's start (``positionOnB``), the pre-solve velocity (post-solve minus the
        contact impulse: Bullet damps and adds gravity before the solve, so this is the
        incoming flight at t + dt/2) and, rotating, the pre-solve spin (post-solve minus the
        impulse's torque (r_c × J)_y / I, lever r_c = r n, n = normalOnB from the sphere to
        the plate), both at t + dt/2."""
        x_now, _, vx1b, vz1b = self.sphere_state(i)
        jx, jz = self.velocity_change(cp)
        pos_b = cp[CP_POSITION_ON_B]
        half = 0.5 * self.dt
        if not self.rotating:
            return ImpactReading(pos_b[0], pos_b[2], vx1b - jx, vz1b - jz, half, vx1b, vz1b, x_now)
        r, m, nrm = self.radius, self.mass, cp[CP_NORMAL_ON_B]
        sp1 = self.sphere_spin(i)
        dsp = SPIN_AXIS * m * r * (nrm[2] * jx - nrm[0] * jz) / self.inertia
        return ImpactReading(pos_b[0], pos_b[2], vx1b - jx, vz1b - jz, half, vx1b, vz1b, x_now,
                             sp1 - dsp, sp1)


def plate_velocity_offset(world: BulletStepping) -> float:
    """Normal offset [L/T] added to the plate velocity v_s(t_n - lag dt) set before a fixed step.

    Bullet's step (btDiscreteDynamicsWorld::internalSingleStepSimulation) damps every body's
    velocity (predictUnconstraintMotion -> btRigidBody::applyDamping) *before* the contact
    solve, and the sequential-impulse solver builds both its restitution target and its
    velocity error from these damped velocities (setupContactConstraint: rel_vel from
    getVelocityInLocalPoint; the gravity impulses of sphere and plate are equal and cancel).
    The solver therefore sees R = (damped sphere velocity) - (damped plate velocity).

    With the plate damped like the spheres (``damp_plate``, fixed stepping with the exact drag
    coupling) R = e^{-k dt} (v_{n-1/2} - v_s(t_n - dt/2)): the relative velocity, damped as
    a whole, which the exact carry-back of the rebound from t_n + dt/2 to t_c (factor
    e^{k (t_n + dt/2 - t_c)}) undoes to within e^{±k dt/2}; the offset is 0. Rebound error
    (1 + e)(frac - 1/2) dt (a_s + g + k v_s) to first order, zero mean over frac. With an
    undamped plate the solver compared a damped sphere with an undamped plate: a bias
    (1 + e) k v_s dt, and e^{1.5 k dt} once carried back (docs/bullet_stiff_drag.md). The
    undamped plate (event stepping's contact intervals, which use no restitution) keeps the
    old offset g_b dt - g dt.
    """
    if world.plate_damping > 0.0:
        return 0.0
    return world.g_bullet * world.dt - world.g * world.dt


def plate_velocity_offset_x(world: BulletStepping) -> float:
    """Tangential offset [L/T] added to the plate velocity set before a step on an inclined
    plate (tilted gravity; 0 on the paper's plate): -g_x,bullet dt (over the plate's damping
    factor e^{-k dt} when it is damped), so that the plate's velocity at the solve, after
    Bullet has added its own gravity increment, is the prescribed one.

    Unlike the normal direction, nothing restores a tangential position: with the increment
    left in (offset 0), a particle sticking to a still inclined plate moved with the plate's
    post-gravity velocity g_x dt and crept downhill at g sin α dt (measured 1.3e-5 m/s at
    α = 5°, dt = 1e-5 s; tests/test_scene_options.py). The price is a tangential bias of
    g sin α dt in the relative velocity an impact's friction sees (1e-4 Aω at 5°), far inside
    the single-impact errors of docs/bullet.md."""
    if world.gx_bullet == 0.0:
        return 0.0
    off = -world.gx_bullet * world.dt
    if world.plate_damping > 0.0:
        off /= (1.0 - world.plate_damping) ** world.dt
    return off


def run_fixed(world: BulletStepping, scene: Scene, starts: pd.DataFrame, n_bounces: int,
              t_end: float | None, skip: int, dt_si: float, max_steps: int | None,
              spins: np.ndarray | None = None, scatter: RestitutionScatter | None = None):
    """Fixed stepping: the shared recorder (:class:`~bullet_salt.backends.stepping.FixedStepRecorder`)
    over this world, then the final-state check (a sphere whose bottom lies more than r + h
    below the plate surface after the last step, h the plate half thickness, or a non-finite
    state). Returns (data dict in SI, ended_by list, counters). ``spins``: initial spin per
    start [rad/s] (rotating sphere only); ``scatter``: per-impact restitution (None: constant e)."""
    rec = FixedStepRecorder(world, scene, n_bounces, skip, scatter)
    rows, ends, counters = rec.run(starts, t_end, dt_si, max_steps, spins)
    rec.check_final_states(world.radius + world.plate_half_thickness)
    return rows_to_si(rows, scene, world.units, world.flight, world.rotating, world.grain), ends, counters
