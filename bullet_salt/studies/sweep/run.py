"""The sweep: :func:`run_sweep` runs every task of a sweep file that has no table yet, on the
chosen executor, records each result as it comes, keeps the manifest current and writes the
results."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any, Callable

from ...errors import InputError
from ...io import prepare_out_dir
from .executors import run_dask, run_pool, run_serial
from .maps import write_results
from .spec import read_sweep
from .store import error_file, is_done, lock_out_dir, record, remove_temporaries, write_manifest
from .tasks import TaskResult, make_tasks

__all__ = ["run_sweep"]


def run_sweep(sweep_path: str | Path, out: str | Path, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True,
              on_result: Callable[[TaskResult], None] | None = None) -> dict[str, Any]:
    """Run every task of a sweep file that has no table in ``out`` yet; write the results.

    ``workers``: 0 = in this process, N >= 1 = local process pool (default: CPU count);
    ``scheduler``: Dask scheduler address (then ``workers`` is ignored). Returns counts
    (``n_tasks, n_skipped, n_ran, n_ok, n_failed``), times [s] (``wall_s``: executor start to
    last result; ``results_s``: summary, maps and plots; ``total_s``: the whole call) and the
    per-task timings ``results`` (:meth:`TaskResult.timings`: id, ok, sim_s, backend_s, task_s, pid,
    start/end epoch s, error).
    """
    t_call = time.perf_counter()
    sweep = read_sweep(sweep_path)
    tasks = make_tasks(sweep)
    out = prepare_out_dir(out)
    (out / "tasks").mkdir(exist_ok=True)
    lock = lock_out_dir(out)
    try:
        remove_temporaries(out)
        status = {t.id: {"status": "done"} for t in tasks if is_done(out, t.id)}
        todo = [t for t in tasks if t.id not in status]
        for t in todo:
            if error_file(out, t.id).is_file():
                status[t.id] = {"status": "failed",
                                "error": json.loads(error_file(out, t.id).read_text())["error"]}
        workers = _cpu_count() if workers is None else workers
        if workers < 0:
            raise InputError(f"--workers must be >= 0, got {workers}")
        warm = any(t.payload["backend"] == "reference" for t in todo)
        if any(t.payload.get("store", "events") != "events" for t in todo):
            warm = "stream"         # the streaming tally too (any backend)
        how = f"dask:{scheduler}" if scheduler else ("serial" if workers == 0 else f"pool:{workers}")
        run = {"started": time.strftime("%Y-%m-%dT%H:%M:%S"), "executor": how, "n_to_run": len(todo)}
        write_manifest(out, sweep, tasks, status, run)
        if scheduler:
            results = run_dask(todo, scheduler, warm)
        elif workers == 0:
            results = run_serial(todo, warm, out)
        else:
            results = run_pool(todo, min(workers, max(len(todo), 1)), warm, out)
        bar = _progress(len(todo), progress)
        timings, n_failed, last, known = [], 0, time.monotonic(), {}
        t0, run["start_epoch"] = time.perf_counter(), time.time()
        try:
            for res in (results if todo else ()):
                record(out, res)
                status[res.id] = ({"status": "done"} if res.ok else {"status": "failed", "error": res.error})
                n_failed += not res.ok
                if res.ok and res.summary is not None:  # (a table recovered from a lost chunk is read back)
                    known[res.id] = {"summary": res.summary, "backend_s": res.backend_s}
                timings.append(res.timings())
                if on_result:
                    on_result(res)
                bar.update(1)
                bar.set_postfix(failed=n_failed, refresh=False)
                if time.monotonic() - last > 2.0:
                    write_manifest(out, sweep, tasks, status, run)
                    last = time.monotonic()
        finally:
            if todo:
                results.close()
            bar.close()
            run["wall_s"] = time.perf_counter() - t0
            run["n_ran"], run["n_failed"] = len(timings), n_failed
            write_manifest(out, sweep, tasks, status, run)
        t_results = time.perf_counter()
        write_results(out, sweep, tasks, known)
        results_s = time.perf_counter() - t_results
    finally:
        lock.close()
    return {"n_tasks": len(tasks), "n_skipped": len(tasks) - len(todo), "n_ran": len(timings),
            "n_ok": len(timings) - n_failed, "n_failed": n_failed, "wall_s": run["wall_s"],
            "total_s": time.perf_counter() - t_call, "results_s": results_s,
            "executor": how, "start_epoch": run["start_epoch"], "results": timings, "out": str(out)}


def _cpu_count() -> int:
    """CPUs this process may use (affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _progress(total: int, enabled: bool):
    # lazy: tqdm only for a sweep that shows a bar (docs/architecture.md, Imports)
    from tqdm import tqdm
    return tqdm(total=total, desc="tasks", unit="task", disable=not enabled or total == 0, dynamic_ncols=True)
