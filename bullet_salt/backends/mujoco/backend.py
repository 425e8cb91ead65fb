"""The MuJoCo backend object (:class:`MujocoBackend`, the registry's ``BACKEND``): its options,
the checks and refusals before a run, one model per run, and the table with its attrs."""
from __future__ import annotations

import math
import time as _time
from dataclasses import asdict

import mujoco
import numpy as np
import pandas as pd

from ...errors import ImplausibleResult, RefusedSetting
from ...params import Scene
from ..base import (ROTATION_OPTIONS, Backend, Capabilities, Option, check_flag, inertia_of,
                    initial_spins, refuse_departures)
from ..engine_limits import mujoco_limits, refuse, transport_record
from ..stepping import rotation_attrs, stepping_table
from ..stepping.grain import GRAIN_OPTIONS, grain_attrs, grain_inertia_factor
from ..stepping.grain import run_grains as run_grain_recorder
from ..stepping.options import check_dt, common_options, max_steps_option
from .adapter import run_fixed
from .bed import MujocoBed, check_bed, run_bed_fixed
from .limits import check_setting, rebound_tolerance
from .settings import DEFAULT_DT, DRAG_COUPLINGS, SUPPORTED_DEPARTURES, MujocoSettings, choose_units
from .shapes import MujocoGrainWorld
from .world import MujocoWorld

__all__ = ["BACKEND", "MujocoBackend", "run"]


class MujocoBackend(Backend):
    """The scene in MuJoCo (the package docstring, :mod:`bullet_salt.backends.mujoco`); every
    engine setting explicit.

    Options: ``dt`` physical time step [s] (<= 1/20 of the plate period); ``settings``
    :class:`MujocoSettings` (default ``MujocoSettings()``); ``drag_coupling`` "exact"
    (explicit joint damping with the exact-discrete coefficient and scaled gravity: exact
    flight for any dt/τ) or "viscosity" (MuJoCo's fluid model, explicit; both refused for
    k dt > ``settings.max_kdt``); ``friction_correction``: Coulomb sliding through the friction
    rows' reference (True) or MuJoCo's uncorrected cone (False); ``max_steps``: safety cap on
    the number of steps (default: 100 simulated seconds or t_end); ``rotation``: a rotating
    sphere with I = c m r² (c = ``inertia_factor``) on a hinge, rotational Stokes drag coupled
    like the linear drag, columns ``spin_in``, ``spin_out`` [rad/s] (clockwise positive as the
    reference; :data:`SPIN_AXIS`); ``initial_spin`` [rad/s]: scalar or per particle (a
    ``spin`` column of the starts wins). No restitution scatter (``simulate`` refuses a scene
    with ``restitution_spread`` > 0 here).
    """
    name = "mujoco"
    extra = "mujoco"
    capabilities = Capabilities(rotation=True, time_step=True, beds=True, shapes=True)
    options = (
        *common_options(DEFAULT_DT, MujocoSettings, DRAG_COUPLINGS, "MuJoCo"),
        Option("friction_correction", True, check_flag("friction_correction"),
               "Coulomb sliding through the friction rows (False: MuJoCo's raw cone)"),
        max_steps_option(),
        *ROTATION_OPTIONS,
        *GRAIN_OPTIONS,
    )

    def run(self, scene: Scene, starts: pd.DataFrame, n_bounces: int | None, t_end: float | None,
            skip: int, *, dt: float, settings: MujocoSettings | None, drag_coupling: str,
            friction_correction: bool, max_steps: int | None, rotation: bool,
            inertia_factor: float, initial_spin, seed: int = 0, motion: str = "planar",
            tilt: float = 0.0) -> pd.DataFrame:
        """Run the batch in one MuJoCo model (the contract: :class:`Backend`); ``seed`` draws a
        bed's packing (``Scene.bed``); a grain that is not a sphere runs in :func:`run_grains`."""
        dt = check_dt(scene, dt)
        settings = MujocoSettings() if settings is None else settings
        if not scene.particle.is_sphere:
            return run_grains(scene, starts, n_bounces, t_end, skip, dt, settings, drag_coupling,
                              friction_correction, max_steps, initial_spin, motion, tilt)
        c = inertia_of(rotation, inertia_factor)
        refuse_departures(scene, "mujoco", SUPPORTED_DEPARTURES,
                          "this backend models the paper's plate only (level plate, straight "
                          "stroke, Stokes drag)",
                          "use the reference or the bullet backend, or the parameter at its default")
        check_setting(scene, dt, drag_coupling, settings, friction_correction, c)
        # values MuJoCo would clamp (engine_limits: mjMINMU, the solimp range, impratio)
        refuse("mujoco", mujoco_limits(scene, dt, friction_correction, settings.solimp, settings.impratio))
        if scene.bed is not None:
            check_bed(scene, rotation)
        spins = initial_spins(starts, len(starts), initial_spin, rotation)
        return _run(scene, starts, n_bounces, t_end, skip, dt, settings, drag_coupling,
                    friction_correction, max_steps, rotation, c, spins, seed)


