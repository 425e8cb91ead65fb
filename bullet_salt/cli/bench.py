"""``bullet-salt bench``: PyBullet and MuJoCo speed against error (:mod:`bullet_salt.studies.bench`)."""
from __future__ import annotations

import argparse
import sys

from ..errors import InputError
from ..progress import Progress
from ..studies import bench
from .common import study_inputs

__all__ = ["parse_particles", "run", "add_parser"]


def parse_particles(text: str) -> list[str]:
    """"A,B,C" -> ["A", "B", "C"] (InputError on an empty list or duplicates)."""
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names or len(set(names)) != len(names):
        raise InputError(f"--particles must be a comma-separated list of distinct names, got {text!r}")
    return names


def run(args: argparse.Namespace) -> int:
    if args.seed < 0:
        raise InputError(f"--seed must be >= 0, got {args.seed}")
    particles = parse_particles(args.particles or ("A" if args.quick else "A,B,C"))
    scene_path, out = study_inputs(args, particles)
    grid = bench.default_grid(args.quick)
    bar = Progress("bench", len(particles) * sum(bench.setting_weight(st) for st in grid), unit="settings",
                   count=len(particles) * len(grid), enabled=not args.quiet)
    bar.message(f"bench: {len(grid)} settings x {len(particles)} particle(s) ({', '.join(particles)})")
    try:
        table, meta = bench.run_bench(particles, quick=args.quick, scene_path=scene_path, progress=bar.message,
                                      seed=args.seed, grid=grid,
                                      on_setting=lambda st: bar.advance(bench.setting_weight(st), st.label))
    finally:
        bar.close()
    bench.write_outputs(out, table, meta)
    d = meta["default"]
    print(f"bench: default by rule: {d['label']} ({d['rule']}); wrote {out}/bench.csv, "
          f"bench.json, pareto.png, pareto.svg in {meta['wall_s']:.0f} s", file=sys.stderr, flush=True)
    return 0


def add_parser(subparsers) -> None:
    """Register ``bullet-salt bench``."""
    p = subparsers.add_parser("bench", help="PyBullet and MuJoCo (if installed) speed against error (CSV, Pareto plot)",
                              description=bench.__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quick", action="store_true", help="tiny sweep for tests (< 60 s)")
    p.add_argument("--particles", default=None, help="comma-separated particle names "
                   "(default A,B,C; A with --quick)")
    p.add_argument("--scene", default=None, help="scene TOML (default: models/paper.toml)")
    p.add_argument("--seed", type=int, default=0, help="seed of the start states")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)
