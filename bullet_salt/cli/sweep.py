"""``bullet-salt sweep SWEEP.toml``: resumable parameter sweeps (:mod:`bullet_salt.studies.sweep`).

Exit codes: 0 every task has a table; 1 some task failed (the others ran); 2 bad input;
130 interrupted (Ctrl-C); 143 terminated (SIGTERM: handled like Ctrl-C, finished tasks kept,
workers terminated).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..studies import sweep as S

__all__ = ["run", "add_parser"]


def run(args: argparse.Namespace) -> int:
    if args.out is None:
        args.out = f"{Path(args.sweep).stem}_sweep"
    if args.dry_run:
        sweep = S.read_sweep(args.sweep)
        tasks = S.make_tasks(sweep)
        out = Path(args.out)
        done = sum(S.is_done(out, t.id) for t in tasks) if out.is_dir() else 0
        print(f"{len(tasks)} tasks ({', '.join(f'{g}: {len(p)} points' for g, p in sweep.grids.items())}; "
              f"backends {', '.join(sweep.backends)}; {len(sweep.seeds)} seed(s)); {done} already done in {out}")
        return 0
    res = S.run_sweep(args.sweep, args.out, workers=args.workers, scheduler=args.scheduler,
                      progress=not args.quiet)
    print(f"{res['n_tasks']} tasks: {res['n_skipped']} already done, {res['n_ok']} ran, "
          f"{res['n_failed']} failed ({res['executor']}, {res['wall_s']:.3g} s); results in {res['out']}")
    for r in res["results"]:
        if not r["ok"]:
            print(f"  failed {r['id']}: {r['error']}")
    return 1 if res["n_failed"] else 0


def _workers(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {v}")
    return v


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="run a parameter sweep (resumable) and map the paper statistics",
                       description="Run the tasks of SWEEP.toml that have no result yet in --out; "
                                   "exit 1 if a task failed (see docs/sweep.md).")
    p.add_argument("sweep", help="sweep TOML file")
    p.add_argument("--out", default=None, help="output folder (default: <sweep file stem>_sweep in the cwd)")
    p.add_argument("--workers", type=_workers, default=None,
                   help="local worker processes (default: CPU count; 0 = run in this process)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://host:port)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--dry-run", action="store_true", help="count the tasks and those already done; run nothing")
    p.set_defaults(func=run)
