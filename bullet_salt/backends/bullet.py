"""PyBullet backend: the paper's mass-point scene in Bullet's rigid-body solver (DIRECT mode).

Scene. One very heavy dynamic box is the plate; before every step its pose is reset to the exact
x_s(t_n), y_s(t_n) and its velocity to the value the contact solver should use (see
``plate_velocity_lag`` and :func:`plate_velocity_offset`; in fixed stepping the plate has the
spheres' linear damping, so that Bullet's solver compares velocities damped alike). Its box is
half ``plate_half_thickness`` thick (:func:`plate_half_thickness`: deep enough for one step).
Each particle is a dynamic sphere with zero inertia (a mass point: Bullet stores 1/I = 0, so it
never rotates), restitution e and friction μ (the plate has e = μ = 1 and Bullet combines the
two bodies by product), no rolling/spinning friction, no sleeping, no damping other than the
Stokes drag. Spheres never collide with each other (collision groups/masks) and
sit apart in Bullet's y direction so their bounding boxes never overlap: one ``stepSimulation``
advances the whole batch. Bullet's z axis is the paper's normal y; Bullet's x is the paper's x.

Rotating sphere (``rotation=True``): I = c m r², angular velocity kept, rotational Stokes drag
as angular damping (or a torque with ``drag_coupling="force"``), spin = Bullet's +ω_y
(:data:`SPIN_AXIS`), watched spheres kept at identity pose so manifold points do not turn with
them; columns ``spin_in``, ``spin_out`` as the reference's (docs/bullet.md, "Rotating sphere").

Units. Inside Bullet lengths are in units of ``L`` (default the smaller of max(ax, ay) and the
sphere diameter D; D for a still plate; see :func:`choose_units`),
time in units of the step (``T = dt`` by default, so Bullet's step is 1) and mass in units of the
particle mass. Users see SI only.

Time grid. Steps sit on the absolute grid t_n = n dt, so a particle's discretisation does not
depend on the batch it runs in. Bullet's semi-implicit Euler is read as a staggered (leapfrog)
scheme: positions are states at t_n, the stored velocity is the velocity at t_n - dt/2. With the
exact drag coupling the velocity recursion equals the exact flight map, so free flight is exact
(to round-off without drag, to O(k² dt³) per step with drag).

Drag. ``drag_coupling="exact"`` uses Bullet's linear damping, v <- v (1 - d)^dt, with
1 - d = exp(-k T), and gravity scaled by (1 - e^{-k dt})/(k dt): the velocity recursion is then
the exact solution of dv/dt = -g - k v for any dt/τ. ``"force"`` applies -k m v with one
``applyExternalForce`` per sphere per step (explicit Euler: unstable once dt > 2τ); it exists to
show where that breaks.

Accuracy with stiff drag (issue 11; docs/bullet_stiff_drag.md). Fixed stepping solves a contact
at one instant of the step, while a stiff particle's velocity relative to its terminal velocity
changes by e^{k dt/2} in half a step: :func:`impact_error_bound` bounds the rebound error, and
fixed stepping with dt > :func:`max_accurate_dt` is refused before the run (``RefusedSetting``,
naming dt, τ, dt/τ, the largest accurate dt and ``stepping="event"``, which has no such limit).

Events (one ``getContactPoints`` call per step for the whole batch). A sphere whose contact
carries a positive normal impulse is "in contact" during that step.
- impact: a sphere in flight gets a contact. Its position at t_n (contact point) and its
  pre-solve velocity (post-solve velocity minus the contact impulse; the velocity at
  t_n + dt/2 of the incoming flight) define the incoming exact flight; the impact time is the
  root of the exact gap y(t) - y_s(t) inside the step (Newton from the linear interpolation of
  the gap). vx_in, vy_in are that flight at the root; vx_out, vy_out are the post-solve velocity
  carried back from t_n + dt/2 to the root with the exact flight law; x, y, plate state at the
  root.
- contact: if the sphere is in contact again at the next step, the impact row gets
  ``contact=True`` and the sphere stays on the plate until a step without impulse.
- release: the first step without impulse after a contact interval; the event is placed at that
  step's start t_n, with the velocity carried from t_n + dt/2 to t_n and y = y_s(t_n).
"""
from __future__ import annotations

import heapq
import math
import os
import time as _time
from dataclasses import asdict, dataclass, fields
from functools import partial
from typing import Any, Callable

import numpy as np
import pandas as pd
import pybullet as pb

from .. import errors
from ..errors import InputError
from ..events import build_table
from .. import nonlinear_flight as nlf
from ..errors import RefusedSetting
from ..params import Scene
from ..scatter import restitution_draw, scatter_attrs, stream_key
from ..physics import (SN_A, SN_B, SPIN_CONVENTION, gravity_components, release_phases,
                       rotation_rates)
from .base import (ROTATION_OPTIONS, Backend, Capabilities, Option, check_choice, check_flag,
                   check_reynolds_range, inertia_of, initial_spins)
from .reference.contact import next_contact, params_vector
from .stepping import (Units, check_max_steps, gap_root, grid_start, impact_error_bound, rows_to_si,
                       settings_check)

#: Default physical time step [s]: the rebound-error targets (median |Δvy| <= 0.005 Aω,
#: max <= 0.02 Aω) are met at 1e-5 s for the paper's plate (see docs/bullet.md).
DEFAULT_DT = 1e-5

DRAG_COUPLINGS = ("exact", "force")

#: "fixed": every step on the grid t_n = n dt; "event": exact flights and one Bullet step at
#: each exact contact instant, fixed steps only during contact intervals (see ``_run_event``)
STEPPINGS = ("fixed", "event")

END_NAMES = ("n_bounces", "t_end")

#: Bullet axes: x_b = paper x, z_b = paper y (normal), so y_b = z_b × x_b = -z of the paper's
#: right-handed (x, y, z) frame. The paper's clockwise-positive spin (rotation about -z) is a
#: rotation about +y_b: ω_paper = SPIN_AXIS · ω_y(Bullet). Check: the bottom point of a sphere
#: (offset -r z_b) moves at v_x + (ω_y ŷ × (-r ẑ))_x = v_x - ω_y r, the reference's slip u.
SPIN_AXIS = 1.0


