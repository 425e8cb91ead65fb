"""The PyBullet engine wrapper: :class:`BulletWorld`, the only holder of pybullet handles (the
client, the plate, the spheres): construction, sphere placement and reading, drag forces,
contact reading, the hot calls of the stepping loops. Its fixed-step adapter methods are
:class:`~.fixed.BulletStepping`."""
from __future__ import annotations

import math
import os
from functools import partial
from typing import Callable

import pybullet as pb

from ... import nonlinear_flight as nlf
from ...params import Scene
from ...physics import SN_A, SN_B, gravity_components, rotation_rates
from ..stepping import Units, WatchPolicy
from .fixed import BulletStepping
from .settings import (CP_DISTANCE, CP_FRICTION_1, CP_FRICTION_2, CP_FRICTION_DIR_1, CP_FRICTION_DIR_2,
                       CP_NORMAL_FORCE, CP_NORMAL_ON_B, QUAT, SPIN_AXIS, ZERO3, BulletSettings,
                       plate_half_thickness)

__all__ = ["PARK_HEIGHT", "BulletWorld"]

#: height [L] at which a sphere waits out of reach of the plate (event stepping)
PARK_HEIGHT = 1e6

#: Connected DIRECT clients no world uses, as (process id, client id); at most one is kept.
_IDLE_CLIENTS: list[tuple[int, int]] = []


def _acquire_client() -> int:
    """A DIRECT client with an empty world: this process's idle one if it has one, else a new one.

    One client per process is reused from world to world (a sweep worker runs many tasks):
    connecting costs 2-3 ms, a sizeable part of a one-sphere task. ``resetSimulation`` empties
    the world, and every engine parameter the backend ever changes is set again by each world,
    so a reused client gives the same results as a fresh one (tests/test_bullet.py).
    """
    while _IDLE_CLIENTS:
        pid, cid = _IDLE_CLIENTS.pop()
        if pid == os.getpid() and pb.isConnected(physicsClientId=cid):
            pb.resetSimulation(physicsClientId=cid)
            return cid
    cid = pb.connect(pb.DIRECT)
    pb.resetSimulation(physicsClientId=cid)
    return cid


def _release_client(cid: int) -> None:
    """Empty the world and keep the client for the next world (or disconnect if one is kept)."""
    if _IDLE_CLIENTS:
        pb.disconnect(physicsClientId=cid)
        return
    pb.resetSimulation(physicsClientId=cid)
    _IDLE_CLIENTS.append((os.getpid(), cid))


