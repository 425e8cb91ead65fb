"""Exact recurrences of an event table, and whether they survive a tiny kick (docs/recurrence.md).

The reference keeps the plate phase as integer cycles + θ, so a release (the normal force
falls to 0) always happens at the same bit-identical phase with the plate's vertical velocity,
and after sticking with its tangential velocity too. The vertical motion does not depend on
v_x, so a run can repeat one release-to-release segment forever: its statistics are then
those of one segment. Whether such a segment is a real attractor or a round-off artifact is
decided by kicking it.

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

*Robust.* From the first release of the period (else its longest free flight) the reference is
re-run with the post-event vertical velocity kicked upward, v_y + κ |v_y| for each κ in
``kicks``. The kicked state is carried in closed form to half that flight and restarted there
with the plate phase set to the event's phase (:func:`kicked_start`), so the restart itself adds
only round-off of about 1e-16. The kicked run follows the same orbit when, for ``KICK_PERIODS``
periods, its events have the period's kinds and contact flags, each period takes the same whole
number of plate cycles (to ``kick_tol``) and at the end it is back at the anchor's state (every
column within ``kick_tol`` of its scale). ``robust``: every kick follows the same orbit. Only
reference tables are re-run: for other backends ``robust`` is None (``robust_note`` says so);
a fixed-step engine restarted from a kicked state would not be on its own time grid, so it would
test a different run.

*Tolerance-free.* The same re-run from the anchor, unkicked, with the reference's
``lock_velocity`` (the collapse threshold of its chatter sequences) multiplied by each factor in
``lock_factors`` (default 0.1 and 10): ``lock_robust`` says whether the orbit survives a change
of the model's own numerical tolerance, not only of its state. Since the exact collapse
(docs/reference.md) a sequence's result does not depend on where it is summed, so the check
passes unless the orbit depends on the explicit chatter above the threshold.

Public as :func:`bullet_salt.stats.recurrence`. Layer: an analysis module of the
table; the kicked re-runs use the exact reference through the backend registry
(``backends.get("reference")``, the :class:`~bullet_salt.backends.Backend` contract), never an
engine module, and everything that loads numba is imported only when a kick runs.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import pandas as pd

from .errors import InputError

#: default relative tolerance between repeats (see the module docstring)
DEFAULT_TOL = 1e-9
#: default relative kicks of the post-event vertical velocity
DEFAULT_KICKS = (1e-12, 1e-9)
#: largest deviation (in column scales, and in plate cycles) of a kicked run from the orbit at the
#: end of KICK_PERIODS periods that still counts as the same orbit (docs/recurrence.md: paper
#: C's orbit is back to 1e-14 for κ up to 1e-6; fragile segments change their events outright)
DEFAULT_KICK_TOL = 1e-3
#: default factors of the re-runs' lock_velocity for the tolerance check
DEFAULT_LOCK_FACTORS = (0.1, 10.0)
#: rows per period that must repeat: 2 = the period is seen twice in a row
DEFAULT_MIN_REPEATS = 2
#: periods a kicked re-run is followed (a kick of a stable orbit may need more than one to decay,
#: e.g. paper C's sliding release speed after κ = 1e-6)
KICK_PERIODS = 2

VELOCITY_COLUMNS = ("vx_in", "vy_in", "vx_out", "vy_out", "vsx", "vsy")
LENGTH_COLUMNS = ("y", "height", "rise", "distance")
SPIN_COLUMNS = ("spin_in", "spin_out")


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

def _scales(table: pd.DataFrame) -> dict[str, float]:
    """Column scales from ``attrs["scene"]`` (else from the table's own plate columns)."""
    sc = table.attrs.get("scene")
    if sc:
        return _scene_scales(sc)
    else:  # no record of the run: plate amplitude and speed as the table shows them
        amp = float(np.nanmax(np.abs(table["y"].to_numpy()))) if len(table) else 1.0
        vmax = float(np.nanmax(np.abs(table[["vsx", "vsy"]].to_numpy()))) if len(table) else 1.0
        w = vmax / amp if amp > 0 else 1.0
        r, period = amp, 2.0 * math.pi / w
    amp = amp if amp > 0 else 2.0 * r           # still plate: lengths on the particle's scale
    vel = amp * w if amp * w > 0 else 1.0
    return {"velocity": vel, "length": amp, "time": period, "spin": vel / r, "omega": w}


def _scene_scales(sc: dict[str, Any]) -> dict[str, float]:
    """Column scales from a scene record (``Scene.to_dict()``)."""
    p = sc["plate"]
    amp = max(p["ax"], p["ay"])
    w = 2.0 * math.pi * p["frequency"]
    r = 0.5 * sc["particle"]["diameter"]
    amp = amp if amp > 0 else 2.0 * r           # still plate: lengths on the particle's scale
    vel = amp * w if amp * w > 0 else 1.0
    return {"velocity": vel, "length": amp, "time": 1.0 / p["frequency"], "spin": vel / r, "omega": w}


def _columns(table: pd.DataFrame) -> list[tuple[str, str]]:
    cols = [(c, "velocity") for c in VELOCITY_COLUMNS] + [(c, "length") for c in LENGTH_COLUMNS]
    cols += [("flight_time", "time"), ("phase", "phase")]
    cols += [(c, "spin") for c in SPIN_COLUMNS if c in table.columns]
    return cols


class _Rows:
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

def _period(rows: _Rows, tol: float, min_repeats: int) -> int | None:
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


def _detect(g: dict[str, np.ndarray], scales: dict[str, float], cols, tol: float, min_repeats: int):
    """(rows, period p, onset row index, max mismatch) of one particle; p None if not periodic."""
    rows = _Rows(g, scales, cols)
    p = _period(rows, tol, min_repeats)
    if p is None:
        return rows, None, None, None
    ok, dev = rows.match(slice(0, rows.n - p), slice(p, rows.n), tol)
    bad = np.flatnonzero(~ok)
    onset = int(bad[-1] + 1) if len(bad) else 0
    return rows, p, onset, float(dev[onset:].max()) if rows.n - p > onset else 0.0


# --- robustness -------------------------------------------------------------------------------

def _anchor(rows: _Rows, onset: int, p: int) -> int | None:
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


def _rerun_options(attrs: dict[str, Any], lock_factor: float = 1.0) -> dict[str, Any]:
    opts: dict[str, Any] = {}
    lock = (attrs.get("solver") or {}).get("lock_velocity")
    if lock is not None:
        opts["lock_velocity"] = float(lock) * lock_factor
    rot = attrs.get("rotation") or {}
    if rot.get("enabled"):
        opts["rotation"] = True
        opts["inertia_factor"] = float(rot["inertia_factor"])
    return opts


def kicked_start(scene, attrs: dict[str, Any], g: dict[str, np.ndarray], a: int, kick: float):
    """(scene, start, s0): the reference re-run of the flight after row ``a`` with v_y kicked.

    The kicked state v_y + κ |v_y| is carried along the scene's flight to half the row's flight time s0
    (a restart on the plate itself would be decided by the round-off of a zero gap, which
    erases kicks below about 1e-9) and restarted there, with the plate phase set to the row's
    phase so that the restart carries θ bit for bit: t = 0 is the event, t = s0 the start.
    """
    from .nonlinear_flight import FlightLaw
    from .physics import rotation_rates
    vy = float(g["vy_out"][a])
    vy_k = vy + kick * (abs(vy) if vy != 0.0 else scene.plate.speed_amplitude or 1.0)
    s0 = 0.5 * float(g["flight_time"][a])
    # the scene's flight (closed-form Stokes on the paper's plate; tilted gravity and
    # Schiller-Naumann drag when the scene has them)
    x, y, vx, vyk = FlightLaw.of_scene(scene).state(s0, 0.0, float(g["y"][a]), float(g["vx_out"][a]), vy_k)
    start = {"t": [s0], "x": [x], "y": [y], "vx": [vx], "vy": [vyk]}
    if "spin_out" in g:
        c = float((attrs.get("rotation") or {}).get("inertia_factor") or math.inf)
        kr = rotation_rates(scene, c)[1]
        start["spin"] = [float(g["spin_out"][a]) * math.exp(-kr * s0)]
    return scene.replace(**{"plate.phase": float(g["phase"][a])}), start, s0


def _rerun_reference(scene, start: dict[str, list[float]], n_bounces: int, t_end: float,
                     options: dict[str, Any]) -> pd.DataFrame:
    """The exact reference from ``start`` (one particle, nothing skipped), through the registry
    (the Backend contract: options checked by the backend; the seed is irrelevant here, kicks
    run only without a restitution scatter)."""
    from . import backends
    engine = backends.get("reference")
    opts = engine.check_options(options)
    if engine.capabilities.restitution_scatter:
        opts["seed"] = 0
    return engine.run(scene, pd.DataFrame(start), n_bounces, t_end, 0, **opts)


def _kick(attrs: dict[str, Any], g: dict[str, np.ndarray], rows: _Rows | None, a: int, p: int,
          cycles: int, kick: float, kick_tol: float, scales: dict[str, float], cols,
          orbit: tuple[_Rows, float] | None = None, lock_factor: float = 1.0) -> KickResult:
    """Re-run the reference after row a with v_y kicked by ``kick`` (0: unkicked) and its
    lock_velocity times ``lock_factor`` for KICK_PERIODS periods and compare event j with the
    period's row a + 1 + (j mod p) (module docstring), or, with ``orbit`` = (rows of the
    unkicked re-run from the same restart, its first event's time), with that re-run's row j (a
    period longer than the rows kept: :func:`_orbit`)."""
    from .params import Scene
    scene = Scene.from_dict(attrs["scene"])
    kscene, start, _s0 = kicked_start(scene, attrs, g, a, kick)
    period = scales["time"]
    n = KICK_PERIODS * p
    k = _rerun_reference(kscene, start, n + 1, 2.0 * KICK_PERIODS * (cycles + 1) * period,
                         _rerun_options(attrs, lock_factor))
    if len(k) < n + 1:
        return KickResult(kick, False, int(len(k)), math.inf, math.inf, math.nan)
    k.attrs = {}
    kc = _Rows({c: k[c].to_numpy() for c in k.columns}, scales, cols)   # kc.n = n complete rows
    if orbit is None:
        ref, first_t = a + 1 + np.arange(n) % p, float(g["flight_time"][a])
    else:
        (rows, first_t), ref = orbit, np.arange(n)
    kinds_ok = bool((kc.kind == rows.kind[ref]).all() and (kc.contact == rows.contact[ref]).all())
    d = np.abs(kc.mat[:n] - rows.mat[ref])
    d[:, kc.circular] = np.minimum(d[:, kc.circular], 1.0 - d[:, kc.circular])
    d = np.where(np.isnan(d), np.inf, d)
    first = abs(float(k["t"].iloc[0]) - first_t) / period
    dev = max(float(d.max()), first)
    ret = float(d[-1].max())
    t = k["t"].to_numpy()
    k_cycles = float(t[p - 1]) / period
    cyc_ok = all(abs(float(t[j * p - 1]) / period - j * cycles) <= kick_tol
                 for j in range(1, KICK_PERIODS + 1))
    same = kinds_ok and cyc_ok and ret <= kick_tol
    return KickResult(kick, same, n, dev if kinds_ok else math.inf, ret if kinds_ok else math.inf,
                      k_cycles)


#: columns of a release row that must repeat bit for bit for a period found from release
#: states (:func:`_release_period`): the row's own state (not t, x: they grow along the run)
RELEASE_STATE_COLUMNS = ("kind_code", "phase", "y", "vx_in", "vy_in", "vx_out", "vy_out", "vsx", "vsy",
                         "contact", "height")


def _release_period(rel: np.ndarray, min_repeats: int) -> tuple[int, int, int] | None:
    """(period in events P, in releases q, index in ``rel`` of the anchor release) of the
    smallest q for which the last min_repeats·q + 1 release rows repeat with period q (the
    release state seen min_repeats + 1 times, min_repeats full periods), bit for bit in
    :data:`RELEASE_STATE_COLUMNS` and at one event gap P; None if there is none.

    ``rel``: a particle's last release rows (:data:`bullet_salt.stream.RELEASE_COLUMNS`). The
    reference keeps the plate phase as integer cycles + θ, so a release state that repeats bit
    for bit repeats everything after it: the events end in a period of P events. The anchor is
    the release that starts the last full period."""
    from .events import ROW_COLUMNS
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


def _orbit(attrs: dict[str, Any], g: dict[str, np.ndarray], p: int, cycles: int, kick_tol: float,
           scales: dict[str, float], cols) -> tuple[_Rows, float] | None:
    """The unkicked re-run from the release in ``g`` (row 0; the restart of
    :func:`kicked_start` with κ = 0) for KICK_PERIODS periods of ``p`` events: (its rows, its
    first event's time), or None when it does not follow the period (each period after
    ``cycles`` plate cycles within ``kick_tol``, the same kinds and contact flags, back at its
    first period's last state within ``kick_tol``): the orbit does not survive the restart's
    round-off, i.e. it is fragile."""
    from .params import Scene
    scene = Scene.from_dict(attrs["scene"])
    oscene, start, _s0 = kicked_start(scene, attrs, g, 0, 0.0)
    period = scales["time"]
    n = KICK_PERIODS * p
    o = _rerun_reference(oscene, start, n + 1, 2.0 * KICK_PERIODS * (cycles + 1) * period,
                         _rerun_options(attrs))
    if len(o) < n + 1:
        return None
    o.attrs = {}
    oc = _Rows({c: o[c].to_numpy() for c in o.columns}, scales, cols)
    t = o["t"].to_numpy()
    i = np.arange(n - p)
    same = bool((oc.kind[i] == oc.kind[i + p]).all() and (oc.contact[i] == oc.contact[i + p]).all())
    d = np.abs(oc.mat[n - 1] - oc.mat[p - 1])
    d[oc.circular] = np.minimum(d[oc.circular], 1.0 - d[oc.circular])
    same = same and float(np.where(np.isnan(d), np.inf, d).max()) <= kick_tol
    same = same and all(abs(float(t[j * p - 1]) / period - j * cycles) <= kick_tol   # t = 0: the release
                        for j in range(1, KICK_PERIODS + 1))
    return (oc, float(t[0])) if same else None


# --- public entry -----------------------------------------------------------------------------

def recurrence(table: pd.DataFrame, tol: float = DEFAULT_TOL,
               kicks: Sequence[float] = DEFAULT_KICKS, kick_tol: float = DEFAULT_KICK_TOL,
               min_repeats: int = DEFAULT_MIN_REPEATS,
               lock_factors: Sequence[float] = DEFAULT_LOCK_FACTORS) -> Recurrence:
    """Detect exact recurrences in an event table and kick them (module docstring).

    ``table``: an event table of any backend (attrs as ``simulate`` records them; the kicked
    re-runs need ``attrs["backend"] == "reference"`` and ``attrs["scene"]``). ``tol``: relative
    tolerance between repeats; ``kicks``: relative kicks of the post-event vertical velocity
    (empty: robustness not tested); ``kick_tol``: largest deviation of a kicked period that
    still counts as the same orbit; ``min_repeats``: periods that must be seen (>= 2);
    ``lock_factors``: factors of lock_velocity for the unkicked tolerance re-runs (empty: not
    tested; tested only where the kicks are).
    Returns the whole table's :class:`Recurrence` with one record per particle in
    ``particles``. Identical periods (same anchor state) are kicked once.
    """
    kicks = _check_arguments(tol, kicks, kick_tol, min_repeats)
    lock_factors = _check_factors(lock_factors)
    cols = _columns(table)
    bare = table.copy(deep=False)
    bare.attrs = {}                              # pandas deep-copies attrs on column access
    bare = bare.sort_values(["particle", "bounce"], kind="stable")
    need = {"particle", "kind", "contact", "t", "x", "bounce", "phase", "y", "vx_out", "vy_out"} | {c for c, _ in cols}
    arr = {c: bare[c].to_numpy() for c in need}
    pid_all = arr["particle"]
    cuts = np.flatnonzero(np.diff(pid_all)) + 1 if len(pid_all) else np.empty(0, dtype=int)
    bounds = zip(np.r_[0, cuts], np.r_[cuts, len(pid_all)]) if len(pid_all) else iter(())
    groups = ((int(pid_all[lo]), {c: v[lo:hi] for c, v in arr.items()}) for lo, hi in bounds)
    return _search(groups, table.attrs, _scales(table), cols, tol, kicks, kick_tol, min_repeats,
                   lock_factors=lock_factors)


def recurrence_of_rows(rows: dict[int, np.ndarray], attrs: dict[str, Any], tol: float = DEFAULT_TOL,
                       kicks: Sequence[float] = DEFAULT_KICKS, kick_tol: float = DEFAULT_KICK_TOL,
                       min_repeats: int = DEFAULT_MIN_REPEATS,
                       releases: dict[int, np.ndarray] | None = None,
                       lock_factors: Sequence[float] = DEFAULT_LOCK_FACTORS) -> Recurrence:
    """:func:`recurrence` of the event table that :func:`bullet_salt.events.build_table` would
    build from raw rows, without building it: ``rows`` {particle id: float64 [m, >= 13] in the
    reference kernel's layout (:data:`bullet_salt.events.ROW_COLUMNS`), in event order},
    ``attrs`` the run's record (``scene``, ``backend``, ...). The table columns are derived with
    build_table's float operations, events are numbered from 0 per particle, and particles keep
    their ids. A streamed sweep task's tails go through here (a few ms for 20 000 rows instead
    of ~10 ms through a DataFrame). No spin columns: the rows do not carry them.

    ``releases``: {particle id: its last release rows (:data:`bullet_salt.stream.RELEASE_COLUMNS`,
    e.g. ``PartialStatistics.releases``)}. A particle whose rows hold no period is then also
    searched for a release state that repeats bit for bit (:func:`_release_record`): periods
    longer than half the rows kept are found too, and kicked against an unkicked re-run."""
    kicks = _check_arguments(tol, kicks, kick_tol, min_repeats)
    lock_factors = _check_factors(lock_factors)
    from .events import KINDS, ROW_COLUMNS
    kinds = np.array(KINDS, dtype=object)
    cols = [(c, "velocity") for c in VELOCITY_COLUMNS] + [(c, "length") for c in LENGTH_COLUMNS]
    cols += [("flight_time", "time"), ("phase", "phase")]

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

    groups = ((int(pid), columns(rows[pid])) for pid in sorted(rows) if len(rows[pid]))
    sc = attrs.get("scene")
    if not sc:
        raise InputError("recurrence_of_rows needs attrs['scene'] (the column scales come from it)")
    return _search(groups, attrs, _scene_scales(sc), cols, tol, kicks, kick_tol, min_repeats, releases,
                   lock_factors)


def _check_factors(factors) -> tuple[float, ...]:
    factors = tuple(float(f) for f in factors)
    if any(not (f > 0.0 and math.isfinite(f)) for f in factors):
        raise InputError(f"lock_factors must be finite factors > 0, got {factors!r}")
    return factors


def _check_arguments(tol, kicks, kick_tol, min_repeats) -> tuple[float, ...]:
    if isinstance(tol, bool) or not (isinstance(tol, (int, float)) and 0.0 <= tol < 1.0):
        raise InputError(f"tol must be a number in [0, 1), got {tol!r}")
    if isinstance(kick_tol, bool) or not (isinstance(kick_tol, (int, float)) and kick_tol > 0.0):
        raise InputError(f"kick_tol must be a number > 0, got {kick_tol!r}")
    if isinstance(min_repeats, bool) or not isinstance(min_repeats, int) or min_repeats < 2:
        raise InputError(f"min_repeats must be an integer >= 2, got {min_repeats!r}")
    kicks = tuple(float(k) for k in kicks)
    if any(not (k > 0.0 and math.isfinite(k)) for k in kicks):
        raise InputError(f"kicks must be finite relative kicks > 0, got {kicks!r}")
    return kicks


#: kick verdicts of this process, {(scene, re-run options, anchor state, period, kick, kick_tol):
#: KickResult}: the kicked re-run depends only on these, so a sweep's seeds that settle on the
#: same orbit are kicked once (at most _KICK_CACHE_MAX entries, oldest dropped first)
_KICK_CACHE: dict[bytes, Any] = {}
_KICK_CACHE_MAX = 256


def _not_tested(kicks, can_kick: bool, backend, spread) -> str | None:
    """Why a period is not kicked (None: it is)."""
    if not kicks:
        return "not tested (no kicks)"
    if not can_kick:
        return (f"not tested: kicked re-runs use the exact reference; this table is from backend "
                f"{backend!r}")
    if spread:
        return "not tested: restitution_spread > 0 (every re-run draws other e_i)"
    return None


def _release_record(pid: int, rel: np.ndarray, attrs: dict[str, Any], scales: dict[str, float], cols,
                    run_key: bytes, can_kick: bool, backend, spread, kicks: tuple[float, ...],
                    kick_tol: float, min_repeats: int, lock_factors: tuple[float, ...] = ()
                    ) -> Recurrence | None:
    """The record of a period found from repeating release states (:func:`_release_period`),
    for a particle whose kept rows are shorter than two periods; None if none repeats.

    It is kicked like a period found in the rows, from the release that starts the last full
    period, but each kicked run is compared with an unkicked re-run from the same restart
    (:func:`_orbit`) instead of the table's rows; when that re-run itself leaves the period the
    orbit is fragile (robust False, no kicks run). ``onset_event`` is the first release of the
    repeats seen (the period may have started earlier), ``n_repeats`` None, ``max_mismatch``
    0 (bit-identical states)."""
    from .events import KINDS, ROW_COLUMNS
    found = _release_period(rel, min_repeats)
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
    note = _not_tested(kicks, can_kick, backend, spread)
    results: tuple[KickResult, ...] = ()
    locks: tuple[ToleranceResult, ...] = ()
    lock_robust = None
    if note is not None:
        robust = None
    elif not math.isfinite(float(g["flight_time"][0])):
        robust, note = None, "not tested: the anchor release has no next event"
    else:
        key = run_key + b"release" + np.array([g[c][0] for c in ("phase", "y", "vx_out", "vy_out")]
                                              + [P, cycles, kick_tol]).tobytes()
        okey, kkeys = key + b"orbit", [key + np.float64(kk).tobytes() for kk in kicks]
        orbit = None
        if _KICK_CACHE.get(okey) is not False and any(kk not in _KICK_CACHE for kk in kkeys):
            orbit = _orbit(attrs, g, P, cycles, kick_tol, scales, cols)   # not cached: ~12 floats per event
            _cache(okey, orbit is not None)
            if orbit is not None:
                for kk, kkey in zip(kicks, kkeys):
                    if kkey not in _KICK_CACHE:
                        _cache(kkey, _kick(attrs, g, None, 0, P, cycles, kk, kick_tol, scales, cols, orbit=orbit))
        if _KICK_CACHE.get(okey) is False:
            robust, note = False, ("the unkicked restart from the release leaves the period (period "
                                   "found from repeating release states, longer than the kept rows)")
            if lock_factors and (attrs.get("solver") or {}).get("lock_velocity") is not None:
                # no orbit to compare a changed tolerance with: an orbit that a bare restart
                # leaves is not one a tolerance change can be shown to keep (as the rows' check finds)
                lock_robust = False
        else:
            need = any(key + b"lock" + np.float64(f).tobytes() not in _KICK_CACHE for f in lock_factors)
            if orbit is None and need:
                orbit = _orbit(attrs, g, P, cycles, kick_tol, scales, cols)
            if orbit is not None:
                oc = orbit[0]
                ridx = np.arange(KICK_PERIODS * P)
                locks, lock_robust = _lock_checks(attrs, g, oc, ridx, oc.t[ridx], 0, cycles, kick_tol,
                                                  scales, cols, key, lock_factors)
            elif not need:
                locks, lock_robust = _lock_checks(attrs, g, None, None, None, 0, cycles, kick_tol,
                                                  scales, cols, key, lock_factors)
            results = tuple(_KICK_CACHE[kkey] for kkey in kkeys)
            robust = all(r.same for r in results)
            note = (f"period found from repeating release states (longer than the kept rows); kicked "
                    f"v_y after the release by {', '.join(f'{x:g}' for x in kicks)}, compared with "
                    f"the unkicked re-run: " + ("same orbit every time" if robust else "the orbit changed"))
    onset = int(ev[m - 1 - min_repeats * q])
    return Recurrence(True, P, cycles, robust, particle=pid, onset_event=onset, n_repeats=None,
                      period_releases=q, anchor=KINDS[1], anchor_phase=float(col["phase"][k]),
                      max_mismatch=0.0, kicks=results, robust_note=note, n_releases=q, n_periodic=1,
                      n_fragile=int(robust is False), lock_robust=lock_robust, lock_checks=locks,
                      n_lock_fragile=int(lock_robust is False))


#: a row takes part in the tolerance check's comparison when it is a release or its incoming
#: relative normal speed exceeds LOCK_COARSE × the larger of the two lock velocities: chatter
#: rows below that are recorded at one tolerance and summed at the other
LOCK_COARSE = 1e3


def _coarse(rows: _Rows, idx: np.ndarray, vmin: float) -> np.ndarray:
    """The rows of ``idx`` that are releases or impacts with |v_y,in - v_sy| > vmin (scale units)."""
    c_in, c_s = rows.cols.index("vy_in"), rows.cols.index("vsy")
    vin = np.abs(rows.mat[idx, c_in] - rows.mat[idx, c_s])
    return idx[(rows.kind[idx] == "release") | (vin > vmin)]


def _lock_check(attrs: dict[str, Any], g: dict[str, np.ndarray], ref: _Rows, ref_idx: np.ndarray,
                ref_t: np.ndarray, a: int, cycles: int, factor: float, kick_tol: float,
                scales: dict[str, float], cols) -> ToleranceResult:
    """Re-run from the anchor row ``a`` of ``g`` (unkicked) with lock_velocity × ``factor`` for
    KICK_PERIODS periods of ``cycles`` plate cycles and compare its releases and its impacts above
    the chatter (:func:`_coarse`) with those of the period: ``ref`` rows ``ref_idx`` at times
    ``ref_t`` after the anchor event. The same orbit: the same kinds and contact flags, every
    column and time within ``kick_tol`` of its scale."""
    from .params import Scene
    lock = float(attrs["solver"]["lock_velocity"])
    vmin = LOCK_COARSE * max(lock, lock * factor) / scales["velocity"]
    scene = Scene.from_dict(attrs["scene"])
    kscene, start, _s0 = kicked_start(scene, attrs, g, a, 0.0)
    period = scales["time"]
    span = KICK_PERIODS * cycles * period
    k = _rerun_reference(kscene, start, None, span + (cycles + 1) * period, _rerun_options(attrs, factor))
    k.attrs = {}
    kc = _Rows({c: k[c].to_numpy() for c in k.columns}, scales, cols)
    kt = k["t"].to_numpy()[:kc.n]
    kidx = _coarse(kc, np.flatnonzero(kt <= span * (1.0 + 1e-12)), vmin)
    keep = np.isin(ref_idx, _coarse(ref, np.unique(ref_idx), vmin))
    ridx, rt = ref_idx[keep], ref_t[keep]
    n = len(ridx)
    if len(kidx) != n or n == 0:
        return ToleranceResult(factor, lock * factor, False, int(len(kidx)), math.inf, math.inf, math.nan)
    kinds_ok = bool((kc.kind[kidx] == ref.kind[ridx]).all() and (kc.contact[kidx] == ref.contact[ridx]).all())
    d = np.abs(kc.mat[kidx] - ref.mat[ridx])
    d[:, kc.circular] = np.minimum(d[:, kc.circular], 1.0 - d[:, kc.circular])
    d = np.where(np.isnan(d), np.inf, d)
    dt = np.abs(kt[kidx] - rt) / period
    dev = max(float(d.max()), float(dt.max()))
    ret = max(float(d[-1].max()), float(dt[-1]))
    same = kinds_ok and dev <= kick_tol
    return ToleranceResult(factor, lock * factor, same, n, dev if kinds_ok else math.inf,
                           ret if kinds_ok else math.inf, float(kt[kidx[-1]]) / period)


def _lock_checks(attrs: dict[str, Any], g: dict[str, np.ndarray], ref: _Rows, ref_idx: np.ndarray,
                 ref_t: np.ndarray, a: int, cycles: int, kick_tol: float, scales: dict[str, float],
                 cols, key: bytes, factors: tuple[float, ...]
                 ) -> tuple[tuple[ToleranceResult, ...], bool | None]:
    """:func:`_lock_check` for each factor (cached like the kicks): (results, all followed the
    same orbit), or ((), None) when not tested."""
    if not factors or (attrs.get("solver") or {}).get("lock_velocity") is None:
        return (), None
    out = []
    for f in factors:
        kk = key + b"lock" + np.float64(f).tobytes()
        if kk not in _KICK_CACHE:
            _cache(kk, _lock_check(attrs, g, ref, ref_idx, ref_t, a, cycles, f, kick_tol, scales, cols))
        out.append(_KICK_CACHE[kk])
    return tuple(out), all(r.same for r in out)


def _period_reference(rows: _Rows, a: int, p: int, cycles: int, period: float):
    """(row indices, times after row a's event) of KICK_PERIODS periods after anchor row a."""
    j = np.arange(KICK_PERIODS * p)
    idx = a + 1 + j % p
    t = rows.t[idx] - rows.t[a] + (j // p) * cycles * period
    return idx, t


def _cache(key: bytes, value: Any) -> None:
    """Keep ``value`` in the process's kick cache (oldest entry dropped beyond _KICK_CACHE_MAX)."""
    if len(_KICK_CACHE) >= _KICK_CACHE_MAX:
        del _KICK_CACHE[next(iter(_KICK_CACHE))]
    _KICK_CACHE[key] = value


def _search(groups, attrs: dict[str, Any], scales: dict[str, float], cols, tol: float,
            kicks: tuple[float, ...], kick_tol: float, min_repeats: int,
            releases: dict[int, np.ndarray] | None = None,
            lock_factors: tuple[float, ...] = ()) -> Recurrence:
    """The per-particle search and kicks of :func:`recurrence`; ``groups``: (particle id,
    {column: values in event order}) per particle; ``releases``: {particle id: its last
    release rows} searched when its rows hold no period (:func:`_release_record`)."""
    import json
    backend = attrs.get("backend")
    can_kick = backend == "reference" and bool(attrs.get("scene"))
    spread = ((attrs.get("scene") or {}).get("particle") or {}).get("restitution_spread", 0.0)
    run_key = json.dumps([attrs.get("scene"), _rerun_options(attrs) if can_kick else None],
                         sort_keys=True, default=str).encode()
    per: list[Recurrence] = []
    states = []
    for pid, g in groups:
        is_rel = g["kind"] == "release"
        # the normal motion never depends on v_x: a release's (phase, v_y) fixes every later flight
        states.append(np.stack([g["phase"][is_rel], g["vy_out"][is_rel]], axis=1))
        n_rel = int(is_rel.sum())
        rows, p, onset, mism = _detect(g, scales, cols, tol, min_repeats)
        rel = None if p is not None or releases is None else releases.get(pid)
        if rel is not None and len(rel):
            long = _release_record(pid, rel, attrs, scales, cols, run_key, can_kick, backend, spread,
                                   kicks, kick_tol, min_repeats, lock_factors)
            if long is not None:
                per.append(long)
                continue
        if p is None:
            per.append(Recurrence(False, None, None, None, particle=pid, n_releases=n_rel,
                                  robust_note="not periodic"))
            continue
        cycles = int(round((rows.t[onset + p] - rows.t[onset]) / scales["time"]))
        n_rel = int((rows.kind[onset:onset + p] == "release").sum())
        a = _anchor(rows, onset, p)
        results: tuple[KickResult, ...] = ()
        locks: tuple[ToleranceResult, ...] = ()
        lock_robust = None
        note = _not_tested(kicks, can_kick, backend, spread)
        if note is not None:
            robust = None
        elif a is None:
            robust, note = None, "not tested: no event of the period starts a free flight"
        else:
            key = run_key + np.array([g[c][a] for c in ("phase", "y", "vx_out", "vy_out")]
                                     + [g[c][a] for c in SPIN_COLUMNS[1:] if c in g]
                                     + [p, cycles, kick_tol]).tobytes()
            out = []
            for k in kicks:
                kk = key + np.float64(k).tobytes()
                if kk not in _KICK_CACHE:
                    _cache(kk, _kick(attrs, g, rows, a, p, cycles, k, kick_tol, scales, cols))
                out.append(_KICK_CACHE[kk])
            results = tuple(out)
            robust = all(r.same for r in results)
            ridx, rt = _period_reference(rows, a, p, cycles, scales["time"])
            locks, lock_robust = _lock_checks(attrs, g, rows, ridx, rt, a, cycles, kick_tol, scales,
                                              cols, key, lock_factors)
            note = (f"kicked v_y after the {rows.kind[a]} by "
                    f"{', '.join(f'{k:g}' for k in kicks)}: "
                    + ("same orbit every time" if robust else "the orbit changed"))
        per.append(Recurrence(True, int(p), cycles, robust, particle=pid,
                              onset_event=int(rows.bounce[onset]), n_repeats=(rows.n - onset) / p,
                              period_releases=n_rel, anchor=None if a is None else str(rows.kind[a]),
                              anchor_phase=None if a is None else float(g["phase"][a]),
                              max_mismatch=mism, kicks=results, robust_note=note,
                              n_releases=n_rel, n_periodic=1, n_fragile=int(robust is False),
                              lock_robust=lock_robust, lock_checks=locks,
                              n_lock_fragile=int(lock_robust is False)))
    allstates = np.concatenate(states) if states else np.empty((0, 2))
    n_states = int(len(np.unique(allstates, axis=0))) if len(allstates) else 0
    return _overall(per, n_states)


def _overall(per: list[Recurrence], n_states: int) -> Recurrence:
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
    """Plain-data summary of a whole table's record (for reports): counts of particles that are
    periodic, robust, fragile, released at least once; distinct release states; the ``top`` most
    common periods as [events, cycles, particles]."""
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
