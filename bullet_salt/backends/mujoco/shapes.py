"""Grains that are not spheres in MuJoCo (docs/grains.md): :class:`MujocoGrainWorld`, ``n`` grains
each on its own driven plate, with the fixed-step recorder's grain rules.

Bodies. Each grain is one body in the frame of
:data:`bullet_salt.backends.stepping.grain.GRAIN_TO_BODY` (centre of mass at its origin,
principal inertia explicit) carrying MuJoCo's own primitives: a box, an ellipsoid, a capsule
(turned from MuJoCo's z onto x), several sphere geoms (a clump) or a mesh asset (MuJoCo
collides its convex hull). Every geom has an explicit contact pair with the grain's plate
(:func:`~.model.pair_xml`, the spheres' contact parameters).

Motion. ``"planar"``: slide joints x, z and a hinge about y (the paper's x, normal and cross
axis): exact planar motion. ``"3d"``: slide joints x, y, z and a ball joint. Drag as the
spheres' exact coupling: joint damping m (1 - e^{-k dt})/dt on the slides, gravity scaled; the
hinge (ball) gets I_z (1 - e^{-k_r dt})/dt with the equal-volume sphere's torque (ball: the same
scalar on its three axes, so only the cross axis decays exactly).

Penetration recovery (``MujocoSettings.penetration_recovery``): after the step a grain whose
deepest contact penetrates beyond ``recovery_residual`` is lifted by that much, velocities
kept (the mass point's recovery; its z before the lift is kept for the impact reading).

Friction. MuJoCo's elliptic cone slides wrongly (the spheres' known flaw: its projection
raises the normal impulse; 5-12 % of the impact speed in a grain's sliding impacts). With
``friction_correction=True`` (the default) :func:`correct_grain_friction` solves each grain's
planar contacts for Coulomb's law between ``mj_step1`` and ``mj_step2`` and sets the rows'
references so that MuJoCo's own solve returns that solution (2e-4 of the impact speed in the
checks, docs/grains.md); it is planar only (3-D with it is refused by the backend).

Reading. Pre-solve velocity and spin v - dt·qacc (that of t - dt/2), post-solve ones at
t + dt/2, centre and angle at t (after-step position minus dt v), lowest point from the
grain's support, contact point in the grain frame the normal-force-weighted mean of the
contacts' positions (relative to the centre at t).
"""
from __future__ import annotations

import math
from typing import Any, Callable

import mujoco
import numpy as np

from ...grains import lowest_point
from ...nonlinear_flight import FlightLaw
from ...params import Scene
from ...physics import rotation_rates
from ..stepping import BodyState, Engine, ImpactReading, Units
from ..stepping.grain import (body_point, count_deep_contact, grain_inertia_factor, lowest_depth,
                              planar_angle, quaternion, rotation_matrix)
from .model import header_xml, pair_xml, plate_xml
from .settings import SPIN_AXIS, MujocoSettings

__all__ = ["MujocoGrainWorld", "correct_grain_friction", "grain_model_xml"]


def _f(v: float) -> str:
    return repr(float(v))


def _geoms(world: "MujocoGrainWorld", i: int) -> tuple[list[str], list[str], list[str]]:
    """(assets, geoms, geom names) of grain i in the body frame [L]."""
    g, L = world.geom, world.units.length
    assets, geoms, names = [], [], []
    for k, part in enumerate(g.parts):
        name = f"g{i}_{k}"
        pos = body_point(part.pos) / L
        at = f'name="{name}" pos="{_f(pos[0])} {_f(pos[1])} {_f(pos[2])}" contype="0" conaffinity="0"'
        if part.kind == "box" or part.kind == "ellipsoid":
            a, b, c = (x / L for x in part.size)
            geoms.append(f'<geom {at} type="{part.kind}" size="{_f(a)} {_f(c)} {_f(b)}"/>')
        elif part.kind == "capsule":
            r, h = (x / L for x in part.size)
            geoms.append(f'<geom {at} type="capsule" size="{_f(r)} {_f(h)}" quat="{_f(math.sqrt(0.5))} 0 '
                         f'{_f(math.sqrt(0.5))} 0"/>')
        elif part.kind == "sphere":
            geoms.append(f'<geom {at} type="sphere" size="{_f(part.size[0] / L)}"/>')
        else:
            v = body_point(np.asarray(part.vertices)) / L
            if i == 0:
                assets.append(f'<mesh name="hull" vertex="{" ".join(_f(x) for x in v.ravel())}"/>')
            geoms.append(f'<geom {at} type="mesh" mesh="hull"/>')
        names.append(name)
    return assets, geoms, names


