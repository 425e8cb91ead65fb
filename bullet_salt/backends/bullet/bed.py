"""PyBullet's bed of grains (issue 25; docs/beds.md): :class:`BulletBed`, a
:class:`~.world.BulletWorld` whose spheres collide with each other and with two side walls
(rule 9 of :mod:`bullet_salt.backends.stepping.engine`), its refusals (:func:`check_bed`) and
:func:`run_bed_fixed` (the shared bed run, :func:`bullet_salt.backends.stepping.run_bed`).

Bullet combines the restitution and the friction of two bodies by their product, so every grain
and the plate get sqrt(e) and sqrt(μ): grain-plate and grain-grain pairs then have e and μ
(the single particle's plate has e = μ = 1 and the particle e, μ: the same pair values). The
walls (one heavy body of two boxes, driven with the plate) get sqrt(e) and μ_w / sqrt(μ).
Grains are mass points (zero inertia: they never rotate, friction acts on the relative velocity
of their centres)."""
from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np
import pybullet as pb

from ...errors import RefusedSetting
from ...params import Scene
from ..stepping import ImpactReading, Units, overlap_tolerance, rows_to_si, run_bed, twin_pool
from .settings import (CP_BODY_B, CP_DISTANCE, CP_FRICTION_1, CP_FRICTION_2, CP_FRICTION_DIR_1, CP_FRICTION_DIR_2,
                       CP_NORMAL_FORCE, CP_NORMAL_ON_B, CP_POSITION_ON_B, QUAT, ZERO3, BulletSettings)
from .world import BulletWorld

__all__ = ["WALL_HEIGHT", "BulletBed", "check_bed", "run_bed_fixed"]

#: side walls' height [D]: well above any bed these scenes make (a grain over a wall is lost to
#: the strip and counted by the final-state check only if it falls below the plate)
WALL_HEIGHT = 200.0
#: fields of a ``getContactPoints`` row not named in settings: body A, position on A
CP_BODY_A, CP_POSITION_ON_A = 1, 5


def check_bed(scene: Scene, stepping: str, rotation: bool) -> None:
    """Refuse (:class:`RefusedSetting`) what a PyBullet bed does not run: event stepping (its
    exact flights assume grains that never meet), rotating grains, the per-impact scatter of
    e (Bullet's product rule would give a grain pair e_i e_j), and wall friction with
    frictionless grains (the product would be 0)."""
    if stepping != "fixed":
        raise RefusedSetting("a bed of grains needs stepping='fixed' (event stepping flies each particle's "
                             "exact flight, which grains that collide do not have); use stepping='fixed'")
    if rotation:
        raise RefusedSetting("rotation=True with a bed is not modelled yet (the grains are mass points); "
                             "use rotation=False")
    if scene.particle.restitution_spread > 0.0:
        raise RefusedSetting("Particle.restitution_spread with a bed: Bullet combines two grains' "
                             "restitutions by their product, so per-grain draws would not give the scatter "
                             "of e; use restitution_spread = 0")
    if scene.particle.friction == 0.0 and scene.bed.wall_friction > 0.0:
        raise RefusedSetting("Bed.wall_friction > 0 with Particle.friction = 0: Bullet's pair friction is "
                             "the product of the two bodies' (0 here); use wall_friction = 0")


def _impulse(cp: tuple, side: float, scale: float) -> tuple[float, float, float]:
    """(Δvx, Δvcross, Δvz) the contact ``cp`` gave the body on ``side`` (+1: body A, -1: B):
    the normal and both friction impulses (forces × dt) times ``scale`` = dt / m."""
    n, d1, d2 = cp[CP_NORMAL_ON_B], cp[CP_FRICTION_DIR_1], cp[CP_FRICTION_DIR_2]
    fn, f1, f2 = cp[CP_NORMAL_FORCE], cp[CP_FRICTION_1], cp[CP_FRICTION_2]
    k = side * scale
    return (k * (fn * n[0] + f1 * d1[0] + f2 * d2[0]), k * (fn * n[1] + f1 * d1[1] + f2 * d2[1]),
            k * (fn * n[2] + f1 * d1[2] + f2 * d2[2]))


