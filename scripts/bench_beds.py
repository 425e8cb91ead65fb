"""Speed and scale of beds (issue 25, docs/beds.md): the cost per grain-second at N = 10, 100, 1000
grains in PyBullet and MuJoCo, the recorder's loop against the bare engine step, and memory.

    python scripts/bench_beds.py [--grains 10,100,1000] [--repeats 3] [--steps 400] [--out FILE.json]
                                 [--settle-time 0.005] [--bare-world fresh|run] [--no-warmup]

Per engine and N, in a fresh subprocess each (so that its peak resident memory is its own), after
an untimed warm-up run of 10 grains (the first impact of a process loads numba's cached kernels,
about 0.5 s that fell inside the first repeat's timed loop before; ``--no-warmup``): a
bed of particle A on the paper plate (coverage 1, a strip 2:1, dt = 1e-5 s) is built, packed and
settled (``settle_time``, ``--settle-time``, default 0.005 s), then ``--steps`` steps of the full
bed loop (the shared recorder: the plate drive, one contact read per step, collisions and
overlaps counted, the periodic seam and its twins, the bed's state every 1/16 period) are timed;
then the same number of bare engine steps (``stepSimulation`` / ``mj_step``), alternating,
``--repeats`` times; medians. The bare steps run on (``--bare-world``):

- ``fresh`` (default): a world of the same bed packed and settled alike, the plate held still
  (every grain resting: the engine's costliest state, so loop / bare is a lower bound of the
  loop's overhead);
- ``run``: the run's own world right after its last step (the same bodies, contacts and engine
  caches as the loop had), the plate's and the walls' velocities set to zero first; one settling
  per repeat instead of two (half the cost where settling dominates, as at N = 1000).

Reported: the loop's seconds per grain and simulated second, loop / bare (median loop over
median bare), the bare step per grain, peak RSS [MB] and its growth over the empty process; a
second line gives each repeat's loop / bare (loop and bare measured back to back) and their
median, and the child's CPU and wall seconds. Quote only the ratios (the machine is shared): the
load average is printed.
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
settle_time, bare_world, warmup = float(sys.argv[6]), sys.argv[7], sys.argv[8] == "1"
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
sc = load_scene(scene_path, "A")
D = sc.particle.diameter


def bed_scene(grains):
    length = math.sqrt(2.0 * grains * math.pi / 4.0) * D   # coverage 1 on a 2:1 strip
    return sc.replace(bed=Bed(grains=grains, length=length, width=length / 2.0, settle_time=settle_time))


scene = bed_scene(n)
dt = 1e-5
period_steps = int(round(sc.plate.period / dt))
if warmup:
    # untimed: the first impact in a process loads numba's cached kernels (about 0.5 s, inside
    # the first run's timed loop otherwise)
    simulate(bed_scene(10), backend=engine, n_bounces=None, t_end=(100 + period_steps) * dt, skip=0, dt=dt)
if engine == "bullet":
    import pybullet as pb
    from bullet_salt.backends.bullet import backend as engine_backend
else:
    import mujoco
    from bullet_salt.backends.mujoco import backend as engine_backend


def bare_steps(w):
    # the engine's bare step of world w, timed over ``steps`` steps [s per step]
    if engine == "bullet":
        step = lambda: pb.stepSimulation(w.cid)
    else:
        step = lambda: mujoco.mj_step(w.model, w.data)
    t = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - t) / steps


if bare_world == "run":
    # the bare steps on the run's own world, after its last step and before the backend closes it
    run_bed_fixed = engine_backend.run_bed_fixed
    measured = []

    def run_then_bare(world, *args, **kwargs):
        out = run_bed_fixed(world, *args, **kwargs)
        if engine == "bullet":
            for body in (world.plate, world.walls):     # the plate stopped where the run left it
                pb.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=world.cid)
        else:
            world.plate_qvel[:] = 0.0
        measured.append(bare_steps(world))
        return out
    engine_backend.run_bed_fixed = run_then_bare
loops, bares = [], []
for r in range(repeats):
    t_end = (steps + period_steps) * dt + 0.0
    df = simulate(scene, backend=engine, n_bounces=None, t_end=t_end, skip=0, dt=dt)
    loops.append(df.attrs["loop_time_s"] / df.attrs["steps"])
    if bare_world == "run":
        bares.append(measured.pop())
        continue
    # the bare step on a settled world of the same size (built as the backend builds it)
    if engine == "bullet":
        from bullet_salt.backends.bullet import BulletBed, BulletSettings, choose_units
        st = BulletSettings(); w = BulletBed(scene, dt, st, choose_units(scene, dt, st))
    else:
        from bullet_salt.backends.mujoco import MujocoBed, MujocoSettings, choose_units
        st = MujocoSettings(); w = MujocoBed(scene, dt, st, choose_units(scene, dt, st), friction_correction=True)
    from bullet_salt.backends.stepping import drive_start_step, pack_grains, settle
    w.place_grains(pack_grains(scene, 0, w.units.length), np.zeros((n, 3)))
    settle(w, scene, int(round(settle_time / dt)), drive_start_step(scene, dt))   # as the run settles it
    bares.append(bare_steps(w))
    if hasattr(w, "close"):
        w.close()
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
loop, bare = statistics.median(loops), statistics.median(bares)
print(json.dumps({"engine": engine, "grains": n, "steps": steps, "repeats": repeats,
                  "loop_s_per_step": loop, "bare_s_per_step": bare,
                  "loop_s_per_grain_second": loop / (n * dt), "bare_s_per_grain_second": bare / (n * dt),
                  "loop_over_bare": loop / bare, "peak_rss_mb": rss / 1024.0,
                  "rss_growth_mb": (rss - rss0) / 1024.0,
                  "table_rows": int(len(df)), "bed_state_rows": len(df.attrs["bed"]["state"]["t"]),
                  "settle_time_s": settle_time, "bare_world": bare_world, "warmup": warmup,
                  "loop_s_per_step_repeats": loops, "bare_s_per_step_repeats": bares,
                  "loop_over_bare_repeats": [a / b for a, b in zip(loops, bares)],
                  "loop_over_bare_median_of_repeats": statistics.median(a / b for a, b in zip(loops, bares))}))
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grains", default="10,100,1000")
    ap.add_argument("--engines", default="bullet,mujoco")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--scene", default="models/paper.toml")
    ap.add_argument("--out", default=None)
    ap.add_argument("--settle-time", type=float, default=0.005,
                    help="the bed's settle_time [s] (the run's and the fresh bare world's settling)")
    ap.add_argument("--bare-world", choices=("fresh", "run"), default="fresh",
                    help="the bare steps on a fresh settled world of the same bed (default) or on the "
                         "run's own world after its last step")
    ap.add_argument("--no-warmup", action="store_true",
                    help="no untimed warm-up run (numba's cache load then falls in the first repeat's loop)")
    a = ap.parse_args(argv)
    rows = []
    print(f"load average before: {os.getloadavg()}")
    for n in [int(x) for x in a.grains.split(",")]:
        for engine in a.engines.split(","):
            t = time.perf_counter()
            cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            out = subprocess.run([sys.executable, "-c", CHILD, engine, str(n), str(a.steps), str(a.repeats), a.scene,
                                  repr(a.settle_time), a.bare_world, "0" if a.no_warmup else "1"],
                                 capture_output=True, text=True)
            cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            if out.returncode:
                print(out.stderr[-2000:], file=sys.stderr)
                continue
            row = json.loads(out.stdout.strip().splitlines()[-1])
            row["wall_s"] = time.perf_counter() - t
            row["cpu_s"] = (cpu1.ru_utime + cpu1.ru_stime) - (cpu0.ru_utime + cpu0.ru_stime)
            row["load"] = os.getloadavg()[0]
            rows.append(row)
            print(f"{engine:7s} N={n:5d}: loop {row['loop_s_per_grain_second']:.3g} s per grain-second, "
                  f"loop/bare {row['loop_over_bare']:.2f}, bare {row['bare_s_per_step'] * 1e6 / n:.2f} µs per "
                  f"grain-step, peak RSS {row['peak_rss_mb']:.0f} MB (+{row['rss_growth_mb']:.0f}), load {row['load']:.1f}")
            per = ", ".join(f"{x:.2f}" for x in row["loop_over_bare_repeats"])
            print(f"        loop/bare per repeat [{per}], median {row['loop_over_bare_median_of_repeats']:.2f} "
                  f"(bare world: {row['bare_world']}, settle {row['settle_time_s']:g} s); "
                  f"child {row['cpu_s']:.0f} CPU-s in {row['wall_s']:.0f} s wall")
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
