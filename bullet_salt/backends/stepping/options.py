"""The options every time-stepping backend declares (``dt``, ``settings``, ``drag_coupling``,
``max_steps``) and the check of its step against the plate period."""
from __future__ import annotations

from typing import Any, Callable

from ... import errors
from ...errors import InputError
from ..base import Option, check_choice

__all__ = ["check_dt", "check_max_steps", "common_options", "max_steps_option", "settings_check"]


def settings_check(cls: type) -> Callable[[Any], Any]:
    """The check of a ``settings`` option: None (the defaults) or an instance of the frozen
    settings record ``cls``; anything else is an InputError naming the record."""
    def check(v: Any):
        if v is None or isinstance(v, cls):
            return v
        raise InputError(f"settings must be a {cls.__name__}, got {type(v).__name__}")
    return check


def check_max_steps(v: Any) -> int | None:
    """The check of a ``max_steps`` option: None (the backend's default cap) or an integer >= 1."""
    return None if v is None else errors.integer("max_steps", v, 1)


def common_options(default_dt: float, settings_cls: type, couplings: tuple[str, ...],
                   engine: str) -> tuple[Option, Option, Option]:
    """The ``dt`` [s], ``settings`` (a ``settings_cls`` or None) and ``drag_coupling`` (one of
    ``couplings``) options of a stepping backend for ``engine`` (its name in the help)."""
    return (
        Option("dt", default_dt, lambda v: errors.number("dt [s]", v, 0.0, lo_open=True),
               "physical time step [s]"),
        Option("settings", None, settings_check(settings_cls),
               f"{settings_cls.__name__} (None: the defaults)"),
        Option("drag_coupling", couplings[0], check_choice("drag_coupling", couplings),
               f"how Stokes drag enters {engine}: " + " or ".join(repr(c) for c in couplings)),
    )


def max_steps_option() -> Option:
    """The ``max_steps`` option: a cap on the steps (None: 100 simulated seconds or t_end)."""
    return Option("max_steps", None, check_max_steps, "cap on the steps (None: 100 s simulated)")


def check_dt(scene: Any, dt: float) -> float:
    """``dt`` [s] as a float; InputError if it exceeds 1/20 of the plate period (the drive
    phase would be undersampled)."""
    dt = float(dt)
    if dt > 0.05 * scene.plate.period:
        raise InputError(f"dt = {dt!r} s is too large: it must be <= 1/20 of the plate period "
                         f"({0.05 * scene.plate.period:.3g} s)")
    return dt
