"""Exact periods of an event table: detection only, no re-run (docs/recurrence.md).

The reference keeps the plate phase as integer cycles + θ, so a release (the normal force
falls to 0) always happens at the same bit-identical phase with the plate's vertical velocity,
and after sticking with its tangential velocity too. The vertical motion does not depend on
v_x, so a run can repeat one release-to-release segment forever: its statistics are then
those of one segment.

*Periodic.* A particle's events (the rows of complete flights, in order) have settled onto a
period of p events when the last ``min_repeats`` · p rows repeat with period p: every compared
column of row i equals that of row i + p to within ``tol`` times the column's scale, and
``kind`` and ``contact`` are equal. Scales: plate speed amplitude Aω for velocities, max(ax, ay)
for y, height, rise and distance, the plate period T for flight_time, 2π for the phase
(compared on the circle), Aω / r for spin columns. flight_time and distance are differences of
absolute t and x, whose round-off grows with the run: they also get 16 ulp of the largest
|t| (|x|) of the particle. In the reference the other columns repeat bit for bit, so any tol far
below the physics works; the default 1e-9 also accepts a backend whose arithmetic carries
round-off around a stable orbit. The period in plate cycles is round(Δt / T) over one period;
the onset is the first event from which the table repeats to its end.

Whether a period is a real attractor or a round-off artifact is decided by kicking it: that
re-runs the exact reference and lives one layer up, in :mod:`bullet_salt.recurrence`
(:func:`bullet_salt.recurrence.recurrence`), which hands its kick test to :func:`search` as a
:class:`Tester`. Layer: analysis of a table (ground floor only; no backend, no re-run):
:func:`find_periods` and :func:`find_periods_of_rows` are the detection alone, with
``robust`` None.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any, Iterable, Iterator, NamedTuple, Protocol

import numpy as np
import pandas as pd

from .errors import InputError
from .events import KINDS, ROW_COLUMNS

__all__ = ["DEFAULT_TOL", "DEFAULT_MIN_REPEATS", "KickResult", "ToleranceResult", "Recurrence",
           "Verdict", "Tester", "find_periods", "find_periods_of_rows", "digest"]

#: default relative tolerance between repeats (see the module docstring)
DEFAULT_TOL = 1e-9
#: rows per period that must repeat: 2 = the period is seen twice in a row
DEFAULT_MIN_REPEATS = 2

VELOCITY_COLUMNS = ("vx_in", "vy_in", "vx_out", "vy_out", "vsx", "vsy")
LENGTH_COLUMNS = ("y", "height", "rise", "distance")
SPIN_COLUMNS = ("spin_in", "spin_out")
#: the note of a period that nobody kicked (:func:`find_periods`)
DETECTION_ONLY = "not tested (detection only: bullet_salt.recurrence.recurrence kicks)"


@dataclass(frozen=True)
class KickResult:
    """One kicked re-run of a period.

    kick: κ (relative, upward); same: it followed the same orbit (same kinds and contact flags
    for KICK_PERIODS periods, each after the period's plate cycles, and back at the anchor's
    state within kick_tol at the end); n_events: events compared; max_deviation: largest
    difference over them and return_deviation: at the last one (the anchor's recurrence), both
    in column scales (inf when kinds, contact flags or the number of events differ);
    period_cycles: plate cycles of the kicked run from the anchor to its p-th event."""
    kick: float
    same: bool
    n_events: int
    max_deviation: float
    return_deviation: float
    period_cycles: float


@dataclass(frozen=True)
class ToleranceResult:
    """One unkicked re-run of a period with the reference's lock_velocity multiplied by
    ``lock_factor`` (its value ``lock_velocity`` [m/s]); the other fields as :class:`KickResult`."""
    lock_factor: float
    lock_velocity: float
    same: bool
    n_events: int
    max_deviation: float
    return_deviation: float
    period_cycles: float


@dataclass(frozen=True)
class Recurrence:
    """Recurrence of one particle (``particle`` set) or of a whole table (``particle`` None).

    periodic: the events end in an exactly repeating sequence; period_events, period_cycles:
    its period in events and whole plate cycles (None when not periodic); robust: every kick
    followed the same orbit (None when not periodic or not tested); onset_event: ``bounce`` of
    the first row of the repeating tail; n_repeats: periods seen in the tail; period_releases:
    releases per period; anchor: kind of the kicked event; anchor_phase [rad]; max_mismatch: the
    largest difference between repeats in column scales (0: bit-identical); kicks: the kicked
    re-runs; robust_note: how ``robust`` was decided or why it is None. n_releases: release rows
    of the particle(s). lock_robust: every re-run with a changed lock_velocity followed the same
    orbit (None when not tested; False without re-runs when a bare restart from the streamed
    release rows already leaves the period); lock_checks: those re-runs (:class:`ToleranceResult`).

    Whole table: periodic if any particle is; period = the most common (events, cycles) among
    the periodic particles; robust False if any periodic particle is fragile, True if all are
    robust, else None (lock_robust likewise; n_lock_fragile counts the particles whose orbit a
    changed lock_velocity leaves); n_periodic, n_fragile count particles; ``particles`` holds the
    per-particle records; n_release_states counts distinct (bit-identical) release states
    (phase, v_y) over all particles: with Stokes drag the normal motion does not depend on v_x,
    so particles released at the same state have identical flights (heights, flight times,
    impact phases) from then on and are not independent samples of them (Schiller-Naumann drag
    couples v_x in: there the count is only an upper bound on the coincidences).
    """
    periodic: bool
    period_events: int | None
    period_cycles: int | None
    robust: bool | None
    particle: int | None = None
    onset_event: int | None = None
    n_repeats: float | None = None
    period_releases: int | None = None
    anchor: str | None = None
    anchor_phase: float | None = None
    max_mismatch: float | None = None
    kicks: tuple[KickResult, ...] = ()
    robust_note: str = ""
    n_releases: int = 0
    n_particles: int = 1
    n_periodic: int = 0
    n_fragile: int = 0
    n_release_states: int = 0
    lock_robust: bool | None = None
    lock_checks: tuple[ToleranceResult, ...] = ()
    n_lock_fragile: int = 0
    particles: tuple["Recurrence", ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (kicks, lock checks and particles as lists of dicts)."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__
             if k not in ("kicks", "lock_checks", "particles")}
        d["kicks"] = [vars(k).copy() for k in self.kicks]
        d["lock_checks"] = [vars(k).copy() for k in self.lock_checks]
        d["particles"] = [p.to_dict() for p in self.particles]
        return d


# --- scales and row comparison ------------------------------------------------------------

def table_scales(table: pd.DataFrame) -> dict[str, float]:
    """Column scales from ``attrs["scene"]`` (else from the table's own plate columns)."""
    sc = table.attrs.get("scene")
    if sc:
        return scene_scales(sc)
    else:  # no record of the run: plate amplitude and speed as the table shows them
        amp = float(np.nanmax(np.abs(table["y"].to_numpy()))) if len(table) else 1.0
        vmax = float(np.nanmax(np.abs(table[["vsx", "vsy"]].to_numpy()))) if len(table) else 1.0
        w = vmax / amp if amp > 0 else 1.0
        r, period = amp, 2.0 * math.pi / w
    amp = amp if amp > 0 else 2.0 * r           # still plate: lengths on the particle's scale
    vel = amp * w if amp * w > 0 else 1.0
    return {"velocity": vel, "length": amp, "time": period, "spin": vel / r, "omega": w}


def scene_scales(sc: dict[str, Any]) -> dict[str, float]:
    """Column scales from a scene record (``Scene.to_dict()``)."""
    p = sc["plate"]
    amp = max(p["ax"], p["ay"])
    w = 2.0 * math.pi * p["frequency"]
    r = 0.5 * sc["particle"]["diameter"]
    amp = amp if amp > 0 else 2.0 * r           # still plate: lengths on the particle's scale
    vel = amp * w if amp * w > 0 else 1.0
    return {"velocity": vel, "length": amp, "time": 1.0 / p["frequency"], "spin": vel / r, "omega": w}


def compared_columns(table: pd.DataFrame) -> list[tuple[str, str]]:
    cols = [(c, "velocity") for c in VELOCITY_COLUMNS] + [(c, "length") for c in LENGTH_COLUMNS]
    cols += [("flight_time", "time"), ("phase", "phase")]
    cols += [(c, "spin") for c in SPIN_COLUMNS if c in table.columns]
    return cols


class Rows:
    """One particle's complete rows as a normalised matrix plus the discrete columns.

    ``g``: column name -> that particle's values (numpy arrays, rows in event order)."""

    def __init__(self, g: dict[str, np.ndarray], scales: dict[str, float], cols: list[tuple[str, str]]):
        n = max(len(g["t"]) - 1, 0)                     # the last row has no flight: dropped
        self.n = n
        self.kind = g["kind"][:n]
        self.contact = g["contact"][:n].astype(bool)
        self.t = g["t"]
        self.bounce = g["bounce"]
        self.cols = [c for c, _ in cols]
        mat = np.empty((n, len(cols)))
        atol, circ = [], []
        t_ulp = 16.0 * np.spacing(np.nanmax(np.abs(self.t))) if len(self.t) else 0.0
        x = g["x"]
        x_ulp = 16.0 * np.spacing(np.nanmax(np.abs(x))) if len(x) else 0.0
        for k, (c, kind) in enumerate(cols):
            s = 2.0 * math.pi if kind == "phase" else scales[kind]
            np.divide(g[c][:n], s, out=mat[:, k])
            extra = t_ulp if c == "flight_time" else (x_ulp if c == "distance" else 0.0)
            atol.append(extra / s)
            circ.append(kind == "phase")
        self.mat = mat                                  # rows contiguous: row pairs are cheap
        self.extra = np.array(atol)
        self.circular = np.array(circ)

    def diff(self, i: np.ndarray | slice, j: np.ndarray | slice) -> np.ndarray:
        """|row i - row j| per column in scale units (phase on the circle); a pair of NaN gives
        0, one NaN inf. ``i``, ``j``: index arrays or slices of equal length."""
        a, b = self.mat[i], self.mat[j]
        d = np.abs(a - b)
        if self.circular.any():
            d[:, self.circular] = np.minimum(d[:, self.circular], 1.0 - d[:, self.circular])
        nan = np.isnan(d)
        if nan.any():
            d[nan] = np.inf
            d[np.isnan(a) & np.isnan(b)] = 0.0
        return d

    def match(self, i: np.ndarray | slice, j: np.ndarray | slice, tol: float) -> tuple[np.ndarray, np.ndarray]:
        """(rows equal within tol plus the round-off allowance, their largest difference in scales)."""
        d = self.diff(i, j)
        ok = (self.kind[i] == self.kind[j]) & (self.contact[i] == self.contact[j])
        ok &= (d <= tol + self.extra).all(axis=1)
        return ok, d.max(axis=1) if d.shape[1] else np.zeros(len(d))


# --- detection --------------------------------------------------------------------------------

def _period(rows: Rows, tol: float, min_repeats: int) -> int | None:
    """Smallest p whose last min_repeats·p rows repeat with period p, or None."""
    n = rows.n
    if n < 2:
        return None
    last = n - 1
    ph = rows.mat[:, rows.cols.index("phase")]       # cheap pre-filter: same phase and kind
    dph = np.abs(ph[:last] - ph[last])
    cand = np.flatnonzero((np.minimum(dph, 1.0 - dph) <= tol) & (rows.kind[:last] == rows.kind[last]))
    ok, _ = rows.match(cand, np.full(len(cand), last), tol)
    for j in cand[ok][::-1]:                         # nearest earlier copy of the last row first
        p = int(last - j)
        if min_repeats * p > n:
            return None
        if rows.match(slice(n - min_repeats * p, n - p), slice(n - (min_repeats - 1) * p, n), tol)[0].all():
            return p
    return None


def detect(g: dict[str, np.ndarray], scales: dict[str, float], cols, tol: float, min_repeats: int):
    """(rows, period p, onset row index, max mismatch) of one particle; p None if not periodic."""
    rows = Rows(g, scales, cols)
    p = _period(rows, tol, min_repeats)
    if p is None:
        return rows, None, None, None
    ok, dev = rows.match(slice(0, rows.n - p), slice(p, rows.n), tol)
    bad = np.flatnonzero(~ok)
    onset = int(bad[-1] + 1) if len(bad) else 0
    return rows, p, onset, float(dev[onset:].max()) if rows.n - p > onset else 0.0


def anchor_row(rows: Rows, onset: int, p: int) -> int | None:
    """Row to kick: the first release of the period, else its longest free flight."""
    idx = np.arange(onset, onset + p)
    rel = idx[rows.kind[idx] == "release"]
    if len(rel):
        return int(rel[0])
    free = idx[~rows.contact[idx]]
    if not len(free):
        return None
    ft = rows.mat[free, rows.cols.index("flight_time")]
    return int(free[np.argmax(ft)])


#: columns of a release row that must repeat bit for bit for a period found from release
#: states (:func:`release_period`): the row's own state (not t, x: they grow along the run)
RELEASE_STATE_COLUMNS = ("kind_code", "phase", "y", "vx_in", "vy_in", "vx_out", "vy_out", "vsx", "vsy",
                         "contact", "height")


def release_period(rel: np.ndarray, min_repeats: int) -> tuple[int, int, int] | None:
    """(period in events P, in releases q, index in ``rel`` of the anchor release) of the
    smallest q for which the last min_repeats·q + 1 release rows repeat with period q (the
    release state seen min_repeats + 1 times, min_repeats full periods), bit for bit in
    :data:`RELEASE_STATE_COLUMNS` and at one event gap P; None if there is none.

    ``rel``: a particle's last release rows (:data:`bullet_salt.stream.RELEASE_COLUMNS`). The
    reference keeps the plate phase as integer cycles + θ, so a release state that repeats bit
    for bit repeats everything after it: the events end in a period of P events. The anchor is
    the release that starts the last full period."""
    m = len(rel)
    if m < min_repeats + 1:
        return None
    state = rel[:, [ROW_COLUMNS.index(c) for c in RELEASE_STATE_COLUMNS]].copy().view(np.int64)
    event = rel[:, len(ROW_COLUMNS)]
    for q in range(1, (m - 1) // min_repeats + 1):
        i = np.arange(m - 1 - min_repeats * q, m - q)   # min_repeats full periods end at the last release
        gaps = event[i + q] - event[i]
        if (state[i] == state[i + q]).all() and (gaps == gaps[0]).all() and gaps[0] > 0:
            return int(gaps[0]), q, m - 1 - q
    return None


# --- the search ---------------------------------------------------------------------------------

class Verdict(NamedTuple):
    """A :class:`Tester`'s verdict on one period (the fields of :class:`Recurrence` it sets)."""
    robust: bool | None
    note: str
    kicks: tuple[KickResult, ...] = ()
    lock_robust: bool | None = None
    lock_checks: tuple[ToleranceResult, ...] = ()


class Tester(Protocol):
    """What :func:`search` asks about every period it finds (:class:`bullet_salt.recurrence.KickTest`
    re-runs the exact reference; None: nobody asks, ``robust`` stays None).

    1. ``period(g, rows, a, p, cycles)``: a period of ``p`` events and ``cycles`` plate cycles
       in one particle's rows (``g`` its columns, ``rows`` their :class:`Rows`), ``a`` the
       anchor row (:func:`anchor_row`; None when no event of the period starts a free flight).
    2. ``release(g, p, cycles)``: a period found from repeating release states
       (:func:`release_period`), ``g`` the anchor release's one-row columns ``phase``, ``y``,
       ``vx_out``, ``vy_out`` and ``flight_time`` (inf when it has no next event).
    Both return a :class:`Verdict`."""

    def period(self, g: dict[str, np.ndarray], rows: Rows, a: int | None, p: int, cycles: int) -> Verdict: ...

    def release(self, g: dict[str, np.ndarray], p: int, cycles: int) -> Verdict: ...


def check_detection(tol: Any, min_repeats: Any) -> None:
    """:class:`InputError` unless ``tol`` is a number in [0, 1) and ``min_repeats`` an int >= 2."""
    if isinstance(tol, bool) or not (isinstance(tol, (int, float)) and 0.0 <= tol < 1.0):
        raise InputError(f"tol must be a number in [0, 1), got {tol!r}")
    if isinstance(min_repeats, bool) or not isinstance(min_repeats, int) or min_repeats < 2:
        raise InputError(f"min_repeats must be an integer >= 2, got {min_repeats!r}")


def table_groups(table: pd.DataFrame, cols: list[tuple[str, str]]
                 ) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
    """(particle id, {column: values in event order}) per particle of ``table``."""
    bare = table.copy(deep=False)
    bare.attrs = {}                              # pandas deep-copies attrs on column access
    bare = bare.sort_values(["particle", "bounce"], kind="stable")
    need = {"particle", "kind", "contact", "t", "x", "bounce", "phase", "y", "vx_out", "vy_out"} | {c for c, _ in cols}
    arr = {c: bare[c].to_numpy() for c in need}
    pid_all = arr["particle"]
    cuts = np.flatnonzero(np.diff(pid_all)) + 1 if len(pid_all) else np.empty(0, dtype=int)
    bounds = zip(np.r_[0, cuts], np.r_[cuts, len(pid_all)]) if len(pid_all) else iter(())
    return ((int(pid_all[lo]), {c: v[lo:hi] for c, v in arr.items()}) for lo, hi in bounds)


#: the columns compared in raw rows (no spin: the rows do not carry it)
ROW_COMPARED = ([(c, "velocity") for c in VELOCITY_COLUMNS] + [(c, "length") for c in LENGTH_COLUMNS]
                + [("flight_time", "time"), ("phase", "phase")])


def row_groups(rows: dict[int, np.ndarray]) -> Iterator[tuple[int, dict[str, np.ndarray]]]:
    """:func:`table_groups` of raw rows ({particle id: float64 [m, >= 13] in the layout of
    :data:`bullet_salt.events.ROW_COLUMNS`}): the table's columns derived with
    :func:`bullet_salt.events.build_table`'s float operations, events numbered from 0."""
    kinds = np.array(KINDS, dtype=object)

    def columns(r: np.ndarray) -> dict[str, np.ndarray]:
        col = {c: r[:, j] for j, c in enumerate(ROW_COLUMNS)}
        nan = np.full(min(len(r), 1), np.nan)
        g = {c: col[c] for c in ("t", "phase", "x", "y", *VELOCITY_COLUMNS)}
        g["kind"] = kinds[col["kind_code"].astype(np.int64)]
        g["contact"] = col["contact"] > 0.5
        g["bounce"] = np.arange(len(r))
        g["flight_time"] = np.concatenate([col["t"][1:] - col["t"][:-1], nan])
        g["distance"] = np.concatenate([col["x"][1:] - col["x"][:-1], nan])
        g["height"] = np.concatenate([col["height"][:-1], nan])
        g["rise"] = g["height"] - g["y"]
        return g

    return ((int(pid), columns(rows[pid])) for pid in sorted(rows) if len(rows[pid]))


def rows_scales(attrs: dict[str, Any]) -> dict[str, float]:
    """:func:`scene_scales` of ``attrs["scene"]`` (raw rows have no plate columns to fall back on)."""
    sc = attrs.get("scene")
    if not sc:
        raise InputError("recurrence_of_rows needs attrs['scene'] (the column scales come from it)")
    return scene_scales(sc)


def _release_found(pid: int, rel: np.ndarray, scales: dict[str, float], min_repeats: int,
                   tester: Tester | None) -> Recurrence | None:
    """The record of a period found from repeating release states (:func:`release_period`),
    for a particle whose kept rows are shorter than two periods; None if none repeats.

    Tested (``tester.release``) from the release that starts the last full period.
    ``onset_event`` is the first release of the repeats seen (the period may have started
    earlier), ``n_repeats`` None, ``max_mismatch`` 0 (bit-identical states)."""
    found = release_period(rel, min_repeats)
    if found is None:
        return None
    P, q, k = found
    col = {c: rel[:, j] for j, c in enumerate(ROW_COLUMNS)}
    ev = rel[:, len(ROW_COLUMNS)]
    t_next = rel[:, len(ROW_COLUMNS) + 1]
    m = len(rel)
    cycles = int(round((col["t"][m - 1] - col["t"][k]) / scales["time"]))
    g = {c: col[c][k:k + 1] for c in ("phase", "y", "vx_out", "vy_out")}
    g["flight_time"] = t_next[k:k + 1] - col["t"][k:k + 1]
    v = Verdict(None, DETECTION_ONLY) if tester is None else tester.release(g, P, cycles)
    onset = int(ev[m - 1 - min_repeats * q])
    return Recurrence(True, P, cycles, v.robust, particle=pid, onset_event=onset, n_repeats=None,
                      period_releases=q, anchor=KINDS[1], anchor_phase=float(col["phase"][k]),
                      max_mismatch=0.0, kicks=v.kicks, robust_note=v.note, n_releases=q, n_periodic=1,
                      n_fragile=int(v.robust is False), lock_robust=v.lock_robust,
                      lock_checks=v.lock_checks, n_lock_fragile=int(v.lock_robust is False))


def search(groups: Iterable[tuple[int, dict[str, np.ndarray]]], scales: dict[str, float],
           cols: list[tuple[str, str]], tol: float, min_repeats: int,
           releases: dict[int, np.ndarray] | None = None, tester: Tester | None = None) -> Recurrence:
    """The per-particle search: ``groups`` (particle id, {column: values in event order}) per
    particle; ``releases`` {particle id: its last release rows} searched when its rows hold no
    period; every period found is handed to ``tester`` (None: not tested)."""
    per: list[Recurrence] = []
    states = []
    for pid, g in groups:
        is_rel = g["kind"] == "release"
        # the normal motion never depends on v_x: a release's (phase, v_y) fixes every later flight
        states.append(np.stack([g["phase"][is_rel], g["vy_out"][is_rel]], axis=1))
        n_rel = int(is_rel.sum())
        rows, p, onset, mism = detect(g, scales, cols, tol, min_repeats)
        rel = None if p is not None or releases is None else releases.get(pid)
        if rel is not None and len(rel):
            long = _release_found(pid, rel, scales, min_repeats, tester)
            if long is not None:
                per.append(long)
                continue
        if p is None:
            per.append(Recurrence(False, None, None, None, particle=pid, n_releases=n_rel,
                                  robust_note="not periodic"))
            continue
        cycles = int(round((rows.t[onset + p] - rows.t[onset]) / scales["time"]))
        n_rel = int((rows.kind[onset:onset + p] == "release").sum())
        a = anchor_row(rows, onset, p)
        v = Verdict(None, DETECTION_ONLY) if tester is None else tester.period(g, rows, a, p, cycles)
        per.append(Recurrence(True, int(p), cycles, v.robust, particle=pid,
                              onset_event=int(rows.bounce[onset]), n_repeats=(rows.n - onset) / p,
                              period_releases=n_rel, anchor=None if a is None else str(rows.kind[a]),
                              anchor_phase=None if a is None else float(g["phase"][a]),
                              max_mismatch=mism, kicks=v.kicks, robust_note=v.note,
                              n_releases=n_rel, n_periodic=1, n_fragile=int(v.robust is False),
                              lock_robust=v.lock_robust, lock_checks=v.lock_checks,
                              n_lock_fragile=int(v.lock_robust is False)))
    allstates = np.concatenate(states) if states else np.empty((0, 2))
    n_states = int(len(np.unique(allstates, axis=0))) if len(allstates) else 0
    return overall(per, n_states)


def find_periods(table: pd.DataFrame, tol: float = DEFAULT_TOL,
                 min_repeats: int = DEFAULT_MIN_REPEATS) -> Recurrence:
    """Detect exact recurrences in an event table, without testing them.

    Parameters
    ----------
    table : pandas.DataFrame
        An event table of any backend (:data:`bullet_salt.events.EVENT_SCHEMA`); the column
        scales come from ``attrs["scene"]`` when present, else from the table's plate columns.
    tol : float, optional
        Relative tolerance between repeats, in [0, 1) (module docstring).
    min_repeats : int, optional
        Periods that must be seen in a row (>= 2).

    Returns
    -------
    Recurrence
        The whole table's record, one per particle in ``particles``; ``robust`` None (the kick
        test is :func:`bullet_salt.recurrence.recurrence`'s).

    Raises
    ------
    bullet_salt.errors.InputError
        ``tol`` or ``min_repeats`` out of range.
    """
    check_detection(tol, min_repeats)
    cols = compared_columns(table)
    return search(table_groups(table, cols), table_scales(table), cols, tol, min_repeats)


def find_periods_of_rows(rows: dict[int, np.ndarray], attrs: dict[str, Any], tol: float = DEFAULT_TOL,
                         min_repeats: int = DEFAULT_MIN_REPEATS,
                         releases: dict[int, np.ndarray] | None = None) -> Recurrence:
    """:func:`find_periods` of the table that :func:`bullet_salt.events.build_table` would build
    from raw rows (:func:`row_groups`), without building it; ``attrs`` must hold ``scene``.

    Parameters
    ----------
    rows : dict of int to numpy.ndarray
        {particle id: float64 [m, >= 13] in :data:`bullet_salt.events.ROW_COLUMNS` layout}.
    attrs : dict
        The run's record (``scene`` gives the column scales).
    tol, min_repeats
        As :func:`find_periods`.
    releases : dict of int to numpy.ndarray, optional
        {particle id: its last release rows (:data:`bullet_salt.stream.RELEASE_COLUMNS`)}: a
        particle whose rows hold no period is searched for a repeating release state.

    Returns
    -------
    Recurrence
        As :func:`find_periods`.

    Raises
    ------
    bullet_salt.errors.InputError
        Bad ``tol`` / ``min_repeats``, or no ``attrs["scene"]``.
    """
    check_detection(tol, min_repeats)
    return search(row_groups(rows), rows_scales(attrs), ROW_COMPARED, tol, min_repeats, releases)


def overall(per: list[Recurrence], n_states: int) -> Recurrence:
    """The whole table's record from the per-particle ones (see :class:`Recurrence`)."""
    periodic = [r for r in per if r.periodic]
    n_rel = sum(r.n_releases for r in per)
    if not periodic:
        return Recurrence(False, None, None, None, n_releases=n_rel, n_particles=len(per),
                          n_release_states=n_states, particles=tuple(per),
                          robust_note="no particle is periodic")
    (pe, pc), _ = Counter((r.period_events, r.period_cycles) for r in periodic).most_common(1)[0]
    flags = [r.robust for r in periodic]
    robust = False if False in flags else (True if all(f is True for f in flags) else None)
    n_frag = sum(f is False for f in flags)
    lflags = [r.lock_robust for r in periodic]
    lock_robust = False if False in lflags else (True if all(f is True for f in lflags) else None)
    note = (f"{len(periodic)} of {len(per)} particles periodic, {n_frag} fragile, "
            f"{sum(f is True for f in flags)} robust")
    return Recurrence(True, pe, pc, robust, n_releases=n_rel, n_particles=len(per),
                      n_periodic=len(periodic), n_fragile=n_frag, n_release_states=n_states,
                      particles=tuple(per), robust_note=note, lock_robust=lock_robust,
                      n_lock_fragile=sum(f is False for f in lflags))


def digest(rec: Recurrence, top: int = 3) -> dict[str, Any]:
    """Plain-data summary of a whole table's record (for reports).

    Parameters
    ----------
    rec : Recurrence
        A whole table's record (:func:`find_periods`, :func:`bullet_salt.recurrence.recurrence`).
    top : int, optional
        How many of the most common periods to list.

    Returns
    -------
    dict
        Counts of particles that are periodic, robust, fragile, untested, lock-robust,
        lock-fragile, released at least once; distinct release states; the ``top`` most common
        periods as [events, cycles, particles]; up to three distinct notes.
    """
    per = rec.particles or (rec,)
    periods = Counter((r.period_events, r.period_cycles) for r in per if r.periodic)
    return {"n_particles": len(per), "n_periodic": sum(r.periodic for r in per),
            "n_robust": sum(r.robust is True for r in per), "n_fragile": sum(r.robust is False for r in per),
            "n_untested": sum(r.periodic and r.robust is None for r in per),
            "n_lock_robust": sum(r.lock_robust is True for r in per),
            "n_lock_fragile": sum(r.lock_robust is False for r in per),
            "n_release_particles": sum(r.n_releases > 0 for r in per),
            "n_release_states": rec.n_release_states,
            "periods": [[int(e), int(c), int(n)] for (e, c), n in periods.most_common(top)],
            "notes": sorted({r.robust_note for r in per if r.periodic})[:3]}
