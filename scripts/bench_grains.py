"""Cost per grain-second of each grain shape against the sphere, in PyBullet and MuJoCo, in one
run (docs/grains.md, "Speed").

    python scripts/bench_grains.py [--repeats 5] [--t-sim 0.2] [--n 4]

Every case runs ``--n`` grains of particle A's volume (models/paper.toml) on the paper's plate
for ``--t-sim`` simulated seconds at dt = 1e-5 s from the same seeded drops; the cases are
interleaved within each repeat (so load drift hits all alike) and the median wall time per
grain and simulated second is reported with its ratio to the same engine's mass-point sphere
and rotating sphere (c = 0.4). Every engine at its defaults (MuJoCo's grains with their friction
correction; "(raw cone)": without it); PyBullet's ellipsoid is refused and not run. The load
average is printed before and after.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

from bullet_salt import simulate
from bullet_salt.io import default_scene
from bullet_salt.params import load_scene
from bullet_salt.studies.shapes import GRAINS, grain_particle

ENGINES = {"bullet": {}, "mujoco": {}}


def cases(scene):
    out = []
    for be in ENGINES:
        out.append((be, "sphere (mass point)", scene, {}))
        out.append((be, "sphere (rotating)", scene, {"rotation": True, "inertia_factor": 0.4}))
        for g in GRAINS:
            if g in ("sphere", "mass point"):
                continue
            if be == "bullet" and g.startswith("ellipsoid"):
                continue                # refused (docs/grains.md)
            sc = scene.replace(particle=grain_particle(scene.particle, g))
            out.append((be, g, sc, {}))
            if be == "mujoco":          # its default friction correction, and its raw cone
                out.append((be, g + " (raw cone)", sc, {"friction_correction": False}))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--t-sim", type=float, default=0.2)
    ap.add_argument("--n", type=int, default=4)
    args = ap.parse_args()
    scene = load_scene(default_scene(), "A")
    todo = cases(scene)
    print(f"load average before: {os.getloadavg()}")
    times = {(be, name): [] for be, name, _, _ in todo}
    for rep in range(args.repeats):
        for be, name, sc, opts in (todo if rep % 2 == 0 else todo[::-1]):
            t0 = time.perf_counter()
            simulate(sc, be, n_bounces=None, t_end=args.t_sim, n_particles=args.n, seed=rep, skip=0,
                     dt=1e-5, **opts)
            times[be, name].append((time.perf_counter() - t0) / (args.n * args.t_sim))
    print(f"load average after: {os.getloadavg()}")
    print(f"{'engine':8s} {'grain':32s} {'s per grain-s':>14s} {'/ mass point':>13s} {'/ rotating':>11s}")
    for be in ENGINES:
        mp = statistics.median(times[be, "sphere (mass point)"])
        rot = statistics.median(times[be, "sphere (rotating)"])
        for (b, name), ts in times.items():
            if b != be:
                continue
            m = statistics.median(ts)
            print(f"{be:8s} {name:32s} {m:14.3f} {m / mp:13.2f} {m / rot:11.2f}")


if __name__ == "__main__":
    main()
