"""Statistics of long runs without the event table: :func:`run_statistics` and its partial.

``run_statistics(scene, backend, t_end=T, ...)`` returns the mapping of
:func:`bullet_salt.stats.bounce_statistics` on the table that ``simulate(..., n_bounces=None,
t_end=T)`` with the same arguments would return, without building that table: the backend
hands its rows out in chunks (:meth:`bullet_salt.backends.Backend.run_chunks`) and each chunk
is tallied (:func:`bullet_salt.backends.tally.tally`) into a :class:`PartialStatistics`:

- counts, fractions, min and max: exact, the same numbers as the table's;
- means: the correctly rounded sum over n (:mod:`bullet_salt.lattice`), the same double as
  :func:`bullet_salt.stats.summarize` gives on the table;
- quantiles (q05, median, q95): from fine histograms, within :data:`QUANTILE_RELATIVE_ERROR`
  (2^-8 = 0.39 %) of the exact value (1.1e-19 absolute near zero); ``result["quantiles"]``
  also reports the rank error bound reached (the largest share of the values in a bucket
  that was read).

Both bounce definitions (``definition="flight"`` or ``"landing"``,
:data:`bullet_salt.stats.DEFINITIONS`) stream: a landing bounce spans chunks, so each particle
carries its open bounce (start x, t, y, vx_out and the highest y so far) from chunk to chunk.

Memory: one chunk buffer and one partial (about 7 MB) per thread, whatever the run length.
Partials of disjoint particle sets merge (:meth:`PartialStatistics.merge`; exact and
order-independent), so workers of a pool or a Dask cluster can each run some particles
(``partial_statistics(..., particles=[...])``) and the merged result equals one run.

Backends without ``Capabilities(streams=True)`` (PyBullet, MuJoCo) build their table (memory
O(table), as ``simulate`` does) and hand it over as one chunk per particle: at their speed
(10^3-10^4 events per second) a run's table is small.
"""
from __future__ import annotations

import math
import threading
from dataclasses import asdict
from typing import Any, Iterable

import numpy as np
import pandas as pd

from . import lattice as L
from . import plausibility
from .errors import InputError, integer
from .events import DISTANCE_TIE, ROW_COLUMNS, table_rows
from .params import Scene
from .simulate import check_table_memory, prepare_run, progress_bar
from .stats import QUANTITIES, RATIO_NAMES, SUBSETS, Resolution, check_definition
from .events import build_table

__all__ = ["QUANTILE_RELATIVE_ERROR", "CHUNK_ROWS", "TAIL_ROWS", "RELEASE_ROWS", "RELEASE_COLUMNS",
           "PartialStatistics", "StatisticsSink", "partial_statistics", "run_statistics"]

#: relative error bound of a streamed quantile (one fine-histogram bucket)
QUANTILE_RELATIVE_ERROR = L.RELATIVE_ERROR
#: rows per chunk of a streaming backend (the reference's default)
CHUNK_ROWS = 1 << 16
#: events per particle kept by ``keep_tail`` (the sweep's recurrence flags of a streamed task:
#: periods of up to half of it are found)
TAIL_ROWS = 20000
#: release rows per particle kept by ``keep_tail`` (the sweep's recurrence flags of periods too
#: long for the tail: a repeat of the release state, ``recurrence.recurrence_of_rows``)
RELEASE_ROWS = 64
#: columns of a kept release row: the row (:data:`ROW_COLUMNS`), its event index in the
#: particle's run, and t of the particle's next event (NaN after its last event)
RELEASE_COLUMNS = ROW_COLUMNS + ("event", "t_next")
_QS = (0.05, 0.5, 0.95)
#: attrs added up over partials (the others are per particle or must agree)
_SUMMED = ("forced_roots", "forced_transition_steps", "wall_time_s", "kernel_time_s")
_PER_PARTICLE = ("ended_by", "final_state")


def _zeros() -> dict[str, np.ndarray]:
    nq = len(QUANTITIES)
    return {"counts": np.zeros((2, 5), dtype=np.int64),
            "n": np.zeros((2, nq), dtype=np.int64),
            "vmin": np.full((2, nq), math.inf),
            "vmax": np.full((2, nq), -math.inf),
            "acc": np.zeros((2, nq, 2, L.EXP_BINS), dtype=np.int64),
            "hist": np.zeros((2, nq, L.N_BUCKETS), dtype=np.int64)}