#: the registry's object (``bullet_salt.backends.get("mujoco")``)
BACKEND = MujocoBackend()


def run(scene: Scene, starts: pd.DataFrame, n_bounces: int, t_end: float | None, skip: int,
        **options) -> pd.DataFrame:
    """:meth:`MujocoBackend.run` with ``options`` checked (the module-level contract)."""
    return BACKEND.run(scene, starts, n_bounces, t_end, skip, **BACKEND.check_options(options))


def _run(scene: Scene, starts: pd.DataFrame, n_bounces: int | None, t_end: float | None, skip: int,
         dt: float, settings: MujocoSettings, drag_coupling: str, friction_correction: bool,
         max_steps: int | None, rotation: bool, c: float, spins: np.ndarray, seed: int = 0) -> pd.DataFrame:
    """One model for the batch; the event table with its attrs. Rows are lists that grow as
    events come; ``n_bounces=None`` (no cap) runs to ``t_end``."""
    if n_bounces is None:
        n_bounces = math.inf
    units = choose_units(scene, dt, settings)
    t_wall = _time.perf_counter()
    bed = None
    if scene.bed is not None:        # a bed of grains (docs/beds.md): one plate, the shared bed run
        world = MujocoBed(scene, dt, settings, units, drag_coupling, bool(friction_correction))
        data, ends, counters, bed = run_bed_fixed(world, scene, n_bounces, t_end, skip, dt, max_steps, seed)
    else:
        world = MujocoWorld(scene, len(starts), dt, settings, units, drag_coupling, c,
                            friction_correction=bool(friction_correction))
        data, ends, counters = run_fixed(world, scene, starts, n_bounces, t_end, skip, dt, max_steps,
                                          spins if rotation else None)
    _check_warnings(world.data)
    attrs = {
        "solver": solver_attrs(world, dt, drag_coupling, friction_correction, settings, units),
        "ended_by": ends,
        "unbracketed_impacts": counters["unbracketed"],
        "steps": counters["steps"],
        "contact_steps": counters["contact_steps"],
        "friction_corrections": counters["corrections"],
        "loop_time_s": counters["loop_s"],
        "rotation": rotation_attrs(rotation, c),
        "transport_error": transport_record(scene, dt),
        "monitor": {"counts": {}, "first": {}, "rebound_tolerance": rebound_tolerance(scene, dt, settings),
                    "depth_allowance": settings.plate_half_thickness * units.length},
        "wall_time_s": _time.perf_counter() - t_wall,
    }
    if bed is not None:
        attrs["monitor"].update(counters["monitor"])
        attrs["bed"] = bed
    return stepping_table(data, attrs, rotation)


#: MuJoCo warnings after which the run is not the scene's: a state reset to the model's qpos0
#: (bad position, velocity or acceleration) or a full constraint / contact arena (contacts
#: dropped); docs/engine_limits.md, "after-run"
_FATAL_WARNINGS = ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC", "mjWARN_CNSTRFULL",
                   "mjWARN_CONTACTFULL")


def _check_warnings(data) -> None:
    """Raise ImplausibleResult if MuJoCo reset the state or dropped contacts during the run."""
    hits = {w: int(data.warning[int(getattr(mujoco.mjtWarning, w))].number) for w in _FATAL_WARNINGS}
    hits = {w: n for w, n in hits.items() if n}
    if hits:
        raise ImplausibleResult("MuJoCo warned during the run (" + ", ".join(f"{w} x{n}" for w, n in hits.items())
                                + "): it reset the state or dropped contacts, so the table is not the "
                                "scene's; use a smaller dt or fewer spheres per model")


