"""``bullet-salt bed``: beds of many grains against the single particle and the classical
inelastic mass point (:mod:`bullet_salt.studies.beds`; docs/beds.md)."""
from __future__ import annotations

import argparse

from ..studies import beds
from .common import nonneg_int, print_notes, study_inputs, study_parser

__all__ = ["run", "add_parser"]


def run(args: argparse.Namespace) -> int:
    scene, out = study_inputs(args, "AB")
    result = beds.study(scene, args.quick, workers=args.workers, scheduler=args.scheduler)
    paths = beds.write_outputs(result, out)
    for case, c in beds.summary(result)["cases"].items():
        x = c["crossovers"]
        print(f"{case}: single particle {c['reference_mm_s'][0]:.2f} ± {c['reference_mm_s'][1]:.2f} mm/s; "
              f"bed departs from it at coverage {x['departs_single']}; classical mass point "
              f"{'n/a' if c['classical_mm_s'] is None else format(c['classical_mm_s'], '.2f') + ' mm/s'}, "
              f"reached from coverage {x['reaches_classical']}")
    print_notes(result["notes"])
    print(f"wrote {paths['md']} and {paths['chart']}")
    return 1 if result["failed"] else 0


def add_parser(subparsers) -> None:
    """Register ``bullet-salt bed --out DIR [--scene FILE] [--quick] [--workers N] [--scheduler ADDR]``."""
    p = study_parser(subparsers, "bed", "beds of many grains: conveying velocity and bed height against "
                                        "coverage, with the single particle and the inelastic mass point", run,
                     scene="scene TOML with particles A and B (default: paper)", quick="small run (well under a minute)")
    p.add_argument("--workers", type=nonneg_int, default=0, help="process pool size (0: this process)")
    p.add_argument("--scheduler", default=None, help="address of a Dask scheduler to run the beds on")