class PartialStatistics:
    """The bounce statistics of some particles' events so far: mergeable, picklable.

    ``definition``: what counts as a bounce (:data:`bullet_salt.stats.DEFINITIONS`). Arrays
    (``"flight"``: class 0 resolved bounces and the impacts that end them, class 1 every other
    flight and impact, so "all" is their merge; ``"landing"``: index 0 the resolved subset, 1
    the "all" subset, each complete, since a landing bounce of "all" is not one of the
    resolved ones; quantities in
    :data:`bullet_salt.stats.QUANTITIES` order): ``counts`` [2, 5] (flights, backward, forward,
    impacts, impacts on a descending plate), ``n`` [2, 8] finite values, ``vmin`` / ``vmax``
    [2, 8], ``acc`` [2, 8, 2, 2048] exact sums, ``hist`` [2, 8, N_BUCKETS] fine histograms;
    ``plausibility``: {check: count} of :mod:`bullet_salt.plausibility`; ``tails``: {particle id:
    its last rows} and ``releases``: {particle id: its last :data:`RELEASE_ROWS` release rows,
    :data:`RELEASE_COLUMNS`} when kept (``keep_tail``). ``particles``: {particle id:
    {t_first, t_last, x_first, x_last [s, m], n_events, ended_by, final_state}}; ``attrs``:
    the run record (:func:`partial_statistics`); ``resolved_rows``: {particle id: DataFrame}
    of resolved bounces when kept.
    """

    def __init__(self, resolution: Resolution = Resolution(), definition: str = "flight"):
        if not isinstance(resolution, Resolution):
            raise InputError(f"resolution must be a stats.Resolution, got {type(resolution).__name__}")
        self.resolution = resolution
        self.definition = check_definition(definition)
        self.arrays = _zeros()
        self.particles: dict[int, dict[str, Any]] = {}
        self.attrs: dict[str, Any] = {}
        self.resolved_rows: dict[int, pd.DataFrame] = {}
        self.tails: dict[int, np.ndarray] = {}
        self.releases: dict[int, np.ndarray] = {}
        self.plausibility = {name: 0 for name in plausibility.CHECKS}

    # --- combining --------------------------------------------------------------------------
    def merge(self, other: "PartialStatistics") -> "PartialStatistics":
        """Add ``other`` (other particles) into this partial; returns self. Exact: the result
        does not depend on how the particles were split or in which order partials merge."""
        if other.resolution != self.resolution:
            raise InputError(f"cannot merge statistics of resolution {other.resolution} into {self.resolution}")
        if other.definition != self.definition:
            raise InputError(f"cannot merge statistics of bounce definition {other.definition!r} "
                             f"into {self.definition!r}")
        both = set(self.particles) & set(other.particles)
        if both:
            raise InputError(f"cannot merge partial statistics that share particles {sorted(both)[:5]}")
        a, b = self.arrays, other.arrays
        for k in ("counts", "n", "acc", "hist"):
            a[k] += b[k]
        np.minimum(a["vmin"], b["vmin"], out=a["vmin"])
        np.maximum(a["vmax"], b["vmax"], out=a["vmax"])
        self.particles.update(other.particles)
        self.resolved_rows.update(other.resolved_rows)
        self.tails.update(other.tails)
        self.releases.update(other.releases)
        for name, v in other.plausibility.items():
            self.plausibility[name] = self.plausibility.get(name, 0) + v
        self.attrs = _merge_attrs(self.attrs, other.attrs)
        return self

    @classmethod
    def combine(cls, parts: Iterable["PartialStatistics"]) -> "PartialStatistics":
        """One partial from several (a new object; the parts are left as they are)."""
        parts = list(parts)
        if not parts:
            raise InputError("nothing to combine: no partial statistics given")
        out = cls(parts[0].resolution, parts[0].definition)
        for p in parts:
            out.merge(p)
        return out

    # --- reading ----------------------------------------------------------------------------
    def result(self) -> dict[str, Any]:
        """The :func:`bullet_salt.stats.bounce_statistics` mapping (``definition``,
        ``resolution``, ``resolved``, ``all``) plus ``quantiles`` (method and error bounds), ``plausibility``
        (the monitor's counts, as ``attrs["plausibility"]`` of the table) and ``run`` (events,
        simulated time, transport velocity and the run's attrs)."""
        a = self.arrays
        out: dict[str, Any] = {"definition": self.definition, "resolution": asdict(self.resolution)}
        rank_err = 0.0
        for name in SUBSETS:
            if name == "resolved" or self.definition == "landing":    # one array index per subset
                i = 0 if name == "resolved" else 1
                n, lo, hi, acc, counts = (a[k][i] for k in ("n", "vmin", "vmax", "acc", "counts"))
                classes = a["hist"][i:i + 1]
            else:                               # all = resolved + the rest (exact merge)
                n, acc, counts = (a[k][0] + a[k][1] for k in ("n", "acc", "counts"))
                classes = a["hist"]
                lo, hi = np.minimum(a["vmin"][0], a["vmin"][1]), np.maximum(a["vmax"][0], a["vmax"][1])
            qv, err = _quantiles(classes, n, lo, hi)
            sub: dict[str, Any] = {qname: _summary(int(n[q]), lo[q], hi[q], acc[q], qv[q])
                                   for q, qname in enumerate(QUANTITIES)}
            rank_err = max(rank_err, float(err.max()))
            sub.update(_ratios(counts))
            out[name] = sub
        out["quantiles"] = {"method": "fine histogram on the float lattice (bullet_salt.lattice)",
                            "relative_error": QUANTILE_RELATIVE_ERROR,
                            "absolute_error_near_zero": L.ABSOLUTE_ERROR_NEAR_ZERO,
                            "rank_error": rank_err}
        out["plausibility"] = dict(self.plausibility)
        out["run"] = self.run_summary()
        return out

    def run_summary(self) -> dict[str, Any]:
        """n_events, simulated_time [s] (Σ over particles of t_last - t_first), transport_velocity
        [m/s] (Σ (x_last - x_first) / simulated_time) as the sweep summary computes them, and
        the run's attrs (those of the table ``simulate`` would return, per-particle lists in
        particle order)."""
        ids = sorted(self.particles)
        seen = [self.particles[i] for i in ids if self.particles[i]["n_events"] > 0]
        span = float(np.array([p["t_last"] - p["t_first"] for p in seen]).sum()) if seen else 0.0
        disp = float(np.array([p["x_last"] - p["x_first"] for p in seen]).sum()) if seen else 0.0
        attrs = dict(self.attrs)
        for k in _PER_PARTICLE:
            if any(k in self.particles[i] for i in ids):
                attrs[k] = [self.particles[i].get(k) for i in ids]
        return {"n_events": int(sum(self.particles[i]["n_events"] for i in ids)),
                "n_particles": len(ids), "particles": ids, "simulated_time": span,
                "transport_velocity": disp / span if span > 0 else math.nan, "attrs": attrs}

    def tail_table(self) -> pd.DataFrame:
        """The event table of each particle's last :data:`TAIL_ROWS` events (``keep_tail``;
        particles renumbered 0.. in id order; no spin columns), with the run's attrs."""
        ids = sorted(self.tails)
        parts = [self.tails[i] for i in ids]
        arr = np.concatenate(parts) if parts else np.empty((0, len(ROW_COLUMNS)))
        data = {c: arr[:, j] for j, c in enumerate(ROW_COLUMNS)}
        data["kind_code"] = arr[:, 0].astype(np.int64)
        data["contact"] = arr[:, 11] > 0.5
        data["particle"] = np.repeat(np.arange(len(parts), dtype=np.int64), [len(p) for p in parts])
        return build_table(data, self.run_summary()["attrs"])

    def resolved_table(self) -> pd.DataFrame:
        """The kept resolved bounces of every particle (``keep_resolved``), particle order."""
        parts = [self.resolved_rows[i] for i in sorted(self.resolved_rows)]
        return pd.concat(parts, ignore_index=True) if parts else _resolved_frame(np.empty((0, 9)), 0)

    # --- pickling: the histograms are mostly empty ---------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        arrays = dict(self.arrays)
        for k in ("acc", "hist"):
            flat = arrays[k].ravel()
            idx = np.flatnonzero(flat)
            arrays[k] = (arrays[k].shape, idx, flat[idx])
        state["arrays"] = arrays
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        arrays = state["arrays"]
        for k in ("acc", "hist"):
            shape, idx, vals = arrays[k]
            full = np.zeros(int(np.prod(shape)), dtype=np.int64)
            full[idx] = vals
            arrays[k] = full.reshape(shape)
        self.__dict__.update(state)


