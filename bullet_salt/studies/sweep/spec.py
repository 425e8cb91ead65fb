"""Sweep files: reading and checking one (:func:`read_sweep` -> :class:`Sweep`), expanding its
grids into points (product or zip of lists and ranges), and applying a point to the base scene
(scene and derived parameters)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ... import errors
from ...errors import InputError
from ...backends import get as get_backend, names as backend_names
from ...params import DRAG_LAWS, Scene, load_scene, read_toml
from ...stats import check_definition

__all__ = ["DERIVED_PARAMETERS", "PARAMETERS", "SCENE_PARAMETERS", "STORES", "Sweep", "apply_point",
           "derived_values", "expand", "parse_values", "read_sweep"]

#: Scene parameters a grid may vary (dotted as in :meth:`Scene.replace`).
SCENE_PARAMETERS = ("plate.ax", "plate.ay", "plate.frequency", "plate.phase", "plate.inclination",
                    "plate.phase_x", "particle.diameter", "particle.density", "particle.restitution",
                    "particle.friction", "particle.restitution_spread", "fluid.viscosity",
                    "fluid.density", "fluid.drag_law", "gravity", "drag")
#: Derived parameters: applied after the scene parameters of a point, in this order.
#: plate.gamma sets ay = Γ g / ω²; plate.ax_over_ay sets ax = r ay.
DERIVED_PARAMETERS = ("plate.gamma", "plate.ax_over_ay")
PARAMETERS = SCENE_PARAMETERS + DERIVED_PARAMETERS
#: Backend options a sweep file cannot set (objects, not single values).
_NOT_SWEEPABLE = {"settings", "threads", "progress"}
#: what a task keeps (sweep-file key ``store``): the event table, only its statistics (streamed,
#: :func:`bullet_salt.stream.partial_statistics`), or its resolved bounces' columns as float32
STORES = ("events", "statistics", "resolved")
_TOP_KEYS = {"base", "particle", "backends", "seeds", "n_seeds", "n_bounces", "n_particles", "skip", "store",
             "t_end", "options", "set", "vary", "mode", "grids", "description", "note", "notes",
             "name", "provenance", "definition"}
_GRID_KEYS = {"vary", "mode", "set", "description", "note"}


@dataclass(frozen=True)
class Sweep:
    """A checked sweep file: base scene, grids of points, and the per-task run settings."""
    path: Path
    base: Scene
    grids: dict[str, list[dict[str, Any]]]
    axes: dict[str, list[str]]
    backends: tuple[str, ...]
    seeds: tuple[int, ...]
    n_bounces: int
    n_particles: int
    skip: int | None = None
    t_end: float | None = None
    options: dict[str, dict[str, Any]] = field(default_factory=dict)
    description: str = ""
    store: str = "events"
    #: bounce definition of the summary statistics (:data:`bullet_salt.stats.DEFINITIONS`); the
    #: simulated tables do not depend on it, so it is not part of the id of an event task (a
    #: streamed task's stored statistics do: there it is part of the payload)
    definition: str = "flight"


# --- reading and expanding a sweep file ---------------------------------------------------------

def _err(path: Path, key: str, msg: str) -> InputError:
    return InputError(f"{path}: key '{key}' {msg}")


def _number(path: Path, key: str, v: Any) -> float:
    return errors.number(f"{path}: key '{key}'", v)


def _int(path: Path, key: str, v: Any, lo: int) -> int:
    return errors.integer(f"{path}: key '{key}'", v, lo)


def parse_values(path: Path, key: str, spec: Any) -> list[Any]:
    """A list of values, or a range table ``{start, stop, num, log=false}`` (stop included);
    ``drag`` takes booleans and ``fluid.drag_law`` names of drag laws. ``key`` is the key's
    full name in the file (``vary.drag``, ``grids.g.set.fluid.drag_law``, ...)."""
    param = key.rsplit("vary.", 1)[-1].rsplit("set.", 1)[-1]
    if param == "drag":
        vals = spec if isinstance(spec, list) else [spec]
        if not vals or not all(isinstance(v, bool) for v in vals):
            raise _err(path, key, f"must be true/false or a non-empty list of them, got {spec!r}")
        return list(vals)
    if param == "fluid.drag_law":
        vals = spec if isinstance(spec, list) else [spec]
        if not vals or not all(v in DRAG_LAWS for v in vals):
            raise _err(path, key, f"must be one of {', '.join(map(repr, DRAG_LAWS))} or a non-empty "
                                  f"list of them, got {spec!r}")
        return list(vals)
    if isinstance(spec, list):
        if not spec:
            raise _err(path, key, "is an empty list")
        return [_number(path, f"{key}[{i}]", v) for i, v in enumerate(spec)]
    if isinstance(spec, dict):
        extra = set(spec) - {"start", "stop", "num", "log"}
        if extra or not {"start", "stop", "num"} <= set(spec):
            raise _err(path, key, f"range needs start, stop, num (and optional log), got {sorted(spec)}")
        start, stop = _number(path, f"{key}.start", spec["start"]), _number(path, f"{key}.stop", spec["stop"])
        num = _int(path, f"{key}.num", spec["num"], 1)
        log = spec.get("log", False)
        if not isinstance(log, bool):
            raise _err(path, f"{key}.log", f"must be true or false, got {log!r}")
        if log and (start <= 0 or stop <= 0):
            raise _err(path, key, "log range needs start > 0 and stop > 0")
        vals = np.geomspace(start, stop, num) if log else np.linspace(start, stop, num)
        return [float(v) for v in vals]
    return [_number(path, key, spec)]


def expand(path: Path, where: str, vary: dict[str, Any], mode: str) -> list[dict[str, Any]]:
    """Points of one grid: the Cartesian product (``mode="product"``) or the element-wise zip."""
    if not isinstance(vary, dict) or not vary:
        raise _err(path, f"{where}vary", "must be a non-empty table of parameter = values")
    values = {}
    for key, spec in vary.items():
        if key not in PARAMETERS:
            raise _err(path, f"{where}vary.{key}", f"is not a sweep parameter (allowed: {', '.join(PARAMETERS)})")
        values[key] = parse_values(path, f"{where}vary.{key}", spec)
    keys = list(values)
    if mode == "zip":
        lengths = {k: len(v) for k, v in values.items()}
        if len(set(lengths.values())) > 1:
            raise _err(path, f"{where}vary", f"zip needs lists of equal length, got {lengths}")
        return [dict(zip(keys, combo)) for combo in zip(*values.values())]
    if mode == "product":
        grids = np.meshgrid(*[np.arange(len(values[k])) for k in keys], indexing="ij")
        idx = np.stack([g.ravel() for g in grids], axis=1)
        return [{k: values[k][i] for k, i in zip(keys, row)} for row in idx]
    raise _err(path, f"{where}mode", f"must be \"product\" or \"zip\", got {mode!r}")


def _check_derived(path: Path, where: str, keys: Iterable[str]) -> None:
    keys = set(keys)
    for derived, direct in (("plate.gamma", "plate.ay"), ("plate.ax_over_ay", "plate.ax")):
        if derived in keys and direct in keys:
            raise _err(path, where, f"sets both {derived} and {direct}; {derived} determines {direct}")


def apply_point(base: Scene, point: dict[str, Any]) -> Scene:
    """The base scene with a point's parameters; derived ones (Γ, ax/ay) applied last."""
    direct = {k: v for k, v in point.items() if k not in DERIVED_PARAMETERS}
    scene = base.replace(**direct) if direct else base
    if "plate.gamma" in point:
        gamma = float(point["plate.gamma"])
        if not (gamma >= 0 and math.isfinite(gamma)):
            raise InputError(f"plate.gamma must be a finite number >= 0, got {gamma!r}")
        scene = scene.replace(**{"plate.ay": gamma * scene.gravity / scene.plate.omega ** 2})
    if "plate.ax_over_ay" in point:
        r = float(point["plate.ax_over_ay"])
        if not (r >= 0 and math.isfinite(r)):
            raise InputError(f"plate.ax_over_ay must be a finite number >= 0, got {r!r}")
        scene = scene.replace(**{"plate.ax": r * scene.plate.ay})
    return scene


