"""The sample plan of ``validate`` / ``reproduce`` (:class:`RunPlan`): quick, default and full."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from ..errors import InputError
from ..studies.plans import QuickFull
from .. import backends

__all__ = ["DEFAULT_ENGINES", "ENGINE_OPTIONS", "default_engines", "FidelityGrid", "RunPlan",
           "FULL_GRID", "PLANS"]

#: the engines ``validate`` / ``reproduce`` compare with the reference by default, in column
#: order; an engine whose optional extra is missing is left out with a note (:func:`default_engines`)
DEFAULT_ENGINES = ("bullet", "mujoco")
#: every engine's options in the study: fixed stepping at dt = 1e-5 s (both engines' default and
#: the dt of the single-impact targets, so the columns compare the engines at equal settings)
ENGINE_OPTIONS = {"bullet": {"dt": 1e-5}, "mujoco": {"dt": 1e-5}}


def default_engines() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(engines, notes): :data:`DEFAULT_ENGINES` that can run here, and for each one left out a
    note naming why (its optional extra, e.g. ``pip install 'bullet-salt[mujoco]'``)."""
    engines, notes = [], []
    for e in DEFAULT_ENGINES:
        try:
            backends.get(e)
        except InputError as exc:
            notes.append(f"no {e} column: {exc}")
            continue
        engines.append(e)
    return tuple(engines), tuple(notes)


@dataclass(frozen=True)
class FidelityGrid:
    """The single-impact grid (:func:`bullet_salt.studies.fidelity.impact_errors`): plate
    phases, relative normal approach speeds [Aω] and slip classes."""
    n_phases: int
    normal_speeds: tuple[float, ...]
    slips: tuple[str, ...]


@dataclass(frozen=True)
class RunPlan:
    """Sample sizes of one validation study.

    Every sample is one particle from a random drop, after ``skip`` transient events, cut to
    ``target_bounces`` resolved bounces (the paper's "200 simulated datasets"); a pilot
    reference run (``pilot_particles`` × ``pilot_events``) sizes the runs so that a sample
    holds ``event_margin`` (engines) or ``ref_event_margin`` (reference) times that many on
    average, within ``t_end_factor`` times the expected time. Each engine (``engines``:
    registered backends compared with the exact reference, run with ``engine_options``) runs
    ``engine_particles`` samples per particle kind in one batch; the reference runs
    ``ref_groups`` times as many (disjoint groups shaped like an engine's batch: the KS noise
    floor); ``spread_samples`` reference samples enter the sampling spread and the attractor
    check (each ``bounce_statistics`` call costs ~20 ms). ``fidelity``: the single-impact
    grid run on each engine (validate only). ``recurrence_events``: events of the one long
    reference run per particle kind whose exact recurrences the report examines
    (:func:`bullet_salt.recurrence.recurrence`).
    """
    target_bounces: int
    engine_particles: int
    ref_groups: int
    spread_samples: int
    skip: int
    event_margin: float
    ref_event_margin: float
    pilot_particles: int
    pilot_events: int
    t_end_factor: float
    fidelity: FidelityGrid
    recurrence_events: int = 20000
    engines: tuple[str, ...] = ("bullet",)
    engine_options: Mapping[str, Mapping[str, Any]] = field(
        default_factory=lambda: {k: dict(v) for k, v in ENGINE_OPTIONS.items()})

    def options(self, engine: str) -> dict[str, Any]:
        """The options an engine runs with (its defaults where the plan names none)."""
        return dict(self.engine_options.get(engine, {}))


#: the single-impact grid of the full and default plans: 12 phases x 3 normal speeds x 3 slips
FULL_GRID = FidelityGrid(12, (0.3, 1.0, 3.0), ("forward", "backward", "cap"))

#: --quick, the default and --full. ``full`` is the documented study (48 samples per engine);
#: ``default`` is the same study with half the engine samples, half the reference groups,
#: a quarter of the reference spread samples and reference runs 1.3x (not 2x) the needed length,
#: so that ``validate`` finishes in about two minutes in about 600 MB per process
#: (docs/results.md, "The default report and --full"); its KS noise floor is about sqrt(2)
#: times the full plan's, and the report states it per particle.
PLANS = QuickFull(
    full=RunPlan(target_bounces=200, engine_particles=48, ref_groups=40, spread_samples=1024, skip=100,
                 event_margin=1.1, ref_event_margin=2.0, pilot_particles=64, pilot_events=2000,
                 t_end_factor=3.0, fidelity=FULL_GRID),
    quick=RunPlan(target_bounces=30, engine_particles=4, ref_groups=8, spread_samples=32, skip=20,
                  event_margin=1.1, ref_event_margin=2.0, pilot_particles=8, pilot_events=300,
                  t_end_factor=3.0, fidelity=FidelityGrid(2, (1.0,), ("forward", "cap")),
                  recurrence_events=4000),
    default=RunPlan(target_bounces=200, engine_particles=24, ref_groups=20, spread_samples=256, skip=100,
                    event_margin=1.1, ref_event_margin=1.3, pilot_particles=64, pilot_events=2000,
                    t_end_factor=3.0, fidelity=FULL_GRID),
)
