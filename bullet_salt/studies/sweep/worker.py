"""The worker side: a :class:`~.tasks.Task` in, a :class:`~.tasks.TaskResult` out
(:func:`run_task`; chunks of tiny tasks in one call, :func:`run_chunk`; numba warmed once per
worker, :func:`warm_worker`)."""
from __future__ import annotations

import math
import os
import time
import traceback
from pathlib import Path
from typing import Any

import pandas as pd

from ...backends import get as get_backend
from ...io import encode_columns
from ...params import Scene
from .store import record
from .summary import recurrence_row, statistics_columns, summary_from_statistics, summary_row
from .tasks import Task, TaskResult
from ...io import encode_table
from ...params import Particle, Plate
from ...simulate import simulate
from ...stream import partial_statistics

__all__ = ["run_chunk", "run_task", "table_bytes", "warm_worker"]


def table_bytes(df: pd.DataFrame, attrs: dict[str, Any] | None = None) -> bytes:
    """The table as Parquet bytes with ``attrs`` (default ``df.attrs``), as
    :func:`bullet_salt.io.write_table` writes it."""
    return encode_table(df, attrs)


def warm_worker(stream: bool = False) -> float:
    """Load/compile the numba kernels in this process (with ``stream`` also the streaming
    tally); returns the seconds it took."""
    t = time.perf_counter()
    scene = Scene(Plate(35e-6, 35e-6, 280.0), Particle(500e-6, 2500.0, 0.9, 0.1))
    simulate(scene, n_bounces=2, skip=0)
    if stream:
        partial_statistics(scene, n_bounces=2, skip=0).result()   # the tally and the read-out
    return time.perf_counter() - t


def run_task(task: Task, out: str | None = None) -> TaskResult:
    """Run one task (:class:`TaskResult`). Never raises for a task's own failure. With ``out``
    (a folder this process can write, the pool's case) the table or error file is written
    here, atomically, and the result carries ``written=True`` instead of the bytes."""
    t0 = time.perf_counter()
    p = task.payload
    res = TaskResult(task.id, pid=os.getpid(), start=time.time())
    try:
        scene = Scene.from_dict(p["scene"])
        options = dict(p["options"])
        if "threads" in get_backend(p["backend"]).option_names():
            options["threads"] = 1          # a task is one core: the executors spread the tasks
        store = p.get("store", "events")
        t1, c1 = time.perf_counter(), time.process_time()
        if store == "events":
            df = simulate(scene, backend=p["backend"], n_bounces=p["n_bounces"], t_end=p["t_end"],
                          n_particles=p["n_particles"], seed=p["seed"], skip=p["skip"], **options)
            res.sim_s, res.sim_cpu_s = time.perf_counter() - t1, time.process_time() - c1
            attrs, df.attrs = df.attrs, {}  # a bare table: pandas deep-copies attrs on column access
            row = {**summary_row(df, definition=task.definition), **recurrence_row(df, attrs)}
        else:
            part = partial_statistics(scene, p["backend"], p["t_end"], p["n_particles"], p["seed"], p["skip"],
                                      n_bounces=p["n_bounces"], keep_resolved=store == "resolved",
                                      keep_tail=True, definition=p.get("definition", task.definition),
                                      **options)
            st = part.result()
            res.sim_s, res.sim_cpu_s = time.perf_counter() - t1, time.process_time() - c1
            # the subsets' statistics are the stored row's columns (statistics_columns); the
            # attrs say how they were made (definition, resolution, quantile method and errors)
            attrs = {**st["run"]["attrs"], "plausibility": st["plausibility"],
                     "statistics": {k: st[k] for k in ("definition", "resolution", "quantiles")}}
            row = {**summary_from_statistics(st), **recurrence_row(part.tails, attrs, part.releases)}
            df = statistics_columns(st) if store == "statistics" else part.resolved_table()
        res.backend_s = float(attrs.get("wall_time_s", math.nan))
        res.kernel_s = attrs.get("kernel_time_s")
        res.ok, res.summary = True, row
        meta = {**attrs, "sweep_task": task.to_dict(), "sweep_summary": row}
        res.table = encode_columns(df, meta) if isinstance(df, dict) else table_bytes(df, meta)
    except Exception as exc:  # a task's failure is data, not a crash of the sweep
        res.ok, res.error, res.traceback = False, f"{type(exc).__name__}: {exc}", traceback.format_exc()
    res.task_s = time.perf_counter() - t0
    if out is not None:
        record(Path(out), res)
        res.table, res.written = None, True
    res.end = time.time()
    return res


def run_chunk(tasks: list[Task], out: str | None = None) -> list[TaskResult]:
    """:func:`run_task` on each task of a chunk (one pool call for several tiny tasks); each
    result notes its chunk's size (``chunk``)."""
    results = [run_task(t, out) for t in tasks]
    for r in results:
        r.chunk = len(tasks)
    return results
