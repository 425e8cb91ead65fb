"""Kernel speed of this checkout against another one (A/B), interleaved, with the options off.

    python scripts/bench_kernel_ab.py OTHER_CHECKOUT [--events 200000] [--repeats 7] [--json out.json]

Each repeat runs one process per checkout, in alternating order (so drifting machine load hits
both alike); each process loads its own tree (PYTHONPATH, its own numba cache folder), warms
the kernel up and times the reference kernel (``attrs['wall_time_s']``, the event loop only) on
particles A, B, C of this checkout's ``models/paper.toml`` (the same scenes for both trees,
passed as dicts). Reports the median kernel time per particle and tree and the ratio
this / other; the machine is shared, so only the ratio of one run means anything.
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
import json, sys
from bullet_salt import Scene, simulate
scenes = {k: Scene.from_dict(v) for k, v in json.loads(sys.argv[1]).items()}
n = int(sys.argv[2])
out = {}
for name, sc in scenes.items():
    simulate(sc, n_bounces=100, seed=99, skip=0)
    out[name] = simulate(sc, n_bounces=n, seed=1, skip=0).attrs["wall_time_s"]
print(json.dumps(out))
"""


def run_tree(tree: Path, scenes: str, events: int, cache: Path) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": str(cache),
           "PYTHONDONTWRITEBYTECODE": "1"}
    res = subprocess.run([sys.executable, "-c", CHILD, scenes, str(events)], env=env, cwd=tempfile.gettempdir(),
                         capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", help="the other checkout (a folder with bullet_salt/)")
    ap.add_argument("--events", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from bullet_salt import load_scene
    scenes = json.dumps({p: load_scene(ROOT / "models" / "paper.toml", p).to_dict() for p in "ABC"})
    trees = {"this": ROOT, "other": Path(args.other).resolve()}
    times: dict[str, dict[str, list[float]]] = {t: {p: [] for p in "ABC"} for t in trees}
    with tempfile.TemporaryDirectory() as tmp:
        caches = {t: Path(tmp) / t for t in trees}
        for t in trees:                      # compile once per tree (not timed)
            run_tree(trees[t], scenes, 1000, caches[t])
        for r in range(args.repeats):
            order = list(trees) if r % 2 == 0 else list(trees)[::-1]
            for t in order:
                for p, v in run_tree(trees[t], scenes, args.events, caches[t]).items():
                    times[t][p].append(v)
    out = {"events": args.events, "repeats": args.repeats, "particles": {}}
    print(f"{'particle':>8} {'this [s]':>10} {'other [s]':>10} {'this/other':>11}")
    for p in "ABC":
        a, b = statistics.median(times["this"][p]), statistics.median(times["other"][p])
        out["particles"][p] = {"this_s": times["this"][p], "other_s": times["other"][p], "ratio": a / b}
        print(f"{p:>8} {a:10.4f} {b:10.4f} {a / b:11.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
