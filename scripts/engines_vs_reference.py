"""PyBullet and MuJoCo against the exact reference at equal settings, in one run: the README's
table of both engines (same scene, same dt, same cases, same starts).

    python scripts/engines_vs_reference.py [--dt 1e-5] [--phases 12] [--repeats 5]
                                           [--sizes 1,16,256] [--json out.json]

1. Single impacts (``studies.fidelity.impact_errors``): for particles A, B, C of
   models/paper.toml, ``--phases`` plate phases x 3 normal approach speeds (0.3, 1, 3 Aω) x 3
   slip classes, each engine started on the same exact incoming flight 3.37 steps before the
   impact at the same dt, against the exact impact law at the exact impact instant. Errors in
   units of Aω, impact-time errors in steps. MuJoCo's uncorrected cone is shown too.
2. Speed (particle A, random drops of seed 0, the same for every backend): for each batch size
   N, ``--repeats`` interleaved repeats of PyBullet, MuJoCo and the reference over the same
   simulated time. Reported: MuJoCo / PyBullet per sphere-step of the stepping loops
   (``attrs["loop_time_s"]``), and each engine's cost per simulated sphere-second (whole
   ``simulate`` call) against the reference's for the same spheres (the reference runs
   :data:`T_REF` simulated seconds so that its fixed per-call cost, table and monitor, does not
   dominate); medians of the per-repeat ratios. The machine is shared: quote the ratios, not the absolute times (both are in
   the JSON, with the load average before and after).
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bullet_salt import load_scene, simulate  # noqa: E402
from bullet_salt.io import default_scene, dumps  # noqa: E402
from bullet_salt.studies import fidelity as F  # noqa: E402

#: (label, backend, options) of the single-impact rows
RUNS = (("PyBullet", "bullet", {}), ("MuJoCo", "mujoco", {}),
        ("MuJoCo, uncorrected cone", "mujoco", {"friction_correction": False}))
#: simulated seconds per speed run (0.02 s for larger N)
T_SIM = {1: 0.3, 16: 0.05}
#: simulated seconds of the reference's speed runs
T_REF = 10.0


def single_impacts(names, dt: float, phases: int) -> list[dict]:
    rows = []
    print(f"Single impacts at dt = {dt:g} s: {phases} phases x 3 normal speeds x 3 slips per row; errors / Aω")
    print("| particle | engine | median abs dvx | max abs dvx | median abs dvy | max abs dvy | "
          "max abs dt_impact [steps] |")
    print("|---|---|---|---|---|---|---|")
    for name in names:
        scene = load_scene(default_scene(), name)
        for label, backend, opts in RUNS:
            t0 = time.perf_counter()
            e = F.impact_errors(scene, backend=backend, dt=dt, n_phases=phases, **opts)
            s = F.summarize(e)
            steps = float(e["dt_impact_steps"].abs().max())
            rows.append({"particle": name, "engine": label, "backend": backend, "options": opts, "dt": dt,
                         **s, "max_dt_impact_steps": steps, "wall_s": time.perf_counter() - t0})
            print(f"| {name} | {label} | {s['median_dvx']:.4f} | {s['max_dvx']:.4f} | {s['median_dvy']:.4f} | "
                  f"{s['max_dvy']:.4f} | {steps:.1e} |", flush=True)
    return rows


def _timed(scene, backend: str, n: int, t_sim: float, dt: float) -> tuple[float, float, int]:
    """(stepping-loop seconds per sphere-step or NaN, whole-call seconds, events) of one run."""
    opts = {} if backend == "reference" else {"dt": dt}
    t0 = time.perf_counter()
    # the reference sizes its row buffer from n_bounces: give it a cap above the events of t_sim
    nb = 10 ** 9 if backend != "reference" else int(3000 * t_sim) + 100
    df = simulate(scene, backend=backend, n_particles=n, seed=0, skip=0, n_bounces=nb, t_end=t_sim, **opts)
    call = time.perf_counter() - t0
    a = df.attrs
    loop = a["loop_time_s"] / (a["steps"] * n) if "loop_time_s" in a else float("nan")
    return loop, call, len(df)


def speed(sizes, repeats: int, dt: float, particle: str = "A") -> list[dict]:
    scene = load_scene(default_scene(), particle)
    simulate(scene, n_bounces=5)                     # reference JIT loaded outside the timings
    rows = []
    print(f"\nSpeed, particle {particle}, dt = {dt:g} s, medians of {repeats} interleaved repeats "
          "(ratios only: shared machine)")
    print(f"| N | simulated s (reference {T_REF:g}) | MuJoCo / PyBullet (loop per sphere-step) | "
          "PyBullet / reference (per sphere-second) | MuJoCo / reference (per sphere-second) | "
          "events PyBullet / MuJoCo / reference |")
    print("|---|---|---|---|---|---|")
    for n in sizes:
        t_sim = T_SIM.get(n, 0.02)
        got = {b: [] for b in ("bullet", "mujoco", "reference")}
        for _ in range(repeats):
            for b in got:
                got[b].append(_timed(scene, b, n, T_REF if b == "reference" else t_sim, dt))
        r_loop = statistics.median(m[0] / p[0] for m, p in zip(got["mujoco"], got["bullet"]))
        f = T_REF / t_sim       # per simulated sphere-second
        r_b = statistics.median(f * p[1] / r[1] for p, r in zip(got["bullet"], got["reference"]))
        r_m = statistics.median(f * m[1] / r[1] for m, r in zip(got["mujoco"], got["reference"]))
        ev = {b: got[b][0][2] for b in got}
        rows.append({"n": n, "t_sim": t_sim, "mujoco_over_bullet_loop": r_loop, "bullet_over_reference_call": r_b,
                     "mujoco_over_reference_call": r_m, "events": ev,
                     "raw": {b: [list(x) for x in v] for b, v in got.items()}})
        print(f"| {n} | {t_sim:g} | {r_loop:.2f} | {r_b:.3g} | {r_m:.3g} | {ev['bullet']} / {ev['mujoco']} / "
              f"{ev['reference']} |", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, default=1e-5)
    ap.add_argument("--phases", type=int, default=12)
    ap.add_argument("--particles", default="A,B,C")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sizes", default="1,16,256")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    import mujoco
    import pybullet
    t0 = time.perf_counter()
    out = {"dt": args.dt, "phases": args.phases, "mujoco": mujoco.__version__,
           "pybullet_api": pybullet.getAPIVersion(), "loadavg_start": list(os.getloadavg()),
           "cpu_count": os.cpu_count()}
    out["single_impact"] = single_impacts(args.particles.split(","), args.dt, args.phases)
    out["speed"] = speed([int(s) for s in args.sizes.split(",")], args.repeats, args.dt)
    out["loadavg_end"] = list(os.getloadavg())
    out["wall_s"] = time.perf_counter() - t0
    print(f"\nload average (1 min) {out['loadavg_start'][0]:.2f} at start, {out['loadavg_end'][0]:.2f} at end, "
          f"{os.cpu_count()} cores; {out['wall_s']:.0f} s wall")
    if args.json:
        args.json.write_text(dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