def grain_model_xml(world: "MujocoGrainWorld") -> str:
    """The MJCF of ``world``'s model: its plates, grains (joints per ``world.motion``) and one
    contact pair per grain geom and its plate."""
    n, m = world.n, world.mass
    Ix, Iy, Iz = (_f(x) for x in world.inertia_body)
    b, br = _f(world.damping), _f(world.angular_damping)
    # a dense constraint Jacobian whatever the batch size: the friction correction reads efc_J
    out = [line.replace("<option ", '<option jacobian="dense" ', 1) for line in header_xml(world, 0.0)]
    bodies, pairs, asset_lines = [], [], []
    for i in range(n):
        assets, geoms, names = _geoms(world, i)
        asset_lines += assets
        if world.planar:
            joints = (f'<joint name="sx{i}" type="slide" axis="1 0 0" damping="{b}" armature="0"/>'
                      f'<joint name="sz{i}" type="slide" axis="0 0 1" damping="{b}" armature="0"/>'
                      f'<joint name="sw{i}" type="hinge" axis="0 1 0" damping="{br}" armature="0"/>')
        else:
            joints = (f'<joint name="sx{i}" type="slide" axis="1 0 0" damping="{b}" armature="0"/>'
                      f'<joint name="sy{i}" type="slide" axis="0 1 0" damping="{b}" armature="0"/>'
                      f'<joint name="sz{i}" type="slide" axis="0 0 1" damping="{b}" armature="0"/>'
                      f'<joint name="sb{i}" type="ball" damping="{br}" armature="0"/>')
        bodies.append(f'<body name="grain{i}"><inertial pos="0 0 0" mass="{_f(m)}" '
                      f'diaginertia="{Ix} {Iy} {Iz}"/>{joints}{"".join(geoms)}</body>')
        pairs += [pair_xml(world, nm, i) for nm in names]
    if asset_lines:
        out.append("<asset>" + "".join(asset_lines) + "</asset>")
    out.append("<worldbody>")
    out += [plate_xml(world, i) for i in range(n)] + bodies
    out.append("</worldbody><contact>")
    out += pairs
    out.append("</contact></mujoco>")
    return "\n".join(out)


