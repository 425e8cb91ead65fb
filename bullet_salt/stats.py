"""The paper's per-particle statistics from an impact-event table (Figs. 2-6, 8; Table 3).

A *flight* is an event row with ``contact`` False and a finite ``flight_time`` (the interval
to the particle's next event is spent in the air). A *resolved bounce* is a flight that the
paper's high-speed camera could have seen: ``flight_time >= min_flight_time`` and
``rise >= min_rise`` (:class:`Resolution`, justification in ``docs/conventions.md``).
Every statistic is reported twice: over resolved bounces (``"resolved"``) and over every
flight / impact (``"all"``).

Quantities (SI units), each taken from the row that starts (or, for impacts, ends) a flight:
- ``height``: highest y of the flight above the oscillation centre (Fig. 1-2 convention) [m]
- ``rise``: height above the launch point, height - y [m]
- ``distance``: x at the next event minus x here (Fig. 3) [m]
- ``flight_time`` [s]; ``mean_vx`` = distance / flight_time (Fig. 8) [m/s]
- ``rebound_vx``: v_px2 = vx_out of the event that starts the flight (Fig. 6) [m/s]
- ``incident_vy``: v_py1 as a downward speed, -vy_in of impact rows (Fig. 4) [m/s]; kept
  signed: under ``"all"`` chatter impacts in which the rising plate catches a still-rising
  particle give negative values (for paper particle C most impacts are of this kind)
- ``phase``: paper phase φ of impact rows (Fig. 5; :func:`bullet_salt.events.paper_phase`) [rad]
Resolved impacts are impacts that end a resolved bounce (the previous row of the same
particle is a resolved flight); an impact whose preceding interval is unknown (first row)
counts only under ``"all"``.

What counts as a bounce is an explicit choice, ``definition`` (:data:`DEFINITIONS`,
``docs/conventions.md`` §6a): ``"flight"`` (the default of every function here, above: one
flight long and high enough) or ``"landing"`` (the camera's: everything between two visible
landings is one bounce, chatter and sliding contact included; :func:`landing_bounces`). The
event table is the same for both. :data:`PAPER_DEFINITION` (``"landing"``) is the one the
paper scene was fitted under and the default of the paper-facing commands (``validate``,
``reproduce``, ``calibrate``); Python functions and sweeps default to ``"flight"``.

All results are plain dicts / lists (JSON-serialisable) or DataFrames.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Iterable, Sequence

import numpy as np
import pandas as pd

from .errors import InputError, number
from .events import DISTANCE_TIE, paper_phase
from .lattice import exact_sum
from .periods import KickResult, Recurrence, ToleranceResult

__all__ = ["FLIGHT_QUANTITIES", "IMPACT_QUANTITIES", "QUANTITIES", "SUBSETS", "DEFINITIONS",
           "PAPER_DEFINITION", "SUMMARY_FIELDS", "RATIO_NAMES", "key", "STAT_KEYS", "check_definition",
           "check_key", "spread_of", "Resolution", "flight_mask", "resolved_mask", "impact_mask",
           "quantity_values", "landing_bounces", "landing_keep_mask", "landing_values", "summarize",
           "linear_quantiles",
           "ratios", "subset_statistics", "bounce_statistics", "ecdf", "distributions",
           "split_samples", "flatten", "sample_table", "spread", "sampling_spread", "gap_clusters",
           "attractors"]

FLIGHT_QUANTITIES = ("height", "rise", "distance", "flight_time", "mean_vx", "rebound_vx")
IMPACT_QUANTITIES = ("incident_vy", "phase")
QUANTITIES = FLIGHT_QUANTITIES + IMPACT_QUANTITIES
SUBSETS = ("resolved", "all")
#: What counts as a bounce: "flight" (one visible flight) or "landing" (visible landing to
#: visible landing, :func:`landing_bounces`).
DEFINITIONS = ("flight", "landing")
#: The definition models/paper.toml's particles were fitted under (docs/table1.md): the default
#: of the paper-facing commands (validate, reproduce, calibrate). The Python functions default
#: to "flight".
PAPER_DEFINITION = "landing"
#: the fields of one quantity's summary (:func:`summarize`)
SUMMARY_FIELDS = ("n", "min", "q05", "median", "q95", "max", "mean")
#: the Table 3 counts and ratios of a subset (:func:`ratios`)
RATIO_NAMES = ("n_bounces", "n_backward", "backward_fraction", "n_impacts", "n_down", "down_fraction",
               "forward_fraction")


def key(subset: str, name: str, field: str | None = None) -> str:
    """The flat key of one statistic of :func:`bounce_statistics` (the column names of
    :func:`sample_table`, the keys of :func:`sampling_spread`'s ``stats``), checked:
    ``key("resolved", "incident_vy", "median")`` is ``"resolved.incident_vy.median"``,
    ``key("resolved", "backward_fraction")`` is ``"resolved.backward_fraction"``. A misspelled
    part raises :class:`bullet_salt.errors.InputError` at once (not a NaN after a long run)."""
    if subset not in SUBSETS:
        raise InputError(f"statistic subset must be one of {SUBSETS}, got {subset!r}")
    if name in RATIO_NAMES and field is None:
        return f"{subset}.{name}"
    if name not in QUANTITIES:
        raise InputError(f"unknown statistic {name!r} (quantities: {', '.join(QUANTITIES)}; "
                         f"ratios: {', '.join(RATIO_NAMES)})")
    if field not in SUMMARY_FIELDS:
        raise InputError(f"statistic {subset}.{name} needs a field of {SUMMARY_FIELDS}, got {field!r}")
    return f"{subset}.{name}.{field}"


#: every flat statistic key (:func:`key`)
STAT_KEYS = frozenset([key(s, q, f) for s in SUBSETS for q in QUANTITIES for f in SUMMARY_FIELDS]
                      + [key(s, r) for s in SUBSETS for r in RATIO_NAMES])


def check_definition(definition: Any) -> str:
    """``definition`` if it is one of :data:`DEFINITIONS`, else InputError naming the choices."""
    if not isinstance(definition, str) or definition not in DEFINITIONS:
        raise InputError(f"definition must be one of {', '.join(DEFINITIONS)}, got {definition!r}")
    return definition


def check_key(k: str) -> str:
    """``k`` if it is a flat statistic key (:data:`STAT_KEYS`), else InputError."""
    if k not in STAT_KEYS:
        raise InputError(f"{k!r} is not a statistic key (e.g. {key('resolved', 'height', 'median')!r})")
    return k


def spread_of(spread: dict[str, Any], k: str) -> dict[str, float]:
    """The sampling spread {n, mean, std, q05, q95} of statistic ``k`` in a
    :func:`sampling_spread` result (n = 0 and NaN when no sample had it); ``k`` is checked."""
    return dict(spread["stats"].get(check_key(k), {"n": 0, "mean": math.nan, "std": math.nan,
                                                   "q05": math.nan, "q95": math.nan}))


@dataclass(frozen=True)
class Resolution:
    """Smallest bounce the paper's camera resolves.

    min_flight_time [s]: default 0.25 ms, one frame at 4000 frames/s (about 14 frames per
    280 Hz period). min_rise [m]: default 5 µm, a few pixels of a microscope camera and
    1/7 of the 35 µm plate amplitude. Both are assumptions (the paper does not state its
    camera settings); pass ``Resolution(0.0, 0.0)`` to keep every flight.
    """
    min_flight_time: float = 2.5e-4
    min_rise: float = 5e-6

    def __post_init__(self) -> None:
        for name in ("min_flight_time", "min_rise"):
            object.__setattr__(self, name, number(f"Resolution.{name}", getattr(self, name), 0.0))


# --- selections -------------------------------------------------------------------------------
# These read an event table ``df`` only through :func:`_col`, so they also take a mapping of
# column arrays (rows sorted by (particle, t)): the calibration's per-sample loop passes views
# of one table's columns, which skips pandas' per-access cost (bit-identical values).

def _col(df: Any, name: str, dtype: Any = None) -> np.ndarray:
    """Column ``name`` of a DataFrame or of a mapping of arrays, as an ndarray of ``dtype``."""
    c = df[name]
    return c.to_numpy(dtype=dtype) if isinstance(c, pd.Series) else np.asarray(c, dtype=dtype)


def flight_mask(df: pd.DataFrame) -> np.ndarray:
    """Rows that start a free flight (contact False, next event known)."""
    return (~_col(df, "contact", bool)) & np.isfinite(_col(df, "flight_time", float))


def resolved_mask(df: pd.DataFrame, resolution: Resolution) -> np.ndarray:
    """Rows that start a resolved bounce: a flight at least as long and as high as ``resolution``."""
    ft = _col(df, "flight_time", float)
    rise = _col(df, "rise", float)
    with np.errstate(invalid="ignore"):
        big = (ft >= resolution.min_flight_time) & (rise >= resolution.min_rise)
    return flight_mask(df) & big


def impact_mask(df: pd.DataFrame, resolution: Resolution, resolved: bool) -> np.ndarray:
    """Impact rows; with ``resolved`` only those that end a resolved bounce of the same particle."""
    return _subset_masks(df, resolution, resolved)[1]


def _subset_masks(df: pd.DataFrame, resolution: Resolution, resolved: bool) -> tuple[np.ndarray, np.ndarray]:
    """(flight rows, impact rows) of a subset, each mask computed once."""
    fm = resolved_mask(df, resolution) if resolved else flight_mask(df)
    im = _col(df, "kind") == "impact"
    if resolved:
        prev_ok = np.zeros(len(im), dtype=bool)
        if len(im) > 1:
            pid = _col(df, "particle")
            prev_ok[1:] = fm[:-1] & (pid[1:] == pid[:-1])
        im = im & prev_ok
    return fm, im


def _values(df: pd.DataFrame, fm: np.ndarray, im: np.ndarray) -> dict[str, np.ndarray]:
    out = {q: _col(df, q, float)[fm] for q in ("height", "rise", "distance", "flight_time", "mean_vx")}
    out["rebound_vx"] = _col(df, "vx_out", float)[fm]
    out["incident_vy"] = -_col(df, "vy_in", float)[im]
    out["phase"] = np.asarray(paper_phase(_col(df, "phase", float)[im]))
    return out


def quantity_values(df: pd.DataFrame, resolution: Resolution = Resolution(),
                    resolved: bool = True, definition: str = "flight") -> dict[str, np.ndarray]:
    """Arrays of every quantity in :data:`QUANTITIES` for resolved bounces or all flights
    (``definition="landing"``: :func:`landing_values`)."""
    if check_definition(definition) == "landing":
        return landing_values(df, resolution, resolved)
    return _values(df, *_subset_masks(df, resolution, resolved))


# --- the landing definition: what a camera calls a bounce ---------------------------------------

def landing_bounces(df: pd.DataFrame, resolution: Resolution = Resolution(),
                    resolved: bool = True) -> dict[str, np.ndarray]:
    """Row positions of the bounces of the ``"landing"`` definition (docs/conventions.md §6a).

    A *visible landing* is an impact that ends a visible flight of the same particle: a flight
    with ``flight_time >= min_flight_time`` and ``rise >= min_rise`` (``resolved``), or any
    flight (``resolved`` False: every impact row, the particle's first row included, since every
    impact ends a free flight). These are exactly the resolved impacts of the ``"flight"``
    definition (:func:`impact_mask`). A bounce runs from one visible landing to the particle's
    next one; the chatter flights, contact intervals and releases in between belong to it. The
    particle's first row also opens a bounce when it starts a visible flight (what came before
    the record is unknown, the take-off is seen). The last visible landing of a particle closes
    a bounce but opens none.

    Returns {"start": (n_bounces,) row positions of the event opening each bounce, "end":
    (n_bounces,) row positions of the visible landing closing it, "landing": (n_rows,) bool
    mask of the visible landings}. Rows must be sorted by (particle, t), as every backend writes them.
    """
    fm, im = _subset_masks(df, resolution, resolved)
    pid = _col(df, "particle")
    first = np.r_[True, pid[1:] != pid[:-1]] if len(pid) else np.zeros(0, dtype=bool)
    start = np.flatnonzero(im | (first & fm))
    land = np.flatnonzero(im)
    if not len(land):
        return {"start": start[:0], "end": start[:0], "landing": im}
    pos = np.searchsorted(land, start, side="right")      # the first landing after each start
    ok = pos < len(land)
    end = land[np.minimum(pos, len(land) - 1)]
    ok &= pid[end] == pid[start]
    return {"start": start[ok], "end": end[ok], "landing": im}


def _segment_max(values: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """max(values[start_k:end_k]) for sorted, non-overlapping segments with start_k < end_k."""
    if not len(start):
        return np.empty(0)
    idx = np.empty(2 * len(start), dtype=np.int64)
    idx[0::2], idx[1::2] = start, end
    return np.maximum.reduceat(values, idx)[0::2]


def _landing_parts(df: pd.DataFrame, resolution: Resolution, resolved: bool
                   ) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """(quantity arrays, Table 3 ratios) of the landing definition, from one :func:`landing_bounces`."""
    b = landing_bounces(df, resolution, resolved)
    s, e, im = b["start"], b["end"], b["landing"]
    x, t, y = (_col(df, c, float) for c in ("x", "t", "y"))
    dist = x[e] - x[s]
    dur = t[e] - t[s]
    height = _segment_max(_col(df, "height", float), s, e)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_vx = dist / dur
    vals = {"height": height, "rise": height - y[s], "distance": dist, "flight_time": dur,
            "mean_vx": mean_vx, "rebound_vx": _col(df, "vx_out", float)[s],
            "incident_vy": -_col(df, "vy_in", float)[im],
            "phase": np.asarray(paper_phase(_col(df, "phase", float)[im]))}
    nb, ni = len(s), int(im.sum())
    back = int((dist < -DISTANCE_TIE).sum())
    down = int(_col(df, "plate_down", bool)[im].sum())
    rat = {"n_bounces": nb, "n_backward": back, "backward_fraction": back / nb if nb else math.nan,
           "n_impacts": ni, "n_down": down, "down_fraction": down / ni if ni else math.nan,
           "forward_fraction": float((dist > DISTANCE_TIE).sum()) / nb if nb else math.nan}
    return vals, rat


def landing_keep_mask(df: pd.DataFrame, n_bounces: int, resolution: Resolution = Resolution()) -> np.ndarray:
    """Rows of each particle up to and including the visible landing that closes its
    ``n_bounces``-th landing-definition bounce (all its rows if it has fewer), so the cut table
    holds exactly ``n_bounces`` bounces per particle (rows sorted by (particle, t))."""
    b = landing_bounces(df, resolution, True)
    pid = _col(df, "particle")
    keep = np.ones(len(pid), dtype=bool)
    if not len(b["start"]):
        return keep
    bp = pid[b["start"]]
    new = np.r_[True, bp[1:] != bp[:-1]]
    first = np.maximum.accumulate(np.where(new, np.arange(len(bp)), 0))
    number = np.arange(len(bp)) - first + 1                  # bounce number within its particle
    nth = number == n_bounces
    last_row = np.full(int(pid.max()) + 1 if len(pid) else 0, np.iinfo(np.int64).max, dtype=np.int64)
    last_row[bp[nth]] = b["end"][nth]
    return np.arange(len(pid)) <= last_row[pid]


def landing_values(df: pd.DataFrame, resolution: Resolution = Resolution(),
                   resolved: bool = True) -> dict[str, np.ndarray]:
    """Every quantity of :data:`QUANTITIES` per landing-definition bounce (SI units).

    Per bounce (visible landing ``s`` to the next visible landing ``e``, :func:`landing_bounces`):
    ``distance`` = x_e - x_s and ``flight_time`` = t_e - t_s cover the whole interval, contact
    and chatter included; ``mean_vx`` = distance / flight_time; ``height`` = the highest y of
    every row in [s, e) (flights and contact alike, from the oscillation centre); ``rise`` =
    height - y_s (above the landing point); ``rebound_vx`` = vx_out of the landing that opens
    it. ``incident_vy`` and ``phase`` are over every visible landing (the flight definition's
    resolved impacts), so they do not depend on the definition.
    """
    return _landing_parts(df, resolution, resolved)[0]


# --- summaries --------------------------------------------------------------------------------

def summarize(values: Any) -> dict[str, float]:
    """n, min, 5 %, median, 95 %, max and mean of finite values (NaN when there are none).

    The quantiles are those of ``np.quantile`` (method "linear"), bit for bit, from one sort:
    np.quantile's per-call overhead made it most of the cost of a sweep task's summary. The
    mean is the correctly rounded sum divided by n (:func:`bullet_salt.lattice.exact_sum`), so
    it does not depend on the order of the values: the streaming statistics
    (:func:`bullet_salt.run_statistics`) give the same double.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not len(v):
        return {"n": 0, **{k: math.nan for k in ("min", "q05", "median", "q95", "max", "mean")}}
    q05, med, q95 = linear_quantiles(np.sort(v), (0.05, 0.5, 0.95))
    return {"n": int(len(v)), "min": float(v.min()), "q05": q05, "median": med,
            "q95": q95, "max": float(v.max()), "mean": exact_sum(v) / len(v)}


