"""Grains that are not spheres in PyBullet (docs/grains.md): :class:`BulletGrainWorld`, a
:class:`~.world.BulletWorld` whose bodies are boxes, capsules, convex hulls (an ellipsoid's or
a mesh's) or compound shapes of spheres (clumps), with the fixed-step recorder's grain rules.

Bodies. One collision shape for the batch, in the body frame of
:data:`bullet_salt.backends.stepping.grain.GRAIN_TO_BODY` (centre of mass at the origin,
principal axes along the body axes): a box; a capsule (Bullet's is along z: turned onto x in
a one-child compound); a clump's spheres as a compound; an ellipsoid as the convex hull of
:data:`bullet_salt.grains.ELLIPSOID_HULL_POINTS` points on it (Bullet has no ellipsoid; the
backend refuses it: those impacts err by 0.6-4 % of the impact speed, docs/grains.md); a
mesh as its convex hull. Mass ρV and the principal inertia are set explicitly
(``localInertiaDiagonal``); collision margin 0 on single shapes (a hull's margin would grow it;
a box's is inside its extents anyway).

Planar motion (``motion="planar"``, the default). Bullet has no planar joint for a maximal-
coordinates body, so the out-of-plane components (the cross-axis velocity, rotation about the
plate's x and normal) are removed after every step in which a grain had contacts: its pose is
reset to the planar angle and its velocity to (v_x, 0, v_z), (0, ω, 0). In flight nothing
creates them (torque-free spin about a principal axis stays one); in contact a
sequential-impulse solve of several points (a face's corners) does, at round-off to
solver-tolerance level. ``"3d"``:
no projection; the table's angle and spin are the planar components.

Reading. A contact handle is the list of the body's solved points of the step. Planar motion:
the pre-solve velocity and spin are the state stored before the step, damped as Bullet damps it
and with its gravity increment (btDiscreteDynamicsWorld::predictUnconstraintMotion damps, the
solver adds the external force, then solves): exact. In 3-D (or without a stored state) they
are the post-solve ones minus the points' impulses (normal and both friction directions, over
m; their torque, with the lever from the centre of mass at the step's start, over I); for a
compound (capsule, clump) pybullet reports the manifold with the grain first and negates only
its normal, so its friction directions are taken with the other sign;
the contact point in the grain frame is the impulse-weighted mean of the points (a corner, a
face's centre of pressure), its height the lowest point's.
"""
from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np
import pybullet as pb

from ...grains import ELLIPSOID_HULL_POINTS, ellipsoid_hull, lowest_point
from ...params import Scene
from ..stepping import BodyState, ImpactReading, WatchPolicy
from ..stepping.grain import (body_point, count_deep_contact, grain_inertia_factor, lowest_depth,
                              planar_angle, quaternion)
from .settings import (CP_BODY_B, CP_DISTANCE, CP_FRICTION_1, CP_FRICTION_2, CP_FRICTION_DIR_1,
                       CP_FRICTION_DIR_2, CP_NORMAL_FORCE, CP_NORMAL_ON_B, CP_POSITION_ON_B, SPIN_AXIS,
                       BulletSettings)
from .world import BulletWorld

__all__ = ["GRAIN_SOLVER_ITERATIONS", "BulletGrainWorld"]

#: sequential-impulse iterations of a grain's run when no settings are given: an eccentric
#: contact couples its normal and friction rows (K_nt != 0), which the sweeps converge on
#: slowly; a 2:1 rectangle's sticking corner impact erred by 0.62 % of the impact speed with
#: 10 iterations (the spheres' default), 0.13 % with 20, 0.02 % (the fixed-step floor) with 50
#: and 200 (tests/test_grain_physics.py, docs/grains.md)
GRAIN_SOLVER_ITERATIONS = 50

#: quaternion (x, y, z, w) turning Bullet's z-axis capsule onto the body x axis
CAPSULE_TO_X = (0.0, math.sqrt(0.5), 0.0, math.sqrt(0.5))


