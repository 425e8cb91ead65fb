"""Streaming statistics at scale (docs/streaming.md): paper particle A through
``bullet_salt.run_statistics`` on 2 cores against 2 x the single-core kernel rate measured in
the same run, and the peak resident memory at each size.

    python scripts/bench_stream.py [--impacts 1e7,1e8] [--threads 2] [--particles 4] [--json out.json]

Each size runs in a fresh process (so its peak RSS is its own): a warm-up, the single-core
kernel rate (one thread, a sink that keeps nothing; ``attrs["kernel_time_s"]``, the time inside
the compiled kernel), the streaming path on one thread with the same start (its ratio to the
kernel rate: the cost of the chunked driver and the tally alone), the streamed run on
``--threads`` threads, then the kernel rate again
(the machine may drift: the mean of before and after is the reference). Ratio = streamed
events per second / (threads x kernel events per second). On a loaded machine the threads do
not get their cores: ``cpu_share_of_threads`` says how much CPU they got, and
``ratio_per_cpu_s`` compares events per CPU second of the streamed run with the
single-thread driver's (what the ratio would be with the cores to itself). Also measured: the tally alone on
one chunk, and Apache DataSketches' KLL update on the same values (``--kll``), per value.
The machine may be shared: ``os.getloadavg()`` is recorded.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def kernel_rate(scene, events: int) -> dict:
    """One thread, a sink that drops the rows: events per second of the kernel."""
    from bullet_salt import backends
    from bullet_salt.simulate import random_starts
    engine = backends.get("reference")
    opts = engine.check_options({"threads": 1})
    t0, c0 = time.perf_counter(), time.process_time()
    attrs = engine.run_chunks(scene, random_starts(scene, 1, 99), events, None, 0,
                              lambda i, rows, final: None, 1 << 16, **opts)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"events": events, "kernel_s": attrs["kernel_time_s"], "wall_s": wall, "cpu_s": cpu,
            "kernel_events_per_s": events / attrs["kernel_time_s"], "driver_events_per_s": events / wall,
            "events_per_cpu_s": events / cpu}


def tally_cost(scene, kll: bool) -> dict:
    """ns per event of the tally on one 65536-row chunk (and of a KLL update per value)."""
    import numpy as np
    from bullet_salt import simulate
    from bullet_salt.events import table_rows
    from bullet_salt.stats import Resolution
    from bullet_salt.stream import StatisticsSink
    n = 1 << 16
    df = simulate(scene, n_bounces=n + 1, seed=5, skip=0)
    rows = np.ascontiguousarray(table_rows(df, 1)[0])
    sink = StatisticsSink(Resolution(), [0], monitor_scene=scene)
    sink(0, rows, False)
    best = min(_timed(lambda: sink(0, rows, False)) for _ in range(7))
    out = {"tally_ns_per_event": best / n * 1e9}
    if kll:
        try:
            import datasketches
        except ImportError:
            out["kll"] = "datasketches not installed"
            return out
        v = np.array(df["height"].to_numpy()[:-1], dtype=np.float64)
        sk = datasketches.kll_doubles_sketch(200)
        out["kll_k200_ns_per_value"] = min(_timed(lambda: sk.update(v)) for _ in range(3)) / len(v) * 1e9
        out["values_per_event"] = 8          # 6 flight + 2 impact quantities, each to one sketch
    return out


def _timed(f) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def child(impacts: int, threads: int, particles: int, kll: bool) -> dict:
    from bullet_salt import load_scene, run_statistics
    scene = load_scene(ROOT / "models" / "paper.toml", "A")
    run_statistics(scene, n_bounces=1000, n_particles=2, threads=2)           # warm-up (numba cache)
    k_events = max(min(impacts // 20, 5_000_000), 200_000)
    load = [os.getloadavg()]
    before = kernel_rate(scene, k_events)
    t1 = time.perf_counter()                    # the streaming path on one thread, same size
    one = run_statistics(scene, n_bounces=k_events, n_particles=1, seed=99, threads=1)
    one_wall = time.perf_counter() - t1
    per = -(-impacts // particles)
    t0, c0 = time.perf_counter(), time.process_time()
    st = run_statistics(scene, n_bounces=per, n_particles=particles, seed=0, threads=threads)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    load.append(os.getloadavg())
    after = kernel_rate(scene, k_events)
    load.append(os.getloadavg())
    k = 0.5 * (before["kernel_events_per_s"] + after["kernel_events_per_s"])
    n_ev = st["run"]["n_events"]
    return {
        "impacts_requested": impacts, "events": n_ev, "impacts": st["all"]["n_impacts"],
        "particles": particles, "threads": threads, "wall_s": wall,
        "streamed_events_per_s": n_ev / wall, "kernel_events_per_s": k,
        "ratio_to_threads_x_kernel": n_ev / wall / (threads * k),
        # load-independent view: CPU the streamed run got, and its events per CPU second
        # against the single-thread driver's (kernel + chunk loop, a sink that keeps nothing)
        "cpu_s": cpu, "cpu_share_of_threads": cpu / (threads * wall),
        "ratio_per_cpu_s": n_ev / cpu / (0.5 * (before["events_per_cpu_s"] + after["events_per_cpu_s"])),
        "kernel_time_s_in_stream": st["run"]["attrs"]["kernel_time_s"],
        "kernel_before": before, "kernel_after": after,
        # one thread, the same start as the kernel rate: streamed / bare kernel (load shared alike)
        "one_thread_streamed_events_per_s": k_events / one_wall,
        "one_thread_ratio_to_kernel": k_events / one_wall / k,
        "one_thread_kernel_share": one["run"]["attrs"]["kernel_time_s"] / one_wall,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "loadavg": [[round(x, 2) for x in v] for v in load],
        **tally_cost(scene, kll),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--impacts", default="1e7,1e8", help="comma-separated sizes (events in all)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--particles", type=int, default=4)
    ap.add_argument("--kll", action="store_true", help="also time datasketches' KLL update")
    ap.add_argument("--json", default=None)
    ap.add_argument("--child", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child is not None:
        print(json.dumps(child(int(args.child), args.threads, args.particles, args.kll)))
        return 0
    report = {"cpu_count": os.cpu_count(), "python": sys.version.split()[0], "runs": []}
    for size in (float(s) for s in args.impacts.split(",")):
        cmd = [sys.executable, __file__, "--child", repr(size), "--threads", str(args.threads),
               "--particles", str(args.particles)] + (["--kll"] if args.kll else [])
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
        run = json.loads(out.strip().splitlines()[-1])
        report["runs"].append(run)
        print(f"{run['events']:.3g} events ({run['impacts']:.3g} impacts), {args.threads} threads: "
              f"{run['wall_s']:.1f} s, {run['streamed_events_per_s']:.3g} events/s = "
              f"{run['ratio_to_threads_x_kernel']:.3f} x ({args.threads} x kernel "
              f"{run['kernel_events_per_s']:.3g}/s); per CPU second {run['ratio_per_cpu_s']:.3f} x, "
              f"CPU share {run['cpu_share_of_threads']:.2f}; 1 thread streamed / kernel "
              f"{run['one_thread_ratio_to_kernel']:.3f}; peak RSS {run['peak_rss_mb']:.0f} MB; "
              f"tally {run['tally_ns_per_event']:.0f} ns/event; load {run['loadavg']}", flush=True)
    from bullet_salt.io import dumps
    text = dumps(report, indent=1)
    if args.json:
        Path(args.json).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
