"""The PyBullet backend object (:class:`BulletBackend`, the registry's ``BACKEND``): its options,
the checks and refusals before a run, one world per run, and the table with its attrs."""
from __future__ import annotations

import math
import time as _time
from dataclasses import asdict
from typing import Any

import numpy as np
import pandas as pd
import pybullet as pb

from ...errors import InputError, RefusedSetting
from ...params import Scene
from ...scatter import scatter_attrs
from ..base import (ROTATION_OPTIONS, Backend, Capabilities, Option, check_choice, check_flag,
                    check_reynolds_range, inertia_of, initial_spins)
from ..engine_limits import bullet_limits, refuse, transport_record
from ..stepping import RestitutionScatter, Units, monitor_counts, rotation_attrs, stepping_table
from ..stepping.grain import GRAIN_OPTIONS, grain_attrs, grain_inertia_factor, run_grains
from ..stepping.options import check_dt, common_options, max_steps_option
from .bed import BulletBed, check_bed, run_bed_fixed
from .event import run_event
from .fixed import run_fixed
from .limits import EVENT_REBOUND_TOLERANCE, accuracy_scene, check_accuracy, rebound_tolerance
from .settings import DEFAULT_DT, DRAG_COUPLINGS, STEPPINGS, BulletSettings, choose_units
from .shapes import GRAIN_SOLVER_ITERATIONS, BulletGrainWorld
from .world import BulletWorld

__all__ = ["BACKEND", "BulletBackend", "run"]


