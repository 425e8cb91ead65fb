"""Signed single-impact errors (bias) of both engines for the paper's particles (issue 23, part
4): the fidelity grid of ``studies.fidelity.impact_errors`` at dt, with the *mean* signed
rebound error next to the median |error| the README quotes. A chaotic attractor integrates a
bias impact after impact, while zero-mean errors only add noise.

    python scripts/mujoco_b_bias.py [--dt 1e-5] [--phases 24] [--particles A,B,C]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from bullet_salt import load_scene  # noqa: E402
from bullet_salt.io import default_scene  # noqa: E402
from bullet_salt.studies import fidelity as F  # noqa: E402

RUNS = (("PyBullet", "bullet", {}), ("MuJoCo", "mujoco", {}),
        ("MuJoCo, no friction correction", "mujoco", {"friction_correction": False}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, default=1e-5)
    ap.add_argument("--phases", type=int, default=24)
    ap.add_argument("--particles", default="A,B,C")
    args = ap.parse_args()
    print("| particle | engine | mean dvy | s.e. | median abs dvy | mean dvx | s.e. | median abs dvx |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.particles.split(","):
        scene = load_scene(default_scene(), name)
        for label, backend, opts in RUNS:
            e = F.impact_errors(scene, backend=backend, dt=args.dt, n_phases=args.phases, **opts)
            dvy, dvx = e["dvy"].to_numpy(), e["dvx"].to_numpy()
            se = lambda a: a.std(ddof=1) / np.sqrt(len(a))  # noqa: E731
            print(f"| {name} | {label} | {dvy.mean():+.2e} | {se(dvy):.1e} | {np.median(abs(dvy)):.2e} | "
                  f"{dvx.mean():+.2e} | {se(dvx):.1e} | {np.median(abs(dvx)):.2e} |", flush=True)


if __name__ == "__main__":
    main()