@dataclass(frozen=True)
class BulletSettings:
    """Every Bullet engine parameter that matters here, set explicitly (internal units).

    Lengths are in units of the backend's length unit L, velocities in L/T, where T is the time
    unit; with the default T = dt, Bullet's step is 1. Defaults and their reasons: docs/bullet.md.
    """
    solver_iterations: int = 10            # sequential-impulse iterations (isolated contacts converge in 1-2)
    solver_residual_threshold: float = 0.0  # never stop early on an absolute (scale-dependent) residual
    restitution_velocity_threshold: float = 0.0  # Bullet default 0.2 zeroes e for slow impacts
    use_split_impulse: bool = True           # penetration recovery moves positions, not velocities
    split_impulse_penetration_threshold: float = 1e30  # always split (Bullet: penetration > threshold -> Baumgarte)
    contact_slop: float = 0.0                # Bullet default 1e-5 shifts the contact
    contact_erp: float = 1.0                 # split-impulse position correction: remove penetration in one step
    erp: float = 0.2                         # non-contact constraints (none in this scene); pinned anyway
    friction_erp: float = 0.2                # pinned; irrelevant with split impulse
    global_cfm: float = 0.0                  # rigid contacts
    warm_starting_factor: float = 0.0        # impulses are not carried between steps
    enable_cone_friction: bool = False       # pyramid (box) friction: in 2-D the x direction is exact
    deterministic_overlapping_pairs: bool = True  # contact order independent of insertion history
    contact_breaking_threshold: float = 0.02  # manifold keeps points closer than 0.02 r; also pads AABBs (0.02 L)
    contact_processing_threshold: float = 0.0  # only touching contacts are solved (no speculative contacts)
    allowed_ccd_penetration: float = 0.0     # pinned; CCD is off (ccd swept radius 0)
    num_sub_steps: int = 0                   # one solver step per stepSimulation call
    plate_margin: float = 0.0                # box collision margin (box-sphere contact is exact)
    plate_mass_ratio: float = 1e12           # plate mass / particle mass (impulses move it by 1e-12)
    plate_half_extent: float = 2e4           # plate half width in x and y [L] (Bullet misses box contacts beyond ~1e5)
    plate_half_thickness: float | None = None  # [L]; None: max(1, 10 Aω dt / L) (plate_half_thickness())
    recenter_distance: float = 1e4           # spheres farther out in x are shifted back by 2^13 L multiples
    plate_velocity_lag: float = 0.5          # plate velocity set before a step: v_s(t_n - lag dt) (+ plate_velocity_offset)
    watch_margin: float = 0.1                # contact checks start when a flight nears y = ay + 0.1 L ...
    watch_lead_steps: int = 3                # ... minus 3 steps
    sphere_spacing: float = 3.0              # centre spacing in Bullet y, in diameters (AABBs never overlap)
    length_unit: float | None = None         # L [m]; None: min(max(ax, ay), D), or D for a still plate
    time_unit: float | None = None           # T [s]; None: dt
    mass_unit: float | None = None           # M [kg]; None: particle mass

    def __post_init__(self) -> None:
        for f in fields(self):
            where, v = f"BulletSettings.{f.name}", getattr(self, f.name)
            if f.name in ("length_unit", "time_unit", "mass_unit", "plate_half_thickness"):
                if v is not None:
                    errors.number(where, v, 0.0, lo_open=True)
            elif f.type == "bool":
                errors.flag(where, v)
            elif f.type == "int":
                errors.integer(where, v, 0)
            else:
                errors.number(where, v, finite=False)
        if self.solver_iterations < 1:
            raise InputError(f"BulletSettings.solver_iterations must be >= 1, got {self.solver_iterations}")
        if self.plate_mass_ratio < 1e3:
            raise InputError("BulletSettings.plate_mass_ratio must be >= 1e3 (the plate must not recoil)")
        if self.sphere_spacing < 1.5:
            raise InputError("BulletSettings.sphere_spacing must be >= 1.5 diameters")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (recorded in ``df.attrs["solver"]``)."""
        return asdict(self)


# ---------------------------------------------------------------------------------------------
# units

def choose_units(scene: Scene, dt: float, settings: BulletSettings) -> Units:
    """The backend's internal units for ``scene`` (see :class:`BulletSettings`).

    Default length unit L = min(max(ax, ay), D) (D for a still plate). The plate box and its
    margins are sized in L, and Bullet's sphere-box contact is its generic GJK/EPA one (the
    analytic sphere-box algorithm is compiled out: USE_BUGGY_SPHERE_BOX_ALGORITHM), whose error
    grows with the box size relative to the sphere. With L = max(ax, ay) alone, a 0.5 mm sphere
    on a 27 mm, 10 Hz plate (r = 0.009 L) got contact distances off by 0.16 r and reversed
    normals (hard case freq_10hz). Capping L at D keeps r >= L/2, the range the paper's
    particles (r = 0.7-7 L) are validated in.
    """
    p = scene.plate
    amp = max(p.ax, p.ay)
    d = scene.particle.diameter
    length = settings.length_unit or (min(amp, d) if amp > 0 else d)
    return Units(length=float(length), time=float(settings.time_unit or dt),
                 mass=float(settings.mass_unit or scene.particle.mass))


def plate_half_thickness(scene: Scene, dt: float, settings: BulletSettings, units: Units) -> float:
    """Half thickness of the plate box [L]: ``settings.plate_half_thickness``, or by default
    max(1, 10 Aω dt / L).

    Bullet's box-sphere contact (GJK/EPA) takes the box face nearest to the sphere centre: once
    the centre is deeper than the half thickness h, the normal points down and the solver pushes
    the sphere through the plate. A sphere reaches depth p = (relative speed) dt within one
    step, so the box must satisfy r + h > p. With h = 1 L a 1 µm sphere (L = D) on the paper
    plate at dt = 1e-4 s (the plate alone moves Aω dt = 6.2 µm per step) was pushed below
    the plate (docs/bullet_stiff_drag.md). 10 Aω dt covers relative speeds up to 10 Aω; the
    default keeps h = 1 L wherever that already suffices, so those scenes are unchanged (the
    sphere-box contact depends on the box size at round-off level). Deeper contacts are
    counted by the plausibility monitor (``below_plate``).
    """
    if settings.plate_half_thickness is not None:
        return float(settings.plate_half_thickness)
    return max(1.0, 10.0 * scene.plate.speed_amplitude * dt / units.length)


# ---------------------------------------------------------------------------------------------
# accuracy of fixed stepping with drag (issue 11): the error bound and the refusal rule

#: the drag may add at most this fraction to the drag-free bound where that alone exceeds the bar
DRAG_EXCESS = 0.1


def accuracy_target(scene: Scene, dt: float) -> float:
    """The issue-11 bar [m/s]: max(0.02, 1.5 ω dt) Aω (for a still plate Aω is replaced by the
    terminal speed g τ, the speed a stiff particle lands with)."""
    p = scene.plate
    v = p.speed_amplitude if p.speed_amplitude > 0 else scene.gravity * scene.tau
    return max(0.02, 1.5 * p.omega * dt) * v


def _accepted_error(scene: Scene, dt: float) -> float:
    """The largest rebound error bound [m/s] the rule accepts at ``dt``: the bar, or the
    drag-free bound plus ``DRAG_EXCESS`` where that is larger."""
    free = scene.replace(drag=False) if scene.drag else scene
    return max(accuracy_target(scene, dt), (1.0 + DRAG_EXCESS) * impact_error_bound(free, dt))


def _accurate(scene: Scene, dt: float) -> bool:
    return impact_error_bound(scene, dt) <= _accepted_error(scene, dt)


def rebound_tolerance(scene: Scene, dt: float) -> float:
    """The rebound tolerance [m/s] fixed stepping states for the plausibility monitor: twice
    :func:`impact_error_bound` (headroom over a bound the map's maxima stay below), capped at
    twice what the refusal rule accepts, so a run forced past the rule (``refuse_inaccurate=False``
    or the "force" coupling) is not excused by its own large bound."""
    return 2.0 * min(impact_error_bound(scene, dt), _accepted_error(scene, dt))


def max_accurate_dt(scene: Scene) -> float:
    """Largest time step [s] at which fixed stepping (exact drag coupling) is accurate for
    ``scene``: its rebound error bound :func:`impact_error_bound` is within the bar
    :func:`accuracy_target`, or the drag adds at most ``DRAG_EXCESS`` (10 %) to the drag-free
    bound at that dt (the first-order error the backend has always had without drag); capped at
    1/20 of the plate period. Without drag: 1/20 of the period. ``run`` refuses a larger dt
    (:func:`check_accuracy`); ``stepping="event"`` has no such limit.

    Measured (scripts/dt_tau_map.py, docs/bullet_stiff_drag.md): the map's maximum error stays
    below the bound, and every accepted setting meets the bar.
    """
    hi = 0.05 * scene.plate.period
    if _accurate(scene, hi):
        return hi
    lo = hi
    while not _accurate(scene, lo):
        lo *= 0.5
        if lo < 1e-300:
            return 0.0
    for _ in range(60):                 # bisection in log dt: the accepted set is an interval
        mid = math.sqrt(lo * hi)
        if _accurate(scene, mid):
            lo = mid
        else:
            hi = mid
    return lo


def check_accuracy(scene: Scene, dt: float) -> None:
    """Raise :class:`bullet_salt.errors.RefusedSetting` (an InputError: exit code 2) if fixed
    stepping at ``dt`` [s] is beyond :func:`max_accurate_dt`; the message names dt, τ, dt/τ,
    the largest accurate dt and the alternatives."""
    dt_max = max_accurate_dt(scene)
    if dt <= dt_max * (1.0 + 1e-9):
        return
    tau = scene.tau
    raise RefusedSetting(
        f"dt = {dt:.3g} s is too large for fixed stepping with this particle's drag: tau = {tau:.3g} s, "
        f"dt/tau = {dt / tau:.3g}; the largest accurate dt for this scene is {dt_max:.3g} s "
        f"(single-impact error bound within max(0.02, 1.5 omega dt) A omega, docs/bullet_stiff_drag.md). "
        f"Use dt <= {dt_max:.3g} s or stepping=\"event\"")


# ---------------------------------------------------------------------------------------------
# the engine wrapper: the only place that holds pybullet handles

#: identity orientation and zero vector (pose and velocity resets)
QUAT, ZERO3 = (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0)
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


class BulletWorld:
    """A DIRECT-mode Bullet world with one driven plate and ``n`` mass-point spheres.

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
        n_half_y = max(s.plate_half_extent,
                       0.5 * (n - 1) * s.sphere_spacing * 2 * self.radius + 10 * self.radius + 1.0)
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
        sph = pb.createCollisionShape(pb.GEOM_SPHERE, radius=self.radius, physicsClientId=c)
        self.spheres: list[int] = []
        self.y_lane = [(i - 0.5 * (n - 1)) * s.sphere_spacing * 2 * self.radius for i in range(n)]
        for i in range(n):
            b = pb.createMultiBody(baseMass=self.mass, baseCollisionShapeIndex=sph,
                                   basePosition=[0.0, self.y_lane[i], 10.0 + self.radius],
                                   useMaximalCoordinates=True, physicsClientId=c)
            # mass and inertia in one call (a zero-inertia body is a non-rotating mass point)
            pb.changeDynamics(b, -1, mass=self.mass, localInertiaDiagonal=[self.inertia] * 3,
                              restitution=q.restitution, lateralFriction=q.friction,
                              rollingFriction=0.0, spinningFriction=0.0,
                              linearDamping=self.damping, angularDamping=self.angular_damping,
                              contactProcessingThreshold=s.contact_processing_threshold,
                              frictionAnchor=0, ccdSweptSphereRadius=0.0,
                              activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING,
                              physicsClientId=c)
            pb.setCollisionFilterGroupMask(b, -1, 1, 2, physicsClientId=c)
            self.spheres.append(b)
        self.index = {b: i for i, b in enumerate(self.spheres)}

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
        nrm = cp[7]
        jn = cp[9] * dt / m
        jx = -jn * nrm[0]
        jz = -jn * nrm[2]
        d1, d2 = cp[11], cp[13]
        jx -= (cp[10] * d1[0] + cp[12] * d2[0]) * dt / m
        jz -= (cp[10] * d1[2] + cp[12] * d2[2]) * dt / m
        return jx, jz

    def solved_contact(self) -> tuple | None:
        """The first contact point solved in the last step (touching, positive normal impulse),
        or None (event stepping: the world holds one sphere)."""
        cpt = self.settings.contact_processing_threshold
        for cp in pb.getContactPoints(self.plate, -1, -2, -2, self.cid):
            if cp[9] > 0.0 and cp[8] <= cpt:
                return cp
        return None

    def collide(self) -> None:
        """Run Bullet's collision detection now (updates pairs and manifolds without stepping)."""
        pb.performCollisionDetection(self.cid)

    def touching(self, i: int) -> bool:
        """Whether sphere i had a touching contact with a positive normal impulse in the last step."""
        return any(c[9] > 0.0 and c[8] <= 0.0 for c in
                   pb.getContactPoints(self.plate, self.spheres[i], physicsClientId=self.cid))

    # --- the stepping loop's calls ------------------------------------------------------------
    def hot_calls(self) -> tuple[Callable, Callable, Callable]:
        """``(drive_plate, step, solved_contacts)`` bound for a stepping loop (one call each per
        step, no attribute lookups):

        - ``drive_plate(x, z, vx, vz)``: plate top at (x, z) and the velocity (vx, vz) the
          contact solver should see [L, L/T] (pose and velocity reset every step);
        - ``step()``: one ``stepSimulation``;
        - ``solved_contacts()``: {sphere index: contact point} of the contacts solved in the
          last step, touching (distance <= ``contact_processing_threshold``; unsolved points
          keep a stale impulse) with a positive normal impulse.
        """
        cid, plate, hz, index = self.cid, self.plate, self.plate_half_thickness, self.index
        cpt = self.settings.contact_processing_threshold

        def drive_plate(x, z, vx, vz, _pose=pb.resetBasePositionAndOrientation,
                        _vel=pb.resetBaseVelocity, _q=QUAT, _z=ZERO3):
            _pose(plate, (x, 0.0, z - hz), _q, cid)
            _vel(plate, (vx, 0.0, vz), _z, cid)

        def solved_contacts(_get=pb.getContactPoints):
            now = {}
            for cp in _get(plate, -1, -2, -2, cid):
                if cp[9] > 0.0 and cp[8] <= cpt:
                    now[index[cp[2]]] = cp
            return now

        return drive_plate, partial(pb.stepSimulation, cid), solved_contacts

    def driven_step(self) -> Callable:
        """``drive_plate`` then ``step`` of :meth:`hot_calls` as one call,
        ``driven_step(x, z, vx, vz)``, for a loop with nothing to do between them (one Python
        call per step instead of two)."""
        cid, plate, hz = self.cid, self.plate, self.plate_half_thickness

        def driven_step(x, z, vx, vz, _pose=pb.resetBasePositionAndOrientation,
                        _vel=pb.resetBaseVelocity, _step=pb.stepSimulation, _q=QUAT, _z=ZERO3):
            _pose(plate, (x, 0.0, z - hz), _q, cid)
            _vel(plate, (vx, 0.0, vz), _z, cid)
            _step(cid)

        return driven_step

    def dynamics_info(self, body: int) -> tuple:
        return pb.getDynamicsInfo(body, -1, physicsClientId=self.cid)

    def engine_parameters(self) -> dict:
        return pb.getPhysicsEngineParameters(physicsClientId=self.cid)


def plate_velocity_offset(world: BulletWorld) -> float:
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


def plate_velocity_offset_x(world: BulletWorld) -> float:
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


def accuracy_scene(scene: Scene) -> Scene:
    """The scene :func:`check_accuracy` judges: ``scene`` itself for Stokes drag; for
    Schiller-Naumann drag the Stokes scene whose rate is the linearised drag rate
    k (1 + 1.687 · 0.15 Re^0.687) at twice the plate's peak speed (the drag's stiffness, d(drag)/dv)."""
    if not (scene.drag and scene.fluid.nonlinear):
        return scene
    p = scene.plate
    re = scene.reynolds(2.0 * p.omega * math.hypot(p.ax, p.ay))
    f = 1.0 + (1.0 + SN_B) * SN_A * re ** SN_B
    return scene.replace(**{"fluid.viscosity": scene.fluid.viscosity * f, "fluid.drag_law": "stokes"})


# ---------------------------------------------------------------------------------------------

class RestitutionScatter:
    """Per-impact restitution e_i of each particle (``Particle.restitution_spread`` > 0).

    ``set(i, sphere)`` gives world sphere ``sphere`` (the one that runs start row i) the
    restitution of particle i's next impact, e_j = :func:`bullet_salt.scatter.restitution_draw`
    (key of (seed, i), j = impacts of i so far), with one engine call
    (:meth:`BulletWorld.set_restitution`). Called once per particle before its first impact and
    again right after each of its impacts (fixed stepping), or just before each impact step
    (event stepping).
    """

    def __init__(self, scene: Scene, seed: int, n: int, world: BulletWorld):
        q = scene.particle
        self.e, self.spread, self.world = q.restitution, q.restitution_spread, world
        self.keys = [stream_key(seed, i) for i in range(n)]
        self.count = [0] * n

    def set(self, i: int, sphere: int) -> None:
        e_i = restitution_draw(self.keys[i], self.count[i], self.e, self.spread)
        self.count[i] += 1
        self.world.set_restitution(sphere, e_i)


_check_settings = settings_check(BulletSettings)
_check_max_steps = check_max_steps


class BulletBackend(Backend):
    """The scene in PyBullet (this module's docstring); every engine setting explicit.

    Options: ``dt`` physical time step [s] (<= 1/20 of the plate period); ``settings``
    :class:`BulletSettings` (default ``BulletSettings()``); ``drag_coupling`` "exact"
    (damping + scaled gravity, stable for any dt/τ) or "force" (explicit
    ``applyExternalForce``); ``max_steps`` safety cap on the number of steps (default: 100
    simulated seconds or t_end); ``stepping`` "fixed" (every step on the grid n dt) or "event"
    (exact flights, one Bullet step at each exact contact instant; :class:`_EventRun`);
    ``rotation``: a rotating sphere with I = c m r², c = ``inertia_factor`` (0.4: solid sphere;
    Bullet's localInertiaDiagonal), its angular velocity kept, rotational Stokes drag -πηD³ω
    coupled like the linear drag (exact: angular damping 1 - d = e^{-k_r T}; force: a torque
    per step), no rolling/spinning friction; adds ``spin_in``, ``spin_out`` [rad/s] (clockwise
    positive as the reference; :data:`SPIN_AXIS`); fixed stepping only. ``initial_spin``
    [rad/s]: scalar or per particle (a ``spin`` column of the starts wins).
    ``seed`` (the run's seed, from ``simulate``): with ``Particle.restitution_spread`` > 0 it
    keys particle i's e_i (:class:`RestitutionScatter`: the sphere's restitution is set before
    each contact).
    ``refuse_inaccurate`` (default True): fixed stepping with the exact drag coupling raises
    :class:`bullet_salt.errors.RefusedSetting` for dt > :func:`max_accurate_dt` (False only to
    measure the refused region, as scripts/dt_tau_map.py does; the "force" coupling is never
    refused: it exists to show where explicit drag breaks, and the plausibility monitor counts
    what it returns).

    ``attrs["monitor"]`` (read by :mod:`bullet_salt.plausibility`): the loop's own counts
    (solved contacts deeper than the plate box's mid-plane or with a downward normal, final
    states below the plate or non-finite), the stated rebound tolerance (fixed stepping:
    :func:`rebound_tolerance`; event stepping: ``EVENT_REBOUND_TOLERANCE`` Aω) and the depth
    allowance (the plate half thickness).

    Scene options (docs/assumptions.md): an inclined plate tilts Bullet's gravity, not the
    plate, to (-g sin α, -g cos α) (scaled as the normal gravity for the exact drag coupling);
    ``phase_x`` drives the plate's x with its phase lead; both work with every stepping and
    with rotation. Schiller-Naumann drag: the Stokes part stays Bullet's exact damping and the
    rest is a force per step at the step's midpoint velocity
    (:meth:`BulletWorld.apply_nonlinear_drag`); it needs fixed stepping, the exact coupling
    and the mass point (refused otherwise, before the run); the accuracy rule uses its
    linearised drag rate (:func:`accuracy_scene`).
    """
    name = "bullet"
    capabilities = Capabilities(rotation=True, time_step=True, restitution_scatter=True)
    options = (
        Option("dt", DEFAULT_DT, lambda v: errors.number("dt [s]", v, 0.0, lo_open=True),
               "physical time step [s]"),
        Option("settings", None, _check_settings, "BulletSettings (None: the defaults)"),
        Option("drag_coupling", "exact", check_choice("drag_coupling", DRAG_COUPLINGS),
               "how Stokes drag enters Bullet: 'exact' or 'force'"),
        Option("max_steps", None, _check_max_steps, "cap on the steps (None: 100 s simulated)"),
        Option("stepping", "fixed", check_choice("stepping", STEPPINGS), "'fixed' or 'event'"),
        *ROTATION_OPTIONS,
        Option("refuse_inaccurate", True, check_flag("refuse_inaccurate"),
               "refuse fixed stepping with dt > max_accurate_dt(scene) (False: measure the refused region)"),
    )

    def run(self, scene: Scene, starts: pd.DataFrame, n_bounces: int, t_end: float | None,
            skip: int, *, dt: float, settings: BulletSettings | None, drag_coupling: str,
            max_steps: int | None, stepping: str, rotation: bool, inertia_factor: float,
            initial_spin, refuse_inaccurate: bool, seed: int = 0) -> pd.DataFrame:
        """Run the batch in one Bullet world (the contract: :class:`Backend`)."""
        dt = float(dt)
        if dt > 0.05 * scene.plate.period:
            raise InputError(f"dt = {dt!r} s is too large: it must be <= 1/20 of the plate period "
                             f"({0.05 * scene.plate.period:.3g} s)")
        if stepping == "event" and drag_coupling != "exact":
            raise InputError("stepping='event' flies the exact drag law: drag_coupling must be 'exact'")
        c = inertia_of(rotation, inertia_factor)
        spins = initial_spins(starts, len(starts), initial_spin, rotation)
        if rotation and stepping != "fixed":
            raise InputError("rotation=True needs stepping='fixed' (event stepping is mass-point only)")
        if scene.drag and scene.fluid.nonlinear:
            check_reynolds_range(scene)
            if stepping != "fixed":
                raise InputError("Schiller-Naumann drag needs stepping='fixed' (event stepping flies "
                                 "closed-form Stokes flights); use stepping='fixed'")
            if drag_coupling != "exact":
                raise InputError("Schiller-Naumann drag needs drag_coupling='exact' (its Stokes part "
                                 "is Bullet's damping); use drag_coupling='exact'")
            if rotation:
                raise InputError("Schiller-Naumann drag with rotation=True is not modelled (the "
                                 "rotational drag beyond Stokes is unknown here); use "
                                 "drag_law='stokes' or the mass point")
        if stepping == "fixed" and drag_coupling == "exact" and refuse_inaccurate:
            check_accuracy(accuracy_scene(scene), dt)
        settings = BulletSettings() if settings is None else settings
        return _run(scene, starts, n_bounces, t_end, skip, dt, settings, drag_coupling, max_steps,
                    stepping, rotation, c, spins, seed)


#: the registry's object (``bullet_salt.backends.get("bullet")``)
BACKEND = BulletBackend()


def run(scene: Scene, starts: pd.DataFrame, n_bounces: int, t_end: float | None, skip: int,
        seed: int = 0, **options) -> pd.DataFrame:
    """:meth:`BulletBackend.run` with ``options`` checked (the module-level contract)."""
    return BACKEND.run(scene, starts, n_bounces, t_end, skip, seed=seed,
                       **BACKEND.check_options(options))


def _run(scene: Scene, starts: pd.DataFrame, n_bounces: int | None, t_end: float | None, skip: int,
         dt: float, settings: BulletSettings, drag_coupling: str, max_steps: int | None,
         stepping: str, rotation: bool, c: float, spins: np.ndarray, seed: int) -> pd.DataFrame:
    """One world for the batch (fixed stepping) or one sphere after another (event); the
    event table with its attrs. Rows are lists that grow as events come; ``n_bounces=None``
    (no cap) runs to ``t_end``."""
    if n_bounces is None:
        n_bounces = math.inf
    units = choose_units(scene, dt, settings)
    n = len(starts)
    t_wall = _time.perf_counter()
    world = BulletWorld(scene, n if stepping == "fixed" else 1, dt, settings, units, drag_coupling, c,
                        damp_plate=(stepping == "fixed"))
    spread = scene.particle.restitution_spread
    scatter = RestitutionScatter(scene, seed, n, world) if spread > 0.0 else None
    try:
        if stepping == "fixed":
            out = _run_world(world, scene, starts, n_bounces, t_end, skip, dt, max_steps,
                             spins if rotation else None, scatter)
        else:
            out = _run_event(world, scene, starts, n_bounces, t_end, skip, dt, max_steps, scatter)
    finally:
        world.close()
    data, ends, counters = out
    attrs = {
        "solver": {"name": "bullet", "pybullet_api": int(pb.getAPIVersion()), "dt": dt,
                   "drag_coupling": drag_coupling, "stepping": stepping,
                   **({} if scene.ideal else {
                       "gravity_vector": [world.gx_bullet, world.g_bullet],
                       "nonlinear_drag": ("Stokes part as damping, the rest a midpoint force per "
                                          "step" if world.flight.nonlinear else None)}),
                   "settings": settings.to_dict(),
                   "units": asdict(units),
                   "angular_damping": world.angular_damping,
                   "plate_damping": world.plate_damping,
                   "plate_half_thickness": world.plate_half_thickness},
        "ended_by": ends,
        "unbracketed_impacts": counters["unbracketed"],
        "steps": counters["steps"],
        "contact_queries": counters["contact_queries"],
        "loop_time_s": counters["loop_s"],
        **({"missed_contacts": counters["missed_contacts"],
            "presolve_error": counters["presolve_error"]} if stepping == "event" else {}),
        "rotation": {"enabled": bool(rotation), "inertia_factor": c if rotation else None,
                     "spin_convention": SPIN_CONVENTION},
        "restitution_scatter": scatter_attrs(spread, seed),
        "monitor": _monitor_attrs(scene, dt, stepping, units, world, counters),
        "wall_time_s": _time.perf_counter() - t_wall,
    }
    df = build_table(data, attrs)
    if rotation:
        df["spin_in"] = data["spin_in"]
        df["spin_out"] = data["spin_out"]
    return df


#: stated rebound tolerance of event stepping [Aω]: 1e5 × its measured single-impact maximum
#: (1e-11 Aω, docs/bullet.md); its impacts are solved at the exact instant
EVENT_REBOUND_TOLERANCE = 1e-6


def _monitor_attrs(scene: Scene, dt: float, stepping: str, units: Units, world: BulletWorld,
                   counters: dict) -> dict[str, Any]:
    """``attrs["monitor"]`` for :mod:`bullet_salt.plausibility`: in-loop counts (fixed
    stepping), the stated rebound tolerance [m/s] and the depth allowance [m] (the plate box's
    half thickness: deeper, Bullet's contact normal flips)."""
    mon = counters.get("monitor") or monitor_counts()
    if stepping == "fixed":
        tol = rebound_tolerance(scene, dt)
    else:
        tol = EVENT_REBOUND_TOLERANCE * scene.plate.speed_amplitude
    return {**mon, "rebound_tolerance": tol,
            "depth_allowance": world.plate_half_thickness * units.length}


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
    out = {c: np.empty(n_steps + 1) for c in ("t", "x", "y", "vx", "vy")}
    with BulletWorld(scene, 1, dt, settings, u, drag_coupling) as wd:
        k, h, law = wd.k, 0.5 * wd.dt, wd.flight
        drive_plate, step, _ = wd.hot_calls()
        # the plate is parked far below at rest and falls freely; the sphere never reaches it
        drive_plate(0.0, y / L - 1e4 * (1 + wd.radius), 0.0, 0.0)
        vxh, vyh = law.velocity(-h, vx / V, vy / V)
        wd.set_sphere(0, x / L, y / L, vxh, vyh)
        force_drag = drag_coupling == "force" and k > 0
        for nstep in range(n_steps + 1):
            xs, ys, vxs, vys = wd.sphere_state(0)
            vxs, vys = law.velocity(h, vxs, vys)
            out["t"][nstep] = nstep * dt
            out["x"][nstep], out["y"][nstep] = xs * L, ys * L
            out["vx"][nstep], out["vy"][nstep] = vxs * V, vys * V
            if force_drag:
                wd.apply_force_drag()
            if law.nonlinear:
                wd.apply_nonlinear_drag()
            step()
    return out


def _entry_states(world: BulletWorld, scene: Scene, starts: pd.DataFrame, dt_si: float,
                  spins: np.ndarray | None) -> tuple[int, list[tuple[int, int, tuple]], list[int]]:
    """Where and when each sphere enters the world, in internal units.

    Sphere i enters at its own grid step a_i = floor(t_i / dt), moved back along its exact
    flight by less than dt (positions at t_a, velocities at t_a - dt/2); the batch steps from
    the earliest a_i (returned as ``n0``) and later spheres wait parked high above the plate,
    so each sphere's run is the one it has alone. Returns (n0, entries sorted by step as
    (step, sphere, :meth:`BulletWorld.set_sphere` arguments), the first step at which each
    sphere must be watched). Places every sphere (at its start or parked)."""
    u, p = world.units, scene.plate
    L, T = u.length, u.time
    dt, law = world.dt, world.flight
    ay, w, ph = p.ay / L, p.omega * T, p.phase
    st = world.settings
    watch_level = ay + st.watch_margin
    t_si = starts["t"].to_numpy(dtype=float)
    enter = [int(math.floor(ti / dt_si)) for ti in t_si]
    n0 = min(enter)
    watch_from = [n0] * world.n
    entries: list[tuple[int, int, tuple]] = []
    for i, row in enumerate(starts.itertuples(index=False)):
        s_back = enter[i] * dt - row.t / T    # in (-dt, 0]
        xb, yb, vxb, vyb = grid_start(i, row, enter[i], dt, u, law, ay, w, ph, dt_si)
        vxh, vyh = law.velocity(-0.5 * dt, vxb, vyb)
        # spin at t_a - dt/2: exact decay e^{-k_r s} over the flight s = s_back - dt/2 (<= 0)
        spin_h = 0.0 if spins is None else spins[i] * T * math.exp(-world.kr * (s_back - 0.5 * dt))
        entries.append((enter[i], i, (xb, yb, vxh, vyh, spin_h)))
        s_w = law.time_to_level(yb, vxb, vyb, watch_level)
        watch_from[i] = enter[i] + max(0, int(s_w / dt) - st.watch_lead_steps)
    # parked spheres fall freely until they enter: start them high enough never to reach the plate
    wait = (max(enter) - n0) * dt
    park = watch_level + 1.0 + 0.5 * law.gn * wait * wait
    entries.sort()
    for a, i, state in entries:
        if a == n0:
            world.set_sphere(i, *state)
        else:
            world.set_sphere(i, 0.0, park, 0.0, 0.0)
    return n0, [e for e in entries if e[0] > n0], watch_from


def monitor_counts() -> dict[str, Any]:
    """The backend's own plausibility counts (:data:`bullet_salt.plausibility.CHECKS` names it
    can find inside the loop) and a description of the first find of each."""
    return {"counts": {"below_plate": 0, "non_finite": 0}, "first": {}}


#: sphere modes of the fixed-stepping loop: in flight, impact recorded (is the next step a
#: contact too?), resting or sliding on the plate
FLIGHT, PENDING, CONTACT = 0, 1, 2


class _FixedRun:
    """The fixed-stepping loop (``stepping="fixed"``): every step on the grid t_n = n dt.

    Contact points are read only on steps where some sphere may touch the plate: a sphere in
    flight is "watched" from a few steps before its exact flight (from the Bullet state read at
    its last event) descends to the top of the plate stroke plus a margin. The per-sphere
    bookkeeping lives here; :meth:`run` is the step loop, and each event is one method
    (:meth:`impact`, :meth:`contact_begins`, :meth:`leave`). Rows are lists in internal units
    (layout: :data:`bullet_salt.backends.stepping.ROW_FIELDS`); rotating spheres carry spin_in, spin_out [1/T] at 13, 14.
    """

    def __init__(self, world: BulletWorld, scene: Scene, n_bounces: int, skip: int,
                 scatter: RestitutionScatter | None = None):
        u, p, n = world.units, scene.plate, world.n
        self.scatter = scatter          # per-impact restitution: set before the first impact, after each
        self.world, self.scene, self.n = world, scene, n
        self.n_bounces, self.skip = n_bounces, skip
        self.dt, self.g, self.k, self.law = world.dt, world.g, world.k, world.flight
        self.ax, self.ay = p.ax / u.length, p.ay / u.length
        self.w, self.ph, self.phx = p.omega * u.time, p.phase, p.phase_x
        self.watch_level = self.ay + world.settings.watch_margin
        self.mode = [FLIGHT] * n
        self.rows: list[list[list[float]]] = [[] for _ in range(n)]
        self.nev = [0] * n
        self.done = [False] * n
        self.n_done = 0
        self.last_impact_row: list[list[float] | None] = [None] * n
        self.x_offset = [0.0] * n               # accumulated recentering shifts [L]
        self.heap: list[tuple[int, int, int, int]] = []   # (step, generation, kind, sphere)
        self.gen = [0] * n                      # schedule generation per sphere (stale heap entries skipped)
        self.watched: set[int] = set()
        self.counters = {"unbracketed": 0, "steps": 0, "contact_queries": 0, "loop_s": 0.0}
        # the plausibility monitor's in-loop counts (attrs["monitor"]): a solved contact with the
        # sphere centre below the plate box's mid-plane, or a normal pushing the sphere down
        self.monitor = monitor_counts()
        self.deep = -(world.radius + world.plate_half_thickness)

    # --- bookkeeping ------------------------------------------------------------------------
    def record(self, i: int, row: list[float]) -> None:
        """Count sphere i's event; keep its row unless in the skipped transient or complete."""
        if self.nev[i] >= self.skip and not self.done[i]:
            self.rows[i].append(row)
            if len(self.rows[i]) >= self.n_bounces + 1:
                # the (n_bounces+1)-th row only closed the previous one's flight
                self.rows[i].pop()
                self.done[i] = True
                self.n_done += 1
        self.nev[i] += 1

    def schedule(self, i: int, step_now: int) -> None:
        """Sphere i is in flight after step ``step_now``: decide when it must be watched.

        Above the watch level: unwatch until a lower bound of its descent time minus the lead.
        Below it but rising past it: stay watched, re-decide once it should be above.
        Otherwise stay watched until its next event."""
        g, dt, watch_level, law = self.g, self.dt, self.watch_level, self.law
        x, yb, vx, vz = self.world.sphere_state(i)
        vx1, vz1 = law.velocity(0.5 * dt, vx, vz)            # velocity at the next grid time
        self.gen[i] += 1
        if yb > watch_level:
            s_w = law.time_to_level(yb, vx1, vz1, watch_level)
            if not math.isfinite(s_w):
                return                 # a non-finite state stays watched (the monitor counts it)
            nxt = step_now + 1 + int(s_w / dt) - self.world.settings.watch_lead_steps
            if nxt > step_now + 1:
                self.watched.discard(i)
                heapq.heappush(self.heap, (nxt, self.gen[i], 0, i))
            return
        if vz1 > 0.0:
            ua, y_apex = law.apex(yb, vx1, vz1)
            if y_apex > watch_level:
                d = watch_level - yb
                disc = vz1 * vz1 - 2.0 * g * d
                s_up = 2.0 * d / (vz1 + math.sqrt(disc)) if disc > 0.0 else ua
                heapq.heappush(self.heap, (step_now + 2 + int(s_up / dt), self.gen[i], 1, i))

    # --- events -----------------------------------------------------------------------------
    def impact(self, i: int, cp: tuple, t: float) -> None:
        """A new contact of sphere i at the step starting at t: its impact row, then the sphere
        is recentred in x if it has gone far (the plate is uniform in x)."""
        world, dt, law = self.world, self.dt, self.law
        ax, ay, w, ph = self.ax, self.ay, self.w, self.ph
        x_now, zb, vx1b, vz1b = world.sphere_state(i)
        jx, jz = world.velocity_change(cp)
        vxm, vzm = vx1b - jx, vz1b - jz        # pre-solve velocity = incoming flight at t + dt/2
        pos_b = cp[6]                           # contact point on the sphere at t
        x_n, y_n = pos_b[0], pos_b[2]
        vx_n, vy_n = law.velocity(-0.5 * dt, vxm, vzm)
        tc, ok = gap_root(t, dt, x_n, y_n, vx_n, vy_n, law, ay, w, ph)
        if not ok:
            self.counters["unbracketed"] += 1
        s_in = tc - (t + 0.5 * dt)
        xc, yc, vxi, vyi = law.state(tc - t, x_n, y_n, vx_n, vy_n)
        vxo, vyo = law.velocity(s_in, vx1b, vz1b)
        thc = w * tc + ph
        sc, cc = math.sin(thc), math.cos(thc)
        ccx = cc if not self.phx else math.cos(thc + self.phx)
        row = [0.0, tc, thc, xc + self.x_offset[i], ay * sc if ok else yc, vxi, vyi, vxo, vyo,
               ax * w * ccx, ay * w * cc, 0.0, math.nan]
        if world.rotating:
            # pre-solve spin = post-solve spin minus the impulse's torque (r_c × J)_y / I, with the
            # lever r_c = r n (n = normalOnB points from the sphere to the plate); both carried
            # from t + dt/2 back to t_c by the exact flight decay e^{-k_r s_in}
            r, m, nrm = world.radius, world.mass, cp[7]
            sp1 = world.sphere_spin(i)
            dsp = SPIN_AXIS * m * r * (nrm[2] * jx - nrm[0] * jz) / world.inertia
            decay = math.exp(-world.kr * s_in)
            row += [(sp1 - dsp) * decay, sp1 * decay]
        self.record(i, row)
        self.last_impact_row[i] = row
        if abs(x_now) > world.settings.recenter_distance:
            shift = round(x_now / 8192.0) * 8192.0
            world.shift_sphere(i, shift)
            self.x_offset[i] += shift
        self.mode[i] = PENDING
        self.gen[i] += 1
        if self.scatter is not None:
            self.scatter.set(i, i)

    def contact_begins(self, i: int) -> None:
        """Sphere i is in contact at the step after its impact: the impact row gets
        ``contact=True`` and the sphere stays on the plate until a step without impulse."""
        row = self.last_impact_row[i]
        if row is not None:
            row[11] = 1.0
        self.mode[i] = CONTACT

    def leave(self, i: int, step_n: int, t: float, th: float, sn: float, cs: float) -> None:
        """Sphere i has no contact in the step starting at t (phase th = ωt + φ): after a
        contact interval this is its release, placed at t with the velocity carried from
        t + dt/2 to t and y = y_s(t); then it is in flight."""
        if self.mode[i] == CONTACT:
            world, dt = self.world, self.dt
            ax, ay, w = self.ax, self.ay, self.w
            x, yb, vx, vz = world.sphere_state(i)
            vx0, vz0 = self.law.velocity(-0.5 * dt, vx, vz)
            x0 = x - dt * vx
            csx = cs if not self.phx else math.cos(th + self.phx)
            row = [1.0, t, th, x0 + self.x_offset[i], ay * sn, vx0, ay * w * cs, vx0,
                   ay * w * cs, ax * w * csx, ay * w * cs, 0.0, math.nan]
            if world.rotating:
                sp0 = world.sphere_spin(i) * math.exp(world.kr * (0.5 * dt))
                row += [sp0, sp0]
            self.record(i, row)
        self.mode[i] = FLIGHT
        self.schedule(i, step_n)

    def contacts(self, now: dict[int, tuple], before: set[int], step_n: int, t: float,
                 th: float, sn: float, cs: float) -> set[int]:
        """Turn one step's solved contacts ``now`` ({sphere: contact point}) and the spheres in
        contact at the step before into events; returns the spheres in contact now."""
        mode, deep = self.mode, self.deep
        for i, cp in now.items():
            if cp[8] < deep or cp[7][2] > 0.0:
                self.count_deep(i, t, cp)
            if mode[i] == FLIGHT:
                self.impact(i, cp, t)
            elif mode[i] == PENDING:
                self.contact_begins(i)
        for i in before:
            if i not in now:
                self.leave(i, step_n, t, th, sn, cs)
        return set(now)

    # --- the plausibility monitor's own checks (what the table cannot show) -------------------
    def count_deep(self, i: int, t: float, cp: tuple) -> None:
        """A solved contact with the sphere centre below the plate box's mid-plane (depth beyond
        r + h) or a normal pushing the sphere down: Bullet is pushing it through the plate."""
        u = self.world.units
        self.monitor["counts"]["below_plate"] += 1
        self.monitor["first"].setdefault(
            "below_plate", f"particle {i}, step at t = {t * u.time!r} s: contact distance "
                           f"{cp[8] * u.length!r} m, normal z {cp[7][2]!r}")

    def check_final_states(self, t: float) -> None:
        """Count spheres whose state after the last step (time t [T]) is non-finite, or whose
        bottom lies more than r + h below the plate surface (h: plate half thickness)."""
        world, mon, u = self.world, self.monitor, self.world.units
        ys = self.ay * math.sin(self.w * t + self.ph)
        lim = world.radius + world.plate_half_thickness
        for i in range(world.n):
            x, yb, vx, vz = world.sphere_state(i)
            if not all(map(math.isfinite, (x, yb, vx, vz))):
                mon["counts"]["non_finite"] += 1
                mon["first"].setdefault("non_finite", f"particle {i}: state {(x, yb, vx, vz)} after "
                                        f"the last step (t = {t * u.time!r} s)")
            elif yb < ys - lim:
                mon["counts"]["below_plate"] += 1
                mon["first"].setdefault("below_plate", f"particle {i}: bottom {yb * u.length!r} m, "
                                        f"{(ys - yb) * u.length!r} m below the plate after the last step")

    # --- the loop ---------------------------------------------------------------------------
    def run(self, starts: pd.DataFrame, t_end: float | None, dt_si: float, max_steps: int | None,
            spins: np.ndarray | None) -> tuple[list, list[str], dict[str, Any]]:
        """Step until every sphere has its rows, t_end or the step cap; returns (rows,
        ended_by, counters)."""
        world, n = self.world, self.n
        n0, entries, watch_from = _entry_states(world, self.scene, starts, dt_si, spins)
        if self.scatter is not None:
            for i in range(n):
                self.scatter.set(i, i)
        n_entered = 0
        next_entry = entries[0][0] if entries else -1     # one int compare per step in the loop
        end_step = None if t_end is None else int(math.ceil(t_end / dt_si))
        cap = max_steps if max_steps is not None else int(math.ceil(100.0 / dt_si))
        last_step = n0 + cap if end_step is None else min(end_step, n0 + cap)

        dt, w, ph, ax, ay = self.dt, self.w, self.ph, self.ax, self.ay
        lag = world.settings.plate_velocity_lag
        cl, sl = math.cos(w * lag * dt), math.sin(w * lag * dt)
        axw, ayw = ax * w, ay * w
        dz = plate_velocity_offset(world)         # plate velocity v_s(t - lag dt) + dz
        dzx = plate_velocity_offset_x(world)      # the same for x (0 untilted)
        phx, wl = self.phx, w * lag * dt
        general = bool(phx) or dzx != 0.0         # elliptical drive or an offset in x
        force_drag = world.drag_coupling == "force" and world.k > 0
        nonlinear = world.flight.nonlinear
        rotating = world.rotating
        sin, cos = math.sin, math.cos
        drive_plate, step, solved_contacts = world.hot_calls()
        driven_step = world.driven_step()
        between = rotating or force_drag or nonlinear  # engine calls between plate driving and step
        heap, gen, mode, watched = self.heap, self.gen, self.mode, self.watched
        heap.extend(sorted((watch_from[i], 0, 0, i) for i in range(n)))
        heapq.heapify(heap)
        counters = self.counters
        in_contact_prev: set[int] = set()
        reason = 1 if self.n_done < n else 0
        step_n = n0 - 1
        t_loop = _time.perf_counter()
        for step_n in range(n0, last_step if reason else n0):
            if step_n == next_entry:
                while n_entered < len(entries) and entries[n_entered][0] == step_n:
                    world.set_sphere(entries[n_entered][1], *entries[n_entered][2])
                    n_entered += 1
                next_entry = entries[n_entered][0] if n_entered < len(entries) else -1
            t = step_n * dt
            th = w * t + ph
            sn, cs = sin(th), cos(th)
            cs_l = cs * cl + sn * sl       # cos(th - w lag dt)
            if general:
                xs, vxs = ax * sin(th + phx), axw * cos(th + phx - wl) + dzx
            else:
                xs, vxs = ax * sn, axw * cs_l
            if between:
                drive_plate(xs, ay * sn, vxs, ayw * cs_l + dz)
                if rotating:
                    world.upright(watched)
                if force_drag:
                    world.apply_force_drag()
                if nonlinear:
                    world.apply_nonlinear_drag()
                step()
            else:
                driven_step(xs, ay * sn, vxs, ayw * cs_l + dz)
            while heap and heap[0][0] <= step_n:
                _, gi, kind, i = heapq.heappop(heap)
                if gi != gen[i]:
                    continue
                if kind == 0:
                    watched.add(i)
                elif mode[i] == FLIGHT:
                    self.schedule(i, step_n)
            if not watched:
                continue
            counters["contact_queries"] += 1
            now = solved_contacts()
            if now or in_contact_prev:
                in_contact_prev = self.contacts(now, in_contact_prev, step_n, t, th, sn, cs)
                if self.n_done == n:
                    reason = 0
                    break
        counters["loop_s"] = _time.perf_counter() - t_loop
        counters["steps"] = step_n + 1 - n0
        self.check_final_states((step_n + 1) * dt)
        counters["monitor"] = self.monitor
        ends = [END_NAMES[0] if self.done[i] else END_NAMES[reason] for i in range(n)]
        return self.rows, ends, counters


def _run_world(world: BulletWorld, scene: Scene, starts: pd.DataFrame, n_bounces: int,
               t_end: float | None, skip: int, dt_si: float, max_steps: int | None,
               spins: np.ndarray | None = None, scatter: RestitutionScatter | None = None):
    """The fixed-stepping loop (:class:`_FixedRun`). Returns (data dict in SI, ended_by list,
    counters). ``spins``: initial spin per start [rad/s] (rotating sphere only); ``scatter``:
    per-impact restitution (None: constant e)."""
    rows, ends, counters = _FixedRun(world, scene, n_bounces, skip, scatter).run(starts, t_end, dt_si,
                                                                                max_steps, spins)
    u = world.units
    return rows_to_si(rows, scene, u, world.flight, world.rotating), ends, counters


# ---------------------------------------------------------------------------------------------
# event stepping: exact flights, one Bullet step exactly at each contact instant

#: penetration [L] given to a sphere placed at a predicted contact, so that Bullet's box-sphere
#: test reports the contact (distance <= 0); split impulse removes it without adding velocity
EVENT_PENETRATION = 1e-9


def _keep_row(rows: list, row: list, nev: int, skip: int, n_bounces: int) -> bool:
    """Record event ``row`` (the ``nev``-th of its sphere) unless it is in the skipped transient.

    True once the sphere is complete: its (n_bounces + 1)-th row only closed the previous row's
    flight and is dropped again.
    """
    if nev >= skip:
        rows.append(row)
        if len(rows) >= n_bounces + 1:
            rows.pop()
            return True
    return False


#: simulated seconds per sphere without t_end (event stepping)
EVENT_T_CAP = 100.0


class _EventRun:
    """The event-stepping loop (``stepping="event"``), one sphere after another in a
    single-sphere world (each on its own clock).

    Flights are exact (closed form, the same law Bullet integrates with the exact drag
    coupling); the contact instant t_c is the exact first root of the gap. At t_c one Bullet
    step resolves the impact (:meth:`impact_step`): the sphere is placed touching the plate
    (penetration ``EVENT_PENETRATION``), with a stored velocity that Bullet's gravity and
    damping turn into the exact incoming velocity, and the plate is given its exact state at
    t_c. Bullet's solver (restitution, friction) produces the rebound, read back as vx_out,
    vy_out. If the next exact flight would be shorter than dt, the impact row gets
    ``contact=True`` and the sphere stays in Bullet, stepped at dt (plate driven as in fixed
    stepping) until a step without impulse at which the plate pulls away (exact normal force
    < 0) (:meth:`contact_interval`): the release, placed at the exact instant N fell through 0
    (not before the contact began); the next contact is searched from where N rises through
    0 again.
    """

    def __init__(self, world: BulletWorld, scene: Scene, n_bounces: int, skip: int,
                 dt_si: float, max_steps: int | None, scatter: RestitutionScatter | None = None):
        u, p = world.units, scene.plate
        self.scatter = scatter          # per-impact restitution: set just before each impact step
        self.particle = 0               # start row of the sphere being run
        self.world, self.scene = world, scene
        self.n_bounces, self.skip, self.dt_si = n_bounces, skip, dt_si
        self.P = params_vector(scene)
        self.cap = max_steps if max_steps is not None else int(math.ceil(100.0 / dt_si))
        self.L, self.T, self.V = u.length, u.time, u.velocity
        self.ax, self.ay = p.ax / u.length, p.ay / u.length
        self.w, self.phx = p.omega * u.time, p.phase_x
        self.drive_plate, self.step, _ = world.hot_calls()
        gx, gn = gravity_components(scene.gravity, p.inclination)
        self.law_si = nlf.FlightLaw(gx, gn, scene.kdrag)          # exact flights between contacts [SI]
        self.gn_si = gn
        self.counters = {"unbracketed": 0, "steps": 0, "contact_queries": 0, "loop_s": 0.0,
                         "missed_contacts": 0, "presolve_error": 0.0}

    def impact_step(self, tc: float, vx1: float, vy1: float) -> tuple[list[float], float, float]:
        """One Bullet step at the exact contact instant tc [s] with incoming velocity (vx1,
        vy1) [m/s]: returns the impact row (x filled in by the caller) and Bullet's rebound
        (vx2, vy2) [L/T]."""
        world, counters = self.world, self.counters
        p = self.scene.plate
        ax, ay, w, V, dt = self.ax, self.ay, self.w, self.V, world.dt
        thc = p.omega * tc + p.phase
        sn, cs = math.sin(thc), math.cos(thc)
        snx, csx = (sn, cs) if not self.phx else (math.sin(thc + self.phx), math.cos(thc + self.phx))
        yc = ay * sn
        vsx, vsy = ax * w * csx, ay * w * cs
        # solver sees v_s(t_c): the plate's own gravity increment is added back
        self.drive_plate(ax * snx, yc, vsx - world.gx_bullet * dt, vsy + world.g_bullet * dt)
        vx1i, vy1i = vx1 / V, vy1 / V
        vxs, vzs = world.flight.velocity(-dt, vx1i, vy1i)          # Bullet's step turns it into v_in
        world.set_sphere(0, 0.0, yc - EVENT_PENETRATION, vxs, vzs)
        if self.scatter is not None:
            self.scatter.set(self.particle, 0)
        self.step()
        counters["steps"] += 1
        counters["contact_queries"] += 1
        cp = world.solved_contact()
        vx2, vy2 = world.sphere_velocity(0)
        if cp is None:
            counters["missed_contacts"] += 1
        else:
            jx, jz = world.velocity_change(cp)
            err = max(abs(vx2 - jx - vx1i), abs(vy2 - jz - vy1i)) / (max(ax, ay) * w or 1.0)
            counters["presolve_error"] = max(counters["presolve_error"], err)
        row = [0.0, tc / self.T, thc, math.nan, yc, vx1i, vy1i, vx2, vy2, vsx, vsy, 0.0, math.nan]
        return row, vx2, vy2

    def contact_interval(self, tc: float, x_base: float, t_stop: float
                         ) -> tuple[list[float], tuple[float, ...], float] | None:
        """Fixed steps at dt from the impact at tc [s] (sphere at x_base [L] then) until the
        release; returns (release row, flight state (t, x, y, vx, vy) [SI] after it, time from
        the release from which the next contact is searched [s]), or None at t_stop or the
        step cap."""
        world, counters, p = self.world, self.counters, self.scene.plate
        ax, ay, w, L, T, V = self.ax, self.ay, self.w, self.L, self.T, self.V
        dt, g, k, law = world.dt, world.g, world.k, world.flight
        omega, ph, phx = p.omega, p.phase, self.phx
        lag = world.settings.plate_velocity_lag
        dz = plate_velocity_offset(world)
        dzx = plate_velocity_offset_x(world)
        drive_plate, step = self.drive_plate, self.step
        tn = tc
        while True:
            tn += self.dt_si
            if tn >= t_stop or counters["steps"] >= self.cap:
                return None
            th = omega * tn + ph
            sn, cs = math.sin(th), math.cos(th)
            cs_l = math.cos(th - w * lag * dt)
            if phx or dzx:
                drive_plate(ax * math.sin(th + phx), ay * sn, ax * w * math.cos(th + phx - w * lag * dt) + dzx,
                            ay * w * cs_l + dz)
            else:
                drive_plate(ax * sn, ay * sn, ax * w * cs_l, ay * w * cs_l + dz)
            step()
            counters["steps"] += 1
            counters["contact_queries"] += 1
            # a release needs the plate to pull away (gap curvature > 0 for a particle
            # moving with it, i.e. normal force < 0 in the exact model) and no impulse
            if -g - k * ay * w * cs + ay * w * w * sn <= 0.0 or world.solved_contact() is not None:
                continue
            x_now, _, vx_now, vz_now = world.sphere_state(0)
            vx0 = law.velocity(-0.5 * dt, vx_now, vz_now)[0]
            x0 = x_now - dt * vx_now
            # The release (triggered by Bullet: a step without impulse while the exact N < 0)
            # is placed at the exact instant N fell through 0, at or before this step start
            # and not before the contact began (like impacts at the exact gap root); x, vx
            # are carried back to it with the drag law. The next contact is searched from
            # where N rises through 0 again (docs/bullet_vs_reference_C.md).
            th_fall, th_rise = release_phases(self.gn_si, self.scene.kdrag, p.ay, omega)
            back = (((omega * tn + ph) - th_fall) % (2.0 * math.pi)) / omega
            t_r = max(tn - back, tc)
            xb, _, vxb, _ = law.state((t_r - tn) / T, x0, 0.0, vx0, 0.0)
            th_r = omega * t_r + ph
            sn_r, cs_r = math.sin(th_r), math.cos(th_r)
            state = (t_r, (x_base + xb) * L, p.ay * sn_r, vxb * V, p.ay * omega * cs_r)
            s_from = ((th_rise - th_r) % (2.0 * math.pi)) / omega
            csx_r = cs_r if not phx else math.cos(th_r + phx)
            row = [1.0, t_r / T, th_r, x_base + xb, ay * sn_r, vxb, ay * w * cs_r, vxb,
                   ay * w * cs_r, ax * w * csx_r, ay * w * cs_r, 0.0, math.nan]
            return row, state, s_from

    def sphere(self, start, t_end: float | None) -> tuple[list[list[float]], str]:
        """Rows and end reason of one sphere from its start row (t, x, y, vx, vy) [SI]."""
        world, counters, p = self.world, self.counters, self.scene.plate
        L, V = self.L, self.V
        rows: list[list[float]] = []
        nev = 0
        t0 = float(start.t)
        t_stop = t0 + EVENT_T_CAP if t_end is None else float(t_end)
        t, x, y, vx, vy = t0, float(start.x), float(start.y), float(start.vx), float(start.vy)
        s_from = 0.0
        while True:
            s = next_contact(self.P, t, y, vy, p.omega, p.phase, t_stop - t, s_from)
            s_from = 0.0
            if not math.isfinite(s) or counters["steps"] >= self.cap:
                return rows, END_NAMES[1]
            tc = t + s
            xc, _, vx1, vy1 = self.law_si.state(s, x, y, vx, vy)
            row, vx2, vy2 = self.impact_step(tc, vx1, vy1)
            row[3] = xc / L
            full = _keep_row(rows, row, nev, self.skip, self.n_bounces)
            nev += 1
            if full:
                return rows, END_NAMES[0]
            t, x, y, vx, vy = tc, xc, row[4] * L, vx2 * V, vy2 * V
            if not math.isfinite(next_contact(self.P, t, y, vy, p.omega, p.phase, self.dt_si)):
                # flight of at least one step: park the sphere so that Bullet drops the pair
                world.park_sphere(0)
                continue
            row[11] = 1.0
            released = self.contact_interval(tc, xc / L, t_stop)
            if released is None:
                return rows, END_NAMES[1]
            row, (t, x, y, vx, vy), s_from = released
            full = _keep_row(rows, row, nev, self.skip, self.n_bounces)
            nev += 1
            world.park_sphere(0)
            if full:
                return rows, END_NAMES[0]

    def run(self, starts: pd.DataFrame, t_end: float | None) -> tuple[list, list[str], dict[str, Any]]:
        """Every sphere of ``starts``; returns (rows, ended_by, counters)."""
        world = self.world
        # Bullet refreshes a body's world inverse inertia only while stepping: until the first step
        # the sphere keeps the solid-sphere inertia of its creation (measured: a first-step impact
        # then removes 2/7 of the slip, like a rolling ball). One parked step makes it a mass point.
        world.park_sphere(0, collide=False)
        self.step()
        world.collide()
        t_loop = _time.perf_counter()
        rows_all, ends = [], []
        for i, start in enumerate(starts.itertuples(index=False)):
            self.particle = i
            rows, end = self.sphere(start, t_end)
            rows_all.append(rows)
            ends.append(end)
        self.counters["loop_s"] = _time.perf_counter() - t_loop
        return rows_all, ends, self.counters


def _run_event(world: BulletWorld, scene: Scene, starts: pd.DataFrame, n_bounces: int,
               t_end: float | None, skip: int, dt_si: float, max_steps: int | None,
               scatter: RestitutionScatter | None = None):
    """The event-stepping loop (:class:`_EventRun`); returns what :func:`_run_world` returns."""
    rows, ends, counters = _EventRun(world, scene, n_bounces, skip, dt_si, max_steps,
                                     scatter).run(starts, t_end)
    u = world.units
    return rows_to_si(rows, scene, u, world.flight, world.rotating), ends, counters
