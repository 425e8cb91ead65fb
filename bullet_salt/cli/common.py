"""What the subcommand modules share: the argparse value types (checked by
:mod:`bullet_salt.errors`), the progress line of a long command, and the frame of a study
command (its common options, its inputs checked before any output exists, its staged progress
line, its notes). Imported by every subcommand module and by :mod:`bullet_salt.cli` (which
loads the subcommands by name), never the other way round."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable, Iterable, Mapping, TypeVar

from .. import errors
from ..errors import InputError
from ..io import default_scene, prepare_out_dir
from ..params import load_scene
from ..progress import Progress
from ..studies.plans import bare_step_seconds

__all__ = ["number_type", "positive_int", "nonneg_int", "positive_float", "progress_line", "study_parser",
           "study_inputs", "run_staged", "print_notes"]

T = TypeVar("T")


def number_type(kind: type, lo: float, strict: bool):
    """argparse type: a finite ``kind`` (int or float) >= lo (> lo if ``strict``), checked by
    :mod:`bullet_salt.errors` (argparse then prints the one-line usage error)."""
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if kind is int else 'a number'}, "
                                             f"got {text!r}") from None
        try:
            if kind is int:
                return errors.integer("value", v, int(lo) + int(strict))
            return errors.number("value", v, lo, lo_open=strict)
        except InputError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return parse


def progress_line(what: str, total: float, enabled: bool = True, parallel: int = 1, tail_bare_steps: float = 0.0,
                  count: int | None = None, unit: str = "", t0: float | None = None):
    """The progress line of a long command (:class:`bullet_salt.progress.Progress`) whose
    a-priori estimate is ``total`` units of work in bare PyBullet steps, run on ``parallel``
    processes, on this machine today: its bare step is measured first
    (:func:`bullet_salt.studies.plans.bare_step_seconds`, 0.03 s). ``enabled`` False
    (``--quiet``): a no-op."""
    bare = bare_step_seconds(n_steps=5000, repeats=3) if enabled else None
    return Progress(what, total, unit=unit, count=count,
                    seconds_per_unit=None if bare is None else bare / max(int(parallel), 1),
                    tail_s=0.0 if bare is None else tail_bare_steps * bare, enabled=enabled, t0=t0)


positive_int = number_type(int, 1, False)
nonneg_int = number_type(int, 0, False)
positive_float = number_type(float, 0.0, True)


def study_parser(subparsers, name: str, help: str, run: Callable[[argparse.Namespace], int], *, scene: str,
                 quick: str | None, quiet: bool = False, description: str | None = None) -> argparse.ArgumentParser:
    """Register the study subcommand ``name`` with the options every study command has, in
    this order (its ``--help`` lists them so): ``--out DIR`` (required), ``--scene FILE``
    (default None: the paper's scene, see :func:`study_inputs`; ``scene`` is its help),
    ``--quick`` (``quick`` its help; None: the command adds its own after its other options),
    and ``--quiet`` (no progress line) if ``quiet``. ``run`` (args -> exit code) is its
    ``func``; the command adds its own options to the parser returned."""
    p = subparsers.add_parser(name, help=help, **({} if description is None else {"description": description}))
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scene", default=None, help=scene)
    if quick is not None:
        p.add_argument("--quick", action="store_true", help=quick)
    if quiet:
        p.add_argument("--quiet", action="store_true", help="no progress line on stderr")
    p.set_defaults(func=run)
    return p


def study_inputs(args: argparse.Namespace, particles: Iterable[str]) -> tuple[Path, Path]:
    """Every input of a study command checked before any output exists: the scene file
    (``--scene``, default the paper's) loaded for each of ``particles`` (a bad file or name:
    :class:`bullet_salt.errors.InputError`), then the ``--out`` folder made. Returns (scene
    file, output folder)."""
    scene = Path(args.scene) if args.scene else default_scene()
    for p in particles:
        load_scene(scene, p)
    return scene, prepare_out_dir(args.out)


def run_staged(what: str, costs: Mapping[str, float], quiet: bool,
               study: Callable[[Callable[[str, float], None]], T]) -> T:
    """``study(progress)`` under a staged progress line (:func:`progress_line`): one stage per
    entry of ``costs`` (stage -> estimated cost in bare PyBullet steps); the study calls
    ``progress(stage, cost)`` as each stage ends ("done <stage>"). The line is closed however
    the study ends; returns what it returns. ``quiet`` (``--quiet``): no line."""
    bar = progress_line(what, sum(costs.values()), enabled=not quiet, count=len(costs), unit="stages")
    bar.show()
    try:
        return study(lambda stage, cost: bar.advance(cost, f"done {stage}"))
    finally:
        bar.close()


def print_notes(notes: Iterable[str]) -> None:
    """Each note of a run (an engine left out and why, ...) as a line ``note: ...`` on stderr."""
    for n in notes:
        print(f"note: {n}", file=sys.stderr)
