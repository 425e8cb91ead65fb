"""``bullet-salt calibrate``: Table 1 as an inverse problem (:mod:`bullet_salt.studies.calibrate`)."""
from __future__ import annotations

import argparse
import math
import os
from dataclasses import replace
from pathlib import Path

from ..errors import InputError
from ..io import default_scene
from ..params import read_scene_file
from ..progress import Progress
from ..stats import DEFINITIONS, PAPER_DEFINITION, Resolution
from ..studies import calibrate as C
from .common import nonneg_int, number_type

__all__ = ["parse_fit", "parse_grid", "command_line", "run", "add_parser"]


def parse_fit(text: str) -> list[str]:
    """``--fit``: a comma list of e, mu, tau, spread -> fitted parameter names."""
    alias = {"e": "e", "mu": "mu", "tau": "log10_tau", "log10_tau": "log10_tau", "spread": "spread"}
    names = [s.strip() for s in text.split(",") if s.strip()]
    bad = [n for n in names if n not in alias]
    if bad or not names:
        raise InputError(f"--fit takes a comma list of e, mu, tau, spread; got {text!r}")
    return [alias[n] for n in dict.fromkeys(names)]


def parse_grid(text: str, opt: str) -> tuple[float, ...]:
    """A comma list of finite numbers for a --grid-* option (InputError naming the option)."""
    try:
        vals = tuple(float(v) for v in str(text).split(",") if v.strip())
    except ValueError:
        vals = ()
    if not vals or not all(math.isfinite(v) for v in vals):
        raise InputError(f"--{opt.replace('_', '-')} takes a comma list of numbers, got {text!r}")
    return vals


def command_line(args: argparse.Namespace) -> str:
    """The command line that reproduces this run (options that were given), with the paths
    relative to the scene file's folder, so that what is recorded in the scene file holds on
    any machine."""
    base = os.path.dirname(os.path.abspath(args.scene))

    def rel(path: str) -> str:
        return os.path.relpath(os.path.abspath(path), base)

    parts = ["bullet-salt calibrate"]
    if args.out is not None:
        parts.append(f"--out {rel(args.out)}")
    parts.append(f"--scene {rel(args.scene)}")
    if getattr(args, "apply", None):
        parts.append(f"--apply {rel(args.apply)}")
    for opt in ("particle", "measured", "fit", "samples", "replicates", "bootstrap", "seed", "grid_e", "grid_mu",
                "grid_density", "grid_spread"):
        v = getattr(args, opt, None)
        if v is not None:
            parts.append(f"--{opt.replace('_', '-')} {rel(v) if opt == 'measured' else v}")
    if getattr(args, "definition", None) is not None:
        parts.append(f"--definition {args.definition}")
    if getattr(args, "height_reference", "height") != "height":
        parts.append(f"--height-reference {args.height_reference}")
    res = Resolution()
    if args.min_flight_time != res.min_flight_time:
        parts.append(f"--min-flight-time {args.min_flight_time:g}")
    if args.min_rise != res.min_rise:
        parts.append(f"--min-rise {args.min_rise:g}")
    for flag in ("quick", "resolution_check", "definition_check", "write_scene"):
        if getattr(args, flag, False):
            parts.append("--" + flag.replace("_", "-"))
    return " ".join(parts)


