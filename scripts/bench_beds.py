"""Speed and scale of beds (issue 25, docs/beds.md): the cost per grain-second at N = 10, 100, 1000
grains in PyBullet and MuJoCo, the recorder's loop against the bare engine step, and memory.

    python scripts/bench_beds.py [--grains 10,100,1000] [--repeats 3] [--steps 400] [--out FILE.json]

Per engine and N, in a fresh subprocess each (so that its peak resident memory is its own): a
bed of particle A on the paper plate (coverage 1, a strip 2:1, dt = 1e-5 s) is built, packed and
settled (``settle_time`` 0.005 s), then ``--steps`` steps of the full bed loop (the shared
recorder: the plate drive, one contact read per step, collisions and overlaps counted, the
periodic seam and its twins, the bed's state every 1/16 period) are timed; then the same number
of bare engine steps (``stepSimulation`` / ``mj_step``) on a world of the same bed packed and
settled alike, the plate held still (every grain resting: the engine's costliest state, so
loop / bare is a lower bound of the loop's overhead), alternating, ``--repeats`` times; medians. Reported: the loop's seconds per grain and
simulated second, loop / bare, the bare step per grain, peak RSS [MB] and its growth over the
empty process. Quote only the ratios (the machine is shared): the load average is printed.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

CHILD = r"""
import json, math, os, resource, statistics, sys, time
import numpy as np
from bullet_salt import Bed, load_scene, simulate
from bullet_salt.backends.stepping import FixedStepRecorder, BedSampler, sample_every
engine, n, steps, repeats, scene_path = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
sc = load_scene(scene_path, "A")
D = sc.particle.diameter
length = math.sqrt(2.0 * n * math.pi / 4.0) * D            # coverage 1 on a 2:1 strip
scene = sc.replace(bed=Bed(grains=n, length=length, width=length / 2.0, settle_time=0.005))
dt = 1e-5
period_steps = int(round(sc.plate.period / dt))
loops, bares = [], []
for r in range(repeats):
    t_end = (steps + period_steps) * dt + 0.0
    df = simulate(scene, backend=engine, n_bounces=None, t_end=t_end, skip=0, dt=dt)
    loops.append(df.attrs["loop_time_s"] / df.attrs["steps"])
    # the bare step on a settled world of the same size (built as the backend builds it)
    if engine == "bullet":
        import pybullet as pb
        from bullet_salt.backends.bullet import BulletBed, BulletSettings, choose_units
        st = BulletSettings(); w = BulletBed(scene, dt, st, choose_units(scene, dt, st))
        step = lambda: pb.stepSimulation(w.cid)
    else:
        import mujoco
        from bullet_salt.backends.mujoco import MujocoBed, MujocoSettings, choose_units
        st = MujocoSettings(); w = MujocoBed(scene, dt, st, choose_units(scene, dt, st), friction_correction=True)
        step = lambda: mujoco.mj_step(w.model, w.data)
    from bullet_salt.backends.stepping import drive_start_step, pack_grains, settle
    w.place_grains(pack_grains(scene, 0, w.units.length), np.zeros((n, 3)))
    settle(w, scene, int(round(0.005 / dt)), drive_start_step(scene, dt))   # as the run settles it
    t = time.perf_counter()
    for _ in range(steps):
        step()
    bares.append((time.perf_counter() - t) / steps)
    if hasattr(w, "close"):
        w.close()
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
loop, bare = statistics.median(loops), statistics.median(bares)
print(json.dumps({"engine": engine, "grains": n, "steps": steps, "repeats": repeats,
                  "loop_s_per_step": loop, "bare_s_per_step": bare,
                  "loop_s_per_grain_second": loop / (n * dt), "bare_s_per_grain_second": bare / (n * dt),
                  "loop_over_bare": loop / bare, "peak_rss_mb": rss / 1024.0,
                  "rss_growth_mb": (rss - rss0) / 1024.0,
                  "table_rows": int(len(df)), "bed_state_rows": len(df.attrs["bed"]["state"]["t"])}))
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grains", default="10,100,1000")
    ap.add_argument("--engines", default="bullet,mujoco")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--scene", default="models/paper.toml")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    rows = []
    print(f"load average before: {os.getloadavg()}")
    for n in [int(x) for x in a.grains.split(",")]:
        for engine in a.engines.split(","):
            t = time.perf_counter()
            out = subprocess.run([sys.executable, "-c", CHILD, engine, str(n), str(a.steps), str(a.repeats), a.scene],
                                 capture_output=True, text=True)
            if out.returncode:
                print(out.stderr[-2000:], file=sys.stderr)
                continue
            row = json.loads(out.stdout.strip().splitlines()[-1])
            row["wall_s"] = time.perf_counter() - t
            row["load"] = os.getloadavg()[0]
            rows.append(row)
            print(f"{engine:7s} N={n:5d}: loop {row['loop_s_per_grain_second']:.3g} s per grain-second, "
                  f"loop/bare {row['loop_over_bare']:.2f}, bare {row['bare_s_per_step'] * 1e6 / n:.2f} µs per "
                  f"grain-step, peak RSS {row['peak_rss_mb']:.0f} MB (+{row['rss_growth_mb']:.0f}), load {row['load']:.1f}")
    by = {(r["engine"], r["grains"]): r for r in rows}
    for n in sorted({r["grains"] for r in rows}):
        if ("bullet", n) in by and ("mujoco", n) in by:
            print(f"N={n}: MuJoCo / PyBullet loop per grain-second = "
                  f"{by['mujoco', n]['loop_s_per_grain_second'] / by['bullet', n]['loop_s_per_grain_second']:.2f}")
    print(f"load average after: {os.getloadavg()}")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
