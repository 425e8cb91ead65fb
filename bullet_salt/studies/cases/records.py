"""The hard-case suite's records: a case, its per-backend plans, a run, a check and its result.

Plain frozen dataclasses (a run is mutable: tests copy its table to break it); SI units, the
tolerances in the unit each check states (:class:`Check`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import pandas as pd

from ...params import Scene

__all__ = ["CheckFailed", "BackendPlan", "HardCase", "CaseRun", "CheckResult", "Check"]


class CheckFailed(AssertionError):
    """A check's structural condition does not hold (e.g. an expected event never happens)."""


@dataclass(frozen=True)
class BackendPlan:
    """How one backend runs a case: run length, backend options, tolerances per check."""
    backend: str
    enabled: bool = True
    reason: str = ""
    n_bounces: int = 200
    t_end: float | None = None
    skip: int | None = None
    options: dict[str, Any] = field(default_factory=dict)
    tol: dict[str, float] = field(default_factory=dict)
    max_wall_s: float = 120.0
    known_failures: dict[str, str] = field(default_factory=dict)  # check -> reason (a bug or limit)
    expect_refusal: str = ""     # the backend must refuse the setting (RefusedSetting); why, if so
    pending_wiring: str = ""     # the refusal needs a check not yet wired into the backend (why)


@dataclass(frozen=True)
class HardCase:
    """One named scene with its start, checks and per-backend plans."""
    name: str
    description: str
    physics: str
    scene: Scene
    start: dict[str, float]
    checks: tuple[str, ...]
    plans: dict[str, BackendPlan]


@dataclass
class CaseRun:
    """The result of running one case on one backend."""
    case: HardCase
    backend: str
    df: pd.DataFrame | None
    wall_s: float
    refusal: str | None = None   # the backend's RefusedSetting message when it refused the setting

    @property
    def scene(self) -> Scene:
        return self.case.scene

    @property
    def plan(self) -> BackendPlan:
        return self.case.plans[self.backend]


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one check: measured value, the limit it was held to, pass/fail, a note."""
    case: str
    backend: str
    check: str
    ok: bool
    measured: float
    limit: float
    unit: str
    detail: str


@dataclass(frozen=True)
class Check:
    """A named check: ``fn(run, tol) -> (measured, limit, detail)``; it fails when ``measured >
    limit`` or when it raises :class:`CheckFailed`. ``unit``: the tolerance's unit ("" if the
    check takes none)."""
    fn: Callable[[CaseRun, float | None], tuple[float, float, str]]
    unit: str   # unit of the tolerance; "" if the check takes none
    doc: str
