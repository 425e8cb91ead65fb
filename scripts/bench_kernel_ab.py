"""Kernel speed of this checkout against another one (A/B), interleaved, with the options off.

    python scripts/bench_kernel_ab.py OTHER_CHECKOUT [--events 200000] [--repeats 7]
        [--compile 0] [--json out.json]

Each repeat runs one process per checkout, in alternating order (so drifting machine load hits
both alike); each process loads its own tree (PYTHONPATH, its own numba cache folder), warms
the kernel up and times the reference kernel on particles A, B, C of this checkout's
``models/paper.toml`` (the same scenes for both trees, passed as dicts): ``wall``, the event
loop's wall time (``attrs['wall_time_s']``), and ``cpu``, the CPU time of the calling thread
over the whole ``simulate`` call (the kernel runs in it for one particle; immune to the
preemption of a loaded machine, but it includes building the table, the same in both trees).

Reported per particle and clock: the median time per tree, and the paired ratio this / other
of each repeat (the two processes of a repeat run back to back) as median [min, max]; the
machine is shared, so only ratios of one run mean anything. The load average is printed with
each repeat. ``--compile N`` also times N first calls per tree with an empty numba cache
(compile time of every function the Stokes mass-point kernel needs), interleaved, as CPU and
wall seconds.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, sys, time
t0, c0 = time.perf_counter(), time.process_time()
from bullet_salt import Scene, simulate
scenes = {k: Scene.from_dict(v) for k, v in json.loads(sys.argv[1]).items()}
n = int(sys.argv[2])
out = {}
for i, (name, sc) in enumerate(scenes.items()):
    simulate(sc, n_bounces=100, seed=99, skip=0)
    if i == 0:
        out["_first"] = {"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0}
    if n > 0:
        c = time.thread_time()
        wall = simulate(sc, n_bounces=n, seed=1, skip=0).attrs["wall_time_s"]
        out[name] = {"wall": wall, "cpu": time.thread_time() - c}
print(json.dumps(out))
"""


def run_tree(tree: Path, scenes: str, events: int, cache: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": str(cache),
           "PYTHONDONTWRITEBYTECODE": "1"}
    res = subprocess.run([sys.executable, "-c", CHILD, scenes, str(events)], env=env,
                         cwd=tempfile.gettempdir(), capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _spread(v: list[float]) -> str:
    return f"{statistics.median(v):.3f} [{min(v):.3f}, {max(v):.3f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", help="the other checkout (a folder with bullet_salt/)")
    ap.add_argument("--events", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--compile", type=int, default=0, help="first calls with an empty cache per tree")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from bullet_salt import load_scene
    scenes = json.dumps({p: load_scene(ROOT / "models" / "paper.toml", p).to_dict() for p in "ABC"})
    trees = {"this": ROOT, "other": Path(args.other).resolve()}
    clocks = ("wall", "cpu")
    times = {t: {p: {c: [] for c in clocks} for p in "ABC"} for t in trees}
    first = {t: {c: [] for c in clocks} for t in trees}
    loads = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.compile):           # empty caches: compile time
            for t in (list(trees) if r % 2 == 0 else list(trees)[::-1]):
                f = run_tree(trees[t], scenes, 0, Path(tmp) / f"fresh_{t}_{r}")["_first"]
                for c in clocks:
                    first[t][c].append(f[c])
                print(f"compile {r} {t}: cpu {f['cpu']:.1f} s, wall {f['wall']:.1f} s", flush=True)
        caches = {t: Path(tmp) / t for t in trees}
        for t in trees:                      # compile once per tree (not timed)
            run_tree(trees[t], scenes, 1000, caches[t])
        for r in range(args.repeats):
            order = list(trees) if r % 2 == 0 else list(trees)[::-1]
            for t in order:
                for p, v in run_tree(trees[t], scenes, args.events, caches[t]).items():
                    if p != "_first":
                        for c in clocks:
                            times[t][p][c].append(v[c])
            loads.append(os.getloadavg()[0])
            print(f"repeat {r}: load {loads[-1]:.1f}; " + ", ".join(
                f"{p} {times['this'][p]['cpu'][-1] / times['other'][p]['cpu'][-1]:.3f}" for p in "ABC")
                  + " (cpu ratio)", flush=True)
    out = {"events": args.events, "repeats": args.repeats, "load_average": loads, "particles": {},
           "compile": first}
    print(f"\nload average over the repeats: {_spread(loads)}")
    print(f"{'particle':>8} {'clock':>5} {'this [s]':>9} {'other [s]':>9}  paired this/other: median [min, max]")
    for p in "ABC":
        out["particles"][p] = {}
        for c in clocks:
            a, b = times["this"][p][c], times["other"][p][c]
            ratios = [x / y for x, y in zip(a, b)]
            out["particles"][p][c] = {"this_s": a, "other_s": b, "ratios": ratios,
                                      "median_ratio": statistics.median(ratios)}
            print(f"{p:>8} {c:>5} {statistics.median(a):9.4f} {statistics.median(b):9.4f}  {_spread(ratios)}")
    if args.compile:
        for t in trees:
            print(f"compile (first call, empty cache) {t}: cpu {_spread(first[t]['cpu'])} s, "
                  f"wall {_spread(first[t]['wall'])} s")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
