"""Fidelity of the PyBullet rotating sphere (rotation=True, solid sphere c = 0.4) against the
rotating reference's impact law: single impacts, errors of v_x, v_y and ω r in units of Aω.

    python scripts/fidelity_rotation.py [--phases 12] [--dts 5e-6,1e-5,2e-5] [--json out.json]

Grid per row: ``--phases`` plate phases × 3 relative normal approach speeds (0.3, 1, 3 Aω) ×
3 slip classes (forward, backward, cap; slip scaled by 1 + Q) × incident ω r = 0, +Aω, -Aω,
for particles A, B, C of models/paper.toml. Mass-point rows (same phases, speeds and slips)
are printed next to them for comparison.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bullet_salt.io import dumps  # noqa: E402
from bullet_salt import load_scene  # noqa: E402
from bullet_salt.studies import fidelity as F  # noqa: E402

SCENE = Path(__file__).resolve().parent.parent / "models" / "paper.toml"
SPINS = (0.0, 1.0, -1.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phases", type=int, default=12)
    ap.add_argument("--dts", default="5e-6,1e-5,2e-5")
    ap.add_argument("--particles", default="A,B,C")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    dts = [float(x) for x in args.dts.split(",")]
    rows = []
    t0 = time.perf_counter()
    print(f"Single impacts: {args.phases} phases x 3 normal speeds x 3 slips (x 3 spins when rotating); "
          "errors / Aω")
    print("| particle | model | dt [s] | cases | median abs dvx | max abs dvx | median abs dvy | max abs dvy "
          "| median abs d(ωr) | max abs d(ωr) | max abs dt_impact [s] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in args.particles.split(","):
        scene = load_scene(SCENE, name)
        for dt in dts:
            for model, kw in (("mass point", {}), ("rotating", {"inertia_factor": 0.4, "spins": SPINS})):
                s = F.summarize(F.impact_errors(scene, dt=dt, n_phases=args.phases, **kw))
                rows.append({"particle": name, "model": model, "dt": dt, **s})
                spin = (f"{s['median_dspin']:.4f} | {s['max_dspin']:.4f}" if "max_dspin" in s else "- | -")
                print(f"| {name} | {model} | {dt:g} | {s['n_cases']} | {s['median_dvx']:.4f} | {s['max_dvx']:.4f} "
                      f"| {s['median_dvy']:.4f} | {s['max_dvy']:.4f} | {spin} | {s['max_dt_impact']:.2g} |",
                      flush=True)
    print(f"\n{time.perf_counter() - t0:.0f} s wall")
    if args.json:
        args.json.write_text(dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