def linear_quantiles(sorted_v: np.ndarray, qs: Sequence[float]) -> list[float]:
    """np.quantile(v, qs) for sorted, finite, non-empty v: numpy's "linear" method and its
    lerp (a + d t below t = 0.5, b - d (1 - t) from there on), so results are identical."""
    n = len(sorted_v)
    out = []
    for q in qs:
        pos = q * (n - 1)
        lo = min(int(math.floor(pos)), n - 1)
        hi = min(lo + 1, n - 1)
        t = pos - lo
        a, b = float(sorted_v[lo]), float(sorted_v[hi])
        d = b - a
        out.append(b - d * (1.0 - t) if t >= 0.5 else a + d * t)
    return out


def ratios(df: pd.DataFrame, resolution: Resolution = Resolution(), resolved: bool = True,
           definition: str = "flight") -> dict[str, float]:
    """Table 3: N_back/N_total over bounces (distance < -DISTANCE_TIE) and N_down/N_total over
    collisions.

    Also ``forward_fraction`` (distance > DISTANCE_TIE) and the counts. NaN when the
    denominator is 0. (:data:`bullet_salt.events.DISTANCE_TIE` = 10 pm: smaller displacements
    are ties, not backward or forward bounces.) ``definition``: what counts as a bounce
    (:data:`DEFINITIONS`).
    """
    if check_definition(definition) == "landing":
        return _landing_parts(df, resolution, resolved)[1]
    return _ratios(df, *_subset_masks(df, resolution, resolved))


