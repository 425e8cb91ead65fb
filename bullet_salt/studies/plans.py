"""The two sizes every study comes in: ``full`` (the documented numbers) and ``quick`` (smoke
tests and CI; too small for conclusions). Each study keeps its own typed plan (the report's
:class:`bullet_salt.report.plan.RunPlan`, the bench's :class:`bullet_salt.studies.bench.Plan`,
the rotation study's :class:`bullet_salt.studies.rotation.RotationPlan`, the calibration's
:class:`bullet_salt.studies.calibrate.FitSettings`) and offers the pair as one ``QuickFull``,
which is what ``--quick`` selects from."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, TypeVar

P = TypeVar("P")


@dataclass(frozen=True)
class QuickFull(Generic[P]):
    """A study's full and quick plans; :meth:`pick` is what ``--quick`` chooses."""
    full: P
    quick: P

    def pick(self, quick: bool) -> P:
        return self.quick if quick else self.full
