"""The report's independent runs as task records, what a worker returns (:class:`Analysis`),
and the pool that runs them (spawn processes, each with its own PyBullet client)."""
from __future__ import annotations

import math
import sys
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import Any
import ctypes
import gc
import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures import as_completed

import numpy as np

from .. import backends, stats, theory
from ..recurrence import digest, recurrence
from ..stats import Resolution
from .paper import QUANTITIES
from .plan import FidelityGrid
from .markup import Section
from .providers import SECTION_COST, provider_section, section_cost
from ..params import Scene
from ..simulate import simulate
from ..studies.fidelity import impact_errors, summarize

__all__ = ["Analysis", "analyze_table", "events_per_sample", "truncate_to_bounces", "group_cumsum",
           "SimulationTask", "FidelityTask", "RecurrenceTask", "SectionTask", "TaskPool", "COST",
           "task_cost", "release_memory"]


def log(msg: str, t0: float) -> None:
    """A progress line on stderr, with the seconds since ``t0``."""
    print(f"[{time.perf_counter() - t0:7.1f} s] {msg}", file=sys.stderr, flush=True)


# --- sample sizing -----------------------------------------------------------------------------

def events_per_sample(pilot, res: Resolution, target_bounces: int, margin: float = 1.0,
                      definition: str = "flight") -> tuple[int, float, float]:
    """Events per sample so that it holds ``margin`` x ``target_bounces`` resolved bounces on average.

    Returns (n_events, resolved share of events, mean simulated time per event [s]) measured
    on a pilot event table; the share is floored at 2 % (at most 50x the target). Bounces are
    counted under ``definition``.
    """
    if stats.check_definition(definition) == "landing":
        share = float(len(stats.landing_bounces(pilot, res)["start"])) / max(len(pilot), 1)
    else:
        share = float(stats.resolved_mask(pilot, res).sum()) / max(len(pilot), 1)
    span = pilot.groupby("particle")["t"].agg(["min", "max"])
    per_event = float((span["max"] - span["min"]).sum()) / max(len(pilot) - len(span), 1)
    return int(math.ceil(margin * target_bounces / max(share, 0.02))), share, per_event