def _ratios(df: pd.DataFrame, fm: np.ndarray, im: np.ndarray) -> dict[str, float]:
    nb, ni = int(fm.sum()), int(im.sum())
    dist = _col(df, "distance", float)[fm]
    back = int((dist < -DISTANCE_TIE).sum())
    down = int(_col(df, "plate_down", bool)[im].sum())
    return {"n_bounces": nb, "n_backward": back, "backward_fraction": back / nb if nb else math.nan,
            "n_impacts": ni, "n_down": down, "down_fraction": down / ni if ni else math.nan,
            "forward_fraction": float((dist > DISTANCE_TIE).sum()) / nb if nb else math.nan}


def subset_statistics(df: pd.DataFrame, resolution: Resolution = Resolution(),
                      resolved: bool = True, definition: str = "flight") -> dict[str, Any]:
    """One subset of :func:`bounce_statistics`: {quantity: summary, ratio: value} over resolved
    bounces (``resolved``) or every flight / impact, under ``definition``."""
    if df.attrs:  # pandas deep-copies attrs on every column access
        df = df.copy(deep=False)
        df.attrs = {}
    if check_definition(definition) == "landing":
        vals, rat = _landing_parts(df, resolution, resolved)
        return {**{q: summarize(vals[q]) for q in QUANTITIES}, **rat}
    fm, im = _subset_masks(df, resolution, resolved)
    vals = _values(df, fm, im)
    out: dict[str, Any] = {q: summarize(vals[q]) for q in QUANTITIES}
    out.update(_ratios(df, fm, im))
    return out