class BulletBed(BulletWorld):
    """A Bullet world of ``scene.bed.grains`` colliding grains between two side walls on the
    driven plate (module docstring; internal units). Contacts are read with one
    ``getContactPoints`` call per step for the whole world: plate contacts for the recorder,
    grain-grain and wall contacts counted (a collision: a pair whose impulse turns positive
    after a step without), overlaps beyond :attr:`overlap_tolerance` counted into the monitor."""

    def __init__(self, scene: Scene, dt: float, settings: BulletSettings, units: Units,
                 drag_coupling: str = "exact"):
        bed = scene.bed
        super().__init__(scene, bed.grains, dt, settings, units, drag_coupling, math.inf, damp_plate=True)
        self.bed = bed
        self.watch = None                   # rule 9: every step's contacts are read
        self.recenter_distance = math.inf   # the bed's periodic seam moves grains instead
        self.overlap_tolerance = overlap_tolerance(scene, dt) / units.length
        q, c = scene.particle, self.cid
        self.e_root, self.mu_root = math.sqrt(q.restitution), math.sqrt(q.friction)
        pb.changeDynamics(self.plate, -1, restitution=self.e_root, lateralFriction=self.mu_root,
                          physicsClientId=c)
        for b in self.spheres:
            pb.changeDynamics(b, -1, restitution=self.e_root, lateralFriction=self.mu_root, physicsClientId=c)
        d = 2.0 * self.radius
        half_w = 0.5 * bed.width / units.length
        hx = 0.5 * bed.length / units.length + 4.0 * d
        hh = 0.5 * WALL_HEIGHT * d
        shape = pb.createCollisionShapeArray(
            [pb.GEOM_BOX, pb.GEOM_BOX], halfExtents=[[hx, d, hh], [hx, d, hh]],
            collisionFramePositions=[[0.0, half_w + d, hh], [0.0, -(half_w + d), hh]], physicsClientId=c)
        wall_mass = settings.plate_mass_ratio * self.mass
        self.walls = pb.createMultiBody(baseMass=wall_mass, baseCollisionShapeIndex=shape,
                                        basePosition=[0, 0, 0], useMaximalCoordinates=True, physicsClientId=c)
        wall_mu = bed.wall_friction / self.mu_root if self.mu_root > 0.0 else 0.0
        pb.changeDynamics(self.walls, -1, mass=wall_mass, localInertiaDiagonal=[0.0, 0.0, 0.0],
                          restitution=self.e_root, lateralFriction=wall_mu, rollingFriction=0.0,
                          spinningFriction=0.0, linearDamping=self.plate_damping, angularDamping=0.0,
                          contactProcessingThreshold=settings.contact_processing_threshold,
                          collisionMargin=settings.plate_margin, frictionAnchor=0,
                          activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=c)
        pb.setCollisionFilterGroupMask(self.walls, -1, 4, 1, physicsClientId=c)
        # the periodic images (docs/beds.md): a pool of twins that collide with grains only
        self.half_length = 0.5 * bed.length / units.length
        self.twins: list[int] = []
        sph = pb.createCollisionShape(pb.GEOM_SPHERE, radius=self.radius, physicsClientId=c)
        for k in range(twin_pool(scene, dt)):
            tb = pb.createMultiBody(baseMass=self.mass, baseCollisionShapeIndex=sph,
                                    basePosition=self.park_spot(k), useMaximalCoordinates=True,
                                    physicsClientId=c)
            pb.changeDynamics(tb, -1, mass=self.mass, localInertiaDiagonal=[0.0, 0.0, 0.0],
                              restitution=self.e_root, lateralFriction=self.mu_root, rollingFriction=0.0,
                              spinningFriction=0.0, linearDamping=self.damping, angularDamping=0.0,
                              contactProcessingThreshold=settings.contact_processing_threshold,
                              frictionAnchor=0, ccdSweptSphereRadius=0.0,
                              activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=c)
            pb.setCollisionFilterGroupMask(tb, -1, 8, 1, physicsClientId=c)
            self.twins.append(tb)
        for b in self.spheres:
            pb.setCollisionFilterGroupMask(b, -1, 1, 15, physicsClientId=c)
        self.active_twins: list[tuple[int, int]] = []    # (twin body, its grain)
        self.twin_overflow = 0
        self.grain_collisions = self.wall_collisions = self.plate_contacts = 0
        self.per_grain = np.zeros(bed.grains, dtype=np.int64)
        self.max_overlap = 0.0
        self.seam_overlaps = 0
        self.seam_grains: set[int] = set()      # moved across the seam at the last sample
        self._pairs: set = set()
        self._wall_pairs: set = set()

    # --- rule 9 ---------------------------------------------------------------------------------
    def place_grains(self, pos: np.ndarray, vel: np.ndarray) -> None:
        """Every grain's centre and velocity (arrays [n, 3], Bullet axes x, cross, normal)."""
        c = self.cid
        for i, b in enumerate(self.spheres):
            pb.resetBasePositionAndOrientation(b, pos[i].tolist(), QUAT, physicsClientId=c)
            pb.resetBaseVelocity(b, vel[i].tolist(), ZERO3, physicsClientId=c)

    def grain_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(centres, velocities) of every grain now, arrays [n, 3]."""
        c, get_pos, get_vel = self.cid, pb.getBasePositionAndOrientation, pb.getBaseVelocity
        pos = np.array([get_pos(b, c)[0] for b in self.spheres])
        vel = np.array([get_vel(b, c)[0] for b in self.spheres])
        return pos.reshape(-1, 3), vel.reshape(-1, 3)

    def settling(self, on: bool) -> None:
        """Restitution 0 for every grain while the bed settles (``on``), sqrt(e) after."""
        e = 0.0 if on else self.e_root
        for b in self.spheres:
            pb.changeDynamics(b, -1, restitution=e, physicsClientId=self.cid)

    def park_spot(self, k: int) -> list[float]:
        """Where unused twin k waits: far above the bed, 3 D from the next (never touching)."""
        return [6.0 * self.radius * k, 0.0, 1e4]

    def assign_twins(self, grains: np.ndarray) -> None:
        """Give ``grains`` (near the +L/2 end) twins until the next call; the other twins parked
        at rest (a parked twin falls for one sample interval only)."""
        c = self.cid
        grains = grains.tolist()
        self.twin_overflow += max(0, len(grains) - len(self.twins))
        for tb, g in self.active_twins:
            self.index.pop(tb, None)
        self.active_twins = list(zip(self.twins, grains))
        for tb, g in self.active_twins:
            self.index[tb] = g                      # a twin's contacts are its grain's
        for k in range(len(self.active_twins), len(self.twins)):
            pb.resetBasePositionAndOrientation(self.twins[k], self.park_spot(k), QUAT, physicsClientId=c)
            pb.resetBaseVelocity(self.twins[k], ZERO3, ZERO3, physicsClientId=c)

    def bed_counts(self) -> dict[str, Any]:
        return {"grain_collisions": self.grain_collisions, "wall_collisions": self.wall_collisions,
                "per_grain": self.per_grain, "max_overlap": self.max_overlap,
                "seam_overlaps": self.seam_overlaps, "plate_contacts": self.plate_contacts,
                "twin_pool": len(self.twins), "twin_overflow": self.twin_overflow}

    # --- drive, contacts, impacts ----------------------------------------------------------------
    def stepper(self, watched: set[int]) -> Callable[[float, float, float, float], bool]:
        """``advance(x, z, vx, vz)``: the plate and the walls reset (pose and velocity), the
        "force" coupling's or Schiller-Naumann drag forces applied, one ``stepSimulation``."""
        cid, plate, walls, hz = self.cid, self.plate, self.walls, self.plate_half_thickness
        force = self.apply_force_drag if self.drag_coupling == "force" and self.k > 0 else None
        sn_drag = self.apply_nonlinear_drag if self.flight.nonlinear else None
        spheres, lx, scale = self.spheres, 2.0 * self.half_length, self.dt / self.mass

        def advance(x, z, vx, vz, _pose=pb.resetBasePositionAndOrientation, _vel=pb.resetBaseVelocity,
                    _step=pb.stepSimulation, _get_pos=pb.getBasePositionAndOrientation,
                    _get_vel=pb.getBaseVelocity, _contacts=pb.getContactPoints, _q=QUAT, _z=ZERO3):
            _pose(plate, (x, 0.0, z - hz), _q, cid)
            _vel(plate, (vx, 0.0, vz), _z, cid)
            _pose(walls, (x, 0.0, z), _q, cid)
            _vel(walls, (vx, 0.0, vz), _z, cid)
            twins = self.active_twins
            for tb, g in twins:                       # each twin: its grain's state at x - L
                b = spheres[g]
                p = _get_pos(b, cid)[0]
                _pose(tb, (p[0] - lx, p[1], p[2]), _q, cid)
                _vel(tb, _get_vel(b, cid)[0], _z, cid)
            if force is not None:
                force()
            if sn_drag is not None:
                sn_drag()
            _step(cid)
            for tb, g in twins:                       # the twin's contact impulses go to its grain
                cps = _contacts(tb, -1, -1, -2, cid)
                if cps:
                    dvx = dvy = dvz = 0.0
                    for cp in cps:
                        if cp[CP_NORMAL_FORCE] > 0.0:
                            jx, jy, jz = _impulse(cp, 1.0, scale)
                            dvx += jx
                            dvy += jy
                            dvz += jz
                    b = spheres[g]
                    v = _get_vel(b, cid)[0]
                    _vel(b, (v[0] + dvx, v[1] + dvy, v[2] + dvz), _z, cid)
            return True
        return advance

    def contact_query(self, monitor: dict[str, Any]) -> Callable[[float], dict[int, tuple]]:
        """``contacts(t)``: {grain: (plate contact point, side, the grain's other contacts)} of the
        plate contacts solved in the last step, from one ``getContactPoints`` call for the world;
        grain-grain and wall contacts are counted (collisions, overlaps) on the way."""
        cid, plate, walls, index = self.cid, self.plate, self.walls, self.index
        cpt, tol, u = self.settings.contact_processing_threshold, self.overlap_tolerance, self.units
        counts, first = monitor["counts"], monitor["first"]
        counts.setdefault("grain_overlap", 0)
        per_grain = self.per_grain

        def contacts(t, _get=pb.getContactPoints):
            now, others, pairs, wall_pairs = {}, {}, set(), set()
            worst = 0.0
            for cp in _get(-1, -1, -2, -2, cid):
                if cp[CP_NORMAL_FORCE] <= 0.0 or cp[CP_DISTANCE] > cpt:
                    continue
                a, b = cp[CP_BODY_A], cp[CP_BODY_B]
                if a == plate:
                    now[index[b]] = (cp, -1.0)
                elif b == plate:
                    now[index[a]] = (cp, 1.0)
                elif a == walls or b == walls:
                    g, side = (index[b], -1.0) if a == walls else (index[a], 1.0)
                    wall_pairs.add(g)
                    others.setdefault(g, []).append((cp, side))
                else:
                    ia, ib = index[a], index[b]
                    pairs.add((ia, ib) if ia < ib else (ib, ia))
                    others.setdefault(ia, []).append((cp, 1.0))
                    others.setdefault(ib, []).append((cp, -1.0))
                    over = -cp[CP_DISTANCE]
                    if over > tol and (ia in self.seam_grains or ib in self.seam_grains):
                        self.seam_overlaps += 1
                        continue
                    if over > worst:
                        worst = over
                    if over > tol:
                        counts["grain_overlap"] += 1
                        first.setdefault("grain_overlap", f"grains {ia} and {ib}, step at t = {t * u.time!r} s: "
                                                          f"overlap {over * u.length!r} m")
            new = pairs - self._pairs
            if new:
                self.grain_collisions += len(new)
                for ia, ib in new:
                    per_grain[ia] += 1
                    per_grain[ib] += 1
            self.wall_collisions += len(wall_pairs - self._wall_pairs)
            self._pairs, self._wall_pairs = pairs, wall_pairs
            if worst > self.max_overlap:
                self.max_overlap = worst
            self.plate_contacts = len(now)
            return {g: (cp, side, others.get(g)) for g, (cp, side) in now.items()}

        return contacts

    def read_impact(self, i: int, handle: tuple) -> ImpactReading:
        """Grain i's impact: the contact point on the grain at the step's start, the pre-solve
        velocity (post-solve minus every impulse the grain got in the step: the plate's, other
        grains', the walls'; the incoming flight at t + dt/2), ``loaded`` if there were others."""
        cp, side, extra = handle
        x_now, _, vx1, vz1 = self.sphere_state(i)
        scale = self.dt / self.mass
        jx, _, jz = _impulse(cp, side, scale)
        for cp2, side2 in extra or ():
            kx, _, kz = _impulse(cp2, side2, scale)
            jx += kx
            jz += kz
        pos = cp[CP_POSITION_ON_A] if side > 0 else cp[CP_POSITION_ON_B]
        return ImpactReading(pos[0], pos[2], vx1 - jx, vz1 - jz, 0.5 * self.dt, vx1, vz1, x_now,
                             loaded=1.0 if extra else 0.0)


def run_bed_fixed(world: BulletBed, scene: Scene, n_bounces: float, t_end: float | None, skip: int,
                  dt_si: float, max_steps: int | None, seed: int):
    """The shared bed run over this world; returns (data dict in SI, ended_by, counters, the
    bed's record)."""
    rows, ends, counters, record = run_bed(world, scene, n_bounces, skip, t_end, dt_si, max_steps, seed,
                                           world.radius + world.plate_half_thickness)
    record["engine"] = {"restitution_per_body": world.e_root, "friction_per_body": world.mu_root,
                        "combine": "product (Bullet)"}
    return rows_to_si(rows, scene, world.units, world.flight, False, loaded=True), ends, counters, record
