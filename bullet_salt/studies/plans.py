"""The sizes every study comes in: ``full`` (the documented numbers), ``quick`` (smoke tests
and CI; too small for conclusions) and, for the studies a command runs by default in reduced
form, ``default`` (what ``validate`` and ``reproduce`` run without ``--quick`` or ``--full``:
smaller samples whose statistical power the report states). Each study keeps its own typed
plan (the report's :class:`bullet_salt.report.plan.RunPlan`, the bench's
:class:`bullet_salt.studies.bench.Plan`, the rotation study's
:class:`bullet_salt.studies.rotation.RotationPlan`, the calibration's
:class:`bullet_salt.studies.calibrate.FitSettings`) and offers them as one ``QuickFull``, which
is what ``--quick`` / ``--full`` select from.

:func:`bare_step_seconds` measures the machine's speed the way the documented timings quote it
(PyBullet's bare step of one sphere), so that a command can turn a plan into an estimate of its
wall time on this machine today.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Generic, TypeVar
import statistics

from ..errors import InputError

__all__ = ["QuickFull", "SIZES", "bare_step_seconds", "check_size"]

P = TypeVar("P")

#: the plan sizes, smallest first
SIZES = ("quick", "default", "full")


def check_size(size: str) -> str:
    """``size`` if it is one of :data:`SIZES`, else a ValueError naming them."""
    if size not in SIZES:
        raise InputError(f"plan size must be one of {', '.join(SIZES)}, got {size!r}")
    return size


@dataclass(frozen=True)
class QuickFull(Generic[P]):
    """A study's full and quick plans, and optionally a reduced ``default`` (None: the
    default is the full plan). :meth:`pick` is what ``--quick`` chooses, :meth:`size` what
    ``--quick`` / ``--full`` / neither choose."""
    full: P
    quick: P
    default: P | None = None

    def pick(self, quick: bool) -> P:
        return self.quick if quick else self.full

    def size(self, size: str) -> P:
        """The plan of ``size`` (one of :data:`SIZES`)."""
        check_size(size)
        if size == "default":
            return self.full if self.default is None else self.default
        return self.quick if size == "quick" else self.full


def bare_step_seconds(n_steps: int = 20000, repeats: int = 3) -> float:
    """Seconds per ``stepSimulation`` of a PyBullet world holding one sphere and a plate box,
    both falling freely (no contact) at dt = 1e-5 s, median of ``repeats`` (about 0.1 s in all):
    the machine's speed in the unit the documented timings quote, the bare step of
    ``scripts/bench_bullet.py`` (docs/results.md)."""

    # lazy: pybullet prints its build banner on import; only the measurement needs it
    import pybullet as pb
    cid = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0, 0, -9.81, physicsClientId=cid)
        pb.setPhysicsEngineParameter(fixedTimeStep=1e-5, numSolverIterations=10,
                                     deterministicOverlappingPairs=1, physicsClientId=cid)
        box = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.05, 0.05, 0.005], physicsClientId=cid)
        pb.createMultiBody(1.0, box, basePosition=[0, 0, 0], useMaximalCoordinates=True, physicsClientId=cid)
        ball = pb.createCollisionShape(pb.GEOM_SPHERE, radius=0.001, physicsClientId=cid)
        pb.createMultiBody(1e-5, ball, basePosition=[0, 0, 1.0], useMaximalCoordinates=True, physicsClientId=cid)
        step = pb.stepSimulation
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(n_steps):
                step(physicsClientId=cid)
            times.append((time.perf_counter() - t0) / n_steps)
        return statistics.median(times)
    finally:
        pb.disconnect(cid)