def bounce_statistics(df: pd.DataFrame, resolution: Resolution = Resolution(),
                      definition: str = "flight") -> dict[str, Any]:
    """Ranges, quantiles and medians of every quantity plus Table 3 ratios, resolved and all.

    Parameters
    ----------
    df : pandas.DataFrame
        An event table of any backend (:data:`bullet_salt.events.EVENT_SCHEMA`).
    resolution : Resolution, optional
        What the camera resolves (``min_flight_time`` [s], ``min_rise`` [m]): which flights are
        resolved bounces (module docstring, ``docs/conventions.md``).
    definition : {"flight", "landing"}, optional
        What counts as a bounce (:data:`DEFINITIONS`): one visible flight, or visible landing to
        visible landing (:func:`landing_bounces`).

    Returns
    -------
    dict
        ``{"definition": str, "resolution": {...}, "resolved": {...}, "all": {...}}``: per
        subset (:data:`SUBSETS`) a :func:`summarize` dict per quantity (:data:`QUANTITIES`, SI)
        and the Table 3 counts and ratios (:data:`RATIO_NAMES`).

    Raises
    ------
    bullet_salt.errors.InputError
        An unknown ``definition``.
    """
    check_definition(definition)
    return {"definition": definition, "resolution": asdict(resolution),
            **{s: subset_statistics(df, resolution, s == "resolved", definition) for s in SUBSETS}}


