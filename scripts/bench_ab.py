"""A/B speed of the time-stepping backends between two checkouts, interleaved in one run.

    python scripts/bench_ab.py OLD_REPO [NEW_REPO] [--repeats 9] [--only mujoco/1] [--json out.json]

Starts one worker process per checkout (each imports ``bullet_salt`` and the benchmark
functions of its own ``scripts/bench_bullet.py`` and ``scripts/bench_mujoco.py``) and sends
them the same measurements in alternation: PyBullet full loop and bare ``stepSimulation`` at
N = 1 and 256, MuJoCo full loop and bare ``mj_step`` at N = 1 (the measurements of those two
scripts). Per repeat it forms each checkout's full/bare ratio and the NEW/OLD ratio of the
full loops (wall time of the loop, ``attrs["loop_time_s"]``, and CPU time of the whole call,
which a loaded machine disturbs less); the table gives medians over the repeats. The machine
is shared and drifts: only ratios measured side by side mean anything, and the load average
is printed with them.
NEW_REPO defaults to this checkout.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

WORKER = r"""
import json, sys, time
repo = sys.argv[1]
sys.path.insert(0, repo + "/scripts")
import bench_bullet as bb
from bullet_salt import load_scene
scene = load_scene(repo + "/models/paper.toml", "A")
try:
    import bench_mujoco as bm
except ImportError:
    bm = None
import bullet_salt
print(json.dumps({"ready": bullet_salt.__file__}), flush=True)
for line in sys.stdin:
    job = json.loads(line)
    eng, n, t_end = job["engine"], job["n"], job["t_end"]
    c0 = time.process_time()
    if eng == "bullet":
        full, info = bb.full_step_time(scene, n, t_end)
    else:
        full, info = bm.full_step_time(scene, "mujoco", n, t_end)
    c1 = time.process_time()
    bare = (bb if eng == "bullet" else bm).bare_step_time(scene, n, info["steps"])
    c2 = time.process_time()
    steps = info["steps"]
    print(json.dumps({"full": full, "bare": bare, "steps": steps, "full_cpu": (c1 - c0) / steps,
                      "bare_cpu": (c2 - c1) / steps}), flush=True)
"""

#: (engine, N, simulated seconds per measurement)
JOBS = (("bullet", 1, 0.3), ("bullet", 256, 0.05), ("mujoco", 1, 0.3))


class Worker:
    def __init__(self, repo: Path):
        self.p = subprocess.Popen([sys.executable, "-c", WORKER, str(repo)], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, text=True, cwd=str(repo))
        self.package = json.loads(self.p.stdout.readline())["ready"]

    def run(self, engine: str, n: int, t_end: float) -> dict:
        self.p.stdin.write(json.dumps({"engine": engine, "n": n, "t_end": t_end}) + "\n")
        self.p.stdin.flush()
        return json.loads(self.p.stdout.readline())

    def close(self) -> None:
        self.p.stdin.close()
        self.p.wait()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path, nargs="?", default=Path(__file__).resolve().parent.parent)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--only", default=None, help="comma-separated jobs, e.g. mujoco/1,bullet/1")
    args = ap.parse_args(argv)
    jobs = [j for j in JOBS if args.only is None or f"{j[0]}/{j[1]}" in args.only.split(",")]
    old, new = Worker(args.old.resolve()), Worker(args.new.resolve())
    print(f"old: {old.package}\nnew: {new.package}")
    loads = [os.getloadavg()[0]]
    res = {f"{e}/{n}": {"old": [], "new": []} for e, n, _ in jobs}
    for r in range(args.repeats):
        for e, n, t in jobs:
            pair = (old, new) if r % 2 == 0 else (new, old)   # alternate who goes first
            for w in pair:
                res[f"{e}/{n}"]["old" if w is old else "new"].append(w.run(e, n, t))
        loads.append(os.getloadavg()[0])
        print(f"repeat {r + 1}/{args.repeats} done (load {loads[-1]:.1f})", file=sys.stderr, flush=True)
    old.close()
    new.close()
    print(f"load average (1 min) during the run: {min(loads):.1f} - {max(loads):.1f}; "
          f"medians of {args.repeats} interleaved repeats")
    print("| engine, N | old full/bare | new full/bare | new/old full loop | new/old bare | "
          "new/old full (CPU) | new/old bare (CPU) | old full µs/step |")
    print("|---|---|---|---|---|---|---|---|")
    table = {}
    for key, v in res.items():
        o, w = v["old"], v["new"]
        rat = {"old_full_bare": statistics.median(a["full"] / a["bare"] for a in o),
               "new_full_bare": statistics.median(a["full"] / a["bare"] for a in w),
               "new_old_full": statistics.median(b["full"] / a["full"] for a, b in zip(o, w)),
               "new_old_bare": statistics.median(b["bare"] / a["bare"] for a, b in zip(o, w)),
               "new_old_full_cpu": statistics.median(b["full_cpu"] / a["full_cpu"] for a, b in zip(o, w)),
               "new_old_bare_cpu": statistics.median(b["bare_cpu"] / a["bare_cpu"] for a, b in zip(o, w)),
               "old_full_us": statistics.median(a["full"] for a in o) * 1e6}
        table[key] = {**rat, "raw": v}
        print(f"| {key} | {rat['old_full_bare']:.3f} | {rat['new_full_bare']:.3f} | "
              f"{rat['new_old_full']:.3f} | {rat['new_old_bare']:.3f} | {rat['new_old_full_cpu']:.3f} | "
              f"{rat['new_old_bare_cpu']:.3f} | {rat['old_full_us']:.2f} |")
    if args.json:
        args.json.write_text(json.dumps({"loads": loads, "table": table}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
