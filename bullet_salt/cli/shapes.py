"""``bullet-salt shapes``: the effective mass point (e, μ) of grains that are not spheres
(:mod:`bullet_salt.studies.shapes`; docs/grains.md)."""
from __future__ import annotations

import argparse
import sys

from ..studies import shapes
from .common import study_inputs, study_parser

__all__ = ["run", "add_parser"]


def run(args: argparse.Namespace) -> int:
    scene, out = study_inputs(args, [args.particle])
    result = shapes.study(scene, args.quick, particle=args.particle, backend=args.backend,
                          log=lambda s: print(s, file=sys.stderr))
    paths = shapes.write_outputs(result, out)
    for r in result["rows"]:
        print(f"{r['setting']}, {r['grain']}: e = {r['e']:.3f} ± {r['sigma_e']:.3f}, "
              f"mu = {r['mu']:.3f} ± {r['sigma_mu']:.3f}, chi2/dof = {r['chi2_dof']:.2f} ({r['dof']}), "
              f"transport / sphere = {r.get('transport_ratio', float('nan')):.3f}")
    print(f"wrote {paths['md']}, {paths['figure']}")
    return 0


def add_parser(subparsers) -> None:
    """Register ``bullet-salt shapes --out DIR [--scene FILE] [--particle A] [--quick]``."""
    p = study_parser(subparsers, "shapes", "grains that are not spheres: the mass point (e, mu) that "
                                           "describes each, its chi2, and transport vs the sphere", run,
                     scene="scene TOML (default: paper)", quick=None)       # --quick after its own options
    p.add_argument("--particle", default="A", help="the particle whose volume, density, e and mu the grains take")
    p.add_argument("--backend", choices=("bullet", "mujoco"), default="bullet",
                   help="the engine that runs the grains (default bullet; mujoco needs its extra)")
    p.add_argument("--quick", action="store_true",
                   help="smoke run (sphere and cube on the paper's plate, seconds; too small for conclusions)")
