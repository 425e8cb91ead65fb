"""The record of one validation study (:class:`Study`): what :func:`bullet_salt.report.study.run_study`
measured, read by the comparisons, figures, verdicts and HTML sections."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..params import Scene
from ..stats import Resolution
from .markup import Section
from .plan import RunPlan
from .tasks import Analysis

__all__ = ["REFERENCE", "Pilot", "ParticleResults", "Study"]

#: the backend every engine is compared with
REFERENCE = "reference"


@dataclass(frozen=True)
class Pilot:
    """Sample sizing of one particle kind from its pilot run: events per engine and reference
    sample, the resolved share of events, the mean time per event [s] and the stop times [s]."""
    n_events: int
    n_events_reference: int
    resolved_share: float
    time_per_event_s: float
    t_end_s: float
    t_end_reference_s: float


@dataclass
class ParticleResults:
    """One particle kind: the :class:`Analysis` per backend (the reference first), the
    single-impact fidelity per engine (validate only) and the recurrence digest of one long
    reference run (``recurrence_long``, :class:`RecurrenceTask`)."""
    backends: dict[str, Analysis]
    fidelity: dict[str, dict[str, Any]] = field(default_factory=dict)
    recurrence_long: dict[str, Any] | None = None

    def __getitem__(self, backend: str) -> Analysis:
        return self.backends[backend]


@dataclass
class Study:
    """Everything one ``validate`` / ``reproduce`` run measured (see :func:`run_study`)."""
    scene_path: str
    quick: bool
    seed: int
    workers: int
    plan: RunPlan
    resolution: Resolution
    pilots: dict[str, Pilot]
    scenes: dict[str, Scene]
    particles: dict[str, ParticleResults]
    sections: list[Section]
    walls: dict[str, Any]
    ks: list[dict[str, Any]] = field(default_factory=list)
    reported: list[dict[str, Any]] = field(default_factory=list)
    #: what counts as a bounce in every statistic (:data:`bullet_salt.stats.DEFINITIONS`)
    definition: str = "flight"
    #: the paper's numbers against the reference under every definition (compare.reported_by_definition)
    reported_by_definition: list[dict[str, Any]] = field(default_factory=list)
    #: one line per default engine left out of the study and why (report.plan.default_engines)
    notes: list[str] = field(default_factory=list)
    #: the plan size (studies.plans.SIZES): quick, default or full
    size: str = "full"

    @property
    def engines(self) -> tuple[str, ...]:
        """The backends compared with the reference."""
        return self.plan.engines

    @property
    def backends(self) -> tuple[str, ...]:
        """The reference, then the engines."""
        return (REFERENCE,) + self.plan.engines
