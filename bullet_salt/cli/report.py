"""``bullet-salt reproduce`` and ``bullet-salt validate``: the paper's figures and the
cross-validation report (:mod:`bullet_salt.report`)."""
from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Callable

from .. import backends
from .. import report as R
from ..errors import InputError
from ..io import atomic_write, default_scene, prepare_out_dir, write_json
from ..progress import Progress
from ..stats import DEFINITIONS, PAPER_DEFINITION
from .common import nonneg_int, positive_int, print_notes, progress_line

__all__ = ["TAIL_BARE_STEPS", "run_reproduce", "run_validate", "add_parser"]


def _size(args: argparse.Namespace) -> str:
    """The plan size the options choose (``studies.plans.SIZES``)."""
    return "quick" if args.quick else ("full" if args.full else "default")


def _prepare(args: argparse.Namespace) -> tuple[Path, Path, R.RunPlan, tuple[str, ...]]:
    """Every input checked (scene, workers, engines) before the output folder is made; the
    notes say which default engine was left out and why (its optional extra missing)."""
    scene = Path(args.scene)
    R.load_particles(scene)                       # bad scene: InputError before anything is written
    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    notes: tuple[str, ...] = ()
    if args.backends is None:
        engines, notes = R.default_engines()      # PyBullet, and MuJoCo when its extra is installed
    else:
        engines = tuple(dict.fromkeys(s.strip() for s in args.backends.split(",") if s.strip()))
        if not engines or "reference" in engines:
            raise InputError(f"--backends names the engines compared with the reference, got {args.backends!r}")
        for e in engines:
            backends.get(e)                       # unknown, or its optional extra missing: one line
    plan = replace(R.PLANS.size(_size(args)), engines=engines)
    return scene, prepare_out_dir(args.out), plan, notes


def _start(command: str, args: argparse.Namespace, scene: Path, plan: R.RunPlan, t0: float) -> Progress:
    """The first line (what runs, at which size, how to get the other sizes) and the progress
    line, whose estimate comes from the tasks' costs and this machine's bare PyBullet step."""
    size = _size(args)
    names = ", ".join(R.load_particles(scene))
    engines = ", ".join(R.sections.label(e) for e in plan.engines)
    other = {"default": f"--full: {R.PLANS.full.engine_particles} and the full sections",
             "full": "the documented sizes", "quick": "too small for conclusions"}[size]
    print(f"bullet-salt {command}: particles {names} of {scene}; exact reference vs {engines}; "
          f"{size} plan: {plan.engine_particles} samples of {plan.target_bounces} bounces per engine and "
          f"particle ({other})", file=sys.stderr, flush=True)
    parallel = max(min(args.workers, os.cpu_count() or 1), 1)
    return progress_line(command, 0.0, enabled=not args.quiet, parallel=parallel, tail_bare_steps=TAIL_BARE_STEPS,
                         count=0, unit="tasks", t0=t0)


#: the work after the pool (comparisons, figures, the page) in bare PyBullet steps (docs/results.md)
TAIL_BARE_STEPS = 7.7e6


def _run(command: str, args: argparse.Namespace, fidelity: bool, sections: bool, writing: str,
         write: Callable[[R.Study, Path, dict], None]) -> tuple[R.Study, Path, dict]:
    """``reproduce`` and ``validate`` up to their last lines: the inputs checked
    (:func:`_prepare`), the notes and the first line printed, the study run
    (:func:`bullet_salt.report.run_study`), then, with the progress line saying ``writing``, the
    figures written (their wall time and the total recorded in ``study.walls``) and
    the other outputs (``write(study, out, figures)``); the line is closed however this ends;
    then the bounce definition and the headline numbers printed. Returns (study, output folder,
    figures)."""
    t0 = time.perf_counter()
    scene, out, plan, notes = _prepare(args)
    print_notes(notes)
    progress = _start(command, args, scene, plan, t0)
    try:
        study = R.run_study(scene, workers=args.workers, seed=args.seed, fidelity=fidelity, sections=sections,
                            out_dir=out, plan=plan, definition=args.definition, size=_size(args),
                            progress=progress)
        progress.status = writing
        progress.show()
        study.notes = list(notes)
        t1 = time.perf_counter()
        figs = R.write_figures(study, out)
        study.walls["figures_s"] = time.perf_counter() - t1
        study.walls["total_s"] = time.perf_counter() - t0
        write(study, out, figs)
    finally:
        progress.close()
    print(f"bounce definition: {study.definition}")
    for line in R.headline_lines(study):
        print(line)
    return study, out, figs


