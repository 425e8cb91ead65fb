"""Fidelity of the MuJoCo backend against the exact impact law (single impacts), with and without
the friction-row correction, next to PyBullet in the same run; the free-flight drift of a 1 mm
drop; the first impacts of a full trajectory against the reference.

    python scripts/fidelity_mujoco.py [--phases 12] [--dts 5e-6,1e-5,2e-5] [--json out.json]

Grid: ``--phases`` plate phases × 3 relative normal approach speeds (0.3, 1, 3 Aω) × 3 slip
classes (forward, backward, no-reversal cap), for particles A, B, C of models/paper.toml
(bullet_salt.fidelity). Errors in units of the plate speed amplitude Aω; impact-time errors in
seconds and in steps.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bullet_salt import load_scene  # noqa: E402
from bullet_salt.io import default_scene, dumps  # noqa: E402
from bullet_salt.studies import fidelity as F  # noqa: E402

SCENE = default_scene()
#: (label, backend, options)
RUNS = (("mujoco", "mujoco", {}),
        ("mujoco, no correction", "mujoco", {"friction_correction": False}),
        ("pybullet", "bullet", {}))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phases", type=int, default=12)
    ap.add_argument("--dts", default="5e-6,1e-5,2e-5")
    ap.add_argument("--particles", default="A,B,C")
    ap.add_argument("--rotation", action="store_true",
                    help="also the rotating sphere (c = 0.4, incident ω r = 0, ±Aω)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    dts = [float(x) for x in args.dts.split(",")]
    names = args.particles.split(",")
    out = {"single_impact": [], "rotation": [], "drift": [], "first_impacts": []}
    print(f"Single impacts: {args.phases} phases x 3 normal speeds x 3 slips per row; errors / Aω")
    print("| particle | dt [s] | run | median abs dvx | max abs dvx | median abs dvy | max abs dvy | "
          "max abs dt_impact [steps] |")
    print("|---|---|---|---|---|---|---|---|")
    for name in names:
        scene = load_scene(SCENE, name)
        for dt in dts:
            for label, backend, opts in RUNS:
                e = F.impact_errors(scene, backend=backend, dt=dt, n_phases=args.phases, **opts)
                s = F.summarize(e)
                steps = float(e["dt_impact_steps"].abs().max())
                out["single_impact"].append({"particle": name, "dt": dt, "run": label, **s,
                                             "max_dt_impact_steps": steps})
                print(f"| {name} | {dt:g} | {label} | {s['median_dvx']:.4f} | {s['max_dvx']:.4f} | "
                      f"{s['median_dvy']:.4f} | {s['max_dvy']:.4f} | {steps:.1e} |", flush=True)
    if args.rotation:
        print("\nRotating sphere (c = 0.4), incident ω r = 0, ±Aω; errors / Aω")
        print("| particle | dt [s] | run | median abs dvx | max abs dvx | median abs dvy | max abs dvy | "
              "median abs d(ωr) | max abs d(ωr) |")
        print("|---|---|---|---|---|---|---|---|---|")
        for name in names:
            scene = load_scene(SCENE, name)
            for dt in dts:
                for label, backend, opts in RUNS:
                    e = F.impact_errors(scene, backend=backend, dt=dt, n_phases=args.phases,
                                        inertia_factor=0.4, spins=(0.0, 1.0, -1.0), **opts)
                    s = F.summarize(e)
                    out["rotation"].append({"particle": name, "dt": dt, "run": label, **s})
                    print(f"| {name} | {dt:g} | {label} | {s['median_dvx']:.4f} | {s['max_dvx']:.4f} | "
                          f"{s['median_dvy']:.4f} | {s['max_dvy']:.4f} | {s['median_dspin']:.4f} | "
                          f"{s['max_dspin']:.4f} |", flush=True)
    print("\nFree-flight drift, 1 mm drop from rest onto a still plate")
    print("| particle | dt [s] | drag coupling | fall time [s] | fall-time error [s] | impact-speed rel. error | PyBullet fall-time error [s] | PyBullet impact-speed rel. error |")
    print("|---|---|---|---|---|---|---|---|")
    for name in names:
        scene = load_scene(SCENE, name)
        for dt in dts:
            b = F.drop_drift(scene, 1e-3, dt, backend="bullet")
            for coupling in ("exact", "viscosity"):
                try:
                    d = F.drop_drift(scene, 1e-3, dt, backend="mujoco", drag_coupling=coupling)
                except ValueError as exc:
                    print(f"| {name} | {dt:g} | {coupling} | refused: {exc} | | | | |")
                    continue
                out["drift"].append({"particle": name, "dt": dt, "drag_coupling": coupling, **d,
                                     "bullet": b})
                print(f"| {name} | {dt:g} | {coupling} | {d['fall_time_s']:.6f} | {d['fall_time_error_s']:.2g} | "
                      f"{d['impact_speed_rel_error']:.2g} | {b['fall_time_error_s']:.2g} | "
                      f"{b['impact_speed_rel_error']:.2g} |")
    print("\nFirst 3 impacts of one trajectory (drop from rest 0.5 mm above the stroke at t = 1.23 ms) vs the reference")
    print("| particle | dt [s] | impact | t_ref [s] | MuJoCo time error [steps] | dvx_out / Aω | dvy_out / Aω | PyBullet time error [steps] | dvx_out / Aω | dvy_out / Aω |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        scene = load_scene(SCENE, name)
        for dt in dts:
            fm = F.first_impacts(scene, 3, dt, backend="mujoco")
            fb = F.first_impacts(scene, 3, dt, backend="bullet")
            for r, q in zip(fm.itertuples(index=False), fb.itertuples(index=False)):
                out["first_impacts"].append({"particle": name, "dt": dt, "mujoco": r._asdict(),
                                             "bullet": q._asdict()})
                print(f"| {name} | {dt:g} | {r.impact} | {r.t_ref:.6f} | {r.dt_impact_steps:.3f} | "
                      f"{r.dvx_out:.4f} | {r.dvy_out:.4f} | {q.dt_impact_steps:.3f} | {q.dvx_out:.4f} | "
                      f"{q.dvy_out:.4f} |")
    if args.json:
        args.json.write_text(dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
