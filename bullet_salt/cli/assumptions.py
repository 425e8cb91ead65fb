"""``bullet-salt assumptions``: drag beyond Stokes, inclined troughs, elliptical drives
(:mod:`bullet_salt.studies.assumptions`)."""
from __future__ import annotations

import argparse
import math

from ..studies import assumptions
from .common import run_staged, study_inputs, study_parser

__all__ = ["run", "add_parser"]


def run(args: argparse.Namespace) -> int:
    scene, out = study_inputs(args, "ABC")
    plan = assumptions.PLANS.pick(args.quick)
    result = run_staged("assumptions", assumptions.stage_costs(plan), args.quiet,
                        lambda progress: assumptions.study(scene, args.quick, plan=plan, progress=progress))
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
    study_parser(subparsers, "assumptions", "drag law, inclination and elliptical drive vs the paper's model", run,
                 scene="scene TOML with particles A, B, C (default: paper)",
                 quick="small run (smoke tests; too small for conclusions)", quiet=True)