def _write_numbers(study: R.Study, out: Path, figs: dict) -> None:
    """``reproduce``'s output after the figures: numbers.json."""
    write_json(out / "numbers.json", {"scene_file": study.scene_path, "quick": study.quick, "size": study.size,
                                      "backends": list(study.backends), "notes": study.notes,
                                      "resolution": asdict(study.resolution), "definition": study.definition,
                                      "reported": study.reported,
                                      "reported_by_definition": study.reported_by_definition,
                                      "verdicts": R.verdicts(study),
                                      "wall_times_s": study.walls})


def run_reproduce(args: argparse.Namespace) -> int:
    study, out, paths = _run("reproduce", args, False, False, "writing the figures", _write_numbers)
    print(f"wrote {len(paths)} figures (PNG + SVG) to {out / 'figures'} and {out / 'numbers.json'} "
          f"in {study.walls['total_s']:.1f} s")
    return 0


def _write_report(study: R.Study, out: Path, figs: dict) -> None:
    """``validate``'s outputs after the figures: summary.json and the self-contained report.html."""
    summ = R.summary(study)
    write_json(out / "summary.json", summ)
    page = R.build_html(study, summ, figs, out)
    atomic_write(out / "report.html", lambda tmp: tmp.write_text(page, encoding="utf-8"))


def run_validate(args: argparse.Namespace) -> int:
    study, out, _ = _run("validate", args, True, not args.no_sections, "writing the figures and the report",
                         _write_report)
    for s in study.sections:
        if s.error:
            print(f"warning: section {s.module} failed: {s.error}", file=sys.stderr)
    print(f"wrote {out / 'report.html'}, {out / 'summary.json'} and figures in {study.walls['total_s']:.1f} s")
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", default=str(default_scene()), help="scene TOML file (default: models/paper.toml)")
    p.add_argument("--out", required=False, default="report", help="output folder (default: report)")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="tiny samples (smoke tests and CI; not for conclusions)")
    size.add_argument("--full", action="store_true",
                      help="the full study: 48 samples per engine, 40 reference groups, the full rotation and "
                           "assumptions sections (about 3x the default's time; the default has half the engine "
                           "samples and reduced sections, and states its KS noise floor)")
    p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    p.add_argument("--workers", type=positive_int, default=2, help="worker processes (default 2; 1 = in-process)")
    p.add_argument("--seed", type=nonneg_int, default=0, help="base seed (reference; engines seed+1, pilot seed+2)")
    p.add_argument("--backends", default=None,
                   help="comma-separated engines compared with the exact reference (default: bullet,mujoco; "
                        "mujoco only when its optional extra is installed, with a note otherwise)")
    p.add_argument("--definition", choices=DEFINITIONS, default=PAPER_DEFINITION,
                   help=f"what counts as a bounce (default {PAPER_DEFINITION}, the one models/paper.toml was "
                        "fitted under; the Python functions default to flight): one visible flight (flight) "
                        "or visible landing to visible landing (landing); docs/conventions.md")


def add_parser(sub) -> None:
    p = sub.add_parser("reproduce", help="write the paper's Figures 1-8 for the reference and the engines")
    _common(p)
    p.set_defaults(func=run_reproduce)
    v = sub.add_parser("validate", help="self-contained HTML report + summary.json: paper vs reference vs engines")
    _common(v)
    v.add_argument("--no-sections", action="store_true", help="skip optional sections (e.g. rotation)")
    v.set_defaults(func=run_validate)