def ecdf(values: Any) -> dict[str, list[float]]:
    """Empirical CDF: sorted finite values x and F = i/n, i = 1..n."""
    v = np.sort(np.asarray(values, dtype=float)[np.isfinite(np.asarray(values, dtype=float))])
    return {"x": v.tolist(), "F": (np.arange(1, len(v) + 1) / max(len(v), 1)).tolist()}


def distributions(df: pd.DataFrame, resolution: Resolution = Resolution(),
                  definition: str = "flight") -> dict[str, dict[str, Any]]:
    """Empirical CDF of every quantity (incl. the impact-phase CDF of Fig. 5), resolved and all."""
    return {s: {q: ecdf(v) for q, v in quantity_values(df, resolution, s == "resolved", definition).items()}
            for s in SUBSETS}


# --- sampling spread over independent samples -------------------------------------------------

def split_samples(tables: pd.DataFrame | Sequence[pd.DataFrame], n_events: int | None = 200,
                  block: bool = False) -> list[pd.DataFrame]:
    """Independent samples: one per (table, particle), its first ``n_events`` events.

    With ``block`` True each particle is instead cut into consecutive blocks of ``n_events``
    events (an incomplete last block is dropped); blocks of one trajectory share its attractor
    and are only approximately independent. ``None`` keeps every event of the particle.
    """
    if isinstance(tables, pd.DataFrame):
        tables = [tables]
    out = []
    for df in tables:
        # pandas deep-copies attrs on every column access: samples carry none (25x faster)
        df = df.copy(deep=False)
        df.attrs = {}
        for _, g in df.groupby("particle", sort=True):
            g = g.reset_index(drop=True)
            if n_events is None:
                out.append(g)
            elif block:
                out.extend(g.iloc[i:i + n_events].reset_index(drop=True)
                           for i in range(0, len(g) - n_events + 1, n_events))
            else:
                out.append(g.iloc[:n_events].reset_index(drop=True))
    return out


