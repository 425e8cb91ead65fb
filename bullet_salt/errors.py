"""Bad input: the one exception that says so, and the checks of single values that raise it.

:class:`InputError` is raised by every validation of user input: scene parameters, scene /
sweep / hard-case files, ``simulate`` arguments, backend options and command-line values. It is
a ``ValueError``, so ``except ValueError`` and ``pytest.raises(ValueError)`` keep working. The
command line turns it (and only it, plus argparse's usage errors) into one line on stderr and
exit code 2; :class:`RefusedSetting` (a backend refusing a setting it cannot run accurately) is
one. :class:`ImplausibleResult` (``strict=True``: a table the physics cannot produce) is one
line and exit code 3. Any other exception is a bug and exits 1 with its traceback.

The checks below are the only number validators of the package: each returns the value in its
canonical type or raises :class:`InputError` whose message starts with ``where`` (the field,
key or option name), gives the value and the allowed range.
"""
from __future__ import annotations

import math
import os
from typing import Any, Iterable

import numpy as np

__all__ = ["InputError", "RefusedSetting", "Terminated", "ImplausibleResult", "number", "integer",
           "flag", "choice", "available_memory", "memory"]


class InputError(ValueError):
    """Invalid user input; the message is one line that names the input and the problem."""


class RefusedSetting(InputError):
    """A backend refuses, before running, a setting it cannot run accurately (e.g. PyBullet
    fixed stepping with dt beyond ``backends.bullet.max_accurate_dt``). An input error (exit
    code 2): the message names the limit and the way out."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (what ``kill``, ``timeout`` and cluster schedulers send) arrived: raised in the
    main thread by the command line's handler and treated like Ctrl-C by every cleanup (a
    sweep keeps its finished tasks and terminates its workers); the command line exits 143."""


class ImplausibleResult(RuntimeError):
    """``simulate(..., strict=True)``: the backend returned a result the physics cannot produce
    (:mod:`bullet_salt.plausibility`). Not an input error and not a bug in the caller's input:
    the command line reports it as one line with exit code 3."""


def _is_real(value: Any) -> bool:
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))


def _range_text(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    lo_s = "-inf" if lo is None else repr(lo)
    hi_s = "inf" if hi is None else repr(hi)
    return (f"{'(' if lo_open or lo is None else '['}{lo_s}, {hi_s}"
            f"{')' if hi_open or hi is None else ']'}")


def number(where: str, value: Any, lo: float | None = None, hi: float | None = None, *,
           lo_open: bool = False, hi_open: bool = False, finite: bool = True) -> float:
    """``value`` as a finite float in [lo, hi] (ends excluded with ``lo_open`` / ``hi_open``;
    None: unbounded; ``finite=False`` also admits ±inf, never NaN), else :class:`InputError`
    naming ``where``, the value and the range."""
    if not _is_real(value):
        raise InputError(f"{where} must be a number, got {value!r}")
    v = float(value)
    bad = math.isnan(v) or (finite and math.isinf(v))
    if lo is not None and (v < lo or (lo_open and v == lo)):
        bad = True
    if hi is not None and (v > hi or (hi_open and v == hi)):
        bad = True
    if bad:
        raise InputError(f"{where} = {value!r} is outside the allowed range "
                         f"{_range_text(lo, hi, lo_open, hi_open)}")
    return v


def integer(where: str, value: Any, lo: int | None = None) -> int:
    """``value`` as an int >= ``lo`` (bools and floats are refused), else :class:`InputError`."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or (lo is not None and value < lo):
        bound = "" if lo is None else f" >= {lo}"
        raise InputError(f"{where} must be an integer{bound}, got {value!r}")
    return int(value)


def flag(where: str, value: Any) -> bool:
    """``value`` as a bool (True/False only), else :class:`InputError`."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"{where} must be true or false, got {value!r}")
    return bool(value)


def choice(where: str, value: Any, choices: Iterable[Any]) -> Any:
    """``value`` if it is one of ``choices``, else :class:`InputError` listing them."""
    options = tuple(choices)
    if value not in options:
        raise InputError(f"{where} must be one of {options}, got {value!r}")
    return value


def available_memory() -> int | None:
    """Memory this machine can still give [bytes]: MemAvailable of /proc/meminfo (Linux), else
    the free physical pages; None when neither is known."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def memory(where: str, need: float, hint: str) -> None:
    """Refuse (:class:`InputError`) a request of ``need`` bytes that the machine cannot meet
    (more than :func:`available_memory`); the message starts with ``where`` and ends with
    ``hint``, the way out."""
    avail = available_memory()
    if avail is not None and need > avail:
        raise InputError(f"{where} needs about {need / 1e9:.3g} GB, more than the {avail / 1e9:.3g} GB "
                         f"of memory available; {hint}")
