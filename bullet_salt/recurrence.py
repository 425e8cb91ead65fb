"""Whether an exact recurrence survives a tiny kick: the kick test (docs/recurrence.md).

The periods themselves are found by :mod:`bullet_salt.periods` (analysis of the table: no
backend). This module decides whether each is a real attractor or a round-off artifact by
re-running the exact reference; :func:`recurrence` is the detection plus that test.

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

Layer: above the registry, next to :mod:`bullet_salt.simulate` (docs/architecture.md): the
re-runs use the exact reference through ``backends.get("reference")`` (the
:class:`~bullet_salt.backends.Backend` contract), never an engine module. The records and the
detection are :mod:`bullet_salt.periods`' (re-exported here).
"""
from __future__ import annotations

import json
import math
from typing import Any, Sequence

import numpy as np
import pandas as pd

from . import backends
from .errors import InputError
from .params import Scene
from .periods import (DEFAULT_MIN_REPEATS, DEFAULT_TOL, SPIN_COLUMNS, KickResult, Recurrence, Rows,
                      ROW_COMPARED, ToleranceResult, Verdict, check_detection, compared_columns, digest,
                      row_groups, rows_scales, search, table_groups, table_scales)

__all__ = ["DEFAULT_KICKS", "DEFAULT_KICK_TOL", "DEFAULT_LOCK_FACTORS", "KICK_PERIODS", "KickResult",
           "ToleranceResult", "Recurrence", "KickTest", "recurrence", "recurrence_of_rows",
           "kicked_start", "digest"]