def flatten(d: dict[str, Any], prefix: str = "") -> dict[str, float]:
    """Nested statistics dict -> {'resolved.height.median': value, ...}."""
    flat = {}
    for k, v in d.items():
        if isinstance(v, dict):
            flat.update(flatten(v, f"{prefix}{k}."))
        else:
            flat[f"{prefix}{k}"] = v
    return flat


def sample_table(samples: Iterable[pd.DataFrame], resolution: Resolution = Resolution(),
                 definition: str = "flight") -> pd.DataFrame:
    """One row per sample, one column per statistic (``resolved.height.median`` etc.)."""
    rows = []
    for s in samples:
        st = bounce_statistics(s, resolution, definition)
        st.pop("resolution")
        st.pop("definition")
        rows.append(flatten(st))
    return pd.DataFrame(rows)


def spread(per_sample: pd.DataFrame) -> dict[str, dict[str, float]]:
    """Mean, standard deviation (ddof=1), 5-95 % range and count of each column over samples."""
    out = {}
    for col in per_sample.columns:
        v = per_sample[col].to_numpy(dtype=float)
        v = v[np.isfinite(v)]
        if not len(v):
            out[col] = {"n": 0, "mean": math.nan, "std": math.nan, "q05": math.nan, "q95": math.nan}
            continue
        q05, q95 = np.quantile(v, [0.05, 0.95])
        out[col] = {"n": int(len(v)), "mean": float(v.mean()),
                    "std": float(v.std(ddof=1)) if len(v) > 1 else math.nan,
                    "q05": float(q05), "q95": float(q95)}
    return out


def sampling_spread(tables: pd.DataFrame | Sequence[pd.DataFrame], resolution: Resolution = Resolution(),
                    n_events: int | None = 200, block: bool = False, definition: str = "flight") -> dict[str, Any]:
    """Each statistic's mean and spread over independent ``n_events``-event samples.

    Returns {"n_samples", "n_events", "resolution", "definition", "stats": {column: {n, mean,
    std, q05, q95}}}.
    """
    samples = split_samples(tables, n_events, block)
    return {"n_samples": len(samples), "n_events": n_events, "resolution": asdict(resolution),
            "definition": check_definition(definition),
            "stats": spread(sample_table(samples, resolution, definition))}