class BulletBackend(Backend):
    """The scene in PyBullet (the package docstring, :mod:`bullet_salt.backends.bullet`); every
    engine setting explicit.

    Options: ``dt`` physical time step [s] (<= 1/20 of the plate period); ``settings``
    :class:`BulletSettings` (default ``BulletSettings()``); ``drag_coupling`` "exact"
    (damping + scaled gravity, stable for any dt/τ) or "force" (explicit
    ``applyExternalForce``); ``max_steps`` safety cap on the number of steps (default: 100
    simulated seconds or t_end); ``stepping`` "fixed" (every step on the grid n dt) or "event"
    (exact flights, one Bullet step at each exact contact instant; :class:`~.event.EventRun`);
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
    capabilities = Capabilities(rotation=True, time_step=True, restitution_scatter=True, beds=True,
                                shapes=True)
    options = (
        *common_options(DEFAULT_DT, BulletSettings, DRAG_COUPLINGS, "Bullet"),
        max_steps_option(),
        Option("stepping", "fixed", check_choice("stepping", STEPPINGS), "'fixed' or 'event'"),
        *ROTATION_OPTIONS,
        Option("refuse_inaccurate", True, check_flag("refuse_inaccurate"),
               "refuse fixed stepping with dt > max_accurate_dt(scene) (False: measure the refused region)"),
        *GRAIN_OPTIONS,
    )

    def run(self, scene: Scene, starts: pd.DataFrame, n_bounces: int, t_end: float | None,
            skip: int, *, dt: float, settings: BulletSettings | None, drag_coupling: str,
            max_steps: int | None, stepping: str, rotation: bool, inertia_factor: float,
            initial_spin, refuse_inaccurate: bool, motion: str = "planar", tilt: float = 0.0,
            seed: int = 0) -> pd.DataFrame:
        """Run the batch in one Bullet world (the contract: :class:`Backend`)."""
        dt = check_dt(scene, dt)
        refuse("bullet", bullet_limits(scene, dt))     # values Bullet would clamp (engine_limits)
        if not scene.particle.is_sphere:
            return self.run_grains(scene, starts, n_bounces, t_end, skip, dt, settings, drag_coupling,
                                   max_steps, stepping, rotation, initial_spin, refuse_inaccurate,
                                   motion, tilt, seed)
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
        if scene.bed is not None:
            check_bed(scene, stepping, rotation)
        if stepping == "fixed" and drag_coupling == "exact" and refuse_inaccurate:
            check_accuracy(accuracy_scene(scene), dt)
        settings = BulletSettings() if settings is None else settings
        return _run(scene, starts, n_bounces, t_end, skip, dt, settings, drag_coupling, max_steps,
                    stepping, rotation, c, spins, seed)


    def run_grains(self, scene: Scene, starts: pd.DataFrame, n_bounces, t_end, skip: int, dt: float,
                   settings, drag_coupling: str, max_steps, stepping: str, rotation: bool,
                   initial_spin, refuse_inaccurate: bool, motion: str, tilt: float,
                   seed: int) -> pd.DataFrame:
        """Grains that are not spheres (:mod:`.shapes`): fixed stepping, the exact drag coupling,
        Stokes drag, no restitution scatter (each refused otherwise, before the run); they
        always rotate (``rotation`` needs no setting; the spin is the planar one). Without
        ``settings`` the solver runs :data:`~.shapes.GRAIN_SOLVER_ITERATIONS` iterations."""
        q = scene.particle
        if q.shape == "ellipsoid":
            raise RefusedSetting("PyBullet has no ellipsoid: as the convex hull of points on it, its "
                                 "impacts err by 0.6-4 % of the impact speed (faceted lever and normal; "
                                 "2e-4 for boxes, capsules, clumps and polyhedral meshes; docs/grains.md); "
                                 "use the mujoco backend (a native ellipsoid) or a capsule")
        for bad, why in ((stepping != "fixed", "stepping='event' (its flights are a sphere's)"),
                         (drag_coupling != "exact", "drag_coupling='force'"),
                         (scene.drag and scene.fluid.nonlinear, "Schiller-Naumann drag"),
                         (q.restitution_spread > 0.0, "Particle.restitution_spread > 0")):
            if bad:
                raise RefusedSetting(f"a {q.shape!r} grain runs with fixed stepping, the exact drag "
                                     f"coupling, Stokes drag and a constant e only, not {why}; use the "
                                     f"default setting (docs/grains.md)")
        if stepping == "fixed" and refuse_inaccurate:
            check_accuracy(scene, dt)
        settings = BulletSettings(solver_iterations=GRAIN_SOLVER_ITERATIONS) if settings is None else settings
        spins = initial_spins(starts, len(starts), initial_spin, True)
        units = choose_units(scene, dt, settings)
        t_wall = _time.perf_counter()
        world = BulletGrainWorld(scene, len(starts), dt, settings, units, drag_coupling, motion, tilt)
        try:
            data, ends, counters, finals = run_grains(
                world, scene, starts, math.inf if n_bounces is None else n_bounces, t_end, skip, dt,
                max_steps, spins)
        finally:
            world.close()
        c = grain_inertia_factor(q.grain)
        attrs = {
            "solver": {"name": "bullet", "pybullet_api": int(pb.getAPIVersion()), "dt": dt,
                       "drag_coupling": drag_coupling, "stepping": stepping,
                       "settings": settings.to_dict(), "units": asdict(units),
                       "angular_damping": world.angular_damping, "plate_damping": world.plate_damping,
                       "plate_half_thickness": world.plate_half_thickness},
            "ended_by": ends, "final_state": finals, "unbracketed_impacts": counters["unbracketed"],
            "steps": counters["steps"], "contact_queries": counters["contact_queries"],
            "loop_time_s": counters["loop_s"],
            "rotation": rotation_attrs(True, c),
            # the fixed-step transport rule (engine_limits.transport_error) is the sphere's: not
            # stated for grains (docs/grains.md)
            "transport_error": None,
            "grain": grain_attrs(q, motion, tilt, engine_shape=world.engine_shape),
            "restitution_scatter": scatter_attrs(0.0, seed),
            "monitor": _monitor_attrs(scene, dt, "fixed", units, world, counters),
            "wall_time_s": _time.perf_counter() - t_wall,
        }
        return stepping_table(data, attrs, True)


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
    if scene.bed is not None:        # a bed of grains (docs/beds.md): one world, the shared bed run
        world = BulletBed(scene, dt, settings, units, drag_coupling)
    else:
        world = BulletWorld(scene, n if stepping == "fixed" else 1, dt, settings, units, drag_coupling, c,
                            damp_plate=(stepping == "fixed"))
    spread = scene.particle.restitution_spread
    scatter = RestitutionScatter(scene, seed, n, world) if spread > 0.0 else None
    bed = None
    try:
        if scene.bed is not None:
            *out, bed = run_bed_fixed(world, scene, n_bounces, t_end, skip, dt, max_steps, seed)
        elif stepping == "fixed":
            out = run_fixed(world, scene, starts, n_bounces, t_end, skip, dt, max_steps,
                            spins if rotation else None, scatter)
        else:
            out = run_event(world, scene, starts, n_bounces, t_end, skip, dt, max_steps, scatter)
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
        "rotation": rotation_attrs(rotation, c),
        "restitution_scatter": scatter_attrs(spread, seed),
        "transport_error": transport_record(scene, dt) if stepping == "fixed" else None,
        "monitor": _monitor_attrs(scene, dt, stepping, units, world, counters),
        "wall_time_s": _time.perf_counter() - t_wall,
    }
    if bed is not None:
        attrs["bed"] = bed
    return stepping_table(data, attrs, rotation)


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
