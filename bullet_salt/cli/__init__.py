"""Command line: ``bullet-salt SUBCOMMAND``.

Exit codes. Bad input (an :class:`bullet_salt.errors.InputError`: unreadable or invalid scene
file, bad option value, unwritable output; or an argparse usage error) ends with a one-line
message on stderr and exit code 2, never a traceback, and never leaves a partial output file
(outputs are written to a temporary name and renamed). Any other exception is a bug in
bullet-salt: exit code 1 with its traceback and a line asking the user to report it. A run
with ``--strict`` whose table fails the plausibility monitor (an
:class:`bullet_salt.errors.ImplausibleResult`: the physics cannot produce the result, and the
user asked not to get it) ends with one line naming the first violation and exit code 3.
Interrupted: 130 (Ctrl-C); terminated by SIGTERM: 143, handled like Ctrl-C (a
:class:`bullet_salt.errors.Terminated` raised in the main thread: outputs stay whole, a sweep
keeps its finished tasks and ends its workers). (``sweep`` also exits 1 when some task
failed.)

Each subcommand is one module of this package (``simulate``, ``report`` for reproduce and
validate, ``calibrate``, ``bench``, ``sweep``, ``rotation``, ``assumptions``, ``bed``) that parses its
options, checks the combinations and calls the study it runs; it registers itself through
``add_parser(subparsers)``, setting ``func`` (args -> exit code). What the subcommands share
is in :mod:`.common`: the argparse value types, the progress line, and a study command's
frame (its common options, its inputs checked before any output exists, its staged progress
line, its notes).
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
import traceback

from ..errors import ImplausibleResult, InputError, Terminated
from .common import (nonneg_int, number_type, positive_float, positive_int,  # noqa: F401 (importable
                     progress_line)                                           # here too, as before)

__all__ = ["main", "build_parser", "EXIT_IMPLAUSIBLE", "SUBCOMMAND_MODULES"]

#: modules providing ``add_parser(subparsers)``; missing ones are skipped
SUBCOMMAND_MODULES = ("bullet_salt.cli.simulate", "bullet_salt.cli.report", "bullet_salt.cli.calibrate",
                      "bullet_salt.cli.bench", "bullet_salt.cli.sweep", "bullet_salt.cli.rotation",
                      "bullet_salt.cli.assumptions", "bullet_salt.cli.conveyor", "bullet_salt.cli.bed",
                      "bullet_salt.cli.shapes")

#: exit code of a --strict run whose result fails the plausibility monitor
EXIT_IMPLAUSIBLE = 3

#: Printed after the traceback of an unexpected exception (exit code 1).
BUG_LINE = ("bullet-salt: internal error: this is a bug in bullet-salt, not a problem with your "
            "input; please report it with the traceback above and the command you ran")




class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own errors: one line, exit 2
        print(f"bullet-salt: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def optional_module(name: str):
    """The module ``name``, or None if it does not exist (an import error inside it still raises)."""
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == name:
            return None
        raise


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="bullet-salt", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in SUBCOMMAND_MODULES:
        module = optional_module(name)
        if module is not None:
            module.add_parser(sub)
    return parser


def _on_sigterm(signum, frame):
    raise Terminated(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        return int(args.func(args) or 0)
    except Terminated:
        print("bullet-salt: terminated (SIGTERM)", file=sys.stderr)
        return 143
    except InputError as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"bullet-salt: error: {msg}", file=sys.stderr)
        return 2
    except ImplausibleResult as exc:
        print(f"bullet-salt: implausible result (--strict; no output written): {exc}", file=sys.stderr)
        return EXIT_IMPLAUSIBLE
    except KeyboardInterrupt:
        print("bullet-salt: interrupted", file=sys.stderr)
        return 130
    except Exception:
        traceback.print_exc()
        print(BUG_LINE, file=sys.stderr)
        return 1
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