# --- multiple attractors ----------------------------------------------------------------------

def gap_clusters(values: Any, min_gap: float = 0.5) -> np.ndarray:
    """1-D single-linkage clusters of log10(values): a new cluster starts at every gap > ``min_gap``.

    Labels 0, 1, ... in increasing value; non-finite or non-positive values (e.g. a sample
    with no flight) get label -1.
    """
    v = np.asarray(values, dtype=float)
    labels = np.full(len(v), -1, dtype=np.int64)
    ok = np.isfinite(v) & (v > 0)
    if not ok.any():
        return labels
    idx = np.flatnonzero(ok)
    lv = np.log10(v[idx])
    order = np.argsort(lv)
    jumps = np.r_[0, (np.diff(lv[order]) > min_gap).astype(np.int64)]
    labels[idx[order]] = np.cumsum(jumps)
    return labels


def attractors(tables: pd.DataFrame | Sequence[pd.DataFrame], resolution: Resolution = Resolution(),
               n_events: int | None = 200, feature: str = "flight_time", min_gap: float = 0.5,
               block: bool = False, statistic: str = "mean", definition: str = "flight") -> dict[str, Any]:
    """Detect distinct long-time states among independent samples and report each separately.

    Each sample is characterised by the mean (``statistic``) of ``feature`` (``flight_time`` or
    ``rise``) over all its flights; samples are clustered on a log10 scale by
    :func:`gap_clusters` with a default gap of 0.5 decade (factor 3.2). Measured with the
    reference backend (30 seeds x 200 events each of paper particles A, B, C) the log10 mean
    flight time scatters by <= 0.053 decade (std) with no gap above 0.044 decade within one
    state. The median over all flights is a poor feature: when chatter makes up about half of
    the flights it jumps between the chatter and bounce populations (gaps up to 0.50 decade for C).
    Returns {"feature", "statistic", "min_gap", "n_samples", "clusters": [{"label", "share", "n",
    "feature_min", "feature_max", "spread": sampling spread within the cluster}]}.
    Label -1 collects samples without any flight (locked onto the plate). The clustering
    feature is always over every *flight* (a property of the state, not of what a camera calls
    a bounce); ``definition`` applies to each cluster's spread.
    """
    check_definition(definition)
    if feature not in ("flight_time", "rise"):
        raise InputError(f"feature must be 'flight_time' or 'rise' (positive), got {feature!r}")
    if statistic not in ("mean", "median"):
        raise InputError(f"statistic must be 'mean' or 'median', got {statistic!r}")
    reduce = np.mean if statistic == "mean" else np.median
    samples = split_samples(tables, n_events, block)
    feats = np.array([reduce(quantity_values(s, resolution, False)[feature])
                      if flight_mask(s).any() else math.nan for s in samples])
    labels = gap_clusters(feats, min_gap)
    clusters = []
    for lab in sorted(set(labels.tolist())):
        sel = [s for s, l in zip(samples, labels) if l == lab]
        f = feats[labels == lab]
        clusters.append({
            "label": int(lab), "n": len(sel), "share": len(sel) / len(samples),
            "feature_min": float(np.nanmin(f)) if np.isfinite(f).any() else math.nan,
            "feature_max": float(np.nanmax(f)) if np.isfinite(f).any() else math.nan,
            "spread": spread(sample_table(sel, resolution, definition)),
        })
    return {"feature": feature, "statistic": statistic, "min_gap": min_gap, "n_samples": len(samples),
            "definition": definition, "clusters": clusters}


# --- exact recurrences ------------------------------------------------------------------------

def __getattr__(name: str) -> Any:
    """``stats.recurrence`` moved up a layer (issue 21): it re-runs the exact reference, which the
    analysis of a table does not; a clear error instead of a silent detection-only result."""
    if name == "recurrence":
        raise AttributeError("bullet_salt.stats.recurrence moved to bullet_salt.recurrence.recurrence "
                             "(its kick test re-runs the reference); detection alone: "
                             "bullet_salt.periods.find_periods")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