def correct_grain_friction(world: "MujocoGrainWorld") -> int:
    """Coulomb sliding for a grain's contacts (planar motion), between ``mj_step1`` and
    ``mj_step2``; returns the number of grains corrected.

    Per grain, over its contacts' normal and x-friction rows (the cross-axis rows have no
    Jacobian in planar motion): A = J M⁻¹ Jᵀ, a0 = J qacc_smooth, and MuJoCo's own targets
    a* = a0 + imp (aref - a0) (restitution in the normal rows, a stopped slip in the friction
    rows). If the forces that reach every target stay inside the friction cones, MuJoCo's own
    solve is Coulomb's (sticking) and nothing changes. Otherwise the contacts outside slide,
    f_t = s μ f_n with s the sign of the stick force (then flipped where the slip after the
    step would not oppose it: the velocity-level law's "reverse" branch), the rest solved
    from the normal and sticking targets (least squares: a face's several contacts share the
    impulse evenly). The rows' references become aref = a0 + (A + R) f: the unconstrained
    minimum of MuJoCo's convex problem is then exactly f, which lies in the cone, so MuJoCo's
    solver returns it."""
    m, d = world.model, world.data
    ncon = d.ncon
    if ncon == 0:
        return 0
    mujoco.mj_fwdActuation(m, d)
    mujoco.mj_fwdAcceleration(m, d)
    nefc, nv = d.nefc, m.nv
    jac = np.asarray(d.efc_J)[:nefc * nv].reshape(nefc, nv)
    a0 = jac @ d.qacc_smooth
    aref, vel, r_diag, kbip = d.efc_aref, d.efc_vel, d.efc_R, d.efc_KBIP
    con, mu, h = d.contact, world.friction, world.dt
    groups: dict[int, list[int]] = {}
    for j in range(ncon):
        a = int(con.efc_address[j])
        if a >= 0 and con.dim[j] == 3:
            fr = con.frame[j]
            # the friction row along the plate's x (the other tangent is the cross axis)
            t = a + 1 if abs(fr[3]) >= abs(fr[6]) else a + 2
            groups.setdefault(int(world.body_of_geom[con.geom1[j]]), []).extend((a, t))
    n_corr = 0
    for rows_list in groups.values():
        rows = np.array(rows_list)
        jr = jac[rows]
        x = np.empty_like(jr)
        mujoco.mj_solveM(m, d, x, jr)
        amat = jr @ x.T
        b = kbip[rows, 2] * (aref[rows] - a0[rows])            # MuJoCo's targets less a0
        f = np.linalg.lstsq(amat, b, rcond=None)[0]
        fn, ft = f[0::2], f[1::2]
        if np.all(np.abs(ft) <= mu * fn + 1e-12 * np.abs(fn)):
            continue
        k = len(rows) // 2
        slide = np.abs(ft) > mu * fn
        sign = np.sign(ft)
        for _ in range(4):
            # unknowns: every f_n, the sticking f_t; sliding f_t = s μ f_n
            cols = np.zeros((2 * k, 2 * k))
            for c in range(k):
                cols[2 * c, 2 * c] = 1.0
                if slide[c]:
                    cols[2 * c + 1, 2 * c] = sign[c] * mu
                else:
                    cols[2 * c + 1, 2 * c + 1] = 1.0
            keep = np.array([True if r % 2 == 0 else not slide[r // 2] for r in range(2 * k)])
            z = np.linalg.lstsq((amat @ cols)[keep][:, keep], b[keep], rcond=None)[0]
            full = np.zeros(2 * k)
            full[keep] = z
            f = cols @ full
            fn, ft = f[0::2], f[1::2]
            u_after = vel[rows[1::2]] + h * (a0[rows[1::2]] + (amat @ f)[1::2])
            flip = slide & (u_after * sign > 1e-12 * np.abs(u_after).max(initial=1.0))
            grow = ~slide & (np.abs(ft) > mu * fn * (1 + 1e-9))
            if not (flip.any() or grow.any()):
                break
            sign = np.where(flip, -sign, sign)
            slide = slide | grow
        aref[rows] = a0[rows] + (amat + np.diag(r_diag[rows])) @ f
        n_corr += 1
    return n_corr


class MujocoGrainWorld(Engine):
    """``n`` grains of ``scene.particle``'s shape, each on its own plate (module docstring); the
    recorder's adapter with ``grain = True``."""
    grain = True
    rotating = True

    def __init__(self, scene: Scene, n: int, dt: float, settings: MujocoSettings, units: Units,
                 motion: str = "planar", tilt: float = 0.0, friction_correction: bool = False):
        self.settings = s = settings
        self.friction_correction = bool(friction_correction)
        self.units = u = units
        self.n = n
        q = scene.particle
        self.geom = q.grain
        self.motion, self.planar = motion, motion == "planar"
        self.tilt = float(tilt) if motion == "3d" else 0.0
        self.dt = h = dt / u.time
        self.mass = m = q.mass / u.mass
        self.g = scene.gravity / u.acceleration
        self.k = scene.kdrag * u.time
        self.restitution, self.friction = q.restitution, q.friction
        self.flight = FlightLaw(0.0, self.g, self.k)
        self.watch = None
        self.park_clearance = 10.0 + self.geom.bounding_radius / u.length
        self.recenter_distance = s.recenter_distance
        self.plate_velocity_lag = s.plate_velocity_lag
        L = u.length
        gx, gy, gz = self.geom.gyration
        self.inertia_body = (m * gx / L ** 2, m * gz / L ** 2, m * gy / L ** 2)
        self.inertia = self.inertia_body[1]
        self.kr = rotation_rates(scene, grain_inertia_factor(self.geom))[1] * u.time
        kdt = self.k * h
        if kdt > 0.0:
            em = -math.expm1(-kdt)
            self.damping, self.g_model = m * em / h, self.g * em / kdt
        else:
            self.damping, self.g_model = 0.0, self.g
        self.angular_damping = self.inertia * -math.expm1(-self.kr * h) / h
        self.plate_mass = s.plate_mass_ratio * m
        self.xml = grain_model_xml(self)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = d = mujoco.MjData(self.model)
        self.nq, self.nv = (3, 3) if self.planar else (7, 6)
        self.plate_qpos = d.qpos[:2 * n].reshape(n, 2)
        self.plate_qvel = d.qvel[:2 * n].reshape(n, 2)
        self.gq = d.qpos[2 * n:].reshape(n, self.nq)
        self.gv = d.qvel[2 * n:].reshape(n, self.nv)
        self.ga = d.qacc[2 * n:].reshape(n, self.nv)
        # geom -> grain, plates included (MuJoCo may put a pair's plate first: box-box pairs)
        self.body_of_geom = np.full(self.model.ngeom, -1, dtype=np.int64)
        for i in range(n):
            self.body_of_geom[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"p{i}")] = i
            for k in range(len(self.geom.parts)):
                self.body_of_geom[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"g{i}_{k}")] = i
        self.pre_lift: dict[int, float] = {}
        self.corrections = 0

    # --- state (rule 3) -------------------------------------------------------------------
    def _iz(self) -> int:
        """qpos index of z within a grain's block."""
        return 1 if self.planar else 2

    def orientation(self, i: int) -> tuple[float, float, float, float]:
        """Grain i's orientation (x, y, z, w)."""
        qp = self.gq[i]
        if self.planar:
            h = 0.5 * SPIN_AXIS * float(qp[2])
            return (0.0, math.sin(h), 0.0, math.cos(h))
        w, x, y, z = (float(v) for v in qp[3:7])
        return (x, y, z, w)

    def depth(self, i: int) -> float:
        q = self.orientation(i)
        if self.planar:
            return lowest_point(self.geom, planar_angle(q))[0] / self.units.length
        return lowest_depth(self.geom, q, self.units.length)

    def spin(self, i: int, v: Any) -> float:
        """Planar spin of grain i from its qvel block ``v`` (ball: angular velocity in the body
        frame, turned to the world's y)."""
        if self.planar:
            return SPIN_AXIS * float(v[2])
        w_world = rotation_matrix(self.orientation(i)) @ np.asarray(v[3:6], dtype=float)
        return SPIN_AXIS * float(w_world[1])

    def set_body(self, i: int, state: BodyState) -> None:
        qp, qv = self.gq[i], self.gv[i]
        qt = quaternion(state.angle, self.tilt)
        if self.planar:
            qp[:] = (state.x, 0.0, SPIN_AXIS * state.angle)
            qv[:] = (state.vx, state.vy, SPIN_AXIS * state.spin)
        else:
            x, y, z, w = qt
            qp[:] = (state.x, 0.0, 0.0, w, x, y, z)
            qv[:] = (state.vx, 0.0, state.vy, 0.0, 0.0, 0.0)
            qv[3:6] = rotation_matrix(qt).T @ np.array([0.0, SPIN_AXIS * state.spin, 0.0])
        qp[self._iz()] = state.y + self.depth(i)

    def body_state(self, i: int) -> BodyState:
        qp, qv = self.gq[i], self.gv[i]
        iz = self._iz()
        return BodyState(float(qp[0]), float(qp[iz]) - self.depth(i), float(qv[0]), float(qv[iz]),
                         planar_angle(self.orientation(i)), self.spin(i, qv))

    def shift_body(self, i: int, dx: float) -> None:
        self.gq[i, 0] -= dx

    # --- drive and step (rule 4) ----------------------------------------------------------
    def plate_velocity_offsets(self) -> tuple[float, float]:
        """As the spheres': (0, -gravity_offset g dt / (1 + e)) (docs/mujoco.md)."""
        return 0.0, -(self.settings.gravity_offset * self.g * self.dt / (1.0 + self.restitution))

    def lift(self, ncon: int) -> None:
        """Penetration recovery after the step (module docstring)."""
        con, eps, iz = self.data.contact, self.settings.recovery_residual, self._iz()
        deepest: dict[int, float] = {}
        for j in range(ncon):
            dj = float(con.dist[j])
            if dj < -eps:
                i = int(self.body_of_geom[con.geom1[j]])
                deepest[i] = min(deepest.get(i, 0.0), dj)
        self.pre_lift.clear()
        for i, dj in deepest.items():
            self.pre_lift[i] = float(self.gq[i, iz])
            self.gq[i, iz] -= dj + eps

    def stepper(self, watched: set[int]) -> Callable[[float, float, float, float], int]:
        """``advance``: the plates' joint positions and velocities set, ``mj_step1``,
        ``mj_step2``, then the penetration recovery. Returns ``d.ncon``."""
        m, d = self.model, self.data
        step1, step2 = mujoco.mj_step1, mujoco.mj_step2
        recover = self.settings.penetration_recovery
        plate_q, plate_v, lift = self.plate_qpos, self.plate_qvel, self.lift
        pos_buf, vel_buf = np.zeros(2), np.zeros(2)
        correction = self.friction_correction

        def advance(xs, ys, vxs, vys):
            pos_buf[0], pos_buf[1], vel_buf[0], vel_buf[1] = xs, ys, vxs, vys
            plate_q[:] = pos_buf
            plate_v[:] = vel_buf
            step1(m, d)
            ncon = d.ncon
            if ncon and correction:
                self.corrections += correct_grain_friction(self)
            step2(m, d)
            if ncon and recover:
                lift(ncon)
            elif self.pre_lift:
                self.pre_lift.clear()
            return ncon

        return advance

    # --- contacts and impacts (rules 5, 7) ------------------------------------------------
    def contact_query(self, monitor: dict[str, Any]) -> Callable[[float], dict[int, list]]:
        """``contacts(t)``: {grain: [(contact index, normal force), ...]} of the contacts that
        carried a positive normal force in the last step; a contact deeper than the plate's half
        thickness (its distance found at the step's start, before the lift) is counted as
        ``below_plate``: the grain's lowest point is nearer the plate's far face than its top,
        where the contact normal can flip (as PyBullet's grains)."""
        d, body_of_geom, u = self.data, self.body_of_geom, self.units
        deep = -self.settings.plate_half_thickness

        def contacts(t):
            now: dict[int, list] = {}
            ncon = d.ncon
            if ncon:
                con = d.contact
                adr, geom1, force, dist = con.efc_address, con.geom1, d.efc_force, con.dist
                for j in range(ncon):
                    a = adr[j]
                    if a >= 0 and force[a] > 0.0:
                        i = int(body_of_geom[geom1[j]])
                        now.setdefault(i, []).append((j, float(force[a])))
                        if dist[j] < deep:
                            count_deep_contact(monitor, i, t * u.time,
                                               f"contact distance {float(dist[j]) * u.length!r} m")
            return now

        return contacts

    def read_impact(self, i: int, handle: list) -> ImpactReading:
        qp, qv, qa, dt, iz = self.gq[i], self.gv[i], self.ga[i], self.dt, self._iz()
        vx1, vz1 = float(qv[0]), float(qv[iz])
        vx0, vz0 = vx1 - dt * float(qa[0]), vz1 - dt * float(qa[iz])
        w1 = self.spin(i, qv)
        w0 = self.spin(i, qv - dt * qa)
        x_now = float(qp[0])
        z = self.pre_lift.get(i, float(qp[iz]))
        cx, cz = x_now - dt * vx1, z - dt * vz1
        theta = planar_angle(self.orientation(i)) - dt * w1
        con = self.data.contact
        wsum = px = pz = 0.0
        for j, fn in handle:
            p = con.pos[j]
            wsum += fn
            px += fn * (float(p[0]) - cx)
            pz += fn * (float(p[2]) - cz)
        rx, rz = (px / wsum, pz / wsum) if wsum > 0 else (0.0, 0.0)
        c, s = math.cos(theta), math.sin(theta)
        if self.planar:
            depth = lowest_point(self.geom, theta)[0] / self.units.length
        else:
            depth = self.depth(i)
        return ImpactReading(cx, cz - depth, vx0, vz0, -(0.5 * dt), vx1, vz1, x_now, w0, w1,
                             theta, rx * c - rz * s, rx * s + rz * c)
