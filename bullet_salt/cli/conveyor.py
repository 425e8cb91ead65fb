"""``bullet-salt conveyor``: the classical conveyor design rule against real particles
(:mod:`bullet_salt.studies.conveyor`, docs/conveyor.md)."""
from __future__ import annotations

import argparse

from ..studies import conveyor
from .common import nonneg_int, study_inputs, study_parser

__all__ = ["run", "add_parser"]


def run(args: argparse.Namespace) -> int:
    scene, out = study_inputs(args, conveyor.PLANS.pick(args.quick).particles)
    result = conveyor.study(scene, args.quick, workers=args.workers, scheduler=args.scheduler)
    paths = conveyor.write_outputs(result, out)
    for p, h in result["holds"].items():
        where = ", ".join(f"{g:g}" for g in h["holds_at"]) or "nowhere on the grid"
        print(f"{p}: the design rule holds (±{conveyor.HOLDS:.0%}) at Γ = {where}; it over-predicts by up to "
              f"{100 * h['over']:+.1f} % (Γ = {h['over_gamma']:g}), under-predicts by up to "
              f"{100 * h['under']:+.1f} % (Γ = {h['under_gamma']:g})")
    print(f"{result['n_tasks']} tasks; wrote {paths['md']}, {paths['chart'].name}, {paths['attribution'].name}")
    return 0


def add_parser(subparsers) -> None:
    """Register ``bullet-salt conveyor --out DIR [--scene FILE] [--quick] [--workers N] [--scheduler ADDR]``."""
    p = study_parser(subparsers, "conveyor", "the classical conveyor theory against real particles and the engines",
                     run, scene="scene TOML with the particles (default: paper)",
                     quick="small run (smoke tests; too small for conclusions)")
    p.add_argument("--workers", type=nonneg_int, default=None,
                   help="local worker processes (default: CPU count, --quick: 0 = this process)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port)")
