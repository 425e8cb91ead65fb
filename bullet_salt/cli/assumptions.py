"""``bullet-salt assumptions``: drag beyond Stokes, inclined troughs, elliptical drives
(:mod:`bullet_salt.studies.assumptions`)."""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from ..io import default_scene, prepare_out_dir
from ..params import load_scene
from ..studies import assumptions
from .common import progress_line

__all__ = ["run", "add_parser"]


def run(args: argparse.Namespace) -> int:
    scene = Path(args.scene) if args.scene else default_scene()
    for p in "ABC":  # every input checked before any output exists
        load_scene(scene, p)
    out = prepare_out_dir(args.out)
    plan = assumptions.PLANS.pick(args.quick)
    costs = assumptions.stage_costs(plan)
    bar = progress_line("assumptions", sum(costs.values()), enabled=not args.quiet, count=len(costs), unit="stages")
    bar.show()
    try:
        result = assumptions.study(scene, args.quick, plan=plan,
                                   progress=lambda stage, cost: bar.advance(cost, f"done {stage}"))
    finally:
        bar.close()
    paths = assumptions.write_outputs(result, out)
    s = assumptions.summary(result)
    for p, r in s["transport_ratio"].items():
        b = s["bullet_transport_ratio"][p]
        print(f"particle {p}: transport velocity Schiller-Naumann/Stokes = {r['ratio']:.3f} ± {r['sem']:.3f} "
              f"(PyBullet {b['ratio']:.3f} ± {b['sem']:.3f}); largest Re {s['max_reynolds'][p]:.3g}")
    stall = ", ".join(f"φ_x {k}: {v:.2f}°" for k, v in s["stall_inclination_deg"].items() if math.isfinite(v))
    print(f"uphill stall (particle A): {stall or 'none in the grid'}; wrote {paths['md']}")
    return 0


def add_parser(subparsers) -> None:
    """Register ``bullet-salt assumptions --out DIR [--scene FILE] [--quick]``."""
    p = subparsers.add_parser("assumptions", help="drag law, inclination and elliptical drive vs the paper's model")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scene", default=None, help="scene TOML with particles A, B, C (default: paper)")
    p.add_argument("--quick", action="store_true", help="small run (smoke tests; too small for conclusions)")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    p.set_defaults(func=run)
