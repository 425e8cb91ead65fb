"""Where tasks run: in this process (:func:`run_serial`), on a local process pool
(:func:`run_pool`: spawn context, chunks sized from the tasks seen so far, a dead worker's
tasks failed) or on a Dask cluster (:func:`run_dask`). Each yields task results as they come."""
from __future__ import annotations

import math
import time
import traceback
from pathlib import Path
from typing import Callable, Iterator
import multiprocessing
from collections import deque
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

import numpy as np

from ...errors import InputError
from .store import is_done
from .tasks import Task, TaskResult
from .worker import run_chunk, run_task, warm_worker

__all__ = ["CHUNK_MAX", "CHUNK_TARGET_S", "IN_FLIGHT_PER_WORKER", "chunk_size", "run_dask", "run_pool",
           "run_serial", "terminate_workers"]


def run_serial(tasks: list[Task], warm: bool | str, out: Path | None = None) -> Iterator[TaskResult]:
    """In this process, one after the other."""
    if warm:
        warm_worker(warm == "stream")
    for task in tasks:
        yield run_task(task, None if out is None else str(out))


def _failure(task: Task, exc: BaseException) -> TaskResult:
    return TaskResult(task.id, ok=False, error=f"{type(exc).__name__}: {exc} (worker lost)",
                      traceback="".join(traceback.format_exception(exc)), task_s=math.nan)


#: Pool calls are chunks of tasks sized to take about this long [s] (from the tasks seen so far).
CHUNK_TARGET_S = 0.25
#: Largest chunk, and chunks in flight per worker (the queue is filled as results come back).
CHUNK_MAX = 64
IN_FLIGHT_PER_WORKER = 2


def chunk_size(durations: list[float], n_pending: int, workers: int) -> int:
    """Tasks in the next pool call: 1 until a task has finished, then about CHUNK_TARGET_S of
    work at the 90th percentile of the last 32 task durations (so a sweep that mixes fast
    reference tasks with slow PyBullet ones keeps one task per call), at most CHUNK_MAX, and
    small enough near the end that the last chunks still spread over every worker."""
    size = 1
    if durations:
        slow = float(np.quantile(durations[-32:], 0.9))
        size = max(1, min(CHUNK_MAX, int(CHUNK_TARGET_S / max(slow, 1e-6))))
    return max(1, min(size, n_pending // (IN_FLIGHT_PER_WORKER * workers)))


def run_pool(tasks: list[Task], workers: int, warm: bool | str, out: Path | None = None,
             call: Callable[[list[Task], str | None], list[TaskResult]] = run_chunk
             ) -> Iterator[TaskResult]:
    """On a local ``ProcessPoolExecutor`` (spawn context) of ``workers`` processes.

    Tasks go out in chunks (:func:`chunk_size`), at most IN_FLIGHT_PER_WORKER chunks per worker
    at a time; with ``out`` the workers write their task files themselves, so a finished task
    is on disk even while the rest of its chunk runs. If a worker dies the pool is broken: the
    tasks it still held fail ("worker lost"), except those whose table is already on disk.
    ``call``: the function a worker runs on a chunk (a test replaces it to kill a worker).
    """
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=warm_worker if warm else None,
                               initargs=(warm == "stream",))
    target = None if out is None else str(out)
    pending, inflight, durations = deque(tasks), {}, []

    def lost(chunk: list[Task], exc: BaseException) -> list[TaskResult]:
        return [TaskResult(t.id, ok=True, written=True) if out is not None and is_done(out, t.id)
                else _failure(t, exc) for t in chunk]

    try:
        while pending or inflight:
            while pending and len(inflight) < IN_FLIGHT_PER_WORKER * workers:
                n = chunk_size(durations, len(pending), workers)
                chunk = [pending.popleft() for _ in range(min(n, len(pending)))]
                try:
                    inflight[pool.submit(call, chunk, target)] = chunk
                except Exception as exc:  # the pool broke: nothing more can run
                    for t in lost(chunk + list(pending), exc):
                        yield t
                    pending.clear()
            if not inflight:
                break
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            for fut in done:
                chunk = inflight.pop(fut)
                try:
                    results = fut.result()
                except Exception as exc:  # a dead worker (BrokenProcessPool)
                    results = lost(chunk, exc)
                for r in results:
                    if isinstance(r.task_s, float) and math.isfinite(r.task_s):
                        durations.append(r.task_s)
                    yield r
    except BaseException:  # Ctrl-C, SIGTERM (errors.Terminated), a closed generator: end the workers
        terminate_workers(pool)
        raise
    finally:  # drop queued tasks, do not wait for running ones
        pool.shutdown(wait=False, cancel_futures=True)


def terminate_workers(pool, grace_s: float = 5.0) -> None:
    """End every worker process of a ``ProcessPoolExecutor`` now (SIGTERM, then SIGKILL after
    ``grace_s``): an interrupted sweep leaves no process behind; what a worker was writing is a
    temporary file the next run deletes. (Python 3.14 has ``terminate_workers``; before it,
    the executor's ``_processes`` map is the only handle on them.)"""
    if hasattr(pool, "terminate_workers"):
        pool.terminate_workers()
        return
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(1.0)


def run_dask(tasks: list[Task], address: str, warm: bool | str) -> Iterator[TaskResult]:
    """On the Dask distributed cluster at ``address`` (its workers need bullet-salt installed)."""
    try:
        # lazy: dask.distributed is an optional extra
        from distributed import Client, as_completed
    except ModuleNotFoundError:
        raise InputError("--scheduler needs dask distributed: pip install 'bullet-salt[dask]'") from None
    try:
        client = Client(address, timeout=30)
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None
    try:
        if warm:
            client.run(warm_worker, warm == "stream")
        futures = client.map(run_task, tasks, key=[f"bullet-salt-task-{t.id}" for t in tasks], pure=False)
        by_key = {f.key: t for f, t in zip(futures, tasks)}
        try:
            for fut in as_completed(futures):
                try:
                    yield fut.result()
                except Exception as exc:
                    yield _failure(by_key[fut.key], exc)
        finally:
            client.cancel(futures)
    finally:
        client.close()