def derived_values(scene: Scene) -> dict[str, float]:
    """Γ = ay ω²/g and ax/ay (NaN for a plate without normal motion) of a scene."""
    p = scene.plate
    return {"plate.gamma": p.gamma(scene.gravity), "plate.ax_over_ay": p.ax / p.ay if p.ay > 0 else math.nan}


def _backend_options(path: Path, backends: tuple[str, ...], options: Any) -> dict[str, dict[str, Any]]:
    """The ``[options.BACKEND]`` tables, checked against each backend's declared options (the
    values are kept as written: they are part of the task ids)."""
    if not isinstance(options, dict):
        raise _err(path, "options", "must be a table of [options.BACKEND] tables")
    out = {}
    for name, opts in options.items():
        if name not in backend_names():
            raise _err(path, f"options.{name}", f"names no backend (known: {', '.join(backend_names())})")
        if not isinstance(opts, dict):
            raise _err(path, f"options.{name}", "must be a table")
        engine = get_backend(name)
        allowed = [o for o in engine.option_names() if o not in _NOT_SWEEPABLE]
        for key, v in opts.items():
            if key not in allowed:
                raise _err(path, f"options.{name}.{key}", f"is not a {name} option (allowed: {', '.join(allowed)})")
            if isinstance(v, (dict, list)):
                raise _err(path, f"options.{name}.{key}", f"must be a single value, got {v!r}")
        try:
            engine.check_options(opts)
        except InputError as exc:
            raise _err(path, f"options.{name}", f"is invalid: {exc}") from None
        out[name] = dict(opts)
    return {b: out.get(b, {}) for b in backends}