def solver_attrs(world, dt: float, drag_coupling: str, friction_correction: bool,
                 settings: MujocoSettings, units) -> dict:
    """``attrs["solver"]`` of a MuJoCo table: every engine setting that changes physics."""
    return {"name": "mujoco", "mujoco_version": mujoco.__version__, "dt": dt,
            "drag_coupling": drag_coupling, "friction_correction": bool(friction_correction),
            "settings": settings.to_dict(), "units": asdict(units),
            "damping": world.damping, "angular_damping": world.angular_damping,
            "gravity_model": world.g_model * units.acceleration}


def run_grains(scene: Scene, starts: pd.DataFrame, n_bounces, t_end, skip: int, dt: float,
               settings: MujocoSettings, drag_coupling: str, friction_correction: bool, max_steps,
               initial_spin, motion: str, tilt: float) -> pd.DataFrame:
    """Grains that are not spheres (:mod:`.shapes`): the exact drag coupling; the friction
    correction is the planar contacts' Coulomb solve (:func:`~.shapes.correct_grain_friction`;
    refused in 3-D); the paper's plate only, as for spheres (each refused before the run)."""
    q = scene.particle
    if friction_correction and motion != "planar":
        raise RefusedSetting(f"friction_correction=True for a {q.shape!r} grain is the planar "
                             f"contacts' Coulomb solve (mujoco/shapes.py); in 3-D MuJoCo's own elliptic "
                             f"cone errs by up to 8 % of the impact speed in sliding impacts "
                             f"(docs/grains.md); use motion='planar', friction_correction=False to "
                             f"accept that, or the bullet backend")
    if drag_coupling != "exact":
        raise RefusedSetting(f"a {q.shape!r} grain runs with drag_coupling='exact' only; use the default")
    refuse_departures(scene, "mujoco", SUPPORTED_DEPARTURES,
                      "this backend models the paper's plate only (level plate, straight "
                      "stroke, Stokes drag)",
                      "use the bullet backend, or the parameter at its default")
    check_setting(scene, dt, drag_coupling, settings, False, grain_inertia_factor(q.grain))
    # values MuJoCo would clamp (engine_limits: mjMINMU, the solimp range, impratio), as for spheres
    refuse("mujoco", mujoco_limits(scene, dt, friction_correction, settings.solimp, settings.impratio))
    spins = initial_spins(starts, len(starts), initial_spin, True)
    units = choose_units(scene, dt, settings)
    t_wall = _time.perf_counter()
    world = MujocoGrainWorld(scene, len(starts), dt, settings, units, motion, tilt, friction_correction)
    data, ends, counters, finals = run_grain_recorder(
        world, scene, starts, math.inf if n_bounces is None else n_bounces, t_end, skip, dt, max_steps,
        spins)
    _check_warnings(world.data)
    c = grain_inertia_factor(q.grain)
    attrs = {
        "solver": solver_attrs(world, dt, drag_coupling, friction_correction, settings, units),
        "ended_by": ends, "final_state": finals, "unbracketed_impacts": counters["unbracketed"],
        "steps": counters["steps"], "contact_steps": counters["contact_queries"],
        "friction_corrections": world.corrections,
        "loop_time_s": counters["loop_s"],
        "rotation": rotation_attrs(True, c),
        # the fixed-step transport rule (engine_limits.transport_error) is the sphere's: not
        # stated for grains (docs/grains.md)
        "transport_error": None,
        "grain": grain_attrs(q, motion, tilt, engine_shape=", ".join(
            sorted({p.kind if p.kind != "hull" else "mesh" for p in q.grain.parts}))),
        # the in-loop counts: contacts deeper than the plate's half thickness (MujocoGrainWorld)
        "monitor": {**counters["monitor"], "rebound_tolerance": rebound_tolerance(scene, dt, settings),
                    "depth_allowance": settings.plate_half_thickness * units.length},
        "wall_time_s": _time.perf_counter() - t_wall,
    }
    return stepping_table(data, attrs, True)
