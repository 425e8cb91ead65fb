"""Sweep tasks: one per distinct (scene, backend, options, seed, run length), identified by a
content hash (:func:`task_id`); the records that travel to and from the workers
(:class:`Task`, :class:`TaskResult`)."""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

import bullet_salt  # the version at call time: a changed version changes every id

from .spec import Sweep, apply_point

__all__ = ["RESULT_TIMINGS", "TASK_FORMAT", "Task", "TaskResult", "make_tasks", "task_id"]

#: Version of the task payload; part of every task id.
TASK_FORMAT = 1


def task_id(payload: dict[str, Any]) -> str:
    """Stable content hash (16 hex digits) of a task payload (canonical JSON, sorted keys) and
    of the bullet-salt version, so a release whose backends compute differently never reuses
    an older release's tables."""
    text = json.dumps({"format": TASK_FORMAT, "version": bullet_salt.__version__, **payload}, sort_keys=True,
                      separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Task:
    """One sweep task. ``id``: content hash of ``payload`` (:func:`task_id`); ``payload``: what
    is simulated and hashed, plain JSON data (scene dict, backend, options, seed, n_bounces,
    n_particles, skip, t_end); ``points``: {grid: the point's nominal parameter values} of
    every grid that shares this task; ``definition``: the bounce definition of its summary
    statistics (not part of the payload: the table does not depend on it)."""
    id: str
    payload: dict[str, Any]
    points: dict[str, dict[str, Any]] = field(default_factory=dict)
    definition: str = "flight"

    def to_dict(self) -> dict[str, Any]:
        """Plain data (stored with the task's table)."""
        return {"id": self.id, "payload": self.payload, "points": self.points, "definition": self.definition}


#: what a task result reports besides its table: (key, meaning)
RESULT_TIMINGS = ("id", "ok", "sim_s", "sim_cpu_s", "backend_s", "kernel_s", "task_s", "pid", "chunk",
                  "start", "end", "error")


@dataclass
class TaskResult:
    """What running a :class:`Task` gives. ``ok``; the summary row (:func:`summary_row`); the
    table as Parquet bytes (None when the worker wrote the file itself: ``written``); or the
    ``error`` and its ``traceback``. Times [s]: ``sim_s`` (the ``simulate`` call;
    ``sim_cpu_s`` its CPU time), ``backend_s`` (the backend's own ``wall_time_s``),
    ``kernel_s`` (the reference's time inside its kernel, ``kernel_time_s``; None otherwise),
    ``task_s`` (the whole task up to writing the file); ``start``/``end`` epoch seconds,
    ``pid`` of the worker, ``chunk`` size of the pool call that ran it."""
    id: str
    ok: bool = False
    summary: dict[str, Any] | None = None
    table: bytes | None = None
    written: bool = False
    error: str | None = None
    traceback: str | None = None
    sim_s: float | None = None
    sim_cpu_s: float | None = None
    backend_s: float | None = None
    kernel_s: float | None = None
    task_s: float | None = None
    pid: int | None = None
    chunk: int | None = None
    start: float | None = None
    end: float | None = None

    def timings(self) -> dict[str, Any]:
        """The result without its table and summary (``run_sweep``'s ``results``)."""
        return {k: getattr(self, k) for k in RESULT_TIMINGS}


def make_tasks(sweep: Sweep) -> list[Task]:
    """One :class:`Task` per distinct (scene, backend, options, seed, ...); grids sharing a
    point share it."""
    tasks: dict[str, Task] = {}
    for grid, points in sweep.grids.items():
        for point in points:
            scene = apply_point(sweep.base, point).to_dict()
            for backend in sweep.backends:
                for seed in sweep.seeds:
                    payload = {"scene": scene, "backend": backend, "options": sweep.options[backend],
                               "seed": seed, "n_bounces": sweep.n_bounces, "n_particles": sweep.n_particles,
                               "skip": sweep.skip, "t_end": sweep.t_end}
                    if sweep.store != "events":     # (task ids of event sweeps unchanged)
                        # a streamed task stores statistics of one definition: part of its id
                        payload["store"], payload["definition"] = sweep.store, sweep.definition
                    tid = task_id(payload)
                    tasks.setdefault(tid, Task(tid, payload, definition=sweep.definition)).points[grid] = point
    return list(tasks.values())