def group_cumsum(groups: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Cumulative sum of ``values`` within runs of equal ``groups`` (rows sorted by group)."""
    c = np.cumsum(values)
    start = np.r_[True, groups[1:] != groups[:-1]]
    offset = np.maximum.accumulate(np.where(start, np.arange(len(values)), 0))
    base = np.where(offset > 0, c[offset - 1], 0)
    return c - base


def truncate_to_bounces(df, res: Resolution, n_bounces: int, definition: str = "flight"):
    """Each particle's rows up to (and including) the row that starts its ``n_bounces``-th
    resolved bounce, so every sample holds exactly ``n_bounces`` resolved bounces whatever the
    backend's share of unresolved events; particles with fewer keep all their rows.
    ``definition="landing"``: up to the visible landing closing the ``n_bounces``-th
    landing-to-landing bounce (:func:`bullet_salt.stats.landing_keep_mask`)."""
    if stats.check_definition(definition) == "landing":
        return df[stats.landing_keep_mask(df, n_bounces, res)].reset_index(drop=True)
    rm = stats.resolved_mask(df, res).astype(np.int64)
    pid = df["particle"].to_numpy()
    count = group_cumsum(pid, rm)
    before = count - rm                      # resolved bounces started before this row
    return df[before < n_bounces].reset_index(drop=True)


# --- what a simulation task returns --------------------------------------------------------

@dataclass
class Analysis:
    """Everything the report needs from one backend's event table of one particle kind (plain
    data, picklable). ``groups``: resolved quantity values of consecutive groups of particles
    (the KS tables); ``spread``: :func:`bullet_salt.stats.sampling_spread` over the first
    samples (each particle one sample, all its events); ``attractors`` over the same samples;
    pooled ``statistics``, ``table2``, ``table3``; the first rows of particle 0 for Fig. 1
    (``trajectory``); the run record (``attrs``: settings, seeds, counts, times); the
    :func:`bullet_salt.recurrence.recurrence` digest of the whole table (``recurrence``); with both
    definitions asked for (the reference), ``spread_by_definition``: the sampling spread under
    every bounce definition, each on samples cut to the target number of its own bounces."""
    groups: list[dict[str, np.ndarray]]
    spread: dict[str, Any]
    attractors: dict[str, Any]
    statistics: dict[str, Any]
    table2: dict[str, Any]
    table3: dict[str, Any]
    trajectory: list[dict[str, Any]]
    attrs: dict[str, Any]
    recurrence: dict[str, Any] = field(default_factory=dict)
    spread_by_definition: dict[str, Any] | None = None
    wall_simulate_s: float = math.nan
    wall_analyze_s: float = math.nan
    cpu_s: float = math.nan

    def pooled(self, quantity: str) -> np.ndarray:
        """Every resolved value of ``quantity`` over all groups."""
        return np.concatenate([g[quantity] for g in self.groups])


def _attrs_summary(df) -> dict[str, Any]:
    a = df.attrs
    keep = ("backend", "seed", "n_particles", "n_bounces", "t_end", "skip", "wall_time_s", "steps",
            "loop_time_s", "contact_queries", "forced_roots", "plausibility",
            "reynolds")
    out = {k: a[k] for k in keep if k in a}
    out["ended_by"] = dict(Counter(a.get("ended_by", [])))
    out["solver"] = a.get("solver")
    out["n_rows"] = int(len(df))
    return out


def analyze_table(df, scene, res: Resolution, group_size: int, spread_samples: int,
                  n_bounces: int | None = None, definition: str = "flight",
                  both_definitions: bool = False) -> Analysis:
    """The :class:`Analysis` of one backend's event table; with ``n_bounces`` each particle is
    first cut to that many resolved bounces (:func:`truncate_to_bounces`), ``group_size``
    particles per KS group, the first ``spread_samples`` particles for spread and attractors.
    Bounces are those of ``definition``; ``both_definitions`` adds ``spread_by_definition``."""
    attrs = _attrs_summary(df)
    rec = digest(recurrence(df))     # before the attrs go: kicks re-run the scene they record
    df = df.copy(deep=False)   # shares the columns: the table is not held twice
    df.attrs = {}        # pandas deep-copies attrs on every column access: drop them for speed
    full = df
    if n_bounces is not None:
        df = truncate_to_bounces(df, res, n_bounces, definition)
    if definition == "landing":
        per = np.zeros(len(df), dtype=int)
        per[stats.landing_bounces(df, res)["start"]] = 1
    else:
        per = stats.resolved_mask(df, res).astype(int)
    counts = np.bincount(df["particle"].to_numpy(), weights=per)[np.sort(df["particle"].unique())]
    attrs["resolved_bounces_per_sample"] = {"min": int(counts.min()), "median": float(np.median(counts)),
                                            "max": int(counts.max()),
                                            "short_samples": int((counts < (n_bounces or 0)).sum())}
    attrs["n_rows_used"] = int(len(df))
    ids = np.sort(df["particle"].unique())
    groups = []
    for g in range(max(len(ids) // group_size, 1)):
        sel = df[df["particle"].isin(ids[g * group_size:(g + 1) * group_size])]
        vals = stats.quantity_values(sel, res, True, definition)
        groups.append({q: vals[q] for q in QUANTITIES})
    sub = df[df["particle"].isin(ids[:spread_samples])]
    first = df[df["particle"] == ids[0]].head(400)
    spread = stats.sampling_spread(sub, res, n_events=None, definition=definition)
    by = None
    if both_definitions:
        by = {definition: spread}
        for d in stats.DEFINITIONS:
            if d not in by:
                cut = full if n_bounces is None else truncate_to_bounces(full, res, n_bounces, d)
                by[d] = stats.sampling_spread(cut[cut["particle"].isin(ids[:spread_samples])], res,
                                              n_events=None, definition=d)
    return Analysis(groups=groups, spread=spread,
                    attractors=stats.attractors(sub, res, n_events=None, definition=definition),
                    statistics=stats.bounce_statistics(df, res, definition),
                    table2=theory.table2_from_events(scene, df, res, definition=definition),
                    table3=theory.table3(df, res, definition),
                    trajectory=first.to_dict("records"), attrs=attrs, recurrence=rec,
                    spread_by_definition=by)


# --- the tasks ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class SimulationTask:
    """Simulate one particle kind (``scene``, as :meth:`Scene.to_dict`) on one backend, cut
    each particle to ``target`` resolved bounces of ``definition`` and analyse it
    (:func:`analyze_table`; ``both_definitions``: also the spread under every definition)."""
    scene: dict[str, Any]
    backend: str
    n_particles: int
    n_events: int
    skip: int
    t_end: float
    seed: int
    resolution: Resolution
    group_size: int
    spread_samples: int
    options: dict[str, Any] = field(default_factory=dict)
    target: int | None = None
    definition: str = "flight"
    both_definitions: bool = False

    def run(self) -> Analysis:
        t0, c0 = time.perf_counter(), time.process_time()
        scene = Scene.from_dict(self.scene)
        df = simulate(scene, backend=self.backend, n_bounces=self.n_events, t_end=self.t_end,
                      n_particles=self.n_particles, seed=self.seed, skip=self.skip, **self.options)
        t1 = time.perf_counter()
        out = analyze_table(df, scene, self.resolution, self.group_size, self.spread_samples, self.target,
                            self.definition, self.both_definitions)
        out.wall_simulate_s = t1 - t0
        out.wall_analyze_s = time.perf_counter() - t1
        out.cpu_s = time.process_time() - c0
        return out


@dataclass(frozen=True)
class FidelityTask:
    """The single-impact grid of one engine against the exact impact law."""
    scene: dict[str, Any]
    backend: str
    options: dict[str, Any]
    grid: FidelityGrid

    def run(self) -> dict[str, Any]:
        t0, c0 = time.perf_counter(), time.process_time()
        opts = dict(self.options)
        dt = opts.pop("dt", 1e-5)
        err = impact_errors(Scene.from_dict(self.scene), backend=self.backend, dt=dt,
                            n_phases=self.grid.n_phases, normal_speeds=self.grid.normal_speeds,
                            slips=self.grid.slips, **opts)
        by_slip = {s: {"median_dvy": float(g["dvy"].abs().median()), "max_dvy": float(g["dvy"].abs().max()),
                       "median_dvx": float(g["dvx"].abs().median()), "max_dvx": float(g["dvx"].abs().max()),
                       "n": int(len(g))} for s, g in err.groupby("slip")}
        return {"summary": summarize(err), "by_slip": by_slip, "dt": dt, "grid": asdict(self.grid),
                "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}


@dataclass(frozen=True)
class RecurrenceTask:
    """One long reference run of one particle kind (after the default transient) and its
    :func:`bullet_salt.recurrence.recurrence` digest: the report's samples are often shorter than
    one period."""
    scene: dict[str, Any]
    n_events: int
    seed: int

    def run(self) -> dict[str, Any]:
        t0, c0 = time.perf_counter(), time.process_time()
        df = simulate(Scene.from_dict(self.scene), n_bounces=self.n_events, seed=self.seed)
        out = digest(recurrence(df))
        out.update(n_events=self.n_events, seed=self.seed, wall_s=time.perf_counter() - t0,
                   cpu_s=time.process_time() - c0)
        return out


@dataclass(frozen=True)
class SectionTask:
    """One optional report section from a provider module (failures are returned, not raised);
    ``size``: the plan size (``studies.plans.SIZES``) passed to providers that take one."""
    module: str
    scene_path: str
    quick: bool
    out_dir: str
    size: str | None = None

    def run(self) -> Section:
        return provider_section(self.module, self.scene_path, self.quick, self.out_dir, self.size)


# --- what each task costs (for the progress line's estimate) --------------------------------------

#: CPU cost of the report's work in bare steps of one PyBullet sphere
#: (:func:`bullet_salt.studies.plans.bare_step_seconds`), fitted to the tasks' CPU times of a
#: default run of the paper scene (docs/results.md): per sphere-step and per recorded event of
#: a batched engine run, per reference event simulated, per table row analysed, per per-sample
#: statistics call (``stats.bounce_statistics``), per single-impact case and per event of the
#: recurrence run
COST = {"sphere_step": {"bullet": 0.41, "mujoco": 0.28}, "engine_event": 320.0, "reference_event": 1.0,
        "row": 1.5, "sample_statistics": 820.0, "fidelity_case": 9300.0, "recurrence_event": 2.0}


def task_cost(task, sim_seconds: float | None = None) -> float:
    """Estimated CPU cost of one task in bare steps (:data:`COST`); ``sim_seconds``: the
    simulated time per particle of a simulation task (from its pilot)."""
    if isinstance(task, SimulationTask):
        rows = task.n_particles * task.n_events
        spread = min(task.spread_samples, task.n_particles)
        calls = spread * (3 if task.both_definitions else 2)        # spread (x definitions) + attractors
        analysis = rows * COST["row"] + calls * COST["sample_statistics"]
        if task.backend == "reference":
            return rows * COST["reference_event"] + analysis
        dt = task.options.get("dt", 1e-5)
        t = sim_seconds if sim_seconds is not None else task.t_end / 3.0
        steps = task.n_particles * t / dt
        return steps * COST["sphere_step"].get(task.backend, 0.41) + rows * COST["engine_event"] + analysis
    if isinstance(task, FidelityTask):
        g = task.grid
        return g.n_phases * len(g.normal_speeds) * len(g.slips) * COST["fidelity_case"]
    if isinstance(task, RecurrenceTask):
        return task.n_events * COST["recurrence_event"]
    if isinstance(task, SectionTask):
        return section_cost(task.module, task.size)
    return SECTION_COST


def release_memory() -> None:
    """Hand the memory a finished task freed back to the system (glibc keeps freed heap pages
    otherwise, so a worker's resident memory would grow with every task it ran)."""
    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):      # not glibc: nothing to trim
        pass


