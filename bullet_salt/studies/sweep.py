"""``bullet-salt sweep SWEEP.toml``: parameter maps of the paper statistics (docs/sweep.md).

A sweep file names a base scene, one or more grids of scene parameters (product or zip of
lists/ranges), the backends, seeds and the events per task. Every (scene, backend, options,
seed, n_bounces, n_particles, skip, t_end) is one *task*, identified by a hash of that content;
its event table goes to ``OUT/tasks/<id>.parquet`` (written atomically, with the task and its
summary row in the Parquet metadata), a failure to ``OUT/tasks/<id>.error.json``. Rerunning
the sweep runs only the tasks without a table. Tasks run in this process (``workers=0``), on a
local process pool (spawn context, one PyBullet DIRECT client per worker process, numba warmed
once per worker, tiny tasks sent in chunks) or on an existing Dask cluster (``scheduler``).
:class:`Task` and :class:`TaskResult` records travel to and from the workers. Pool workers write their task files themselves; Dask
workers (which need not share the folder) send the tables back as Parquet bytes and the main
process writes them. Every file is written to a temporary name and renamed.

Command line (:mod:`bullet_salt.cli.sweep`) exit codes: 0 every task has a table; 1 some task
failed (the others ran); 2 bad input; 130 interrupted (Ctrl-C); 143 terminated (SIGTERM, handled like
Ctrl-C: finished tasks kept, pool workers terminated).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import numpy as np
import pandas as pd

from ..io import atomic_write, dumps, encode_columns, null_to_nan, prepare_out_dir, read_table, table_meta
from .. import errors
from ..errors import InputError
from ..backends import get as get_backend, names as backend_names
from ..params import DRAG_LAWS, Scene, load_scene, read_toml
from ..stats import Resolution, check_definition, flatten, recurrence, subset_statistics
from ..stats import key as stat_key

#: Version of the task payload; part of every task id.
TASK_FORMAT = 1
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
#: Summary columns plotted for each 2-D map: column -> (label, scale to plot units).
MAP_QUANTITIES = {"transport_velocity": ("transport velocity [mm/s]", 1e3),
                  stat_key("resolved", "backward_fraction"): ("N_back / N_total (resolved)", 1.0),
                  stat_key("resolved", "height", "median"): ("median height [mm] (resolved)", 1e3)}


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


# --- tasks ---------------------------------------------------------------------------------------

def task_id(payload: dict[str, Any]) -> str:
    """Stable content hash (16 hex digits) of a task payload (canonical JSON, sorted keys) and
    of the bullet-salt version, so a release whose backends compute differently never reuses
    an older release's tables."""
    from .. import __version__
    text = json.dumps({"format": TASK_FORMAT, "version": __version__, **payload}, sort_keys=True,
                      separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class Task:
    """One sweep task. ``id``: content hash of ``payload`` (:func:`task_id`); ``payload``: what
    is simulated and hashed, plain JSON data (scene dict, backend, options, seed, n_bounces,
    n_particles, skip, t_end); ``points``: {grid: the point's nominal parameter values} of
    every grid that shares this task; ``definition``: the bounce definition of its summary
    statistics (not part of the payload: the table does not depend on it)."""
    id: str
    payload: dict[str, Any]
    points: dict[str, dict[str, Any]] = field(default_factory=dict)
    definition: str = "flight"

    def to_dict(self) -> dict[str, Any]:
        """Plain data (stored with the task's table)."""
        return {"id": self.id, "payload": self.payload, "points": self.points, "definition": self.definition}


#: what a task result reports besides its table: (key, meaning)
RESULT_TIMINGS = ("id", "ok", "sim_s", "sim_cpu_s", "backend_s", "kernel_s", "task_s", "pid", "chunk",
                  "start", "end", "error")


@dataclass
class TaskResult:
    """What running a :class:`Task` gives. ``ok``; the summary row (:func:`summary_row`); the
    table as Parquet bytes (None when the worker wrote the file itself: ``written``); or the
    ``error`` and its ``traceback``. Times [s]: ``sim_s`` (the ``simulate`` call;
    ``sim_cpu_s`` its CPU time), ``backend_s`` (the backend's own ``wall_time_s``),
    ``kernel_s`` (the reference's time inside its kernel, ``kernel_time_s``; None otherwise),
    ``task_s`` (the whole task up to writing the file); ``start``/``end`` epoch seconds,
    ``pid`` of the worker, ``chunk`` size of the pool call that ran it."""
    id: str
    ok: bool = False
    summary: dict[str, Any] | None = None
    table: bytes | None = None
    written: bool = False
    error: str | None = None
    traceback: str | None = None
    sim_s: float | None = None
    sim_cpu_s: float | None = None
    backend_s: float | None = None
    kernel_s: float | None = None
    task_s: float | None = None
    pid: int | None = None
    chunk: int | None = None
    start: float | None = None
    end: float | None = None

    def timings(self) -> dict[str, Any]:
        """The result without its table and summary (``run_sweep``'s ``results``)."""
        return {k: getattr(self, k) for k in RESULT_TIMINGS}


def make_tasks(sweep: Sweep) -> list[Task]:
    """One :class:`Task` per distinct (scene, backend, options, seed, ...); grids sharing a
    point share it."""
    tasks: dict[str, Task] = {}
    for grid, points in sweep.grids.items():
        for point in points:
            scene = apply_point(sweep.base, point).to_dict()
            for backend in sweep.backends:
                for seed in sweep.seeds:
                    payload = {"scene": scene, "backend": backend, "options": sweep.options[backend],
                               "seed": seed, "n_bounces": sweep.n_bounces, "n_particles": sweep.n_particles,
                               "skip": sweep.skip, "t_end": sweep.t_end}
                    if sweep.store != "events":     # (task ids of event sweeps unchanged)
                        # a streamed task stores statistics of one definition: part of its id
                        payload["store"], payload["definition"] = sweep.store, sweep.definition
                    tid = task_id(payload)
                    tasks.setdefault(tid, Task(tid, payload, definition=sweep.definition)).points[grid] = point
    return list(tasks.values())


# --- the worker: a Task in, a TaskResult out ----------------------------------------------------

def _particle_spans(df: pd.DataFrame) -> tuple[float, float]:
    """Σ over particles of (t_last − t_first) and of (x_last − x_first); rows sorted by (particle, t)."""
    pid = df["particle"].to_numpy()
    t, x = df["t"].to_numpy(dtype=float), df["x"].to_numpy(dtype=float)
    if not len(pid):
        return 0.0, 0.0
    change = pid[1:] != pid[:-1]
    first, last = np.r_[True, change], np.r_[change, True]
    return float((t[last] - t[first]).sum()), float((x[last] - x[first]).sum())


def _bare(df: pd.DataFrame) -> pd.DataFrame:
    """A shallow copy without attrs: pandas deep-copies attrs on every column access."""
    bare = df.copy(deep=False)
    bare.attrs = {}
    return bare


def summary_row(df: pd.DataFrame, resolution: Resolution = Resolution(),
                definition: str = "flight") -> dict[str, Any]:
    """Transport velocity, simulated time and the resolved paper statistics (the ``"resolved"``
    part of :func:`stats.bounce_statistics`, bounces of ``definition``) of one table."""
    df = _bare(df) if df.attrs else df
    st = subset_statistics(df, resolution, resolved=True, definition=definition)
    span, disp = _particle_spans(df)
    return {"transport_velocity": disp / span if span > 0 else math.nan,
            "simulated_time": span, "n_events": int(len(df)), "definition": definition,
            **{f"resolved.{k}": v for k, v in flatten(st).items()}}


def summary_from_statistics(st: dict[str, Any]) -> dict[str, Any]:
    """:func:`summary_row` from streamed statistics (:func:`bullet_salt.run_statistics`):
    the same keys; counts, fractions, means, min and max identical to the table's, quantiles
    within the stream's stated error."""
    run = st["run"]
    return {"transport_velocity": run["transport_velocity"], "simulated_time": run["simulated_time"],
            "n_events": int(run["n_events"]), "definition": st["definition"],
            **{f"resolved.{k}": v for k, v in flatten(st["resolved"]).items()}}


def statistics_columns(st: dict[str, Any]) -> dict[str, np.ndarray]:
    """The one-row table a ``store = "statistics"`` task keeps, as columns: every statistic of
    both subsets (``resolved.height.median`` ...), the monitor's counts (``plausibility.*``),
    the run's events, simulated time and transport velocity, and the quantile error bounds."""
    run = st["run"]
    row = {**flatten({k: st[k] for k in ("resolved", "all", "plausibility")}),
           "n_events": int(run["n_events"]), "simulated_time": run["simulated_time"],
           "transport_velocity": run["transport_velocity"],
           **{f"quantiles.{k}": v for k, v in st["quantiles"].items() if k != "method"}}
    return {k: np.array([v], dtype=np.int64 if isinstance(v, int) else np.float64) for k, v in row.items()}


def recurrence_row(df: pd.DataFrame | dict[int, np.ndarray], attrs: dict[str, Any],
                   releases: dict[int, np.ndarray] | None = None) -> dict[str, Any]:
    """The task's recurrence flags (:func:`stats.recurrence` of the table with ``attrs``):
    ``periodic`` (some particle repeats exactly), ``period_events``, ``period_cycles`` (most
    common period; None if not periodic), ``robust`` (None: not periodic or not tested),
    ``n_periodic``, ``n_fragile`` (particles) and ``knife_edge`` (1.0 when a periodic particle
    is fragile: its statistics are those of one round-off-selected segment, else 0.0). A
    streamed task (``store`` other than "events") passes its tails, {particle id: raw rows of
    its last :data:`bullet_salt.stream.TAIL_ROWS` events}
    (:func:`bullet_salt.recurrence.recurrence_of_rows`: the same flags as the tail table's,
    no table built) and ``releases``, its last release rows: periods up to half the tail are
    found in the tail, longer ones from a release state that repeats bit for bit."""
    if isinstance(df, dict):
        from ..recurrence import recurrence_of_rows
        r = recurrence_of_rows(df, attrs, releases=releases)
    else:
        table = df.copy(deep=False)
        table.attrs = attrs
        r = recurrence(table)
    return {"periodic": r.periodic, "period_events": r.period_events, "period_cycles": r.period_cycles,
            "robust": r.robust, "n_periodic": r.n_periodic, "n_fragile": r.n_fragile,
            "knife_edge": float(r.n_fragile > 0)}


def table_bytes(df: pd.DataFrame, attrs: dict[str, Any] | None = None) -> bytes:
    """The table as Parquet bytes with ``attrs`` (default ``df.attrs``), as
    :func:`bullet_salt.io.write_table` writes it."""
    from ..io import encode_table
    return encode_table(df, attrs)


def warm_worker(stream: bool = False) -> float:
    """Load/compile the numba kernels in this process (with ``stream`` also the streaming
    tally); returns the seconds it took."""
    from ..params import Particle, Plate
    from ..simulate import simulate
    t = time.perf_counter()
    scene = Scene(Plate(35e-6, 35e-6, 280.0), Particle(500e-6, 2500.0, 0.9, 0.1))
    simulate(scene, n_bounces=2, skip=0)
    if stream:
        from ..stream import partial_statistics
        partial_statistics(scene, n_bounces=2, skip=0).result()   # the tally and the read-out
    return time.perf_counter() - t


def run_task(task: Task, out: str | None = None) -> TaskResult:
    """Run one task (:class:`TaskResult`). Never raises for a task's own failure. With ``out``
    (a folder this process can write, the pool's case) the table or error file is written
    here, atomically, and the result carries ``written=True`` instead of the bytes."""
    from ..simulate import simulate
    t0 = time.perf_counter()
    p = task.payload
    res = TaskResult(task.id, pid=os.getpid(), start=time.time())
    try:
        scene = Scene.from_dict(p["scene"])
        options = dict(p["options"])
        if "threads" in get_backend(p["backend"]).option_names():
            options["threads"] = 1          # a task is one core: the executors spread the tasks
        store = p.get("store", "events")
        t1, c1 = time.perf_counter(), time.process_time()
        if store == "events":
            df = simulate(scene, backend=p["backend"], n_bounces=p["n_bounces"], t_end=p["t_end"],
                          n_particles=p["n_particles"], seed=p["seed"], skip=p["skip"], **options)
            res.sim_s, res.sim_cpu_s = time.perf_counter() - t1, time.process_time() - c1
            attrs, df.attrs = df.attrs, {}  # a bare table: pandas deep-copies attrs on column access
            row = {**summary_row(df, definition=task.definition), **recurrence_row(df, attrs)}
        else:
            from ..stream import partial_statistics
            part = partial_statistics(scene, p["backend"], p["t_end"], p["n_particles"], p["seed"], p["skip"],
                                      n_bounces=p["n_bounces"], keep_resolved=store == "resolved",
                                      keep_tail=True, definition=p.get("definition", task.definition),
                                      **options)
            st = part.result()
            res.sim_s, res.sim_cpu_s = time.perf_counter() - t1, time.process_time() - c1
            # the subsets' statistics are the stored row's columns (statistics_columns); the
            # attrs say how they were made (definition, resolution, quantile method and errors)
            attrs = {**st["run"]["attrs"], "plausibility": st["plausibility"],
                     "statistics": {k: st[k] for k in ("definition", "resolution", "quantiles")}}
            row = {**summary_from_statistics(st), **recurrence_row(part.tails, attrs, part.releases)}
            df = statistics_columns(st) if store == "statistics" else part.resolved_table()
        res.backend_s = float(attrs.get("wall_time_s", math.nan))
        res.kernel_s = attrs.get("kernel_time_s")
        res.ok, res.summary = True, row
        meta = {**attrs, "sweep_task": task.to_dict(), "sweep_summary": row}
        res.table = encode_columns(df, meta) if isinstance(df, dict) else table_bytes(df, meta)
    except Exception as exc:  # a task's failure is data, not a crash of the sweep
        res.ok, res.error, res.traceback = False, f"{type(exc).__name__}: {exc}", traceback.format_exc()
    res.task_s = time.perf_counter() - t0
    if out is not None:
        record(Path(out), res)
        res.table, res.written = None, True
    res.end = time.time()
    return res


def run_chunk(tasks: list[Task], out: str | None = None) -> list[TaskResult]:
    """:func:`run_task` on each task of a chunk (one pool call for several tiny tasks); each
    result notes its chunk's size (``chunk``)."""
    results = [run_task(t, out) for t in tasks]
    for r in results:
        r.chunk = len(tasks)
    return results


# --- executors: each yields run_task results as they complete ------------------------------------

def run_serial(tasks: list[Task], warm: bool | str, out: Path | None = None) -> Iterator[TaskResult]:
    """In this process, one after the other."""
    if warm:
        warm_worker(warm == "stream")
    for task in tasks:
        yield run_task(task, None if out is None else str(out))


def _failure(task: Task, exc: BaseException) -> TaskResult:
    return TaskResult(task.id, ok=False, error=f"{type(exc).__name__}: {exc} (worker lost)",
                      traceback="".join(traceback.format_exception(exc)), task_s=math.nan)


#: Pool calls are chunks of tasks sized to take about this long [s] (from the tasks seen so far).
CHUNK_TARGET_S = 0.25
#: Largest chunk, and chunks in flight per worker (the queue is filled as results come back).
CHUNK_MAX = 64
IN_FLIGHT_PER_WORKER = 2


def chunk_size(durations: list[float], n_pending: int, workers: int) -> int:
    """Tasks in the next pool call: 1 until a task has finished, then about CHUNK_TARGET_S of
    work at the 90th percentile of the last 32 task durations (so a sweep that mixes fast
    reference tasks with slow PyBullet ones keeps one task per call), at most CHUNK_MAX, and
    small enough near the end that the last chunks still spread over every worker."""
    size = 1
    if durations:
        slow = float(np.quantile(durations[-32:], 0.9))
        size = max(1, min(CHUNK_MAX, int(CHUNK_TARGET_S / max(slow, 1e-6))))
    return max(1, min(size, n_pending // (IN_FLIGHT_PER_WORKER * workers)))


def run_pool(tasks: list[Task], workers: int, warm: bool | str, out: Path | None = None,
             call: Callable[[list[Task], str | None], list[TaskResult]] = run_chunk
             ) -> Iterator[TaskResult]:
    """On a local ``ProcessPoolExecutor`` (spawn context) of ``workers`` processes.

    Tasks go out in chunks (:func:`chunk_size`), at most IN_FLIGHT_PER_WORKER chunks per worker
    at a time; with ``out`` the workers write their task files themselves, so a finished task
    is on disk even while the rest of its chunk runs. If a worker dies the pool is broken: the
    tasks it still held fail ("worker lost"), except those whose table is already on disk.
    ``call``: the function a worker runs on a chunk (a test replaces it to kill a worker).
    """
    import multiprocessing
    from collections import deque
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=warm_worker if warm else None,
                               initargs=(warm == "stream",))
    target = None if out is None else str(out)
    pending, inflight, durations = deque(tasks), {}, []

    def lost(chunk: list[Task], exc: BaseException) -> list[TaskResult]:
        return [TaskResult(t.id, ok=True, written=True) if out is not None and is_done(out, t.id)
                else _failure(t, exc) for t in chunk]

    try:
        while pending or inflight:
            while pending and len(inflight) < IN_FLIGHT_PER_WORKER * workers:
                n = chunk_size(durations, len(pending), workers)
                chunk = [pending.popleft() for _ in range(min(n, len(pending)))]
                try:
                    inflight[pool.submit(call, chunk, target)] = chunk
                except Exception as exc:  # the pool broke: nothing more can run
                    for t in lost(chunk + list(pending), exc):
                        yield t
                    pending.clear()
            if not inflight:
                break
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            for fut in done:
                chunk = inflight.pop(fut)
                try:
                    results = fut.result()
                except Exception as exc:  # a dead worker (BrokenProcessPool)
                    results = lost(chunk, exc)
                for r in results:
                    if isinstance(r.task_s, float) and math.isfinite(r.task_s):
                        durations.append(r.task_s)
                    yield r
    except BaseException:  # Ctrl-C, SIGTERM (errors.Terminated), a closed generator: end the workers
        terminate_workers(pool)
        raise
    finally:  # drop queued tasks, do not wait for running ones
        pool.shutdown(wait=False, cancel_futures=True)


def terminate_workers(pool, grace_s: float = 5.0) -> None:
    """End every worker process of a ``ProcessPoolExecutor`` now (SIGTERM, then SIGKILL after
    ``grace_s``): an interrupted sweep leaves no process behind; what a worker was writing is a
    temporary file the next run deletes. (Python 3.14 has ``terminate_workers``; before it,
    the executor's ``_processes`` map is the only handle on them.)"""
    if hasattr(pool, "terminate_workers"):
        pool.terminate_workers()
        return
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(1.0)


def run_dask(tasks: list[Task], address: str, warm: bool | str) -> Iterator[TaskResult]:
    """On the Dask distributed cluster at ``address`` (its workers need bullet-salt installed)."""
    try:
        from distributed import Client, as_completed
    except ModuleNotFoundError:
        raise InputError("--scheduler needs dask distributed: pip install 'bullet-salt[dask]'") from None
    try:
        client = Client(address, timeout=30)
    except (OSError, TimeoutError) as exc:
        raise InputError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None
    try:
        if warm:
            client.run(warm_worker, warm == "stream")
        futures = client.map(run_task, tasks, key=[f"bullet-salt-task-{t.id}" for t in tasks], pure=False)
        by_key = {f.key: t for f, t in zip(futures, tasks)}
        try:
            for fut in as_completed(futures):
                try:
                    yield fut.result()
                except Exception as exc:
                    yield _failure(by_key[fut.key], exc)
        finally:
            client.cancel(futures)
    finally:
        client.close()


# --- output folder --------------------------------------------------------------------------------

def task_file(out: Path, tid: str) -> Path:
    return out / "tasks" / f"{tid}.parquet"


def error_file(out: Path, tid: str) -> Path:
    return out / "tasks" / f"{tid}.error.json"


def is_done(out: Path, tid: str) -> bool:
    """A task is done when its table exists and its Parquet footer reads."""
    path = task_file(out, tid)
    if not path.is_file():
        return False
    import pyarrow.parquet as pq
    try:
        pq.read_schema(path)
    except Exception:
        return False
    return True


def record(out: Path, result: TaskResult) -> None:
    """Write a result atomically: the table, or the error (a later success removes the error).
    Nothing to do for a result a worker has already written."""
    if result.written:
        return
    tid = result.id
    if result.ok:
        atomic_write(task_file(out, tid), lambda tmp: tmp.write_bytes(result.table))
        error_file(out, tid).unlink(missing_ok=True)
    else:
        info = {k: getattr(result, k) for k in ("id", "error", "traceback", "task_s")}
        text = dumps(info, indent=1)
        atomic_write(error_file(out, tid), lambda tmp: tmp.write_text(text))


def _lock(out: Path):
    """Hold an exclusive lock on OUT/.lock for this process's life (released on any exit)."""
    import fcntl
    fh = open(out / ".lock", "a")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        fh.close()
        raise InputError(f"another sweep is running in {out}") from None
    return fh


def _remove_temporaries(out: Path) -> int:
    """Delete temporary files a killed run left (``.NAME.XXXX.tmp*``); only under the lock."""
    n = 0
    for folder in (out, out / "tasks"):
        for p in folder.glob(".*.tmp*"):
            p.unlink(missing_ok=True)
            n += 1
    return n


def task_meta(path: Path) -> dict[str, Any]:
    """The attrs stored in a task table's Parquet metadata (read without the data)."""
    return table_meta(path)


def write_manifest(out: Path, sweep: Sweep, tasks: list[dict[str, Any]], status: dict[str, dict],
                   run: dict[str, Any]) -> None:
    """OUT/manifest.json: the sweep, every task (id, backend, seed, points, status, error), the last run."""
    rows = []
    for t in tasks:
        p = t.payload
        s = status.get(t.id, {"status": "pending"})
        rows.append({"id": t.id, "backend": p["backend"], "seed": p["seed"], "points": t.points,
                     "file": f"tasks/{t.id}.parquet", **s})
    counts = {k: sum(r["status"] == k for r in rows) for k in ("done", "failed", "pending")}
    doc = {"format": TASK_FORMAT, "sweep_file": str(sweep.path),
           "sweep_sha256": hashlib.sha256(sweep.path.read_bytes()).hexdigest(),
           "description": sweep.description, "n_tasks": len(rows), **{f"n_{k}": v for k, v in counts.items()},
           "last_run": run, "tasks": rows}
    atomic_write(out / "manifest.json", lambda tmp: tmp.write_text(_manifest_text(doc)))


def _manifest_text(doc: dict[str, Any]) -> str:
    """The manifest as JSON with one task per line. Indented JSON goes through the pure-Python
    encoder; this writes each row with the C one (a 1000-task manifest in a few ms)."""
    head = dumps({k: v for k, v in doc.items() if k != "tasks"}, indent=1)
    rows = ",\n  ".join(dumps(r) for r in doc["tasks"])
    return f'{head[:-2]},\n "tasks": [\n  {rows}\n ]\n}}\n'



def summary_table(out: Path, tasks: list[dict[str, Any]],
                  known: dict[str, dict[str, Any]] | None = None) -> pd.DataFrame:
    """One row per finished task: id, backend, seed, grids, scene parameters (+ derived), summary.

    ``known``: {id: {"summary": row, "backend_s": s}} of tasks that ran in this process (their
    files are not read again); the others come from their task files' metadata.
    """
    known = known or {}
    rows = []
    for t in tasks:
        if t.id in known:
            summary, wall = known[t.id]["summary"], known[t.id]["backend_s"]
        else:
            path = task_file(out, t.id)
            if not path.is_file():
                continue
            meta = task_meta(path)
            summary, wall = null_to_nan(meta["sweep_summary"]), meta.get("wall_time_s")
            if summary.get("definition", "flight") != t.definition:   # stored under another definition
                summary = {**summary, **summary_row(read_table(path), definition=t.definition)}
        p = t.payload
        scene = Scene.from_dict(p["scene"])
        rows.append({"id": t.id, "backend": p["backend"], "seed": p["seed"],
                     "grids": ";".join(sorted(t.points)), "n_particles": p["n_particles"],
                     "n_bounces": p["n_bounces"], **flatten(asdict(scene)), **derived_values(scene),
                     **summary, "backend_wall_time_s": wall})
    return pd.DataFrame(rows)


def map_table(summary: pd.DataFrame, tasks: list[dict[str, Any]], grid: str, axes: list[str]) -> pd.DataFrame:
    """A grid's points (nominal axis values) × backend: mean and std over seeds of the map quantities."""
    ids = {t.id: t.points[grid] for t in tasks if grid in t.points}
    sub = summary[summary["id"].isin(list(ids))].copy()
    if sub.empty:
        return pd.DataFrame()
    for a in axes:
        sub[f"axis:{a}"] = [ids[i][a] for i in sub["id"]]
    keys = ["backend"] + [f"axis:{a}" for a in axes]
    agg = sub.groupby(keys, sort=True)[list(MAP_QUANTITIES)].agg(["mean", "std", "count"])
    agg.columns = [f"{q}.{s}" for q, s in agg.columns]
    if "knife_edge" in sub:  # share of the point's seeds on a fragile exact recurrence
        agg["knife_edge.mean"] = sub.groupby(keys, sort=True)["knife_edge"].mean()
    agg = agg.reset_index().rename(columns={f"axis:{a}": a for a in axes})
    agg.insert(0, "grid", grid)
    return agg


def _tick(v: Any) -> str:
    """An axis value as a tick label (numbers to 3 digits; strings such as drag laws as they are)."""
    return v if isinstance(v, str) else f"{v:.3g}"


def plot_map(maps: pd.DataFrame, grid: str, axes: list[str], path: Path) -> None:
    """Heat maps (2 axes) or curves (1 axis) of the seed-mean map quantities, one row per backend;
    points where some seed sits on a fragile exact recurrence (``knife_edge.mean`` > 0) are
    marked with a red ×."""
    from ..io import pyplot
    plt = pyplot()
    backends = list(dict.fromkeys(maps["backend"]))
    nq = len(MAP_QUANTITIES)
    fig, axs = plt.subplots(len(backends), nq, figsize=(4.6 * nq, 3.8 * len(backends)), squeeze=False)
    for i, b in enumerate(backends):
        m = maps[maps["backend"] == b]
        for j, (q, (label, scale)) in enumerate(MAP_QUANTITIES.items()):
            ax = axs[i][j]
            knife = m["knife_edge.mean"].fillna(0).to_numpy() > 0 if "knife_edge.mean" in m else None
            if len(axes) == 1:
                ax.errorbar(m[axes[0]], m[f"{q}.mean"] * scale, yerr=m[f"{q}.std"].fillna(0) * scale, marker="o")
                if knife is not None and knife.any():
                    ax.plot(m[axes[0]][knife], m[f"{q}.mean"][knife] * scale, "x", color="red", ms=10,
                            label="knife-edge (fragile recurrence)")
                    ax.legend(fontsize=7)
                ax.set_xlabel(axes[0])
                ax.set_ylabel(label)
            else:
                piv = m.pivot_table(index=axes[1], columns=axes[0], values=f"{q}.mean") * scale
                im = ax.imshow(piv.to_numpy(), origin="lower", aspect="auto", cmap="viridis")
                ax.set_xticks(range(piv.shape[1]), [_tick(v) for v in piv.columns], rotation=45)
                ax.set_yticks(range(piv.shape[0]), [_tick(v) for v in piv.index])
                ax.set_xlabel(axes[0])
                ax.set_ylabel(axes[1])
                fig.colorbar(im, ax=ax, label=label)
                if knife is not None and knife.any():
                    kp = m.pivot_table(index=axes[1], columns=axes[0], values="knife_edge.mean").to_numpy()
                    for yi, xi in zip(*np.nonzero(np.nan_to_num(kp) > 0)):
                        ax.text(xi, yi, "×", color="red", ha="center", va="center", fontsize=12)
            ax.set_title(f"{grid} · {b}", fontsize=9)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def write_results(out: Path, sweep: Sweep, tasks: list[dict[str, Any]],
                  known: dict[str, dict[str, Any]] | None = None) -> pd.DataFrame:
    """summary.csv/.parquet, maps.csv and plots/<grid>.png (grids of 1 or 2 axes) from the task
    files (``known``: see :func:`summary_table`)."""
    summary = summary_table(out, tasks, known)
    atomic_write(out / "summary.csv", lambda tmp: summary.to_csv(tmp, index=False))
    atomic_write(out / "summary.parquet", lambda tmp: summary.to_parquet(tmp, index=False))
    if summary.empty:
        return summary
    maps = []
    (out / "plots").mkdir(exist_ok=True)
    for grid, axes in sweep.axes.items():
        m = map_table(summary, tasks, grid, axes)
        if m.empty:
            continue
        maps.append(m)
        if len(axes) in (1, 2):
            plot_map(m, grid, axes, out / "plots" / f"{grid}.png")
    if maps:
        allm = pd.concat(maps, ignore_index=True)
        atomic_write(out / "maps.csv", lambda tmp: allm.to_csv(tmp, index=False))
    return summary


# --- the sweep -------------------------------------------------------------------------------------

def run_sweep(sweep_path: str | Path, out: str | Path, workers: int | None = None,
              scheduler: str | None = None, progress: bool = True,
              on_result: Callable[[TaskResult], None] | None = None) -> dict[str, Any]:
    """Run every task of a sweep file that has no table in ``out`` yet; write the results.

    ``workers``: 0 = in this process, N >= 1 = local process pool (default: CPU count);
    ``scheduler``: Dask scheduler address (then ``workers`` is ignored). Returns counts
    (``n_tasks, n_skipped, n_ran, n_ok, n_failed``), times [s] (``wall_s``: executor start to
    last result; ``results_s``: summary, maps and plots; ``total_s``: the whole call) and the
    per-task timings ``results`` (:meth:`TaskResult.timings`: id, ok, sim_s, backend_s, task_s, pid,
    start/end epoch s, error).
    """
    t_call = time.perf_counter()
    sweep = read_sweep(sweep_path)
    tasks = make_tasks(sweep)
    out = prepare_out_dir(out)
    (out / "tasks").mkdir(exist_ok=True)
    lock = _lock(out)
    try:
        _remove_temporaries(out)
        status = {t.id: {"status": "done"} for t in tasks if is_done(out, t.id)}
        todo = [t for t in tasks if t.id not in status]
        for t in todo:
            if error_file(out, t.id).is_file():
                status[t.id] = {"status": "failed",
                                "error": json.loads(error_file(out, t.id).read_text())["error"]}
        workers = _cpu_count() if workers is None else workers
        if workers < 0:
            raise InputError(f"--workers must be >= 0, got {workers}")
        warm = any(t.payload["backend"] == "reference" for t in todo)
        if any(t.payload.get("store", "events") != "events" for t in todo):
            warm = "stream"         # the streaming tally too (any backend)
        how = f"dask:{scheduler}" if scheduler else ("serial" if workers == 0 else f"pool:{workers}")
        run = {"started": time.strftime("%Y-%m-%dT%H:%M:%S"), "executor": how, "n_to_run": len(todo)}
        write_manifest(out, sweep, tasks, status, run)
        if scheduler:
            results = run_dask(todo, scheduler, warm)
        elif workers == 0:
            results = run_serial(todo, warm, out)
        else:
            results = run_pool(todo, min(workers, max(len(todo), 1)), warm, out)
        bar = _progress(len(todo), progress)
        timings, n_failed, last, known = [], 0, time.monotonic(), {}
        t0, run["start_epoch"] = time.perf_counter(), time.time()
        try:
            for res in (results if todo else ()):
                record(out, res)
                status[res.id] = ({"status": "done"} if res.ok else {"status": "failed", "error": res.error})
                n_failed += not res.ok
                if res.ok and res.summary is not None:  # (a table recovered from a lost chunk is read back)
                    known[res.id] = {"summary": res.summary, "backend_s": res.backend_s}
                timings.append(res.timings())
                if on_result:
                    on_result(res)
                bar.update(1)
                bar.set_postfix(failed=n_failed, refresh=False)
                if time.monotonic() - last > 2.0:
                    write_manifest(out, sweep, tasks, status, run)
                    last = time.monotonic()
        finally:
            if todo:
                results.close()
            bar.close()
            run["wall_s"] = time.perf_counter() - t0
            run["n_ran"], run["n_failed"] = len(timings), n_failed
            write_manifest(out, sweep, tasks, status, run)
        t_results = time.perf_counter()
        write_results(out, sweep, tasks, known)
        results_s = time.perf_counter() - t_results
    finally:
        lock.close()
    return {"n_tasks": len(tasks), "n_skipped": len(tasks) - len(todo), "n_ran": len(timings),
            "n_ok": len(timings) - n_failed, "n_failed": n_failed, "wall_s": run["wall_s"],
            "total_s": time.perf_counter() - t_call, "results_s": results_s,
            "executor": how, "start_epoch": run["start_epoch"], "results": timings, "out": str(out)}


def _cpu_count() -> int:
    """CPUs this process may use (affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _progress(total: int, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=total, desc="tasks", unit="task", disable=not enabled or total == 0, dynamic_ncols=True)
