"""``bullet-salt rotation``: rotating sphere vs the paper's mass point (:mod:`bullet_salt.studies.rotation`)."""
from __future__ import annotations

import argparse

from ..studies import rotation
from .common import print_notes, run_staged, study_inputs, study_parser

__all__ = ["run", "add_parser"]


def run(args: argparse.Namespace) -> int:
    scene, out = study_inputs(args, "ABC")
    plan = rotation.PLANS.pick(args.quick)
    engines, _ = rotation.available_engines()
    result = run_staged("rotation", rotation.stage_costs(plan, engines), args.quiet,
                        lambda progress: rotation.study(scene, args.quick, plan=plan, engines=engines,
                                                        progress=progress))
    paths = rotation.write_outputs(result, out)
    s = rotation.summary(result)
    for p, r in s["transport_ratio"].items():
        print(f"particle {p}: transport velocity rotating/mass point = {r['ratio']:.3f} ± {r['sem']:.3f}")
    for e in s["engines"]:
        name = rotation.ENGINE_LABELS.get(e, e)
        for p, r in s[f"{e}_transport_ratio"].items():
            print(f"particle {p} ({name}): transport velocity rotating/mass point = {r['ratio']:.3f} ± {r['sem']:.3f}")
    print_notes(s["notes"])
    print(f"map ratio range {s['map_ratio_min']:.2f} .. {s['map_ratio_max']:.2f}; wrote {paths['md']}")
    return 0


def add_parser(subparsers) -> None:
    """Register ``bullet-salt rotation --out DIR [--scene FILE] [--quick]``."""
    study_parser(subparsers, "rotation", "rotating sphere vs mass point: reference, PyBullet and MuJoCo (if "
                                         "installed); statistics, map, conclusions", run,
                 scene="scene TOML with particles A, B, C (default: paper)",
                 quick="small run (about a tenth of the events)", quiet=True)