def _run(task):
    try:
        return task.run()
    finally:
        release_memory()


def _warm_up() -> None:
    """A pool worker's first job: import what the tasks use (engines, statistics, studies), so
    that it is ready when the tasks come (the first pilot, which compiles the numba kernels
    and writes their cache, runs meanwhile in the main process)."""
    # lazy on purpose: the warm-up imports these in a fresh worker; importing report does not
    from ..studies import assumptions, fidelity, rotation  # noqa: F401
    for name in backends.names():
        try:
            backends.get(name)
        except Exception:          # an optional extra missing: its tasks are not submitted
            pass


class TaskPool:
    """Runs (key, task) pairs (tasks with ``run()``) in a spawn process pool when ``workers``
    > 1 (each worker has its own PyBullet client and loads the numba cache once), else in this
    process in submission order. Tasks may be submitted before others are known (the optional
    sections start while the pilots run); :meth:`collect` waits for all of them, advancing
    ``progress`` (a :class:`bullet_salt.progress.Progress` or None) by each task's estimated
    ``cost`` as it finishes."""

    def __init__(self, workers: int, progress=None):
        self.workers, self.progress = int(workers), progress
        self._pending: list[tuple[str, Any, float]] = []
        self._futures: dict[Any, tuple[str, float]] = {}
        self._pool = None
        if self.workers > 1:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"))

    def warm_up(self) -> None:
        """Start the workers now (they import the engines while this process works)."""
        if self._pool is not None:
            for _ in range(self.workers):
                self._pool.submit(_warm_up)

    def submit(self, key: str, task, cost: float = 1.0) -> None:
        if self._pool is None:
            self._pending.append((key, task, cost))
        else:
            self._futures[self._pool.submit(_run, task)] = (key, cost)

    def collect(self) -> dict[str, Any]:
        """{key: result} of every submitted task."""
        results: dict[str, Any] = {}
        p = self.progress
        if self._pool is None:
            for key, task, cost in self._pending:
                if p is not None:
                    p.last = f"running {key}"
                results[key] = task.run()
                if p is not None:
                    p.advance(cost, f"done {key}")
            return results
        for fut in as_completed(list(self._futures)):
            key, cost = self._futures[fut]
            results[key] = fut.result()
            if p is not None:
                p.advance(cost, f"done {key}")
        return results

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> "TaskPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
