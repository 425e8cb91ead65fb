"""The hard-case file (``models/hard_cases.toml``, bundled: :data:`bullet_salt.io.MODELS`):
reading and validating it into :class:`HardCase` records.

One ``[cases.NAME]`` table per case: the scene, the start, the run length, the checks, and one
plan table per registered backend (options, tolerances, known failures, an expected refusal);
layout in docs/hard_cases.md. Every problem raises :class:`bullet_salt.errors.InputError`
naming the case and the key. Cases test the paper's model, so a scene option that departs
from it is refused here.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from ... import errors
from ...backends import names as backend_names
from ...errors import InputError
from ...io import MODELS
from ...params import Fluid, Particle, Plate, Scene, read_toml
from .checks import CHECKS
from .records import BackendPlan, HardCase

__all__ = ["CASES_FILE", "load_cases"]

CASES_FILE = MODELS / "hard_cases.toml"

#: keys of a case table besides one plan table per backend (any registered backend name)
_CASE_KEYS = {"description", "physics", "plate", "particle", "fluid", "scene", "start", "checks",
              "n_bounces", "t_end", "skip"}
_PLAN_KEYS = {"enabled", "reason", "n_bounces", "t_end", "skip", "tol", "dt", "stepping", "max_wall_s",
              "known_failures", "expect_refusal", "options", "pending_wiring"}
_START_KEYS = {"seed", "t", "x", "y", "vx", "vy", "grazing_depth", "lead"}


def _number(where: str, value: Any, integer: bool = False) -> float | int:
    return errors.integer(where, value, 0) if integer else errors.number(where, value)


def _table(where: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise InputError(f"{where} must be a table")
    return value


def _plan(where: str, name: str, base: dict[str, Any], raw: Any) -> BackendPlan:
    if isinstance(raw, bool):
        raw = {"enabled": raw}
    raw = _table(where, {} if raw is None else raw)
    unknown = set(raw) - _PLAN_KEYS
    if unknown:
        raise InputError(f"{where}: unknown keys {sorted(unknown)} (allowed: {sorted(_PLAN_KEYS)})")
    enabled = raw.get("enabled", True)
    if not isinstance(enabled, bool):
        raise InputError(f"{where}.enabled must be true or false")
    reason = raw.get("reason", "")
    if not enabled and not reason:
        raise InputError(f"{where}: a disabled backend needs a 'reason'")
    merged = {**base, **{k: raw[k] for k in ("n_bounces", "t_end", "skip") if k in raw}}
    n_bounces = int(_number(f"{where}.n_bounces", merged.get("n_bounces", 200), integer=True))
    t_end = merged.get("t_end")
    t_end = None if t_end is None else float(_number(f"{where}.t_end", t_end))
    skip = merged.get("skip")
    skip = None if skip is None else int(_number(f"{where}.skip", skip, integer=True))
    tol = {str(k): float(_number(f"{where}.tol.{k}", v)) for k, v in _table(f"{where}.tol", raw.get("tol", {})).items()}
    options = {"dt": float(_number(f"{where}.dt", raw["dt"]))} if "dt" in raw else {}
    if "stepping" in raw:
        if not isinstance(raw["stepping"], str):
            raise InputError(f"{where}.stepping must be a string")
        options["stepping"] = raw["stepping"]
    for k, v in _table(f"{where}.options", raw.get("options", {})).items():
        if k in ("dt", "stepping") or not isinstance(v, (bool, int, float, str)):
            raise InputError(f"{where}.options.{k}: a scalar backend option other than dt and stepping")
        options[str(k)] = v
    refusal = raw.get("expect_refusal", "")
    if not isinstance(refusal, str):
        raise InputError(f"{where}.expect_refusal must be a reason string")
    pending = raw.get("pending_wiring", "")
    if not isinstance(pending, str) or (pending and not refusal):
        raise InputError(f"{where}.pending_wiring must be a reason string, with expect_refusal")
    max_wall = float(_number(f"{where}.max_wall_s", raw.get("max_wall_s", 120.0)))
    known = _table(f"{where}.known_failures", raw.get("known_failures", {}))
    if not all(isinstance(v, str) and v for v in known.values()):
        raise InputError(f"{where}.known_failures: each entry needs a reason string")
    return BackendPlan(name, enabled, str(reason), n_bounces, t_end, skip, options, tol, max_wall,
                       dict(known), refusal, pending)


def _case(path: Path, name: str, raw: Any) -> HardCase:
    where = f"{path.name}: cases.{name}"
    raw = _table(where, raw)
    unknown = set(raw) - _CASE_KEYS - set(backend_names())
    if unknown:
        raise InputError(f"{where}: unknown keys {sorted(unknown)} (plan tables: one per backend, "
                         f"{', '.join(backend_names())})")
    for key in ("plate", "particle", "checks", "start"):
        if key not in raw:
            raise InputError(f"{where}: missing key '{key}'")
    try:
        scene = Scene(Plate(**_table(f"{where}.plate", raw["plate"])),
                      Particle(**_table(f"{where}.particle", raw["particle"])),
                      Fluid(**_table(f"{where}.fluid", raw.get("fluid", {}))),
                      **_table(f"{where}.scene", raw.get("scene", {})))
    except TypeError as exc:  # unknown or missing dataclass field
        raise InputError(f"{where}: {exc}") from None
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    if not scene.ideal:
        raise InputError(f"{where}: hard cases test the paper's model and their analytic checks assume it; "
                         f"{', '.join(scene.departures())} must stay at the default (tests/test_scene_options.py "
                         f"and tests/test_nonlinear_drag.py check those options)")
    start = _table(f"{where}.start", raw["start"])
    if set(start) - _START_KEYS:
        raise InputError(f"{where}.start: unknown keys {sorted(set(start) - _START_KEYS)}")
    for k, v in start.items():
        _number(f"{where}.start.{k}", v, integer=(k == "seed"))
    checks = raw["checks"]
    if not isinstance(checks, list) or not checks or not all(isinstance(c, str) for c in checks):
        raise InputError(f"{where}.checks must be a non-empty list of check names")
    for c in checks:
        if c not in CHECKS:
            raise InputError(f"{where}: unknown check {c!r} (known: {', '.join(sorted(CHECKS))})")
    base = {k: raw[k] for k in ("n_bounces", "t_end", "skip") if k in raw}
    plans = {b: _plan(f"{where}.{b}", b, base, raw[b]) for b in backend_names() if b in raw}
    for b, plan in plans.items():
        if not plan.enabled or plan.expect_refusal:
            continue
        for c in checks:
            if CHECKS[c].unit and c not in plan.tol:
                raise InputError(f"{where}.{b}: check {c!r} needs a tolerance tol.{c} [{CHECKS[c].unit}]")
        extra = (set(plan.tol) | set(plan.known_failures)) - set(checks)
        if extra:
            raise InputError(f"{where}.{b}: tol/known_failures name checks not listed: {sorted(extra)}")
    return HardCase(name, str(raw.get("description", "")), str(raw.get("physics", "")), scene,
                    dict(start), tuple(checks), plans)


def load_cases(path: str | Path = CASES_FILE) -> dict[str, HardCase]:
    """Read and validate a hard-case file.

    Parameters
    ----------
    path : str or Path
        The TOML file; the bundled suite by default.

    Returns
    -------
    dict of str to HardCase
        The cases by name, in the file's order.

    Raises
    ------
    InputError
        On any problem (unreadable file, unknown key, bad value, unknown check, a missing
        tolerance), naming the case and the key.
    """
    path = Path(path)
    data = read_toml(path, "hard-case file")
    cases = _table(f"{path.name}: cases", data.get("cases"))
    return {name: _case(path, name, raw) for name, raw in cases.items()}
