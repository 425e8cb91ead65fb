"""``bullet-salt shapes``: the effective mass point (e, μ) of grains that are not spheres
(:mod:`bullet_salt.studies.shapes`; docs/grains.md)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..io import default_scene, prepare_out_dir
from ..params import load_scene
from ..studies import shapes

__all__ = ["run", "add_parser"]


def run(args: argparse.Namespace) -> int:
    scene = Path(args.scene) if args.scene else default_scene()
    load_scene(scene, args.particle)          # the input checked before any output exists
    out = prepare_out_dir(args.out)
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
    p = subparsers.add_parser("shapes", help="grains that are not spheres: the mass point (e, mu) that "
                                             "describes each, its chi2, and transport vs the sphere")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scene", default=None, help="scene TOML (default: paper)")
    p.add_argument("--particle", default="A", help="the particle whose volume, density, e and mu the grains take")
    p.add_argument("--backend", choices=("bullet", "mujoco"), default="bullet",
                   help="the engine that runs the grains (default bullet; mujoco needs its extra)")
    p.add_argument("--quick", action="store_true",
                   help="smoke run (sphere and cube on the paper's plate, seconds; too small for conclusions)")
    p.set_defaults(func=run)
