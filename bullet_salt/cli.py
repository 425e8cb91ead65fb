"""Command line: ``bullet-salt SUBCOMMAND``.

Exit codes. Bad input (an :class:`bullet_salt.errors.InputError`: unreadable or invalid scene
file, bad option value, unwritable output; or an argparse usage error) ends with a one-line
message on stderr and exit code 2, never a traceback, and never leaves a partial output file
(outputs are written to a temporary name and renamed). Any other exception is a bug in
bullet-salt: exit code 1 with its traceback and a line asking the user to report it.
Interrupted: 130. (``sweep`` also exits 1 when some task failed.)

Subcommands live in their own modules and register themselves here through
``add_parser(subparsers)`` returning nothing; each sets ``func`` (args -> exit code).
"""
from __future__ import annotations

import argparse
import importlib
import sys
import traceback

from .errors import InputError

#: modules providing ``add_parser(subparsers)``; missing ones are skipped
SUBCOMMAND_MODULES = ("bullet_salt.cli_simulate", "bullet_salt.report", "bullet_salt.calibrate",
                      "bullet_salt.bench", "bullet_salt.sweep", "bullet_salt.rotation")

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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"bullet-salt: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bullet-salt: interrupted", file=sys.stderr)
        return 130
    except Exception:
        traceback.print_exc()
        print(BUG_LINE, file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
