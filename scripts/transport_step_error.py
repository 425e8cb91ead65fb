"""Transport error of the fixed-step engines against the exact reference, per scene and dt
(issue 23, part 5; docs/engine_limits.md, "Transport error at a fixed step").

For each scene: the reference's transport velocity (many particles, long runs, the transient
skipped) and each engine's at each dt; prints one JSON line per (scene, backend, dt) with the
relative error, its standard error (over particles) and the wall time. Run from the repo root:

    python scripts/transport_step_error.py --out transport_step_error.jsonl [--scenes sugar,A] [--dts 1e-5,2e-6]
"""
from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from bullet_salt import Particle, Plate, Scene, load_scene, simulate
from bullet_salt.io import default_scene


def industrial_trough(e: float = 0.5, mu: float = 0.4, gamma: float | None = None) -> Scene:
    """The issue's trough: 50 Hz, 0.5 mm stroke at 30° (Γ = 2.52), a 500 µm sugar crystal."""
    beta, a = math.radians(30.0), 0.5e-3
    if gamma is not None:
        a = gamma * 9.81 / ((2 * math.pi * 50.0) ** 2 * math.sin(beta))
    return Scene(Plate(ax=a * math.cos(beta), ay=a * math.sin(beta), frequency=50.0),
                 Particle(diameter=500e-6, density=1590.0, restitution=e, friction=mu))


def paper_trough(gamma: float, mu: float = 10.0) -> Scene:
    """The paper's plate direction and frequency (β = 45°, 280 Hz) at throw number Γ, the e = 0,
    drag-free 500 µm particle of the classical theory (μ = 10: PyBullet's cap)."""
    beta = math.radians(45.0)
    a = gamma * 9.81 / ((2 * math.pi * 280.0) ** 2 * math.sin(beta))
    return Scene(Plate(ax=a * math.cos(beta), ay=a * math.sin(beta), frequency=280.0),
                 Particle(diameter=500e-6, density=2500.0, restitution=0.0, friction=mu), drag=False)


def scenes() -> dict[str, tuple[Scene, int, float, float]]:
    """name -> (scene, particles, t_end [s], transient skipped [s])."""
    paper = default_scene()
    out = {"sugar": (industrial_trough(), 4, 8.0, 1.0),
           "sugar_e0": (industrial_trough(e=0.0, mu=10.0), 2, 4.0, 1.0),
           "sugar_mu1": (industrial_trough(mu=1.0), 4, 8.0, 1.0),
           "sugar_g1.5": (industrial_trough(gamma=1.5), 4, 8.0, 1.0),
           "e0_g1.2": (paper_trough(1.2), 2, 1.0, 0.1),
           "e0_g2": (paper_trough(2.0), 2, 1.0, 0.1),
           "e0_g3": (paper_trough(3.0), 2, 1.0, 0.1)}
    for p in "ABC":
        out[p] = (load_scene(paper, p), 16, 4.0, 0.2)
    return out


def transport(df, t0: float) -> np.ndarray:
    """Per-particle transport velocity [m/s] after t0."""
    d = df[df.t > t0]
    g = d.groupby("particle")
    return ((g.x.last() - g.x.first()) / (g.t.last() - g.t.first())).to_numpy(dtype=float)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--scenes", default="sugar,sugar_e0,e0_g1.2,e0_g2,e0_g3,A,B,C")
    ap.add_argument("--dts", default="2e-5,1e-5,5e-6,2e-6")
    ap.add_argument("--backends", default="bullet,mujoco")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    table = scenes()
    dts = [float(x) for x in args.dts.split(",")]
    with open(args.out, "a") as fh:
        for name in args.scenes.split(","):
            sc, n, t_end, t0 = table[name]
            t = time.perf_counter()
            ref = transport(simulate(sc, "reference", n_bounces=None, t_end=t_end, n_particles=n,
                                     seed=args.seed, skip=0), t0)
            vr, sr = float(ref.mean()), float(ref.std(ddof=1) / math.sqrt(len(ref)))
            rec = {"scene": name, "backend": "reference", "dt": None, "v": vr, "sem": sr,
                   "wall_s": time.perf_counter() - t}
            print(json.dumps(rec), file=fh, flush=True)
            for b in args.backends.split(","):
                for dt in dts:
                    t = time.perf_counter()
                    try:
                        v = transport(simulate(sc, b, n_bounces=None, t_end=t_end, n_particles=n,
                                               seed=args.seed, skip=0, dt=dt), t0)
                    except Exception as exc:       # a refusal is a result
                        print(json.dumps({"scene": name, "backend": b, "dt": dt, "error": str(exc)}),
                              file=fh, flush=True)
                        continue
                    # paired: the same starts, so the difference per particle has less noise
                    diff = v / vr - 1.0
                    rec = {"scene": name, "backend": b, "dt": dt, "v": float(v.mean()),
                           "rel_error": float(v.mean() / vr - 1.0),
                           "rel_sem": float(math.hypot(v.std(ddof=1) / math.sqrt(len(v)) / vr, sr / vr)),
                           "per_particle": diff.tolist(), "wall_s": time.perf_counter() - t}
                    print(json.dumps(rec), file=fh, flush=True)


if __name__ == "__main__":
    main()
