"""Measure the sweep executors (docs/sweep.md): identical results serial / pool / Dask, the 1- vs
2-worker throughput ratio on equal tasks, the time a sweep of tiny tasks spends outside
simulation, and the time a streamed reference sweep (``store = "statistics"``) spends outside
the kernel. Prints one JSON document (also written to --json).

    python scripts/bench_sweep.py [--repeats 3] [--json bench_sweep.json] [--skip-dask]
    python scripts/bench_sweep.py --parts store --store-tasks 128 --store-bounces 100000
    python scripts/bench_sweep.py --parts store --stores statistics --store-tasks 1024 --store-bounces 100000

The machine may be shared: ``os.getloadavg()`` is recorded before and after each part.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from bullet_salt.io import dumps
from bullet_salt.studies.sweep import run_sweep

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "models" / "paper.toml"
TIMING = ["backend_wall_time_s"]


def write_sweep(folder: Path, name: str, body: str) -> Path:
    path = folder / f"{name}.toml"
    path.write_text(f'base = "{PAPER.as_posix()}"\nparticle = "A"\n{body}')
    return path


def load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def results(out: Path) -> pd.DataFrame:
    df = pd.read_parquet(out / "summary.parquet").drop(columns=TIMING)
    return df.sort_values("id").reset_index(drop=True)


def identical(work: Path, skip_dask: bool) -> dict:
    """Serial, pool(2) and Dask LocalCluster(2) on a mixed reference + Bullet sweep."""
    path = write_sweep(work, "ident", """backends = ["reference", "bullet"]
seeds = [0, 1]
n_bounces = 20
n_particles = 4
skip = 10
[vary]
"particle.restitution" = [0.5, 0.9]
"particle.friction" = [0.05, 0.2]
""")
    runs = {"serial": run_sweep(path, work / "ident_serial", workers=0, progress=False),
            "pool2": run_sweep(path, work / "ident_pool", workers=2, progress=False)}
    if not skip_dask:
        from distributed import LocalCluster
        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
            runs["dask2"] = run_sweep(path, work / "ident_dask", scheduler=c.scheduler_address, progress=False)
    outs = {"serial": "ident_serial", "pool2": "ident_pool", "dask2": "ident_dask"}
    base = results(work / outs["serial"])
    report = {"n_tasks": runs["serial"]["n_tasks"], "n_failed": {k: r["n_failed"] for k, r in runs.items()}}
    for k in runs:
        if k == "serial":
            continue
        other = results(work / outs[k])
        same = other.shape == base.shape and other.equals(base)
        num = base.select_dtypes("number").columns
        diff = float(np.nanmax(np.abs(other[num].to_numpy(float) - base[num].to_numpy(float)))) \
            if other.shape == base.shape else float("nan")
        report[f"{k}_equals_serial"] = bool(same)
        report[f"{k}_max_abs_diff"] = diff
    return report


def scaling(work: Path, repeats: int, n_tasks: int, n_bounces: int) -> dict:
    """Throughput (tasks/s) of 1 and 2 pool workers on ``n_tasks`` equal Bullet tasks, alternated."""
    path = write_sweep(work, "scale", f"""backends = ["bullet"]
