"""``bullet-salt rotation``: rotating sphere vs the paper's mass point (:mod:`bullet_salt.studies.rotation`)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..io import default_scene, prepare_out_dir
from ..params import load_scene
from ..studies import rotation
from .common import progress_line

__all__ = ["run", "add_parser"]


def run(args: argparse.Namespace) -> int:
    scene = Path(args.scene) if args.scene else default_scene()
    for p in "ABC":  # every input checked before any output exists
        load_scene(scene, p)
    out = prepare_out_dir(args.out)
    plan = rotation.PLANS.pick(args.quick)
    engines, _ = rotation.available_engines()
    costs = rotation.stage_costs(plan, engines)
    bar = progress_line("rotation", sum(costs.values()), enabled=not args.quiet, count=len(costs), unit="stages")
    bar.show()
    try:
        result = rotation.study(scene, args.quick, plan=plan, engines=engines,
                                progress=lambda stage, cost: bar.advance(cost, f"done {stage}"))
    finally:
        bar.close()
    paths = rotation.write_outputs(result, out)
    s = rotation.summary(result)
    for p, r in s["transport_ratio"].items():
        print(f"particle {p}: transport velocity rotating/mass point = {r['ratio']:.3f} ± {r['sem']:.3f}")
    for e in s["engines"]:
        name = rotation.ENGINE_LABELS.get(e, e)
        for p, r in s[f"{e}_transport_ratio"].items():
            print(f"particle {p} ({name}): transport velocity rotating/mass point = {r['ratio']:.3f} ± {r['sem']:.3f}")
    for n in s["notes"]:
        print(f"note: {n}", file=sys.stderr)
    print(f"map ratio range {s['map_ratio_min']:.2f} .. {s['map_ratio_max']:.2f}; wrote {paths['md']}")
    return 0


def add_parser(subparsers) -> None:
    """Register ``bullet-salt rotation --out DIR [--scene FILE] [--quick]``."""
    p = subparsers.add_parser("rotation", help="rotating sphere vs mass point: reference, PyBullet and MuJoCo (if installed); statistics, map, conclusions")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scene", default=None, help="scene TOML with particles A, B, C (default: paper)")
    p.add_argument("--quick", action="store_true", help="small run (about a tenth of the events)")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    p.set_defaults(func=run)
