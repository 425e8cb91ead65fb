"""The output folder: one Parquet table (or error file) per task, written atomically
(:func:`record`); what is done (:func:`is_done`); the lock and the temporaries of a killed run;
``manifest.json`` (:func:`write_manifest`); the summary table of every finished task."""
from __future__ import annotations

import hashlib
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow.parquet as pq

from ...errors import InputError
from ...io import atomic_write, dumps, null_to_nan, read_table, table_meta
from ...params import Scene
from ...stats import flatten
from .spec import Sweep, derived_values
from .summary import summary_row
from .tasks import TASK_FORMAT, TaskResult

__all__ = ["error_file", "is_done", "lock_out_dir", "record", "remove_temporaries", "summary_table",
           "task_file", "task_meta", "write_manifest"]


def task_file(out: Path, tid: str) -> Path:
    return out / "tasks" / f"{tid}.parquet"


def error_file(out: Path, tid: str) -> Path:
    return out / "tasks" / f"{tid}.error.json"


def is_done(out: Path, tid: str) -> bool:
    """A task is done when its table exists and its Parquet footer reads."""
    path = task_file(out, tid)
    if not path.is_file():
        return False
    try:
        pq.read_schema(path)
    except Exception:
        return False
    return True


def record(out: Path, result: TaskResult) -> None:
    """Write a result atomically: the table, or the error (a later success removes the error).
    Nothing to do for a result a worker has already written."""
    if result.written:
        return
    tid = result.id
    if result.ok:
        atomic_write(task_file(out, tid), lambda tmp: tmp.write_bytes(result.table))
        error_file(out, tid).unlink(missing_ok=True)
    else:
        info = {k: getattr(result, k) for k in ("id", "error", "traceback", "task_s")}
        text = dumps(info, indent=1)
        atomic_write(error_file(out, tid), lambda tmp: tmp.write_text(text))


def lock_out_dir(out: Path):
    """Hold an exclusive lock on OUT/.lock for this process's life (released on any exit)."""
    # lazy: POSIX only; importing the sweep works elsewhere
    import fcntl
    fh = open(out / ".lock", "a")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise InputError(f"another sweep is running in {out}") from None
    return fh


def remove_temporaries(out: Path) -> int:
    """Delete temporary files a killed run left (``.NAME.XXXX.tmp*``); only under the lock."""
    n = 0
    for folder in (out, out / "tasks"):
        for p in folder.glob(".*.tmp*"):
            p.unlink(missing_ok=True)
            n += 1
    return n


def task_meta(path: Path) -> dict[str, Any]:
    """The attrs stored in a task table's Parquet metadata (read without the data)."""
    return table_meta(path)


def write_manifest(out: Path, sweep: Sweep, tasks: list[dict[str, Any]], status: dict[str, dict],
                   run: dict[str, Any]) -> None:
    """OUT/manifest.json: the sweep, every task (id, backend, seed, points, status, error), the last run."""
    rows = []
    for t in tasks:
        p = t.payload
        s = status.get(t.id, {"status": "pending"})
        rows.append({"id": t.id, "backend": p["backend"], "seed": p["seed"], "points": t.points,
                     "file": f"tasks/{t.id}.parquet", **s})
    counts = {k: sum(r["status"] == k for r in rows) for k in ("done", "failed", "pending")}
    doc = {"format": TASK_FORMAT, "sweep_file": str(sweep.path),
           "sweep_sha256": hashlib.sha256(sweep.path.read_bytes()).hexdigest(),
           "description": sweep.description, "n_tasks": len(rows), **{f"n_{k}": v for k, v in counts.items()},
           "last_run": run, "tasks": rows}
    atomic_write(out / "manifest.json", lambda tmp: tmp.write_text(_manifest_text(doc)))


def _manifest_text(doc: dict[str, Any]) -> str:
    """The manifest as JSON with one task per line. Indented JSON goes through the pure-Python
    encoder; this writes each row with the C one (a 1000-task manifest in a few ms)."""
    head = dumps({k: v for k, v in doc.items() if k != "tasks"}, indent=1)
    rows = ",\n  ".join(dumps(r) for r in doc["tasks"])
    return f'{head[:-2]},\n "tasks": [\n  {rows}\n ]\n}}\n'


def summary_table(out: Path, tasks: list[dict[str, Any]],
                  known: dict[str, dict[str, Any]] | None = None) -> pd.DataFrame:
    """One row per finished task: id, backend, seed, grids, scene parameters (+ derived), summary.

    ``known``: {id: {"summary": row, "backend_s": s}} of tasks that ran in this process (their
    files are not read again); the others come from their task files' metadata.
    """
    known = known or {}
    rows = []
    for t in tasks:
        if t.id in known:
            summary, wall = known[t.id]["summary"], known[t.id]["backend_s"]
        else:
            path = task_file(out, t.id)
            if not path.is_file():
                continue
            meta = task_meta(path)
            summary, wall = null_to_nan(meta["sweep_summary"]), meta.get("wall_time_s")
            if summary.get("definition", "flight") != t.definition:   # stored under another definition
                summary = {**summary, **summary_row(read_table(path), definition=t.definition)}
        p = t.payload
        scene = Scene.from_dict(p["scene"])
        rows.append({"id": t.id, "backend": p["backend"], "seed": p["seed"],
                     "grids": ";".join(sorted(t.points)), "n_particles": p["n_particles"],
                     "n_bounces": p["n_bounces"], **flatten(asdict(scene)), **derived_values(scene),
                     **summary, "backend_wall_time_s": wall})
    return pd.DataFrame(rows)