def read_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep TOML file; every problem is an InputError naming the file and key."""
    path = Path(path)
    data = read_toml(path, "sweep file")
    for key in data:
        if key not in _TOP_KEYS:
            raise _err(path, key, f"is unknown (allowed: {', '.join(sorted(_TOP_KEYS))})")
    if not isinstance(data.get("base"), str):
        raise _err(path, "base", "must name the base scene file (relative to the sweep file)")
    particle = data.get("particle", "A")
    if not isinstance(particle, str):
        raise _err(path, "particle", f"must be a particle name, got {particle!r}")
    base = load_scene(path.parent / data["base"], particle)
    backends = data.get("backends", ["reference"])
    if isinstance(backends, str):
        backends = [backends]
    if not isinstance(backends, list) or not backends or any(b not in backend_names() for b in backends):
        raise _err(path, "backends", f"must be a non-empty list of {list(backend_names())}, got {backends!r}")
    for b in backends:
        get_backend(b)      # a backend whose optional extra is missing: one line naming it
    if len(set(backends)) != len(backends):
        raise _err(path, "backends", f"lists a backend twice: {backends!r}")
    if "seeds" in data and "n_seeds" in data:
        raise _err(path, "seeds", "and 'n_seeds' are both given; use one")
    if "n_seeds" in data:
        seeds = list(range(_int(path, "n_seeds", data["n_seeds"], 1)))
    else:
        seeds = data.get("seeds", [0])
        if not isinstance(seeds, list) or not seeds:
            raise _err(path, "seeds", f"must be a non-empty list of integers >= 0, got {seeds!r}")
        seeds = [_int(path, f"seeds[{i}]", s, 0) for i, s in enumerate(seeds)]
        if len(set(seeds)) != len(seeds):
            raise _err(path, "seeds", f"lists a seed twice: {seeds!r}")
    n_bounces = _int(path, "n_bounces", data.get("n_bounces", 200), 0) or None
    n_particles = _int(path, "n_particles", data.get("n_particles", 1), 1)
    skip = None if "skip" not in data else _int(path, "skip", data["skip"], 0)
    t_end = None
    if "t_end" in data:
        t_end = _number(path, "t_end", data["t_end"])
        if t_end <= 0:
            raise _err(path, "t_end", f"must be > 0 s, got {t_end!r}")
    if n_bounces is None and t_end is None:
        raise _err(path, "n_bounces", "= 0 (no event cap) needs t_end, the time to stop at [s]")
    store = data.get("store", "events")
    if store not in STORES:
        raise _err(path, "store", f"must be one of {', '.join(repr(v) for v in STORES)}, got {store!r}")
    options = _backend_options(path, tuple(backends), data.get("options", {}))
    try:
        definition = check_definition(data.get("definition", "flight"))
    except InputError as exc:
        raise _err(path, "definition", str(exc)) from None
    top_set = data.get("set", {})
    if "grids" in data and ("vary" in data or "mode" in data):
        raise _err(path, "grids", "and a top-level [vary]/mode are both given; use one")
    if "grids" in data:
        if not isinstance(data["grids"], dict) or not data["grids"]:
            raise _err(path, "grids", "must hold at least one [grids.NAME] table")
        tables = data["grids"]
        prefix = "grids."
    else:
        tables = {"main": {k: data[k] for k in ("vary", "mode") if k in data}}
        prefix = ""
    grids, axes = {}, {}
    for name, g in tables.items():
        where = f"{prefix}{name}." if prefix else ""
        if not isinstance(g, dict):
            raise _err(path, f"{prefix}{name}", "must be a table")
        for key in g:
            if key not in _GRID_KEYS:
                raise _err(path, f"{where}{key}", f"is unknown (allowed: {', '.join(sorted(_GRID_KEYS))})")
        fixed = {**_fixed(path, "set", top_set), **_fixed(path, f"{where}set", g.get("set", {}))}
        mode = g.get("mode", "product")
        points = expand(path, where, g.get("vary"), mode)
        axes[name] = list(g["vary"])
        _check_derived(path, f"{where}vary", list(fixed) + axes[name])
        full = []
        for point in points:
            p = {**fixed, **point}
            try:
                apply_point(base, p)
            except InputError as exc:
                raise InputError(f"{path}: grid '{name}' point {point}: {exc}") from None
            full.append(p)
        grids[name] = full
    return Sweep(path=path, base=base, grids=grids, axes=axes, backends=tuple(backends),
                 seeds=tuple(seeds), n_bounces=n_bounces, n_particles=n_particles, skip=skip,
                 t_end=t_end, options=options, description=str(data.get("description", "")),
                 store=store, definition=definition)


def _fixed(path: Path, where: str, table: Any) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise _err(path, where, "must be a table of parameter = value")
    out = {}
    for key, v in table.items():
        if key not in PARAMETERS:
            raise _err(path, f"{where}.{key}", f"is not a sweep parameter (allowed: {', '.join(PARAMETERS)})")
        vals = parse_values(path, f"{where}.{key}", v)
        if len(vals) != 1:
            raise _err(path, f"{where}.{key}", "must be a single value (vary it under [vary])")
        out[key] = vals[0]
    return out
