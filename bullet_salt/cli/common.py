"""What the subcommand modules share: the argparse value types (checked by
:mod:`bullet_salt.errors`) and the progress line of a long command. Imported by every
subcommand module and by :mod:`bullet_salt.cli` (which loads the subcommands by name), never
the other way round."""
from __future__ import annotations

import argparse

from .. import errors
from ..errors import InputError
from ..progress import Progress
from ..studies.plans import bare_step_seconds

__all__ = ["number_type", "positive_int", "nonneg_int", "positive_float", "progress_line"]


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
