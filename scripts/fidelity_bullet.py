"""Fidelity of the PyBullet backend against the exact impact law (single impacts), the free-flight
drift of a 1 mm drop, and the first impacts of a full trajectory against the reference.

    python scripts/fidelity_bullet.py [--phases 12] [--dts 5e-6,1e-5,2e-5] [--json out.json]

Grid: ``--phases`` plate phases × 3 relative normal approach speeds (0.3, 1, 3 Aω) × 3 slip
classes (forward, backward, no-reversal cap), for particles A, B, C of models/paper.toml.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bullet_salt.io import dumps  # noqa: E402
from bullet_salt import load_scene  # noqa: E402
from bullet_salt.studies import fidelity as F  # noqa: E402

SCENE = Path(__file__).resolve().parent.parent / "models" / "paper.toml"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phases", type=int, default=12)
    ap.add_argument("--dts", default="5e-6,1e-5,2e-5")
    ap.add_argument("--particles", default="A,B,C")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    dts = [float(x) for x in args.dts.split(",")]
    out = {"single_impact": [], "drift": [], "first_impacts": []}
    print(f"Single impacts: {args.phases} phases x 3 normal speeds x 3 slips per row; errors / Aω")
    print("| particle | dt [s] | median abs dvx | max abs dvx | median abs dvy | max abs dvy | median abs dt_impact [s] | max abs dt_impact [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.particles.split(","):
        scene = load_scene(SCENE, name)
        for dt in dts:
            s = F.summarize(F.impact_errors(scene, dt=dt, n_phases=args.phases))
            out["single_impact"].append({"particle": name, "dt": dt, **s})
            print(f"| {name} | {dt:g} | {s['median_dvx']:.4f} | {s['max_dvx']:.4f} | {s['median_dvy']:.4f} | "
                  f"{s['max_dvy']:.4f} | {s['median_dt_impact']:.2g} | {s['max_dt_impact']:.2g} |", flush=True)
    print("\nFree-flight drift, 1 mm drop from rest onto a still plate")
    print("| particle | dt [s] | fall time [s] | fall-time error [s] | impact-speed rel. error |")
    print("|---|---|---|---|---|")
    for name in args.particles.split(","):
        scene = load_scene(SCENE, name)
        for dt in dts:
            d = F.drop_drift(scene, 1e-3, dt)
            out["drift"].append({"particle": name, "dt": dt, **d})
            print(f"| {name} | {dt:g} | {d['fall_time_s']:.6f} | {d['fall_time_error_s']:.2g} | "
                  f"{d['impact_speed_rel_error']:.2g} |")
    print("\nFirst 3 impacts of one trajectory (drop from rest 0.5 mm above the stroke at t = 1.23 ms) vs the reference")
    print("| particle | dt [s] | impact | t_ref [s] | time error [steps] | dvx_out / Aω | dvy_out / Aω |")
    print("|---|---|---|---|---|---|---|")
    for name in args.particles.split(","):
        scene = load_scene(SCENE, name)
        for dt in dts:
            fi = F.first_impacts(scene, 3, dt)
            for r in fi.itertuples(index=False):
                out["first_impacts"].append({"particle": name, "dt": dt, **r._asdict()})
                print(f"| {name} | {dt:g} | {r.impact} | {r.t_ref:.6f} | {r.dt_impact_steps:.3f} | "
                      f"{r.dvx_out:.4f} | {r.dvy_out:.4f} |")
    if args.json:
        args.json.write_text(dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