class BulletWorld(BulletStepping):
    """A DIRECT-mode Bullet world with one driven plate and ``n`` mass-point spheres; the
    fixed-step recorder's adapter (:class:`bullet_salt.backends.stepping.Engine`) through
    :class:`~.fixed.BulletStepping` (contact queries cost, so it watches:
    ``settings.watch_margin``, ``watch_lead_steps``).

    All arguments and results are internal units (see :class:`Units`); ``run`` converts.
    """

    def __init__(self, scene: Scene, n: int, dt: float, settings: BulletSettings, units: Units,
                 drag_coupling: str = "exact", inertia_factor: float = math.inf,
                 damp_plate: bool = False):
        self.settings = settings
        self.units = units
        self.n = n
        s = settings
        q = scene.particle
        u = units
        self.dt = dt / u.time                                   # step [T]
        self.radius = 0.5 * q.diameter / u.length               # [L]
        self.mass = q.mass / u.mass                             # [M]
        gx, gn = gravity_components(scene.gravity, scene.plate.inclination)
        self.g = gn / u.acceleration                            # normal gravity g cos α [L/T²]
        self.gx = gx / u.acceleration                           # tangential gravity -g sin α [L/T²]
        self.k = scene.kdrag * u.time                           # Stokes drag rate [1/T]
        # Schiller-Naumann: Re per internal speed unit (0: Stokes)
        nonlinear = scene.drag and scene.fluid.nonlinear
        self.c_re = scene.fluid.reynolds_per_speed(q.diameter) * u.velocity if nonlinear else 0.0
        self.flight = nlf.FlightLaw(self.gx, self.g, self.k, self.c_re, scene.plate.ay / u.length,
                                scene.plate.omega * u.time,
                                nlf.speed_scale(scene.plate.speed_amplitude, scene.gravity,
                                                q.diameter) / u.velocity,
                                scene.gravity / u.acceleration)
        self.drag_coupling = drag_coupling
        # the recorder's view (stepping.Engine): watch policy, parking, recentring, plate lag
        self.watch = WatchPolicy(s.watch_margin, s.watch_lead_steps)
        self.park_clearance = 1.0
        self.recenter_distance = s.recenter_distance
        self.plate_velocity_lag = s.plate_velocity_lag
        # rotating sphere (finite c): I = c m r², rotational drag rate k_r = (4/3) k / c
        self.rotating = math.isfinite(inertia_factor)
        self.inertia = inertia_factor * self.mass * self.radius ** 2 if self.rotating else 0.0
        self.kr = rotation_rates(scene, inertia_factor)[1] * u.time   # [1/T]
        # ω <- ω (1 - d_a)^dt: the exact decay e^{-k_r dt} (no torque other than the drag)
        self.angular_damping = (-math.expm1(-self.kr) if drag_coupling == "exact" and self.rotating
                                else 0.0)
        kdt = self.k * self.dt
        if drag_coupling == "exact" and kdt > 0:
            # v <- v (1-d)^dt then v += g_b dt: exact flight map for one step
            self.damping = -math.expm1(-self.k)                 # 1 - d = e^{-k T}
            self.force_scale = (-math.expm1(-kdt)) / kdt        # (1 - e^{-k dt}) / (k dt)
            self.g_bullet = self.g * (-math.expm1(-kdt)) / kdt  # g (1 - e^{-k dt}) / (k dt)
        else:
            self.damping = 0.0
            self.force_scale = 1.0
            self.g_bullet = self.g
        # tangential gravity, scaled like the normal one (0.0 on the paper's plate)
        self.gx_bullet = self.gx * (-math.expm1(-kdt)) / kdt if self.gx != 0.0 and kdt > 0 and \
            drag_coupling == "exact" else self.gx
        self.cid = _acquire_client()
        c = self.cid
        pb.setPhysicsEngineParameter(
            fixedTimeStep=self.dt, numSubSteps=s.num_sub_steps, numSolverIterations=s.solver_iterations,
            solverResidualThreshold=s.solver_residual_threshold,
            restitutionVelocityThreshold=s.restitution_velocity_threshold,
            useSplitImpulse=int(s.use_split_impulse),
            splitImpulsePenetrationThreshold=s.split_impulse_penetration_threshold,
            contactSlop=s.contact_slop, erp=s.erp, contactERP=s.contact_erp, frictionERP=s.friction_erp,
            globalCFM=s.global_cfm, warmStartingFactor=s.warm_starting_factor,
            enableConeFriction=int(s.enable_cone_friction),
            deterministicOverlappingPairs=int(s.deterministic_overlapping_pairs),
            contactBreakingThreshold=s.contact_breaking_threshold,
            allowedCcdPenetration=s.allowed_ccd_penetration,
            physicsClientId=c)
        pb.setGravity(self.gx_bullet, 0.0, -self.g_bullet, physicsClientId=c)
        # plate: heavy dynamic box, top face at z = 0 in its own frame offset
        self.plate_half_thickness = plate_half_thickness(scene, dt, settings, units)
        # square plate, wider only if the lanes need it: the GJK sphere-box contact depends on
        # the box size at round-off level, so a batch-independent box keeps each sphere's run
        # the one it has alone (to 1e-13 s; a box sized to the batch gave 1e-10..1e-7 s)
        reach = self.body_reach()
        n_half_y = max(s.plate_half_extent, 0.5 * (n - 1) * s.sphere_spacing * 2 * reach + 10 * reach + 1.0)
        box = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[s.plate_half_extent, n_half_y,
                                                                self.plate_half_thickness],
                                      physicsClientId=c)
        plate_mass = s.plate_mass_ratio * self.mass
        self.plate = pb.createMultiBody(baseMass=plate_mass, baseCollisionShapeIndex=box,
                                        basePosition=[0, 0, -self.plate_half_thickness],
                                        useMaximalCoordinates=True, physicsClientId=c)
        # damp_plate: the plate gets the spheres' linear damping (see plate_velocity_offset)
        self.plate_damping = self.damping if damp_plate else 0.0
        pb.changeDynamics(self.plate, -1, mass=plate_mass, localInertiaDiagonal=[0.0, 0.0, 0.0],
                          restitution=1.0, lateralFriction=1.0, rollingFriction=0.0,
                          spinningFriction=0.0, linearDamping=self.plate_damping, angularDamping=0.0,
                          contactProcessingThreshold=s.contact_processing_threshold,
                          collisionMargin=s.plate_margin, frictionAnchor=0,
                          activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING,
                          physicsClientId=c)
        pb.setCollisionFilterGroupMask(self.plate, -1, 2, 1, physicsClientId=c)
        self.y_lane = [(i - 0.5 * (n - 1)) * s.sphere_spacing * 2 * self.body_reach() for i in range(n)]
        self.spheres: list[int] = self.create_bodies(scene)
        self.index = {b: i for i, b in enumerate(self.spheres)}

    def body_reach(self) -> float:
        """The bodies' largest extent from their centre [L] (lanes, plate width): the radius."""
        return self.radius

    def create_bodies(self, scene: Scene) -> list[int]:
        """The ``n`` spheres, each in its lane (body ids): :meth:`add_bodies` of one sphere shape."""
        sph = pb.createCollisionShape(pb.GEOM_SPHERE, radius=self.radius, physicsClientId=self.cid)
        # a zero inertia is a non-rotating mass point
        return self.add_bodies(scene, sph, self.radius, [self.inertia] * 3)

    def add_bodies(self, scene: Scene, shape: int, height: float, inertia: list[float],
                   **extra) -> list[int]:
        """``n`` bodies of collision ``shape``, each in its lane ``height`` [L] above z = 10; mass,
        principal ``inertia`` [M L²], restitution, friction and damping in one ``changeDynamics``
        call each (``extra``: more of its keywords)."""
        c, s, q = self.cid, self.settings, scene.particle
        bodies = []
        for i in range(self.n):
            b = pb.createMultiBody(baseMass=self.mass, baseCollisionShapeIndex=shape,
                                   basePosition=[0.0, self.y_lane[i], 10.0 + height],
                                   useMaximalCoordinates=True, physicsClientId=c)
            pb.changeDynamics(b, -1, mass=self.mass, localInertiaDiagonal=inertia,
                              restitution=q.restitution, lateralFriction=q.friction,
                              rollingFriction=0.0, spinningFriction=0.0,
                              linearDamping=self.damping, angularDamping=self.angular_damping,
                              contactProcessingThreshold=s.contact_processing_threshold,
                              frictionAnchor=0, ccdSweptSphereRadius=0.0,
                              activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING,
                              physicsClientId=c, **extra)
            pb.setCollisionFilterGroupMask(b, -1, 1, 2, physicsClientId=c)
            bodies.append(b)
        return bodies

    def close(self) -> None:
        if self.cid is not None:
            _release_client(self.cid)
            self.cid = None

    def __enter__(self) -> "BulletWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- sphere placement and reading (at starts and events) ------------------------------------
    def set_sphere(self, i: int, x: float, y_bottom: float, vx: float, vz: float,
                   spin: float = 0.0) -> None:
        """Place sphere i; ``spin`` [1/T] is the paper's clockwise-positive ω (:data:`SPIN_AXIS`)."""
        b = self.spheres[i]
        pb.resetBasePositionAndOrientation(b, [x, self.y_lane[i], y_bottom + self.radius], [0, 0, 0, 1],
                                           physicsClientId=self.cid)
        pb.resetBaseVelocity(b, [vx, 0.0, vz], [0.0, SPIN_AXIS * spin, 0.0], physicsClientId=self.cid)

    def park_sphere(self, i: int, collide: bool = True) -> None:
        """Move sphere i far above the plate (velocity kept); with ``collide`` run Bullet's
        collision detection so that the plate-sphere pair and its manifold are dropped now."""
        pb.resetBasePositionAndOrientation(self.spheres[i], (0.0, self.y_lane[i], PARK_HEIGHT),
                                           QUAT, self.cid)
        if collide:
            pb.performCollisionDetection(self.cid)

    def set_restitution(self, i: int, e: float) -> None:
        """Restitution of sphere i from its next contact on (Bullet multiplies it by the
        plate's 1): the per-impact scatter of e (:class:`RestitutionScatter`)."""
        pb.changeDynamics(self.spheres[i], -1, restitution=e, physicsClientId=self.cid)

    def sphere_state(self, i: int) -> tuple[float, float, float, float]:
        """(x, bottom height, vx, vz) of sphere i now (internal units)."""
        b = self.spheres[i]
        pos = pb.getBasePositionAndOrientation(b, physicsClientId=self.cid)[0]
        vel = pb.getBaseVelocity(b, physicsClientId=self.cid)[0]
        return pos[0], pos[2] - self.radius, vel[0], vel[2]

    def sphere_velocity(self, i: int) -> tuple[float, float]:
        """(vx, vz) of sphere i now [L/T]."""
        vel = pb.getBaseVelocity(self.spheres[i], self.cid)[0]
        return vel[0], vel[2]

    def sphere_spin(self, i: int) -> float:
        """Spin of sphere i now [1/T], clockwise positive in the paper's x-y plane."""
        return SPIN_AXIS * pb.getBaseVelocity(self.spheres[i], physicsClientId=self.cid)[1][1]

    def shift_sphere(self, i: int, dx: float) -> None:
        """Translate sphere i by -dx in x, keeping its velocity (the plate is uniform in x)."""
        b = self.spheres[i]
        pos = pb.getBasePositionAndOrientation(b, physicsClientId=self.cid)[0]
        lin, ang = pb.getBaseVelocity(b, physicsClientId=self.cid)
        pb.resetBasePositionAndOrientation(b, [pos[0] - dx, pos[1], pos[2]], [0, 0, 0, 1],
                                           physicsClientId=self.cid)
        pb.resetBaseVelocity(b, lin, ang, physicsClientId=self.cid)

    def upright(self, spheres) -> None:
        """Reset the orientation of ``spheres`` (indices) to identity, velocities kept.

        A sphere's pose carries no physics (isotropic shape and inertia), but a contact point
        stored in the manifold rotates with the body: a point added one step before the impact
        (inside the breaking threshold) then survives next to the new one, takes part of the
        impulse and, tilted by ω dt, adds a spurious normal torque (measured: up to 0.09 Aω spin
        error, particle B). Keeping the watched rotating spheres at identity orientation makes
        manifold points behave as for the mass point. (The pose reset zeroes the velocity and
        the applied forces: the velocity is read and set again; drag is applied after.)"""
        cid, get_vel, get_pos = self.cid, pb.getBaseVelocity, pb.getBasePositionAndOrientation
        reset_pose, reset_vel = pb.resetBasePositionAndOrientation, pb.resetBaseVelocity
        for i in spheres:
            b = self.spheres[i]
            lin, ang = get_vel(b, cid)
            reset_pose(b, get_pos(b, cid)[0], QUAT, cid)
            reset_vel(b, lin, ang, cid)

    def apply_force_drag(self) -> None:
        """``drag_coupling="force"``: apply the Stokes force -k m v (and, rotating, the torque
        -k_r I ω) to every sphere for the next step (Bullet clears applied forces each step)."""
        cid, mk, ikr = self.cid, self.mass * self.k, self.inertia * self.kr
        get_vel, apply_force = pb.getBaseVelocity, pb.applyExternalForce
        for b in self.spheres:
            vel, ang = get_vel(b, cid)
            if self.rotating:
                # a spinning body's LINK_FRAME turns: world frame, applied at the centre
                apply_force(b, -1, (-mk * vel[0], 0.0, -mk * vel[2]),
                            pb.getBasePositionAndOrientation(b, cid)[0], pb.WORLD_FRAME, cid)
                pb.applyExternalTorque(b, -1, (-ikr * ang[0], -ikr * ang[1], -ikr * ang[2]),
                                       pb.WORLD_FRAME, cid)
            else:
                apply_force(b, -1, (-mk * vel[0], 0.0, -mk * vel[2]), ZERO3, pb.LINK_FRAME, cid)

    def apply_nonlinear_drag(self) -> None:
        """Schiller-Naumann drag: the Stokes part -k m v is Bullet's damping (exact, as for
        Stokes drag); the rest, -k m 0.15 (c|v|)^0.687 v, is applied here as a force for the
        next step, evaluated at the step's midpoint velocity (Bullet's stored velocity is
        v(t_n - dt/2); half a step of the exact Stokes flight plus the rest at v(t_n - dt/2)
        predicts v(t_n)), and scaled by (1 - e^{-k dt})/(k dt) like gravity, so that a constant
        force would be integrated exactly: a midpoint rule, second order in dt."""
        cid, k, c, dt = self.cid, self.k, self.c_re, self.dt
        gx, gn, fs = self.gx, self.g, self.force_scale * self.mass
        eh = math.exp(-0.5 * k * dt)
        e1h = -math.expm1(-0.5 * k * dt) / k
        ka, kb = k * SN_A, SN_B
        get_vel, apply_force = pb.getBaseVelocity, pb.applyExternalForce
        for b in self.spheres:
            vel = get_vel(b, cid)[0]
            vx, vz = vel[0], vel[2]
            r = -ka * (c * math.sqrt(vx * vx + vz * vz)) ** kb
            vmx = vx * eh + (gx + r * vx) * e1h
            vmz = vz * eh + (-gn + r * vz) * e1h
            r = -ka * (c * math.sqrt(vmx * vmx + vmz * vmz)) ** kb * fs
            apply_force(b, -1, (r * vmx, 0.0, r * vmz), ZERO3, pb.LINK_FRAME, cid)

    # --- contacts ---------------------------------------------------------------------------
    def velocity_change(self, cp: tuple) -> tuple[float, float]:
        """(Δvx, Δvz) [L/T] the contact point ``cp`` (one ``getContactPoints`` row) gave its
        sphere in the last step: the normal impulse along -normalOnB (normalOnB points from the
        sphere to the plate) plus both friction impulses, divided by the sphere mass."""
        m, dt = self.mass, self.dt
        nrm = cp[CP_NORMAL_ON_B]
        jn = cp[CP_NORMAL_FORCE] * dt / m
        jx = -jn * nrm[0]
        jz = -jn * nrm[2]
        d1, d2 = cp[CP_FRICTION_DIR_1], cp[CP_FRICTION_DIR_2]
        jx -= (cp[CP_FRICTION_1] * d1[0] + cp[CP_FRICTION_2] * d2[0]) * dt / m
        jz -= (cp[CP_FRICTION_1] * d1[2] + cp[CP_FRICTION_2] * d2[2]) * dt / m
        return jx, jz

    def solved_contact(self) -> tuple | None:
        """The first contact point solved in the last step (touching, positive normal impulse),
        or None (event stepping: the world holds one sphere)."""
        cpt = self.settings.contact_processing_threshold
        for cp in pb.getContactPoints(self.plate, -1, -2, -2, self.cid):
            if cp[CP_NORMAL_FORCE] > 0.0 and cp[CP_DISTANCE] <= cpt:
                return cp
        return None

    def collide(self) -> None:
        """Run Bullet's collision detection now (updates pairs and manifolds without stepping)."""
        pb.performCollisionDetection(self.cid)

    def touching(self, i: int) -> bool:
        """Whether sphere i had a touching contact with a positive normal impulse in the last step."""
        return any(c[CP_NORMAL_FORCE] > 0.0 and c[CP_DISTANCE] <= 0.0 for c in
                   pb.getContactPoints(self.plate, self.spheres[i], physicsClientId=self.cid))

    # --- the stepping loop's calls ------------------------------------------------------------
    def hot_calls(self) -> tuple[Callable, Callable]:
        """``(drive_plate, step)`` bound for a stepping loop (no attribute lookups):

        - ``drive_plate(x, z, vx, vz)``: plate top at (x, z) and the velocity (vx, vz) the
          contact solver should see [L, L/T] (pose and velocity reset every step);
        - ``step()``: one ``stepSimulation``.
        """
        cid, plate, hz = self.cid, self.plate, self.plate_half_thickness

        def drive_plate(x, z, vx, vz, _pose=pb.resetBasePositionAndOrientation,
                        _vel=pb.resetBaseVelocity, _q=QUAT, _z=ZERO3):
            _pose(plate, (x, 0.0, z - hz), _q, cid)
            _vel(plate, (vx, 0.0, vz), _z, cid)

        return drive_plate, partial(pb.stepSimulation, cid)

    def dynamics_info(self, body: int) -> tuple:
        return pb.getDynamicsInfo(body, -1, physicsClientId=self.cid)

    def engine_parameters(self) -> dict:
        return pb.getPhysicsEngineParameters(physicsClientId=self.cid)