n_seeds = {n_tasks}
n_bounces = {n_bounces}
n_particles = 4
skip = 20
[vary]
"particle.restitution" = [0.9]
""")
    walls: dict[int, list[float]] = {1: [], 2: []}
    sims: dict[int, list[float]] = {1: [], 2: []}
    before = load()
    for r in range(repeats):
        for w in (1, 2):
            res = run_sweep(path, work / f"scale_w{w}_r{r}", workers=w, progress=False)
            assert res["n_ok"] == n_tasks, res
            walls[w].append(res["wall_s"])
            sims[w].append(sum(x["sim_s"] for x in res["results"]))
    after = load()
    med = {w: statistics.median(v) for w, v in walls.items()}
    return {"n_tasks": n_tasks, "task": f"bullet, 4 spheres, {n_bounces}+20 events each",
            "repeats": repeats, "wall_s": walls, "sim_s_sum": sims,
            "median_task_sim_s": statistics.median(sims[1]) / n_tasks,
            "throughput_tasks_per_s": {w: n_tasks / m for w, m in med.items()},
            "ratio_2_over_1": med[1] / med[2],
            "ratio_per_repeat": [a / b for a, b in zip(walls[1], walls[2])],
            "loadavg_before": before, "loadavg_after": after}


def overhead(work: Path, repeats: int, backend: str, n_tasks: int, n_bounces: int, workers: int = 2) -> dict:
    """Fraction of the sweep's time x workers not spent inside ``simulate``, on tiny tasks.

    ``outside_simulate``: over the whole ``run_sweep`` call (reading the sweep, pool start,
    tasks, writing every file, summary, maps and plots); ``outside_simulate_cpu``: the same with
    the CPU time of the ``simulate`` calls (so CPU the main process takes from a worker counts
    as outside, not as simulation); ``outside_simulate_run``: from the
    executor start to the last result; ``..._after_start``: the same without each worker's
    start (spawn, imports, numba load). ``post_s_per_task``: statistics + Parquet encoding in
    the worker (run_task minus simulate).
    """
    extra = '[options.bullet]\ndt = 1e-5\n' if backend == "bullet" else ""
    path = write_sweep(work, f"tiny_{backend}_{n_tasks}", f"""backends = ["{backend}"]
n_seeds = {n_tasks}
n_bounces = {n_bounces}
n_particles = 1
skip = 0
{extra}[vary]
"particle.restitution" = [0.9]
""")
    rows = []
    before = load()
    for r in range(repeats):
        res = run_sweep(path, work / f"tiny_{backend}_{n_tasks}_r{r}", workers=workers, progress=False)
        assert res["n_ok"] == n_tasks, res
        ok = res["results"]
        sim = sum(x["sim_s"] for x in ok)
        sim_cpu = sum(x["sim_cpu_s"] for x in ok)
        back = sum(x["backend_s"] for x in ok)
        task = sum(x["task_s"] for x in ok)
        # pool start: run start to each worker's first task start; after it the steady state
        first: dict[int, float] = {}
        for x in ok:
            first[x["pid"]] = min(first.get(x["pid"], x["start"]), x["start"])
        startup = sum(v - res["start_epoch"] for v in first.values())
        run_cap, total_cap = res["wall_s"] * workers, res["total_s"] * workers
        rows.append({"total_s": res["total_s"], "wall_s": res["wall_s"], "results_s": res["results_s"],
                     "pool_start_s_per_worker": startup / max(len(first), 1),
                     "outside_simulate": 1 - sim / total_cap,
                     "outside_simulate_cpu": 1 - sim_cpu / total_cap,
                     "outside_simulate_run": 1 - sim / run_cap,
                     "outside_simulate_after_start": 1 - sim / (run_cap - startup),
                     "outside_backend": 1 - back / total_cap, "outside_run_task": 1 - task / total_cap,
                     "median_sim_s": statistics.median(x["sim_s"] for x in ok),
                     "post_s_per_task": statistics.median(x["task_s"] - x["sim_s"] for x in ok)})
    after = load()
    return {"backend": backend, "n_tasks": n_tasks, "n_bounces": n_bounces, "workers": workers,
            "repeats": rows, **{f"median_{k}": statistics.median(r[k] for r in rows) for k in rows[0]},
            "loadavg_before": before, "loadavg_after": after}


def store_overhead(work: Path, repeats: int, store: str, n_tasks: int, n_bounces: int,
                   workers: int = 2) -> dict:
    """Fraction of a reference sweep's time x workers spent outside the compiled kernel.

    ``n_tasks`` tasks of one paper-A sphere and ``n_bounces`` events each, ``store`` = "events"
    or "statistics". ``outside_kernel`` = 1 - Σ kernel_s / (workers x the whole ``run_sweep``
    call), where ``kernel_s`` is the time inside the reference kernel of each task (its
    ``kernel_time_s``): everything else (pool start, the chunked driver, tallying or building
    and encoding the table, files, summary, maps, plots) counts as outside.
    ``outside_kernel_after_start``: the same from each worker's first task on.
    Fixed costs: ``before_start_s`` (reading the sweep, the manifest: both cores idle),
    ``startup_core_s`` (Σ over workers of the time to their first task: spawn, imports, numba)
    and ``results_s`` (summary, maps, plot: one core).
    """
    path = write_sweep(work, f"store_{store}_{n_tasks}x{n_bounces}", f"""backends = ["reference"]
