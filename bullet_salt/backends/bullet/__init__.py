"""PyBullet backend: the paper's mass-point scene in Bullet's rigid-body solver (DIRECT mode).

One concept per module: :mod:`.settings` (``BulletSettings``, units, plate depth),
:mod:`.limits` (the accuracy rule and refusal, the stated tolerances), :mod:`.world`
(``BulletWorld``: the engine wrapper), :mod:`.fixed` (fixed stepping: the recorder's adapter
``BulletStepping``, the plate velocity offsets, the shared recorder over the world),
:mod:`.event` (event stepping), :mod:`.bed` (a bed of colliding grains, ``BulletBed``;
docs/beds.md), :mod:`.probes` (free flight, still-plate stepping),
:mod:`.backend` (``BulletBackend``: options, checks, attrs). Every public name is importable
from here.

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

from ..stepping import END_NAMES, RestitutionScatter, Units, impact_error_bound, monitor_counts
from .backend import BACKEND, BulletBackend, run
from .bed import WALL_HEIGHT, BulletBed, check_bed, run_bed_fixed
from .event import EVENT_PENETRATION, EVENT_T_CAP, EventRun, run_event
from .fixed import BulletStepping, plate_velocity_offset, plate_velocity_offset_x, run_fixed
from .limits import (DRAG_EXCESS, EVENT_REBOUND_TOLERANCE, accuracy_scene, accuracy_target, check_accuracy,
                     max_accurate_dt, rebound_tolerance)
from .probes import free_flight, still_plate_steps
from .settings import (DEFAULT_DT, DRAG_COUPLINGS, QUAT, SPIN_AXIS, STEPPINGS, ZERO3, BulletSettings,
                       choose_units, plate_half_thickness)
from .shapes import GRAIN_SOLVER_ITERATIONS, BulletGrainWorld
from .world import PARK_HEIGHT, BulletWorld

__all__ = ["BACKEND", "DEFAULT_DT", "DRAG_COUPLINGS", "DRAG_EXCESS", "END_NAMES",
           "EVENT_PENETRATION", "EVENT_REBOUND_TOLERANCE", "EVENT_T_CAP", "PARK_HEIGHT", "QUAT",
           "SPIN_AXIS", "STEPPINGS", "WALL_HEIGHT", "ZERO3", "BulletBackend", "BulletBed", "BulletSettings", "BulletStepping",
           "BulletGrainWorld", "BulletWorld", "EventRun", "GRAIN_SOLVER_ITERATIONS", "RestitutionScatter", "Units",
           "accuracy_scene", "accuracy_target", "check_accuracy", "check_bed", "choose_units", "free_flight",
           "impact_error_bound", "max_accurate_dt", "monitor_counts", "plate_half_thickness",
           "plate_velocity_offset", "plate_velocity_offset_x", "rebound_tolerance", "run",
           "run_bed_fixed", "run_event", "run_fixed", "still_plate_steps"]
