"""Speed of the MuJoCo backend: its full loop against the bare ``mj_step`` of the same model and
against the PyBullet backend's loop, per sphere-step, in one run.

    python scripts/bench_mujoco.py [--repeats 7] [--sizes 1,16,256] [--json out.json]

For each batch size N, one repeat runs, in this order:
- MuJoCo full loop: ``simulate(scene, backend="mujoco", n_particles=N, t_end=...)`` (plate
  driving, penetration recovery, friction correction, event extraction; timed inside the backend
  as ``attrs["loop_time_s"]``, model construction and table building excluded);
- the same without the friction correction (``friction_correction=False``);
- bare: the same model (``MujocoWorld``: same bodies, same start states) advanced by
  ``mj_step`` alone for the same number of steps: the plates are not driven, so the spheres
  fall onto still plates and bounce on them (the bare cost includes MuJoCo's contact solves);
- PyBullet full loop on the same scene, batch and time span (``backend="bullet"``).
Each figure is the median over the repeats; ratios are medians of the per-repeat ratios. The
machine is shared: quote the ratios, not the absolute times.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import mujoco  # noqa: E402

from bullet_salt import load_scene, simulate  # noqa: E402
from bullet_salt.io import default_scene, dumps  # noqa: E402
from bullet_salt.physics import flight as flight_state, flight_velocity  # noqa: E402
from bullet_salt.backends.mujoco import MujocoSettings, MujocoWorld, choose_units  # noqa: E402
from bullet_salt.simulate import random_starts  # noqa: E402

DT = 1e-5
T_END = {1: 0.3, 16: 0.05}          # simulated seconds per run (0.02 s for larger N)


def bare_step_time(scene, n: int, n_steps: int, dt: float = DT) -> float:
    """Seconds per ``mj_step`` of the backend's model for ``n`` spheres (nothing else done)."""
    st = MujocoSettings()
    units = choose_units(scene, dt, st)
    starts = random_starts(scene, n, 0)
    w = MujocoWorld(scene, n, dt, st, units)
    L, V = units.length, units.velocity
    for i, r in enumerate(starts.itertuples(index=False)):
        x, y, vx, vy = flight_state(0.0, r.x / L, r.y / L, r.vx / V, r.vy / V, w.g, w.k)
        vxh, vyh = flight_velocity(-0.5 * w.dt, vx, vy, w.g, w.k)
        w.set_sphere(i, x, y, vxh, vyh)
    step, m, d = mujoco.mj_step, w.model, w.data
    t0 = time.perf_counter()
    for _ in range(n_steps):
        step(m, d)
    return (time.perf_counter() - t0) / n_steps


def full_step_time(scene, backend: str, n: int, t_end: float, **options) -> tuple[float, dict]:
    """Seconds per step of a backend's full loop, and run facts."""
    df = simulate(scene, backend=backend, n_particles=n, seed=0, skip=0, n_bounces=10 ** 9,
                  t_end=t_end, dt=DT, **options)
    a = df.attrs
    return a["loop_time_s"] / a["steps"], {"steps": a["steps"], "events": len(df)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--particle", default="A")
    ap.add_argument("--sizes", default="1,16,256")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    scene = load_scene(default_scene(), args.particle)
    results = {"dt": DT, "particle": args.particle, "repeats": args.repeats,
               "mujoco": mujoco.__version__, "rows": []}
    print(f"particle {args.particle}, dt = {DT:g} s, medians of {args.repeats} interleaved repeats; "
          "µs per sphere-step (shared machine: compare ratios)")
    print("| N | MuJoCo full | MuJoCo, no correction | MuJoCo bare mj_step | PyBullet full | "
          "full/bare | MuJoCo/PyBullet | no correction/PyBullet | MuJoCo events | PyBullet events |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n in [int(s) for s in args.sizes.split(",")]:
        t_end = T_END.get(n, 0.02)
        runs = {"full": [], "nocorr": [], "bare": [], "bullet": []}
        ratios = {"full/bare": [], "mujoco/bullet": [], "nocorr/bullet": []}
        info = {}
        for _ in range(args.repeats):
            f, info = full_step_time(scene, "mujoco", n, t_end)
            f0, _ = full_step_time(scene, "mujoco", n, t_end, friction_correction=False)
            b = bare_step_time(scene, n, info["steps"])
            p, pinfo = full_step_time(scene, "bullet", n, t_end)
            for key, v in (("full", f), ("nocorr", f0), ("bare", b), ("bullet", p)):
                runs[key].append(v / n)
            ratios["full/bare"].append(f / b)
            ratios["mujoco/bullet"].append(f / p)
            ratios["nocorr/bullet"].append(f0 / p)
        med = {k: statistics.median(v) * 1e6 for k, v in runs.items()}
        rat = {k: statistics.median(v) for k, v in ratios.items()}
        row = {"n": n, "t_end": t_end, "us_per_sphere_step": med, "ratios": rat,
               "all_ratios": ratios, "mujoco_events": info["events"], "bullet_events": pinfo["events"],
               "steps": info["steps"]}
        results["rows"].append(row)
        print(f"| {n} | {med['full']:.3f} | {med['nocorr']:.3f} | {med['bare']:.3f} | {med['bullet']:.3f} | "
              f"{rat['full/bare']:.2f} | {rat['mujoco/bullet']:.2f} | {rat['nocorr/bullet']:.2f} | "
              f"{info['events']} | {pinfo['events']} |", flush=True)
    if args.json:
        args.json.write_text(dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
