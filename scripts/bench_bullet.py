"""Speed of the PyBullet backend: full loop versus the bare ``stepSimulation`` of the same world.

    python scripts/bench_bullet.py [--repeats 5] [--json out.json]

For each batch size N the full loop is ``simulate(scene, backend="bullet", n_particles=N,
t_end=...)`` (plate driving, drag, contact watch, event extraction; timed inside the backend as
``attrs["loop_time_s"]``, world construction and table building excluded), and the bare cost is
the same world (same bodies, same start states, built by ``BulletWorld``) advanced by
``stepSimulation`` alone for the same number of steps. In the bare world the undriven plate
falls with the spheres, so it has (almost) no contacts: the ratio full/bare therefore also
charges the full loop with the contact solving it does. Full and bare runs alternate and each
figure is the median of the repeats, measured in one process (the machine is shared).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import pybullet as pb  # noqa: E402

from bullet_salt.io import dumps  # noqa: E402
from bullet_salt import load_scene, simulate  # noqa: E402
from bullet_salt.backends.bullet import BulletSettings, BulletWorld, choose_units  # noqa: E402
from bullet_salt.physics import flight, flight_velocity  # noqa: E402
from bullet_salt.simulate import random_starts  # noqa: E402

DT = 1e-5


def bare_step_time(scene, n: int, n_steps: int, dt: float = DT) -> float:
    """Seconds per stepSimulation of the backend's world for ``n`` spheres (nothing else done)."""
    st = BulletSettings()
    units = choose_units(scene, dt, st)
    starts = random_starts(scene, n, 0)
    with BulletWorld(scene, n, dt, st, units) as w:
        L, V = units.length, units.velocity
        for i, r in enumerate(starts.itertuples(index=False)):
            x, y, vx, vy = flight(0.0, r.x / L, r.y / L, r.vx / V, r.vy / V, w.g, w.k)
            vxh, vyh = flight_velocity(-0.5 * w.dt, vx, vy, w.g, w.k)
            w.set_sphere(i, x, y, vxh, vyh)
        step, c = pb.stepSimulation, w.cid
        t0 = time.perf_counter()
        for _ in range(n_steps):
            step(c)
        return (time.perf_counter() - t0) / n_steps


def full_step_time(scene, n: int, t_end: float, dt: float = DT) -> tuple[float, dict]:
    """Seconds per step of the backend's full loop, and run facts."""
    df = simulate(scene, backend="bullet", n_particles=n, seed=0, skip=0, n_bounces=10 ** 9,
                  t_end=t_end, dt=dt)
    a = df.attrs
    return a["loop_time_s"] / a["steps"], {"steps": a["steps"], "events": len(df),
                                            "contact_queries": a["contact_queries"],
                                            "wall_time_s": a["wall_time_s"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--particle", default="A")
    ap.add_argument("--sizes", default="1,16,64,256,1024")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    scene = load_scene(Path(__file__).resolve().parent.parent / "models" / "paper.toml", args.particle)
    results = {"dt": DT, "particle": args.particle, "repeats": args.repeats, "rows": []}

    # wall time per simulated second, 1 sphere (whole simulate call, 1 s simulated)
    walls = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        simulate(scene, backend="bullet", n_particles=1, seed=0, skip=0, n_bounces=10 ** 9,
                 t_end=1.0, dt=DT)
        walls.append(time.perf_counter() - t0)
    results["wall_per_sim_second_1_sphere_s"] = statistics.median(walls)
    print(f"1 sphere, dt = {DT:g} s: wall time per simulated second = {statistics.median(walls):.3f} s "
          f"(median of {args.repeats}; {[round(x, 3) for x in walls]})")

    print("| N | bare µs/step | full µs/step | full/bare | bare sphere-steps/s | full sphere-steps/s | contact queries / steps |")
    print("|---|---|---|---|---|---|---|")
    for n in [int(s) for s in args.sizes.split(",")]:
        t_end = 0.3 if n == 1 else (0.05 if n <= 256 else 0.02)
        bares, fulls, ratios = [], [], []
        info = {}
        for _ in range(args.repeats):
            f, info = full_step_time(scene, n, t_end)
            b = bare_step_time(scene, n, info["steps"])
            fulls.append(f)
            bares.append(b)
            ratios.append(f / b)
        fb, ff, rr = statistics.median(bares), statistics.median(fulls), statistics.median(ratios)
        row = {"n": n, "bare_us_per_step": fb * 1e6, "full_us_per_step": ff * 1e6, "ratio": rr,
               "bare_sphere_steps_per_s": n / fb, "full_sphere_steps_per_s": n / ff,
               "ratios": ratios, **info}
        results["rows"].append(row)
        print(f"| {n} | {fb * 1e6:.2f} | {ff * 1e6:.2f} | {rr:.2f} | {n / fb:.3g} | {n / ff:.3g} | "
              f"{info['contact_queries']}/{info['steps']} |", flush=True)
    if args.json:
        args.json.write_text(dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