#: default relative kicks of the post-event vertical velocity
DEFAULT_KICKS = (1e-12, 1e-9)
#: largest deviation (in column scales, and in plate cycles) of a kicked run from the orbit at the
#: end of KICK_PERIODS periods that still counts as the same orbit (docs/recurrence.md: paper
#: C's orbit is back to 1e-14 for κ up to 1e-6; fragile segments change their events outright)
DEFAULT_KICK_TOL = 1e-3
#: default factors of the re-runs' lock_velocity for the tolerance check
DEFAULT_LOCK_FACTORS = (0.1, 10.0)
#: periods a kicked re-run is followed (a kick of a stable orbit may need more than one to decay,
#: e.g. paper C's sliding release speed after κ = 1e-6)
KICK_PERIODS = 2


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

    Parameters
    ----------
    scene : Scene
        The run's scene (``Scene.from_dict(attrs["scene"])``).
    attrs : dict
        The run's record (``rotation`` gives the inertia factor of a spinning re-run).
    g : dict of str to numpy.ndarray
        One particle's columns (``phase``, ``y``, ``vx_out``, ``vy_out``, ``flight_time``,
        optionally ``spin_out``), rows in event order.
    a : int
        The row whose flight is re-run.
    kick : float
        κ, the relative upward kick of v_y (0: unkicked).

    Returns
    -------
    tuple
        (the scene with ``plate.phase`` set to the row's phase, the start ``{"t", "x", "y",
        "vx", "vy"[, "spin"]: [value]}`` at t = s0, s0 [s]).
    """
    # lazy: numba-compiled (docs/architecture.md, Imports); importing the report or sweep loads no numba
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
    engine = backends.get("reference")
    opts = engine.check_options(options)
    if engine.capabilities.restitution_scatter:
        opts["seed"] = 0
    return engine.run(scene, pd.DataFrame(start), n_bounces, t_end, 0, **opts)


def _kick(attrs: dict[str, Any], g: dict[str, np.ndarray], rows: Rows | None, a: int, p: int,
          cycles: int, kick: float, kick_tol: float, scales: dict[str, float], cols,
          orbit: tuple[Rows, float] | None = None, lock_factor: float = 1.0) -> KickResult:
    """Re-run the reference after row a with v_y kicked by ``kick`` (0: unkicked) and its
    lock_velocity times ``lock_factor`` for KICK_PERIODS periods and compare event j with the
    period's row a + 1 + (j mod p) (module docstring), or, with ``orbit`` = (rows of the
    unkicked re-run from the same restart, its first event's time), with that re-run's row j (a
    period longer than the rows kept: :func:`_orbit`)."""
    scene = Scene.from_dict(attrs["scene"])
    kscene, start, _s0 = kicked_start(scene, attrs, g, a, kick)
    period = scales["time"]
    n = KICK_PERIODS * p
    k = _rerun_reference(kscene, start, n + 1, 2.0 * KICK_PERIODS * (cycles + 1) * period,
                         _rerun_options(attrs, lock_factor))
    if len(k) < n + 1:
        return KickResult(kick, False, int(len(k)), math.inf, math.inf, math.nan)
    k.attrs = {}
    kc = Rows({c: k[c].to_numpy() for c in k.columns}, scales, cols)   # kc.n = n complete rows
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


def _orbit(attrs: dict[str, Any], g: dict[str, np.ndarray], p: int, cycles: int, kick_tol: float,
           scales: dict[str, float], cols) -> tuple[Rows, float] | None:
    """The unkicked re-run from the release in ``g`` (row 0; the restart of
    :func:`kicked_start` with κ = 0) for KICK_PERIODS periods of ``p`` events: (its rows, its
    first event's time), or None when it does not follow the period (each period after
    ``cycles`` plate cycles within ``kick_tol``, the same kinds and contact flags, back at its
    first period's last state within ``kick_tol``): the orbit does not survive the restart's
    round-off, i.e. it is fragile."""
    scene = Scene.from_dict(attrs["scene"])
    oscene, start, _s0 = kicked_start(scene, attrs, g, 0, 0.0)
    period = scales["time"]
    n = KICK_PERIODS * p
    o = _rerun_reference(oscene, start, n + 1, 2.0 * KICK_PERIODS * (cycles + 1) * period,
                         _rerun_options(attrs))
    if len(o) < n + 1:
        return None
    o.attrs = {}
    oc = Rows({c: o[c].to_numpy() for c in o.columns}, scales, cols)
    t = o["t"].to_numpy()
    i = np.arange(n - p)
    same = bool((oc.kind[i] == oc.kind[i + p]).all() and (oc.contact[i] == oc.contact[i + p]).all())
    d = np.abs(oc.mat[n - 1] - oc.mat[p - 1])
    d[oc.circular] = np.minimum(d[oc.circular], 1.0 - d[oc.circular])
    same = same and float(np.where(np.isnan(d), np.inf, d).max()) <= kick_tol
    same = same and all(abs(float(t[j * p - 1]) / period - j * cycles) <= kick_tol   # t = 0: the release
                        for j in range(1, KICK_PERIODS + 1))
    return (oc, float(t[0])) if same else None


#: a row takes part in the tolerance check's comparison when it is a release or its incoming
#: relative normal speed exceeds LOCK_COARSE × the larger of the two lock velocities: chatter
#: rows below that are recorded at one tolerance and summed at the other
LOCK_COARSE = 1e3


def _coarse(rows: Rows, idx: np.ndarray, vmin: float) -> np.ndarray:
    """The rows of ``idx`` that are releases or impacts with |v_y,in - v_sy| > vmin (scale units)."""
    c_in, c_s = rows.cols.index("vy_in"), rows.cols.index("vsy")
    vin = np.abs(rows.mat[idx, c_in] - rows.mat[idx, c_s])
    return idx[(rows.kind[idx] == "release") | (vin > vmin)]


def _lock_check(attrs: dict[str, Any], g: dict[str, np.ndarray], ref: Rows, ref_idx: np.ndarray,
                ref_t: np.ndarray, a: int, cycles: int, factor: float, kick_tol: float,
                scales: dict[str, float], cols) -> ToleranceResult:
    """Re-run from the anchor row ``a`` of ``g`` (unkicked) with lock_velocity × ``factor`` for
    KICK_PERIODS periods of ``cycles`` plate cycles and compare its releases and its impacts above
    the chatter (:func:`_coarse`) with those of the period: ``ref`` rows ``ref_idx`` at times
    ``ref_t`` after the anchor event. The same orbit: the same kinds and contact flags, every
    column and time within ``kick_tol`` of its scale."""
    lock = float(attrs["solver"]["lock_velocity"])
    vmin = LOCK_COARSE * max(lock, lock * factor) / scales["velocity"]
    scene = Scene.from_dict(attrs["scene"])
    kscene, start, _s0 = kicked_start(scene, attrs, g, a, 0.0)
    period = scales["time"]
    span = KICK_PERIODS * cycles * period
    k = _rerun_reference(kscene, start, None, span + (cycles + 1) * period, _rerun_options(attrs, factor))
    k.attrs = {}
    kc = Rows({c: k[c].to_numpy() for c in k.columns}, scales, cols)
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


def _lock_checks(attrs: dict[str, Any], g: dict[str, np.ndarray], ref: Rows, ref_idx: np.ndarray,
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


def _period_reference(rows: Rows, a: int, p: int, cycles: int, period: float):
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


def _check_factors(factors) -> tuple[float, ...]:
    factors = tuple(float(f) for f in factors)
    if any(not (f > 0.0 and math.isfinite(f)) for f in factors):
        raise InputError(f"lock_factors must be finite factors > 0, got {factors!r}")
    return factors


def _check_arguments(tol, kicks, kick_tol, min_repeats) -> tuple[float, ...]:
    check_detection(tol, min_repeats)
    if isinstance(kick_tol, bool) or not (isinstance(kick_tol, (int, float)) and kick_tol > 0.0):
        raise InputError(f"kick_tol must be a number > 0, got {kick_tol!r}")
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


class KickTest:
    """The kick and tolerance test of every period :func:`bullet_salt.periods.search` finds
    (a :class:`bullet_salt.periods.Tester`): the reference re-run from the period's anchor,
    kicked and with a changed lock_velocity (module docstring). Verdicts are cached per process
    (identical periods, e.g. a sweep's seeds on one orbit, are re-run once).

    ``attrs``: the run's record (``backend``, ``scene``, ``solver``, ``rotation``); only
    reference tables without a restitution scatter are re-run, the others get ``robust`` None
    and a note saying why."""

    def __init__(self, attrs: dict[str, Any], scales: dict[str, float], cols, kicks: tuple[float, ...],
                 kick_tol: float, lock_factors: tuple[float, ...]):
        self.attrs, self.scales, self.cols = attrs, scales, cols
        self.kicks, self.kick_tol, self.lock_factors = kicks, kick_tol, lock_factors
        self.backend = attrs.get("backend")
        self.can_kick = self.backend == "reference" and bool(attrs.get("scene"))
        self.spread = ((attrs.get("scene") or {}).get("particle") or {}).get("restitution_spread", 0.0)
        self.run_key = json.dumps([attrs.get("scene"), _rerun_options(attrs) if self.can_kick else None],
                                  sort_keys=True, default=str).encode()

    def period(self, g: dict[str, np.ndarray], rows: Rows, a: int | None, p: int, cycles: int) -> Verdict:
        """Kick a period found in the rows from its anchor row ``a``."""
        attrs, scales, cols, run_key = self.attrs, self.scales, self.cols, self.run_key
        kicks, kick_tol, lock_factors = self.kicks, self.kick_tol, self.lock_factors
        results: tuple[KickResult, ...] = ()
        locks: tuple[ToleranceResult, ...] = ()
        lock_robust = None
        note = _not_tested(kicks, self.can_kick, self.backend, self.spread)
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
        return Verdict(robust, note, results, lock_robust, locks)

    def release(self, g: dict[str, np.ndarray], P: int, cycles: int) -> Verdict:
        """Kick a period found from repeating release states from its anchor release (row 0 of
        ``g``), each kicked run compared with an unkicked re-run from the same restart
        (:func:`_orbit`); when that re-run itself leaves the period the orbit is fragile
        (robust False, no kicks run)."""
        attrs, scales, cols, run_key = self.attrs, self.scales, self.cols, self.run_key
        kicks, kick_tol, lock_factors = self.kicks, self.kick_tol, self.lock_factors
        note = _not_tested(kicks, self.can_kick, self.backend, self.spread)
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
        return Verdict(robust, note, results, lock_robust, locks)


# --- public entry -----------------------------------------------------------------------------

def recurrence(table: pd.DataFrame, tol: float = DEFAULT_TOL,
               kicks: Sequence[float] = DEFAULT_KICKS, kick_tol: float = DEFAULT_KICK_TOL,
               min_repeats: int = DEFAULT_MIN_REPEATS,
               lock_factors: Sequence[float] = DEFAULT_LOCK_FACTORS) -> Recurrence:
    """Detect exact recurrences in an event table and kick them (module docstring).

    Parameters
    ----------
    table : pandas.DataFrame
        An event table of any backend, with the attrs ``simulate`` records; the kicked re-runs
        need ``attrs["backend"] == "reference"`` and ``attrs["scene"]``.
    tol : float, optional
        Relative tolerance between repeats, in [0, 1) (:mod:`bullet_salt.periods`).
    kicks : sequence of float, optional
        Relative kicks κ > 0 of the post-event vertical velocity; empty: robustness not tested.
    kick_tol : float, optional
        Largest deviation (column scales, plate cycles) of a kicked period that still counts
        as the same orbit.
    min_repeats : int, optional
        Periods that must be seen in a row (>= 2).
    lock_factors : sequence of float, optional
        Factors > 0 of the reference's ``lock_velocity`` for the unkicked tolerance re-runs;
        empty: not tested (tested only where the kicks are).

    Returns
    -------
    Recurrence
        The whole table's record, one record per particle in ``particles``. Identical periods
        (same anchor state) are kicked once per process.

    Raises
    ------
    bullet_salt.errors.InputError
        An argument out of range.
    """
    kicks = _check_arguments(tol, kicks, kick_tol, min_repeats)
    lock_factors = _check_factors(lock_factors)
    cols = compared_columns(table)
    scales = table_scales(table)
    return search(table_groups(table, cols), scales, cols, tol, min_repeats,
                  tester=KickTest(table.attrs, scales, cols, kicks, kick_tol, lock_factors))


def recurrence_of_rows(rows: dict[int, np.ndarray], attrs: dict[str, Any], tol: float = DEFAULT_TOL,
                       kicks: Sequence[float] = DEFAULT_KICKS, kick_tol: float = DEFAULT_KICK_TOL,
                       min_repeats: int = DEFAULT_MIN_REPEATS,
                       releases: dict[int, np.ndarray] | None = None,
                       lock_factors: Sequence[float] = DEFAULT_LOCK_FACTORS) -> Recurrence:
    """:func:`recurrence` of the event table that :func:`bullet_salt.events.build_table` would
    build from raw rows, without building it.

    The table columns are derived with build_table's float operations, events are numbered
    from 0 per particle, and particles keep their ids. A streamed sweep task's tails go
    through here (a few ms for 20 000 rows instead of ~10 ms through a DataFrame). No spin
    columns: the rows do not carry them.

    Parameters
    ----------
    rows : dict of int to numpy.ndarray
        {particle id: float64 [m, >= 13] in the reference kernel's layout
        (:data:`bullet_salt.events.ROW_COLUMNS`), in event order}.
    attrs : dict
        The run's record (``scene``, ``backend``, ...); ``scene`` is required.
    tol, kicks, kick_tol, min_repeats, lock_factors
        As :func:`recurrence`.
    releases : dict of int to numpy.ndarray, optional
        {particle id: its last release rows (:data:`bullet_salt.stream.RELEASE_COLUMNS`, e.g.
        ``PartialStatistics.releases``)}. A particle whose rows hold no period is then also
        searched for a release state that repeats bit for bit: periods longer than half the
        rows kept are found too, and kicked against an unkicked re-run.

    Returns
    -------
    Recurrence
        As :func:`recurrence`.

    Raises
    ------
    bullet_salt.errors.InputError
        An argument out of range, or no ``attrs["scene"]``.
    """
    kicks = _check_arguments(tol, kicks, kick_tol, min_repeats)
    lock_factors = _check_factors(lock_factors)
    scales = rows_scales(attrs)
    return search(row_groups(rows), scales, ROW_COMPARED, tol, min_repeats, releases,
                  tester=KickTest(attrs, scales, ROW_COMPARED, kicks, kick_tol, lock_factors))