def run(args: argparse.Namespace) -> int:
    scene_path = Path(args.scene)
    read_scene_file(scene_path)
    if args.apply:
        names = C.apply_result(scene_path, Path(args.apply) / "table1.json")
        print(f"rewrote [particles.{', '.join(names)}] of {scene_path} from {args.apply}/table1.json")
        return 0
    settings = C.SETTINGS.pick(args.quick)
    settings = replace(settings, resolution=Resolution(args.min_flight_time, args.min_rise),
                       definition=args.definition, height_reference=args.height_reference)
    for opt in ("grid_e", "grid_mu", "grid_density", "grid_spread"):
        if getattr(args, opt, None) is not None:
            settings = replace(settings, **{opt: parse_grid(getattr(args, opt), opt)})
    if args.seed is not None:
        settings = replace(settings, seed=args.seed)
    if args.samples is not None:
        settings = replace(settings, n_samples=args.samples)
    if getattr(args, "replicates", None) is not None:
        settings = replace(settings, n_replicates=args.replicates)
    if getattr(args, "bootstrap", None) is not None:
        settings = replace(settings, n_bootstrap=args.bootstrap)
    if args.write_scene and args.quick:
        raise InputError("--write-scene needs a full calibration (drop --quick)")
    if args.out is None:
        raise InputError("--out DIR is required")
    # inputs are checked inside calibrate() before anything is printed (bad input: one line)
    bar = Progress("calibrate", 1.0, unit="particles", count=1, enabled=not args.quiet, heartbeat=60.0)

    def done(p: str, n: int) -> None:
        bar.total, bar.count = float(n), n
        bar.advance(1.0, f"done {p}")

    try:
        table, _ = C.calibrate(scene_path, args.out, settings, particle=args.particle, measured=args.measured,
                               fit_names=parse_fit(args.fit) if args.fit else None,
                               check_resolution=args.resolution_check,
                               check_definitions=args.definition_check, rewrite_scene=args.write_scene,
                               quick=args.quick, command=command_line(args), log=bar.message, progress=done)
    finally:
        bar.close()
    for row in table:
        variant = "" if row.get("variant", "free") == "free" else f" ({row['variant']})"
        spread = (f", spread = {row['restitution_spread']:.3f} ± {row.get('spread_sigma', 0):.3f}"
                  if "restitution_spread" in row else "")
        print(f"{row['particle']}{variant}: e = {row['restitution']:.3f} ± {row.get('e_sigma', 0):.3f}, "
              f"mu = {row['friction']:.3f} ± {row.get('mu_sigma', 0):.3f}{spread}, tau = {row['tau_s']:.4g} s "
              f"(rho = {row['density_kg_m3']:.4g} kg/m3 at D = {row['diameter_m'] * 1e6:.0f} um), "
              f"chi2 = {row['chi2']:.1f} / dof {row['dof']}")
    print(f"wrote {args.out}/table1.csv, table1.json, residuals.csv, calibration.md")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("calibrate", help="fit e, mu, tau (Table 1) to the paper's numbers or a camera CSV")
    p.add_argument("--out", default=None, help="output folder, required unless --apply (table1.csv/.json, residuals.csv, calibration.md)")
    p.add_argument("--scene", default=str(default_scene()), help="scene TOML (default models/paper.toml)")
    p.add_argument("--particle", default=None, help="calibrate only this particle (required with --measured)")
    p.add_argument("--measured", default=None, help="camera CSV of observed bounces (see docs/table1.md)")
    p.add_argument("--fit", default=None, help="parameters to fit: comma list of e, mu, tau, spread (the "
                                               "relative per-impact scatter of e, Particle.restitution_spread; "
                                               "default e,mu,tau for the paper, e,mu for --measured)")
    p.add_argument("--quick", action="store_true", help="small samples and grid (smoke tests, CI)")
    p.add_argument("--samples", type=number_type(int, 2, False), default=None, help="samples (particles) per evaluation")
    p.add_argument("--replicates", type=nonneg_int, default=None,
                   help="refits under other seed sets for the seed term of σ (default FitSettings.n_replicates = 2)")
    p.add_argument("--bootstrap", type=nonneg_int, default=None, metavar="K",
                   help="parametric-bootstrap refits of each fit (K synthetic tables of the fitted model, "
                        "K >= 2; default 0: off); σ adopted = max(sandwich, bootstrap), both in table1.csv")
    p.add_argument("--seed", type=nonneg_int, default=None, help="first seed of the common random numbers")
    p.add_argument("--min-flight-time", type=number_type(float, 0.0, False), default=Resolution().min_flight_time,
                   help="resolution: shortest resolved flight [s] (default 2.5e-4)")
    p.add_argument("--min-rise", type=number_type(float, 0.0, False), default=Resolution().min_rise,
                   help="resolution: lowest resolved rise [m] (default 5e-6)")
    p.add_argument("--resolution-check", action="store_true",
                   help="also evaluate the fitted values with every flight counted (Resolution(0, 0))")
    p.add_argument("--definition", choices=DEFINITIONS, default=PAPER_DEFINITION,
                   help=f"what counts as a bounce: one visible flight (flight) or visible landing to visible "
                        f"landing (landing); default {PAPER_DEFINITION}, the one models/paper.toml was fitted "
                        f"under (the Python functions default to flight); docs/conventions.md")
    p.add_argument("--height-reference", choices=C.HEIGHT_REFERENCES, default="height",
                   help="compare height targets with the height above the oscillation centre (height, "
                        "default) or above the launch/landing point (rise)")
    p.add_argument("--grid-e", default=None, metavar="LIST",
                   help="comma list: the grid's restitution values (default: FitSettings.grid_e)")
    p.add_argument("--grid-mu", default=None, metavar="LIST", help="comma list: the grid's friction values")
    p.add_argument("--grid-density", default=None, metavar="LIST",
                   help="comma list: the grid's densities [kg/m3] (tau = rho D^2 / 18 eta)")
    p.add_argument("--grid-spread", default=None, metavar="LIST",
                   help="comma list: the grid's relative spreads of e (used with --fit ...,spread; "
                        "default FitSettings.grid_spread)")
    p.add_argument("--definition-check", action="store_true",
                   help="also score the fitted values under both definitions and both height references")
    p.add_argument("--write-scene", action="store_true",
                   help="rewrite the [particles.*] tables of --scene with the fitted values and provenance")
    p.add_argument("--apply", default=None, metavar="DIR",
                   help="no fit: rewrite --scene's particles from DIR/table1.json of an earlier full run")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)