def _quantiles(hists: np.ndarray, n: np.ndarray, vmin: np.ndarray, vmax: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """(q05, median, q95 of each quantity [quantities, 3], rank error bound of each): the
    compiled read-out of :func:`bullet_salt.lattice.quantile_from_histogram` (same doubles);
    ``hists``: [classes to merge, quantities, N_BUCKETS]."""
    # lazy: the tally is numba-compiled; importing stream loads no numba (tests/test_layout.py)
    from .backends.tally import quantiles
    out = np.full((len(n), len(_QS)), math.nan)
    err = quantiles(hists, np.ascontiguousarray(n, dtype=np.int64), np.ascontiguousarray(vmin, dtype=np.float64),
                    np.ascontiguousarray(vmax, dtype=np.float64), np.array(_QS), out)
    return out, err


def _summary(n: int, vmin: float, vmax: float, acc: np.ndarray, qv: np.ndarray) -> dict[str, Any]:
    """One quantity's summary (the fields of stats.summarize) from its count, exact min, max
    and sum, and its quantiles ``qv`` (q05, median, q95)."""
    if n == 0:
        return {"n": 0, **{k: math.nan for k in ("min", "q05", "median", "q95", "max", "mean")}}
    q05, med, q95 = (float(v) for v in qv)
    return {"n": n, "min": float(vmin), "q05": q05, "median": med, "q95": q95, "max": float(vmax),
            "mean": L.exact_total(acc) / n}


def _ratios(c: np.ndarray) -> dict[str, Any]:
    """Table 3 from the counts (as stats.ratios computes them)."""
    nb, back, fwd, ni, down = (int(v) for v in c)
    out = {"n_bounces": nb, "n_backward": back, "backward_fraction": back / nb if nb else math.nan,
           "n_impacts": ni, "n_down": down, "down_fraction": down / ni if ni else math.nan,
           "forward_fraction": float(fwd) / nb if nb else math.nan}
    assert tuple(out) == RATIO_NAMES
    return out


def _merge_attrs(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    if not a:
        return dict(b)
    out = dict(a)
    for k, v in b.items():
        if k in _SUMMED and k in out:
            out[k] = out[k] + v
        elif k not in out:
            out[k] = v
    return out


def _resolved_frame(rows: np.ndarray, particle: int) -> pd.DataFrame:
    # lazy: numba-compiled module, as above
    from .backends.tally import RESOLVED_COLUMNS
    df = pd.DataFrame({"particle": np.full(len(rows), particle, dtype=np.int32),
                       "t": rows[:, 0].astype(np.float64)})
    for j, c in enumerate(RESOLVED_COLUMNS[1:], start=1):
        df[c] = rows[:, j].astype(np.float32)
    return df


class StatisticsSink:
    """The sink of :meth:`bullet_salt.backends.Backend.run_chunks` that tallies every chunk.

    One partial per thread (the tally writes its arrays without locks), one small record per
    particle (where its last chunk ended). With ``monitor_scene`` the plausibility monitor's
    row checks run on every chunk (:func:`bullet_salt.plausibility.row_violations`; a
    streaming backend states no tolerances). ``ids``: the particle id of each run index;
    ``keep_resolved``: also keep the resolved bounces' rows (float32); ``progress``: a
    :func:`bullet_salt.simulate.progress_bar` (or None), advanced by simulated seconds or
    events.
    """

    def __init__(self, resolution: Resolution, ids: list[int], keep_resolved: bool = False,
                 progress=None, by_time: bool = True, monitor_scene: Scene | None = None,
                 keep_tail: bool = False, definition: str = "flight"):
        # lazy: numba-compiled module, as above
        from .backends import tally as T
        self.definition = check_definition(definition)
        self._landing = definition == "landing"
        self._tally = T.tally_landing if self._landing else T.tally
        self._scratch, self._landing_state = T.scratch, T.landing_state
        mon = np.full(6, math.nan)
        if monitor_scene is not None:
            sc = monitor_scene
            mon[T.MON_ROUNDOFF], mon[T.MON_AW] = plausibility.ROUNDOFF, sc.plate.speed_amplitude
            mon[T.MON_EMAX], mon[T.MON_TOL] = plausibility.max_restitution(sc), 0.0
            mon[T.MON_DEPTH], mon[T.MON_AY] = 0.5 * sc.particle.diameter, sc.plate.ay
        self._mon = mon
        self.resolution = resolution
        self.keep_tail = keep_tail
        self.ids = ids
        self.keep_resolved = keep_resolved
        self.progress, self.by_time = progress, by_time
        self._local = threading.local()
        self._partials: list[PartialStatistics] = []
        self._checks: list[np.ndarray] = []          # the row checks' counts, per thread
        self._lock = threading.Lock()
        self.tracks: dict[int, dict[str, Any]] = {}
        self._params = (float(resolution.min_flight_time), float(resolution.min_rise), float(DISTANCE_TIE))

    def _mine(self) -> PartialStatistics:
        p = getattr(self._local, "partial", None)
        if p is None:
            p = self._local.partial = PartialStatistics(self.resolution, self.definition)
            self._local.vals = self._scratch()
            self._local.mon = np.zeros(3, dtype=np.int64)
            with self._lock:
                self._partials.append(p)
                self._checks.append(self._local.mon)
        return p

    def __call__(self, i: int, rows: np.ndarray, final: bool) -> None:
        p = self._mine()
        pid = self.ids[i]
        tr = self.tracks.get(pid)
        if tr is None:
            tr = self.tracks[pid] = {"n_events": 0, "prev_resolved": False, "t_first": math.nan,
                                     "x_first": math.nan, "t_last": math.nan, "x_last": math.nan,
                                     "resolved": [], "lstate": self._landing_state()}
        m = len(rows)
        before = tr["t_last"]
        if m:
            if tr["n_events"] == 0:
                tr["t_first"], tr["x_first"] = float(rows[0, 1]), float(rows[0, 3])
            keep = m if final else m - 1
            tr["n_events"] += keep
            tr["t_last"], tr["x_last"] = float(rows[m - 1, 1]), float(rows[m - 1, 3])
            a = p.arrays
            res = np.empty((m if self.keep_resolved else 0, 9))
            vals = self._local.vals
            min_ft, min_rise, tie = self._params
            state = (tr["lstate"],) if self._landing else ()
            tr["prev_resolved"], n_res = self._tally(
                rows, final, tr["prev_resolved"], *state, min_ft, min_rise, tie, a["counts"], a["n"],
                a["vmin"], a["vmax"], a["acc"], a["hist"], res, vals, self._mon, self._local.mon)
            if n_res:
                tr["resolved"].append(res[:n_res].copy())
            if self.keep_tail:
                new = rows[max(0, keep - TAIL_ROWS):keep, :len(ROW_COLUMNS)].copy()
                old = tr.get("tail")
                if old is not None and len(new) < TAIL_ROWS:
                    new = np.concatenate([old[len(old) - (TAIL_ROWS - len(new)):], new])
                tr["tail"] = new
                _keep_releases(tr, rows, keep)
            if self.progress is not None:
                if self.by_time:
                    self.progress(tr["t_last"] - (tr["t_first"] if math.isnan(before) else before))
                else:
                    self.progress(keep)

    def partial(self, attrs: dict[str, Any]) -> PartialStatistics:
        """Every thread's tally merged, with the particles' records and the run's ``attrs``."""
        for p, checks in zip(self._partials, self._checks):
            for name, v in zip(plausibility.CHECKS, checks.tolist()):
                p.plausibility[name] += v
        out = self._partials[0] if self._partials else PartialStatistics(self.resolution, self.definition)
        for p in self._partials[1:]:
            out.merge(p)
        per = {k: attrs.pop(k) for k in _PER_PARTICLE if k in attrs}
        for i, pid in enumerate(self.ids):
            tr = self.tracks.get(pid, {"n_events": 0, "t_first": math.nan, "x_first": math.nan,
                                       "t_last": math.nan, "x_last": math.nan, "resolved": []})
            rec = {k: tr[k] for k in ("t_first", "t_last", "x_first", "x_last", "n_events")}
            for k, v in per.items():
                rec[k] = v[i]
            out.particles[pid] = rec
            if self.keep_resolved:
                rows = np.concatenate(tr["resolved"]) if tr["resolved"] else np.empty((0, 9))
                out.resolved_rows[pid] = _resolved_frame(rows, pid)
            if self.keep_tail:
                out.tails[pid] = tr.get("tail", np.empty((0, len(ROW_COLUMNS))))
                out.releases[pid] = tr.get("releases", np.empty((0, len(RELEASE_COLUMNS))))
        out.attrs = attrs
        return out


def _keep_releases(tr: dict[str, Any], rows: np.ndarray, keep: int) -> None:
    """Append the release rows among the ``keep`` rows just tallied (with their event index
    and the next event's t) to the particle's record ``tr``, keeping the last RELEASE_ROWS."""
    rel = np.flatnonzero(rows[:keep, 0] == 1.0)[-RELEASE_ROWS:]
    if not len(rel):
        return
    block = np.full((len(rel), len(RELEASE_COLUMNS)), np.nan)
    nr = len(ROW_COLUMNS)
    block[:, :nr] = rows[rel, :nr]
    block[:, nr] = tr["n_events"] - keep + rel
    nxt = rel + 1
    has = nxt < len(rows)
    block[has, nr + 1] = rows[nxt[has], 1]
    old = tr.get("releases")
    tr["releases"] = block if old is None else np.concatenate([old, block])[-RELEASE_ROWS:]


def partial_statistics(scene: Scene, backend: str = "reference", t_end: float | None = None,
                       n_particles: int = 1, seed: int = 0, skip: int | None = None, *,
                       particles: Iterable[int] | None = None, n_bounces: int | None = None,
                       initial_state: Any = None, resolution: Resolution = Resolution(),
                       definition: str = "flight", chunk_rows: int = CHUNK_ROWS, keep_resolved: bool = False,
                       keep_tail: bool = False, progress: bool = False,
                       **backend_options: Any) -> PartialStatistics:
    """The :class:`PartialStatistics` of a run (arguments: :func:`run_statistics`).

    ``particles``: run only these particle ids of the ``n_particles`` (default all): each
    starts exactly as in the full run (and, in the reference, draws the same restitution
    scatter: it keys it by the id), so partials of disjoint sets merge into the full run's.
    A backend that packs its particles in one world (PyBullet) runs the subset as its own batch.
    ``definition``: what counts as a bounce (:data:`bullet_salt.stats.DEFINITIONS`, as in
    :func:`bullet_salt.stats.bounce_statistics`);
    ``chunk_rows``: rows per chunk of a streaming backend (>= 2; the results do not depend
    on it); ``keep_resolved``: keep the resolved bounces' rows (``resolved_table``);
    ``keep_tail``: keep each particle's last :data:`TAIL_ROWS` events (``tail_table``) and
    its last :data:`RELEASE_ROWS` release rows (``releases``).
    """
    engine, options, starts, n_bounces, t_end, skip = prepare_run(
        scene, backend, n_bounces, t_end, n_particles, seed, skip, initial_state, backend_options)
    chunk_rows = integer("chunk_rows", chunk_rows, 2)
    definition = check_definition(definition)
    # a bed (docs/beds.md): one start, its grains are the "particles" of the table
    bodies = len(starts) if getattr(scene, "bed", None) is None else scene.bed.grains
    ids = list(range(bodies))
    if particles is not None and bodies != len(starts):
        raise InputError("particles=[...] selects independent particles; a bed's grains run together")
    if particles is not None:
        ids = sorted({integer("particles[]", p, 0) for p in particles})
        bad = [p for p in ids if p >= len(starts)]
        if bad or not ids:
            raise InputError(f"particles must be ids in 0..{len(starts) - 1}, got {list(particles)!r}")
        starts = starts.iloc[ids]              # the row labels stay the run's particle ids
        if not engine.capabilities.streams:
            starts = starts.reset_index(drop=True)
    by_time = t_end is not None
    total = (sum(t_end - float(t) for t in starts["t"]) if by_time else n_bounces * len(starts))
    bar = progress_bar(total, "s" if by_time else "events", progress)
    streams = engine.capabilities.streams
    try:
        sink = StatisticsSink(resolution, ids, keep_resolved, bar.update if progress else None, by_time,
                              scene if streams else None, keep_tail, definition)
        if streams:
            if "progress" in options:
                options["progress"] = None         # the sink reports progress itself
            attrs = engine.run_chunks(scene, starts, n_bounces, t_end, int(skip), sink, chunk_rows, **options)
            counts = plausibility.run_counts(attrs, scene)
        else:                                      # the backend's table, read as one chunk per particle
            if t_end is None:
                check_table_memory(n_bounces * len(starts), f"n_bounces = {n_bounces} for {len(starts)} particle(s)")
            df = engine.run(scene, starts, n_bounces, t_end, int(skip), **options)
            counts, _ = plausibility.evaluate(df, scene)
            attrs = dict(df.attrs)
            df.attrs = {}
            for i, rows in enumerate(table_rows(df, bodies)):
                sink(i, rows, True)
            del df
    finally:
        bar.close()
    attrs.update({"scene": scene.to_dict(), "backend": backend, "seed": int(seed),
                  "n_particles": int(n_particles), "n_bounces": n_bounces, "t_end": t_end,
                  "skip": int(skip), "initial_state": "given" if initial_state is not None else "random"})
    out = sink.partial(attrs)
    for name, v in counts.items():
        out.plausibility[name] = out.plausibility.get(name, 0) + v     # (a bed adds grain_overlap)
    return out


def run_statistics(scene: Scene, backend: str = "reference", t_end: float | None = None,
                   n_particles: int = 1, seed: int = 0, skip: int | None = None,
                   **backend_options: Any) -> dict[str, Any]:
    """The bounce statistics of a run without its event table (module docstring).

    The same random starts and arguments as :func:`bullet_salt.simulate`, and the same
    mapping as ``stats.bounce_statistics(simulate(..., n_bounces=None, t_end=t_end))`` plus
    ``quantiles`` and ``run``: counts, fractions, min, max and means identical, quantiles from
    fine histograms within :data:`QUANTILE_RELATIVE_ERROR` of the value. The reference streams
    its rows in chunks, in memory independent of the run length.

    Parameters
    ----------
    scene : Scene
        The plate, particle and fluid.
    backend : str, optional
        A registered backend (as :func:`bullet_salt.simulate`).
    t_end : float, optional
        Simulated time per particle [s]; required unless ``n_bounces`` is given.
    n_particles, seed, skip
        As :func:`bullet_salt.simulate`.
    **backend_options
        The keywords of :func:`partial_statistics` (``resolution``: a
        :class:`bullet_salt.stats.Resolution`; ``definition``: ``"flight"`` (default) or
        ``"landing"``, as in ``stats.bounce_statistics``; ``n_bounces``: an event cap per
        particle, default None; ``chunk_rows``, ``particles``, ``progress``,
        ``initial_state``); the rest are the backend's options.

    Returns
    -------
    dict
        ``stats.bounce_statistics``' mapping (``resolved`` and ``all``: summaries and Table 3
        ratios), plus ``quantiles`` (the histogram quantiles' rank error) and ``run`` (the
        run's record, as a table's ``attrs``).

    Raises
    ------
    bullet_salt.errors.InputError
        A bad argument or option; :class:`~bullet_salt.errors.RefusedSetting` for a setting the
        backend refuses (as :func:`bullet_salt.simulate`).
    """
    return partial_statistics(scene, backend, t_end, n_particles, seed, skip, **backend_options).result()
