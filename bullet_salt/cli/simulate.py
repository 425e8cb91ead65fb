"""``bullet-salt simulate``: run one backend on one particle of a scene, write the event table."""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .. import backends
from ..backends.engine_limits import transport_warning
from ..errors import InputError
from ..io import check_writable, default_scene, write_table
from ..stats import DEFINITIONS
from .common import nonneg_int, positive_float, positive_int
from ..plausibility import summary_line
from ..params import load_scene
from ..simulate import simulate
from ..io import write_json
from ..stream import run_statistics

__all__ = ["summary_lines", "plausibility_line", "run_simulate", "add_parser"]


def summary_lines(df) -> list[str]:
    """A few human-readable lines about an event table (all particles pooled)."""
    fl = df[~df["contact"] & np.isfinite(df["flight_time"])]
    imp = df[df["kind"] == "impact"]
    span = df.groupby("particle")["t"].agg(["min", "max"])
    total_t = float((span["max"] - span["min"]).sum())
    lines = [
        f"backend {df.attrs.get('backend')}: {len(df)} events ({len(imp)} impacts, "
        f"{int((df['kind'] == 'release').sum())} releases) for {df['particle'].nunique()} particle(s)",
    ]
    if len(fl):
        lines += [
            f"flights: median rise {np.median(fl['rise']) * 1e3:.4g} mm, max {fl['rise'].max() * 1e3:.4g} mm; "
            f"backward fraction {fl['backward'].mean():.3f}",
            f"median |v_py1| {np.median(-imp['vy_in']) * 1e3:.4g} mm/s; N_down/N_total "
            f"{imp['plate_down'].mean():.3f}",
        ]
    if total_t > 0:
        disp = df.groupby("particle")["x"].agg(["first", "last"])
        lines.append(f"transport velocity {(disp['last'] - disp['first']).sum() / total_t * 1e3:.4g} mm/s "
                     f"over {total_t:.4g} s simulated")
    return lines


def plausibility_line(df) -> str | None:
    """The one warning line of the plausibility monitor, or None if every count is 0."""
    return summary_line(df.attrs.get("plausibility") or {})


def _has_time_step(name: str) -> bool:
    """Whether backend ``name`` has a time step (False if it cannot be loaded here)."""
    try:
        return backends.get(name).capabilities.time_step
    except InputError:
        return False


def run_simulate(args: argparse.Namespace) -> int:
    out = Path(args.out if args.out is not None else
               ("statistics.json" if args.statistics else "events.parquet"))
    suffixes = (".json",) if args.statistics else (".parquet", ".csv")
    if out.suffix.lower() not in suffixes:
        raise InputError(f"--out must end in {' or '.join(suffixes)}"
                         f"{' with --statistics' if args.statistics else ''}, got {out.name!r}")
    check_writable(out.parent)          # refused before the run, not after it
    if out.is_dir():
        raise InputError(f"cannot write {out}: it is a folder")
    n_bounces = args.bounces or None
    if n_bounces is None and args.t_end is None:
        raise InputError("--bounces 0 (no event cap) needs --t-end, the time to stop at [s]")
    if args.definition is not None and not args.statistics:
        raise InputError("--definition applies to --statistics (the event table is the same for both)")
    scene = load_scene(args.scene, args.particle)
    engine = backends.get(args.backend)
    options = {}
    if args.dt is not None:
        if not engine.capabilities.time_step:
            with_dt = [n for n in backends.names() if n != args.backend and _has_time_step(n)]
            raise InputError(f"--dt applies to backends with a time step ({', '.join(with_dt)}), "
                             f"not {args.backend}")
        options["dt"] = args.dt
    if args.statistics:
        return _write_statistics(scene, args, n_bounces, options, out)
    df = simulate(scene, backend=args.backend, n_bounces=n_bounces, t_end=args.t_end,
                  n_particles=args.particles, seed=args.seed, skip=args.skip, strict=args.strict,
                  progress=not args.quiet, **options)
    write_table(df, out)
    for line in summary_lines(df):
        print(line)
    warning = plausibility_line(df)
    if warning:
        print(warning)
    step = transport_warning(df.attrs.get("transport_error"), options.get("dt"))
    if step:
        print(step)
    print(f"wrote {out}")
    return 0


def _write_statistics(scene, args: argparse.Namespace, n_bounces, options: dict, out: Path) -> int:
    """``--statistics``: stream the run's statistics (no table) and write them as JSON."""
    if args.strict:
        raise InputError("--strict needs the table (the statistics keep only the monitor's counts)")
    st = run_statistics(scene, backend=args.backend, t_end=args.t_end, n_particles=args.particles,
                        seed=args.seed, skip=args.skip, n_bounces=n_bounces, progress=not args.quiet,
                        definition=args.definition or "flight", **options)
    write_json(out, st)
    run, res = st["run"], st["resolved"]
    print(f"backend {args.backend}: {run['n_events']} events for {run['n_particles']} particle(s), "
          f"{run['simulated_time']:.4g} s simulated; transport velocity "
          f"{run['transport_velocity'] * 1e3:.4g} mm/s")
    if res["n_bounces"]:
        print(f"resolved bounces ({st['definition']}): {res['n_bounces']}, median height {res['height']['median'] * 1e3:.4g} mm, "
              f"N_back/N_total {res['backward_fraction']:.3f}")
    warning = summary_line(st["plausibility"])
    if warning:
        print(warning)
    print(f"wrote {out}")
    return 0


def add_parser(sub) -> None:
    p = sub.add_parser("simulate", help="simulate one particle kind and write its event table")
    p.add_argument("--scene", default=str(default_scene()), help="scene TOML file (default: models/paper.toml)")
    p.add_argument("--particle", default="A", help="particle name in the scene file (default A)")
    p.add_argument("--backend", default="reference", choices=backends.names(),
                   help="simulation backend (default reference)")
    p.add_argument("--bounces", type=nonneg_int, default=2000,
                   help="events per particle (default 2000; 0: no cap, run until --t-end)")
    p.add_argument("--particles", type=positive_int, default=1, help="independent particles (default 1)")
    p.add_argument("--seed", type=nonneg_int, default=0)
    p.add_argument("--skip", type=nonneg_int, default=None, help="transient events discarded (default 100)")
    p.add_argument("--t-end", dest="t_end", type=positive_float, default=None, help="stop at this time [s]")
    p.add_argument("--dt", type=positive_float, default=None,
                   help="time step [s] of a time-stepping backend (bullet)")
    p.add_argument("--out", default=None,
                   help="output .parquet or .csv (default events.parquet); with --statistics a .json "
                        "(default statistics.json)")
    p.add_argument("--statistics", action="store_true",
                   help="stream the bounce statistics (bullet_salt.run_statistics) instead of writing the "
                        "event table: memory independent of the run length")
    p.add_argument("--definition", choices=DEFINITIONS, default=None,
                   help="with --statistics: what counts as a bounce (default flight; docs/conventions.md §6a)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--strict", action="store_true",
                   help="fail (exit 3, no table written) if the plausibility monitor finds a result "
                        "the physics cannot produce, instead of writing it with a warning line")
    p.set_defaults(func=run_simulate)