store = "{store}"
n_seeds = {n_tasks}
n_bounces = {n_bounces}
n_particles = 1
skip = 0
[vary]
"particle.restitution" = [0.9]
""")
    rows = []
    before = load()
    for r in range(repeats):
        res = run_sweep(path, work / f"store_{store}_{n_tasks}x{n_bounces}_r{r}", workers=workers, progress=False)
        assert res["n_ok"] == n_tasks, res
        ok = res["results"]
        kern = sum(x["kernel_s"] for x in ok)
        first: dict[int, float] = {}
        for x in ok:
            first[x["pid"]] = min(first.get(x["pid"], x["start"]), x["start"])
        startup = sum(v - res["start_epoch"] for v in first.values())
        total_cap = res["total_s"] * workers
        rows.append({"total_s": res["total_s"], "wall_s": res["wall_s"], "results_s": res["results_s"],
                     "before_start_s": res["total_s"] - res["wall_s"] - res["results_s"],
                     "startup_core_s": startup,
                     "outside_kernel": 1 - kern / total_cap,
                     "outside_kernel_after_start": 1 - kern / (res["wall_s"] * workers - startup),
                     "median_kernel_s": statistics.median(x["kernel_s"] for x in ok),
                     "median_task_s": statistics.median(x["task_s"] for x in ok),
                     "post_s_per_task": statistics.median(x["task_s"] - x["kernel_s"] for x in ok),
                     "loadavg": load()})
    after = load()
    return {"backend": "reference", "store": store, "n_tasks": n_tasks, "n_bounces": n_bounces,
            "workers": workers, "repeats": rows,
            **{f"median_{k}": statistics.median(r[k] for r in rows) for k in rows[0] if k != "loadavg"},
            "loadavg_before": before, "loadavg_after": after}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scale-tasks", type=int, default=16)
    ap.add_argument("--scale-bounces", type=int, default=60)
    ap.add_argument("--tiny-tasks", type=lambda t: [int(v) for v in t.split(",")], default=[64, 256, 1024],
                    help="sizes of the tiny Bullet sweeps (comma-separated task counts)")
    ap.add_argument("--tiny-bounces", type=int, default=5, help="events per tiny Bullet task (1 sphere)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--skip-dask", action="store_true")
    ap.add_argument("--store-tasks", type=int, default=128, help="tasks of the streamed-store sweep")
    ap.add_argument("--store-bounces", type=lambda t: [int(float(v)) for v in t.split(",")], default=[100000],
                    help="events per task of the streamed-store sweeps (comma-separated)")
    ap.add_argument("--stores", default="statistics,events",
                    help="stores of the streamed-store sweeps (comma-separated)")
    ap.add_argument("--parts", default="identical,scaling,overhead,store")
    args = ap.parse_args(argv)
    parts = args.parts.split(",")
    report: dict = {"cpu_count": os.cpu_count(), "python": sys.version.split()[0]}
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        work = Path(tmp)
        if "identical" in parts:
            report["identical"] = identical(work, args.skip_dask)
        if "scaling" in parts:
            report["scaling"] = scaling(work, args.repeats, args.scale_tasks, args.scale_bounces)
        if "overhead" in parts:
            for n in args.tiny_tasks:
                report[f"overhead_bullet_{n}x{args.tiny_bounces}"] = overhead(work, args.repeats, "bullet", n,
                                                                            args.tiny_bounces)
            report["overhead_bullet_256x50"] = overhead(work, args.repeats, "bullet", 256, 50)
            report["overhead_reference_256x2000"] = overhead(work, args.repeats, "reference", 256, 2000)
        if "store" in parts:
            for nb in args.store_bounces:
                for store in args.stores.split(","):
                    report[f"store_{store}_{args.store_tasks}x{nb}"] = store_overhead(
                        work, args.repeats, store, args.store_tasks, nb)
    text = dumps(report, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