class BulletGrainWorld(BulletWorld):
    """``n`` grains of ``scene.particle``'s shape on the driven plate (module docstring); the
    recorder's adapter with ``grain = True`` (rows gain angle and contact point)."""
    grain = True

    def __init__(self, scene: Scene, n: int, dt: float, settings: BulletSettings, units,
                 drag_coupling: str = "exact", motion: str = "planar", tilt: float = 0.0):
        self.geom = scene.particle.grain
        self.motion, self.tilt = motion, float(tilt) if motion == "3d" else 0.0
        self.planar = motion == "planar"
        # principal inertia in the body frame (x_b, y_b, z_b) = (x_g, -z_g, y_g) [M L²]
        m, L = scene.particle.mass / units.mass, units.length
        gx, gy, gz = self.geom.gyration
        self.inertia_body = (m * gx / L ** 2, m * gz / L ** 2, m * gy / L ** 2)
        super().__init__(scene, n, dt, settings, units, drag_coupling,
                         grain_inertia_factor(self.geom), damp_plate=True)
        self.inertia = self.inertia_body[1]                    # about the cross axis [M L²]
        # the watch sees the lowest point: it may be up to (reach - least depth) lower later
        self.watch = WatchPolicy(settings.watch_margin + (self.geom.bounding_radius - self.geom.min_depth) / L,
                                 settings.watch_lead_steps)
        self.deep = -self.plate_half_thickness                # contact distance counted as below the plate
        # planar: each watched grain's (step, vx, vz, ω_y) stored before that step ([L/T], [1/T])
        self.stored_before: dict[int, tuple] = {}
        self.n_steps = 0
        # pybullet reports a compound's manifold as (grain, plate) and negates only its normal:
        # the friction impulse on the grain is then +f d, not -f d (its getContactPoints)
        self.friction_sign = 1.0 if self.geom.shape in ("capsule", "clump") else -1.0

    # --- building -------------------------------------------------------------------------
    def body_reach(self) -> float:
        return self.geom.bounding_radius / self.units.length

    def collision_shape(self) -> int:
        """The grain's Bullet collision shape in internal units (module docstring)."""
        c, L, g = self.cid, self.units.length, self.geom
        part = g.parts[0]
        self.engine_shape = {"box": "box", "capsule": "capsule (z-axis capsule turned onto x)",
                             "clump": f"compound of {len(g.parts)} spheres"}.get(
            g.shape, f"convex hull of {len(part.vertices) or ELLIPSOID_HULL_POINTS} points")
        if g.shape == "box":
            hx, hy, hz = (x / L for x in part.size)
            return pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[hx, hz, hy], physicsClientId=c)
        if g.shape == "capsule":
            r, h = part.size
            return pb.createCollisionShape(pb.GEOM_CAPSULE, radius=r / L, height=2.0 * h / L,
                                           collisionFrameOrientation=CAPSULE_TO_X, physicsClientId=c)
        if g.shape == "clump":
            pos = [list(body_point(p.pos) / L) for p in g.parts]
            return pb.createCollisionShapeArray([pb.GEOM_SPHERE] * len(g.parts),
                                                radii=[p.size[0] / L for p in g.parts],
                                                collisionFramePositions=pos, physicsClientId=c)
        pts = ellipsoid_hull(part.size) if g.shape == "ellipsoid" else np.asarray(part.vertices)
        return pb.createCollisionShape(pb.GEOM_MESH, vertices=(body_point(pts) / L).tolist(),
                                       physicsClientId=c)

    def create_bodies(self, scene: Scene) -> list[int]:
        """The ``n`` grains (:meth:`collision_shape`), principal inertia explicit; collision margin
        0 on single shapes."""
        extra = {"collisionMargin": 0.0} if self.geom.shape in ("box", "ellipsoid", "mesh") else {}
        return self.add_bodies(scene, self.collision_shape(), self.body_reach(), list(self.inertia_body),
                               **extra)

    # --- state (rule 3) -------------------------------------------------------------------
    def depth(self, q) -> float:
        """Depth [L] of the lowest point below the centre at orientation q."""
        if self.planar:
            return lowest_point(self.geom, planar_angle(q))[0] / self.units.length
        return lowest_depth(self.geom, q, self.units.length)

    def set_body(self, i: int, state: BodyState) -> None:
        """Grain i with its lowest point at ``state.y``, its centre at ``state.x``, planar angle
        and spin as given (3-D: after the ``tilt``)."""
        b, cid = self.spheres[i], self.cid
        q = quaternion(state.angle, self.tilt)
        pb.resetBasePositionAndOrientation(b, [state.x, self.y_lane[i], state.y + self.depth(q)], q,
                                           physicsClientId=cid)
        pb.resetBaseVelocity(b, [state.vx, 0.0, state.vy], [0.0, SPIN_AXIS * state.spin, 0.0],
                             physicsClientId=cid)

    def body_state(self, i: int) -> BodyState:
        b, cid = self.spheres[i], self.cid
        pos, q = pb.getBasePositionAndOrientation(b, physicsClientId=cid)
        lin, ang = pb.getBaseVelocity(b, physicsClientId=cid)
        return BodyState(pos[0], pos[2] - self.depth(q), lin[0], lin[2], planar_angle(q),
                         SPIN_AXIS * ang[1])

    def sphere_state(self, i: int) -> tuple[float, float, float, float]:
        return self.body_state(i)[:4]

    def shift_sphere(self, i: int, dx: float) -> None:
        b, cid = self.spheres[i], self.cid
        pos, q = pb.getBasePositionAndOrientation(b, physicsClientId=cid)
        lin, ang = pb.getBaseVelocity(b, physicsClientId=cid)
        pb.resetBasePositionAndOrientation(b, [pos[0] - dx, pos[1], pos[2]], q, physicsClientId=cid)
        pb.resetBaseVelocity(b, lin, ang, physicsClientId=cid)

    # --- drive and step (rule 4) ----------------------------------------------------------
    def stepper(self, watched: set[int]) -> Callable[[float, float, float, float], bool]:
        """``advance``: (planar motion) the watched grains' velocities stored, the plate reset,
        one ``stepSimulation``. The projection back onto the plane follows in the contact query,
        for the grains that had contacts (nothing else creates out-of-plane motion)."""
        cid, plate, hz, bodies = self.cid, self.plate, self.plate_half_thickness, self.spheres
        planar, stored = self.planar, self.stored_before
        counter = [0]
        get_vel = pb.getBaseVelocity

        def advance(x, z, vx, vz, _pose=pb.resetBasePositionAndOrientation, _vel=pb.resetBaseVelocity,
                    _q=(0.0, 0.0, 0.0, 1.0), _z=(0.0, 0.0, 0.0)):
            counter[0] += 1
            self.n_steps = n = counter[0]
            if planar:
                for i in watched:
                    lin, ang = get_vel(bodies[i], cid)
                    stored[i] = (n, lin[0], lin[2], ang[1])    # the state before this step
            _pose(plate, (x, 0.0, z - hz), _q, cid)
            _vel(plate, (vx, 0.0, vz), _z, cid)
            pb.stepSimulation(cid)
            return True
        return advance

    def project(self, i: int) -> None:
        """Grain i back onto the plane: its pose reset to the planar angle in its lane, its
        velocity to (v_x, 0, v_z), (0, ω, 0) (module docstring)."""
        b, cid = self.spheres[i], self.cid
        pos, q = pb.getBasePositionAndOrientation(b, cid)
        lin, ang = pb.getBaseVelocity(b, cid)
        h = 0.5 * planar_angle(q)
        pb.resetBasePositionAndOrientation(b, (pos[0], self.y_lane[i], pos[2]), (0.0, math.sin(h), 0.0, math.cos(h)), cid)
        pb.resetBaseVelocity(b, (lin[0], 0.0, lin[2]), (0.0, ang[1], 0.0), cid)

    # --- contacts and impacts (rules 5, 7) ------------------------------------------------
    def contact_query(self, monitor: dict[str, Any]) -> Callable[[float], dict[int, list]]:
        """``contacts(t)``: {grain: its solved points} of the last step (touching, positive
        normal impulse), each such grain projected back onto the plane (planar motion); a
        point deeper than the plate's half thickness or with a downward normal is counted as
        ``below_plate`` (Bullet is pushing the grain through)."""
        cid, plate, index = self.cid, self.plate, self.index
        cpt, deep, u = self.settings.contact_processing_threshold, self.deep, self.units
        planar, project = self.planar, self.project

        def contacts(t, _get=pb.getContactPoints):
            now: dict[int, list] = {}
            for cp in _get(plate, -1, -2, -2, cid):
                if cp[CP_NORMAL_FORCE] > 0.0 and cp[CP_DISTANCE] <= cpt:
                    now.setdefault(index[cp[CP_BODY_B]], []).append(cp)
            for i, cps in now.items():
                if planar:
                    project(i)
                for cp in cps:
                    if cp[CP_DISTANCE] < deep or cp[CP_NORMAL_ON_B][2] > 0.0:
                        count_deep_contact(monitor, i, t * u.time,
                                           f"contact distance {cp[CP_DISTANCE] * u.length!r} m, "
                                           f"normal z {cp[CP_NORMAL_ON_B][2]!r}")
            return now

        return contacts

    def read_impact(self, i: int, cps: list) -> ImpactReading:
        """Grain i's impact from its solved points (module docstring): centre x and lowest
        point y at the step's start t, pre-solve velocity and spin (at t + dt/2, as Bullet
        adds gravity before its solve), post-solve ones, angle at t, contact point in the
        grain frame."""
        b, cid, dt, m = self.spheres[i], self.cid, self.dt, self.mass
        pos, q = pb.getBasePositionAndOrientation(b, physicsClientId=cid)
        lin, ang = pb.getBaseVelocity(b, physicsClientId=cid)
        vx1, vz1, w1 = lin[0], lin[2], ang[1]
        cx, cz = pos[0] - dt * vx1, pos[2] - dt * vz1              # centre at t
        theta = planar_angle(q) - dt * SPIN_AXIS * w1             # angle at t
        jx = jz = torque = wsum = px = pz = 0.0
        zmin = math.inf
        fs = self.friction_sign
        for cp in cps:
            nrm, d1, d2 = cp[CP_NORMAL_ON_B], cp[CP_FRICTION_DIR_1], cp[CP_FRICTION_DIR_2]
            fn, f1, f2 = cp[CP_NORMAL_FORCE], cp[CP_FRICTION_1], cp[CP_FRICTION_2]
            ix = (-fn * nrm[0] + fs * (f1 * d1[0] + f2 * d2[0])) * dt       # impulse on the grain
            iz = (-fn * nrm[2] + fs * (f1 * d1[2] + f2 * d2[2])) * dt
            p = cp[CP_POSITION_ON_B]
            rx, rz = p[0] - cx, p[2] - cz
            jx += ix
            jz += iz
            torque += rz * ix - rx * iz                               # (r × J)_y
            wsum += fn
            px += fn * rx
            pz += fn * rz
            zmin = min(zmin, p[2])
        rx, rz = (px / wsum, pz / wsum) if wsum > 0 else (0.0, 0.0)
        c, s = math.cos(theta), math.sin(theta)
        # grain-frame point of the world offset (rx, rz): the inverse of planar_offset
        gxp, gyp = rx * c - rz * s, rx * s + rz * c
        stored = self.stored_before.get(i) if self.planar else None
        if stored is not None and stored[0] == self.n_steps:
            # exact: Bullet damps the stored velocity, then its solver adds gravity, then solves
            _, vxs, vzs, ws = stored
            lin_f, ang_f = (1.0 - self.damping) ** dt, (1.0 - self.angular_damping) ** dt
            vx0, vz0 = vxs * lin_f + self.gx_bullet * dt, vzs * lin_f - self.g_bullet * dt
            w0 = ws * ang_f
        else:
            vx0, vz0, w0 = vx1 - jx / m, vz1 - jz / m, w1 - torque / self.inertia
        return ImpactReading(cx, zmin, vx0, vz0, 0.5 * dt, vx1, vz1, pos[0],
                             SPIN_AXIS * w0, SPIN_AXIS * w1, theta, gxp, gyp)
