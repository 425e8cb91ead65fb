"""MuJoCo's stepping adapter: how the shared fixed-step recorder
(:class:`bullet_salt.backends.stepping.FixedStepRecorder`) steps a :class:`~.world.MujocoWorld`
(:class:`MujocoStepping`: the rules of :class:`bullet_salt.backends.stepping.Engine`; the
penetration recovery), and :func:`run_fixed` (the recorder over the world)."""
from __future__ import annotations

from functools import partial
from typing import Any, Callable

import mujoco
import numpy as np
import pandas as pd

from ...params import Scene
from ..stepping import BodyState, Engine, FixedStepRecorder, ImpactReading, rows_to_si
from .friction import correct_friction
from .settings import SPIN_AXIS

__all__ = ["MujocoStepping", "run_fixed"]


class MujocoStepping(Engine):
    """:class:`~.world.MujocoWorld`'s side of the recorder's contract: every method works on the
    world's model, data and their views (``model``, ``data``, ``sphere_qpos`` / ``qvel`` /
    ``qacc``, ``plate_qpos`` / ``qvel``, ``sphere_of_geom``, ``settings``), and its
    :meth:`~.world.MujocoWorld.correct_friction`."""

    # --- state (rule 3) -------------------------------------------------------------------
    def set_body(self, i: int, state: BodyState) -> None:
        self.set_sphere(i, state.x, state.y, state.vx, state.vy, state.spin)
        if self.rotating and state.angle:
            self.sphere_qpos[i, 3] = SPIN_AXIS * state.angle

    def body_state(self, i: int) -> BodyState:
        """Sphere i's stored state (x, bottom height, vx, vz, angle, spin) now."""
        qp, qv = self.sphere_qpos[i], self.sphere_qvel[i]
        if not self.rotating:
            return BodyState(float(qp[0]), float(qp[2]) - self.radius, float(qv[0]), float(qv[2]))
        return BodyState(float(qp[0]), float(qp[2]) - self.radius, float(qv[0]), float(qv[2]),
                         SPIN_AXIS * float(qp[3]), SPIN_AXIS * float(qv[3]))

    def shift_body(self, i: int, dx: float) -> None:
        self.sphere_qpos[i, 0] -= dx

    # --- drive, step, contacts, impacts (rules 4-7) ----------------------------------------
    def plate_velocity_offsets(self) -> tuple[float, float]:
        """(0, -gravity_offset g dt / (1 + e)): the normal offset that makes the rebound error
        zero-mean (docs/mujoco.md)."""
        return 0.0, -(self.settings.gravity_offset * self.g * self.dt / (1.0 + self.restitution))

    def lift(self, ncon: int, before: bool) -> None:
        """Penetration recovery (MuJoCo has no split impulse; with zero contact stiffness
        nothing pushes a sphere out): a sphere penetrating its plate by more than
        ``recovery_residual`` at the step start is moved up to that depth below the surface,
        velocities untouched, so it leaves from the surface as with Bullet's split impulse.
        The rotating sphere is lifted before the solve (``before``; positions recomputed with
        ``mj_step1``): MuJoCo puts the contact point in the middle of the penetration, so the
        solve would otherwise turn the sphere with the lever r - depth/2. The mass point's
        solve does not depend on the lever (contact normal ±z, flat impedance, zero
        stiffness), so it is lifted after the step by the same amount, which saves the second
        ``mj_step1``; its z before the lift is kept for :meth:`read_impact`."""
        con, sq, eps = self.data.contact, self.sphere_qpos, self.settings.recovery_residual
        dist, geom1, sphere_of_geom = con.dist, con.geom1, self.sphere_of_geom
        lifted, pre = self._lifted, self._pre_lift
        lifted.clear()
        pre.clear()
        moved = False
        for j in range(ncon):
            dj = dist[j]
            if dj < -eps:
                i = int(sphere_of_geom[geom1[j]])
                if before:
                    lifted[i] = lifted.get(i, 0.0) - (dj + eps)
                else:
                    pre.setdefault(i, float(sq[i, 2]))
                sq[i, 2] -= dj + eps
                moved = True
        if moved and before:
            mujoco.mj_step1(self.model, self.data)

    def stepper(self, watched: set[int]) -> Callable[[float, float, float, float], int]:
        """``advance(xs, ys, vxs, vys)``: the plates' joint positions and velocities set
        (scalar stores for a few plates, one broadcast each otherwise), ``mj_step1``, then on a
        step with contacts the rotating sphere's penetration recovery and the friction
        correction, ``mj_step2``, and the mass point's recovery. Returns ``d.ncon`` (collisions
        are found in ``mj_step1`` only: 0 means no contact this step)."""
        m, d, n = self.model, self.data, self.n
        step1, step2 = mujoco.mj_step1, mujoco.mj_step2
        recover = self.settings.penetration_recovery
        lift_before, lift_after = recover and self.rotating, recover and not self.rotating
        correction, correct, lift = self.friction_correction, partial(correct_friction, self), self.lift
        ja0 = np.empty(max(16, 3 * n))
        self.corrections = 0
        # memoryviews of MuJoCo's qpos / qvel: a float stored through one costs about half a numpy
        # scalar store (measured), which pays for the advance call the shared loop makes
        qpos, qvel = memoryview(d.qpos), memoryview(d.qvel)
        plate_q, plate_v = self.plate_qpos, self.plate_qvel
        pos_buf, vel_buf = np.zeros(2), np.zeros(2)
        n_plates = len(plate_q)                 # n, or a bed's one plate
        plate_x = list(range(0, 2 * n_plates, 2))
        few = n_plates <= 4

        def advance(xs, ys, vxs, vys):
            if few:
                # a few plates: scalar stores are cheaper than numpy broadcasts
                for j in plate_x:
                    qpos[j] = xs
                    qpos[j + 1] = ys
                    qvel[j] = vxs
                    qvel[j + 1] = vys
            else:
                pos_buf[0] = xs
                pos_buf[1] = ys
                vel_buf[0] = vxs
                vel_buf[1] = vys
                plate_q[:] = pos_buf
                plate_v[:] = vel_buf
            step1(m, d)
            ncon = d.ncon
            if ncon:
                if lift_before:
                    lift(ncon, True)
                if correction:
                    self.corrections += correct(ja0)
            step2(m, d)
            if ncon and lift_after:
                lift(ncon, False)
            return ncon

        return advance

    def contact_query(self, monitor: dict[str, Any]) -> Callable[[float], dict[int, None]]:
        """``contacts(t)``: {sphere: None} of the spheres whose contact carried a positive
        normal force (``efc_force``) in the last step."""
        d, sphere_of_geom = self.data, self.sphere_of_geom

        def contacts(t):
            now = {}
            ncon = d.ncon
            if ncon:
                con = d.contact
                adr = con.efc_address
                geom1 = con.geom1
                force = d.efc_force
                for j in range(ncon):
                    a = adr[j]
                    if a >= 0 and force[a] > 0.0:
                        now[int(sphere_of_geom[geom1[j]])] = None
            return now

        return contacts

    def read_impact(self, i: int, handle: Any) -> ImpactReading:
        """Sphere i's impact in the last step: post-solve velocity at t + dt/2, pre-solve
        velocity v - dt qacc (that of t - dt/2), the bottom point at t (position after the step
        minus dt v, before any recovery lift) and, rotating, the hinge's spins likewise."""
        sq, sv, sa, dt = self.sphere_qpos, self.sphere_qvel, self.sphere_qacc, self.dt
        vx1, vz1 = float(sv[i, 0]), float(sv[i, 2])            # post-solve, at t + dt/2
        vx0 = vx1 - dt * float(sa[i, 0])                        # pre-solve, at t - dt/2
        vz0 = vz1 - dt * float(sa[i, 2])
        x_now = float(sq[i, 0])
        z = self._pre_lift.get(i)
        if z is None:
            z = float(sq[i, 2])
        x_n = x_now - dt * vx1                                  # position at t
        y_n = z - dt * vz1 - self.radius - self._lifted.get(i, 0.0)   # before the recovery lift
        if not self.rotating:
            return ImpactReading(x_n, y_n, vx0, vz0, -(0.5 * dt), vx1, vz1, x_now)
        sp1 = SPIN_AXIS * float(sv[i, 3])
        sp0 = sp1 - dt * SPIN_AXIS * float(sa[i, 3])
        return ImpactReading(x_n, y_n, vx0, vz0, -(0.5 * dt), vx1, vz1, x_now, sp0, sp1)


def run_fixed(world: MujocoStepping, scene: Scene, starts: pd.DataFrame, n_bounces: int,
              t_end: float | None, skip: int, dt_si: float, max_steps: int | None,
              spins: np.ndarray | None = None):
    """The shared fixed-step recorder (:class:`~bullet_salt.backends.stepping.FixedStepRecorder`)
    over this model. Returns (data dict in SI, ended_by list, counters)."""
    rows, ends, counters = FixedStepRecorder(world, scene, n_bounces, skip).run(
        starts, t_end, dt_si, max_steps, spins)
    counters["contact_steps"] = counters.pop("contact_queries")
    counters["corrections"] = world.corrections
    return rows_to_si(rows, scene, world.units, world.flight, world.rotating), ends, counters
