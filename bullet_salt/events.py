"""The impact-event table: the one contract between backends and everything downstream.

One row per event of one particle. An event is an ``"impact"`` (the particle hits the plate)
or a ``"release"`` (a particle resting or sliding on the plate leaves it because the normal
force reaches zero). The flight columns describe the interval that starts at the event and
ends at the particle's next event; ``contact`` says that this interval is spent in contact
with the plate (after an inelastic collapse) rather than in free flight. The last event of a
particle keeps its row with NaN in the flight columns.

All columns are SI (m, s, m/s, rad). Statistics, theory, figures and reports read only this
table, never a backend.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["EVENT_SCHEMA", "DISTANCE_TIE", "EVENT_COLUMNS", "BED_SCHEMA", "KINDS", "bed_state",
           "paper_phase", "plate_phase", "build_table", "TABLE_BYTES_PER_EVENT", "ROW_COLUMNS",
           "table_rows", "check_table"]

#: column -> (dtype, unit, meaning). The single place where the schema is defined.
EVENT_SCHEMA: dict[str, tuple[str, str, str]] = {
    "particle": ("int64", "-", "particle index in the batch, from 0"),
    "bounce": ("int64", "-", "event index per particle, from 0 (after the skipped transient)"),
    "kind": ("object", "-", "'impact' or 'release'"),
    "t": ("float64", "s", "time of the event"),
    "phase": ("float64", "rad", "plate phase (ωt + phase) mod 2π, in [0, 2π)"),
    "x": ("float64", "m", "particle x (tangential) at the event"),
    "y": ("float64", "m", "particle y (normal, contact point, from the oscillation centre)"),
    "vx_in": ("float64", "m/s", "particle x velocity just before the event"),
    "vy_in": ("float64", "m/s", "particle y velocity just before the event"),
    "vx_out": ("float64", "m/s", "particle x velocity just after the event"),
    "vy_out": ("float64", "m/s", "particle y velocity just after the event"),
    "vsx": ("float64", "m/s", "plate x velocity at the event"),
    "vsy": ("float64", "m/s", "plate y velocity at the event"),
    "plate_down": ("bool", "-", "vsy < 0: the plate moves downward at the event"),
    "contact": ("bool", "-", "the interval after this event is spent in contact with the plate"),
    "flight_time": ("float64", "s", "time to the next event"),
    "height": ("float64", "m", "highest particle y until the next event (from the oscillation centre)"),
    "rise": ("float64", "m", "height - y"),
    "distance": ("float64", "m", "x at the next event - x here"),
    "mean_vx": ("float64", "m/s", "distance / flight_time"),
    "backward": ("bool", "-", "distance < -DISTANCE_TIE (10 pm)"),
}
#: Bounces with |distance| <= this are neither backward nor forward [m]: a floor for round-off,
#: far below any camera. PyBullet's x carries round-off of about 5e-9 of its length unit L:
#: under a purely normal vibration (ax = 0) its distances reach 1.6e-13 m at 280 Hz and
#: 1.3e-12 m at 100 Hz instead of 0, which counted half of all bounces as backward. 10 pm covers
#: L up to about 2 mm and leaves the exact reference's tables of paper particles A and B
#: nearly untouched: 8 and 51 of 80 000 flights, none of them resolved bounces.
DISTANCE_TIE = 1e-11
EVENT_COLUMNS: tuple[str, ...] = tuple(EVENT_SCHEMA)
#: optional columns (column -> (dtype, unit, meaning)), present only when a run models them;
#: every statistic reads the :data:`EVENT_SCHEMA` columns only, so tables with them are read
#: unchanged. Spin: the rotating sphere (docs/rotation.md) and every grain that is not a sphere
#: (docs/grains.md), which also has its orientation and the contact point in its own frame
#: (NaN on release rows).
OPTIONAL_SCHEMA: dict[str, tuple[str, str, str]] = {
    "spin_in": ("float64", "rad/s", "angular velocity just before the event, clockwise positive"),
    "spin_out": ("float64", "rad/s", "angular velocity just after the event, clockwise positive"),
    "angle": ("float64", "rad", "grain orientation about the cross axis at the event, clockwise "
              "positive, in [-π, π) (0: the grain frame's x along the plate)"),
    "px_body": ("float64", "m", "contact point (impulse-weighted mean) in the grain frame, x_g"),
    "py_body": ("float64", "m", "contact point (impulse-weighted mean) in the grain frame, y_g"),
}
#: the columns a bed's table adds (``Scene.bed``; docs/beds.md): one row per plate event of one
#: grain, ``particle`` is the grain's index and ``grain`` repeats it (the mark of a bed's table)
BED_SCHEMA: dict[str, tuple[str, str, str]] = {
    "grain": ("int64", "-", "grain index in the bed, from 0 (= particle)"),
    "loaded": ("bool", "-", "other grains or a side wall also pushed the grain in the impact's step "
                            "(its rebound is not the plate's alone)"),
}
KINDS = ("impact", "release")


def bed_state(df: pd.DataFrame) -> pd.DataFrame:
    """The bed's state over time of a bed's table (``attrs["bed"]["state"]``, SI; columns
    :data:`bullet_salt.backends.stepping.STATE_COLUMNS`, docs/beds.md): one row per sample
    (every ``Bed.sample_interval``). Stored in the attrs as JSON-ready columns so that the
    table's Parquet files and sweeps carry it; raises ValueError for a table without a bed."""
    bed = (df.attrs or {}).get("bed")
    if not bed or "state" not in bed:
        raise ValueError("not a bed's table: attrs['bed']['state'] is missing (Scene.bed was None?)")
    return pd.DataFrame(bed["state"])


def paper_phase(theta: Any) -> Any:
    """Paper phase φ of Section 3.3 from the table's plate phase θ of Eq. (2):
    φ = (θ + π) mod 2π [rad] (docs/conventions.md; every figure uses φ)."""
    return np.mod(np.asarray(theta, dtype=float) + math.pi, 2.0 * math.pi)


def plate_phase(phi: Any) -> Any:
    """Inverse of :func:`paper_phase`: θ = (φ - π) mod 2π [rad]."""
    return np.mod(np.asarray(phi, dtype=float) - math.pi, 2.0 * math.pi)


def build_table(data: dict[str, np.ndarray], attrs: dict[str, Any]) -> pd.DataFrame:
    """Assemble an event table from per-event arrays.

    ``data`` needs ``particle, kind_code (0 impact, 1 release), t, phase, x, y, vx_in, vy_in,
    vx_out, vy_out, vsx, vsy, contact`` sorted by (particle, t). Derived columns (``bounce``,
    ``plate_down``, the flight columns from the next event, and ``height`` via ``data['height']``,
    the maximum y until the next event) are computed here so every backend derives them the
    same way.
    """
    n = len(data["t"])
    particle = np.asarray(data["particle"], dtype=np.int64)
    t = np.asarray(data["t"], dtype=np.float64)
    x = np.asarray(data["x"], dtype=np.float64)
    y = np.asarray(data["y"], dtype=np.float64)
    same_next = np.zeros(n, dtype=bool)
    if n > 1:
        same_next[:-1] = particle[1:] == particle[:-1]
    nxt = np.minimum(np.arange(n) + 1, max(n - 1, 0))
    with np.errstate(invalid="ignore", divide="ignore"):   # non-finite rows are counted later
        flight_time = np.where(same_next, t[nxt] - t, np.nan) if n else np.empty(0)
        distance = np.where(same_next, x[nxt] - x, np.nan) if n else np.empty(0)
        height = np.where(same_next, np.asarray(data["height"], dtype=np.float64), np.nan)
        mean_vx = distance / flight_time
    bounce = np.zeros(n, dtype=np.int64)
    if n:
        starts = np.r_[True, particle[1:] != particle[:-1]]
        idx = np.arange(n)
        bounce = idx - np.maximum.accumulate(np.where(starts, idx, 0))
    kinds = np.array(KINDS, dtype=object)[np.asarray(data["kind_code"], dtype=np.int64)]
    vsy = np.asarray(data["vsy"], dtype=np.float64)
    df = pd.DataFrame({
        "particle": particle,
        "bounce": bounce,
        "kind": pd.Series(kinds, dtype=object),
        "t": t,
        "phase": np.asarray(data["phase"], dtype=np.float64),
        "x": x,
        "y": y,
        "vx_in": np.asarray(data["vx_in"], dtype=np.float64),
        "vy_in": np.asarray(data["vy_in"], dtype=np.float64),
        "vx_out": np.asarray(data["vx_out"], dtype=np.float64),
        "vy_out": np.asarray(data["vy_out"], dtype=np.float64),
        "vsx": np.asarray(data["vsx"], dtype=np.float64),
        "vsy": vsy,
        "plate_down": vsy < 0.0,
        "contact": np.asarray(data["contact"], dtype=bool),
        "flight_time": flight_time,
        "height": height,
        "rise": height - y,
        "distance": distance,
        "mean_vx": mean_vx,
        "backward": np.nan_to_num(distance, nan=0.0) < -DISTANCE_TIE,
    })
    df.attrs.update(attrs)
    return df


#: peak resident memory per event of building an event table in one call [bytes]: a backend's
#: rows (e.g. the reference kernel's 15 float64), their concatenation and the 21-column
#: DataFrame (measured on the reference: the finished table holds about 225 B per event, its
#: construction peaks near 500)
TABLE_BYTES_PER_EVENT = 500

#: the per-event columns a backend gives :func:`build_table`, as the float64 rows of one
#: particle (the reference kernel's output layout; kind_code 0 impact / 1 release, contact
#: 1.0 / 0.0, height [m] the highest y until the next event)
ROW_COLUMNS = ("kind_code", "t", "phase", "x", "y", "vx_in", "vy_in", "vx_out", "vy_out", "vsx",
               "vsy", "contact", "height")


def table_rows(df: pd.DataFrame, n_particles: int) -> list[np.ndarray]:
    """The inverse of :func:`build_table` for the streaming statistics: per particle
    0..n_particles-1, its events as float64 rows [m, len(ROW_COLUMNS)] in time order (m = 0
    for a particle without events); a rotating sphere's ``spin_in``, ``spin_out`` follow as
    two more columns."""
    extra = [c for c in ("spin_in", "spin_out") if c in df.columns]
    arr = np.empty((len(df), len(ROW_COLUMNS) + len(extra)))
    arr[:, 0] = (df["kind"].to_numpy() == "release").astype(np.float64)
    for j, col in enumerate(ROW_COLUMNS[1:] + tuple(extra), start=1):
        arr[:, j] = df[col].to_numpy(dtype=np.float64)
    pid = df["particle"].to_numpy()
    cuts = np.searchsorted(pid, np.arange(n_particles + 1))
    return [arr[cuts[i]:cuts[i + 1]] for i in range(n_particles)]


def check_table(df: pd.DataFrame) -> None:
    """Raise ``ValueError`` if ``df`` does not follow :data:`EVENT_SCHEMA` (columns, dtypes, ranges)."""
    missing = [c for c in EVENT_COLUMNS if c not in df.columns]
    if missing:
        raise ValueError(f"event table lacks columns {missing}")
    for col, (dtype, _, _) in EVENT_SCHEMA.items():
        if str(df[col].dtype) != dtype:
            raise ValueError(f"event table column {col!r} has dtype {df[col].dtype}, expected {dtype}")
    for col, (dtype, _, _) in OPTIONAL_SCHEMA.items():
        if col in df.columns and str(df[col].dtype) != dtype:
            raise ValueError(f"event table column {col!r} has dtype {df[col].dtype}, expected {dtype}")
    if not df["kind"].isin(KINDS).all():
        raise ValueError("event table column 'kind' has values other than 'impact'/'release'")
    ph = df["phase"].to_numpy()
    if len(ph) and not ((ph >= 0.0) & (ph < 2 * np.pi)).all():
        raise ValueError("event table column 'phase' outside [0, 2π)")
    for col in ("t", "x", "y", "vx_in", "vy_in", "vx_out", "vy_out", "vsx", "vsy"):
        if not np.isfinite(df[col].to_numpy()).all():
            raise ValueError(f"event table column {col!r} has non-finite values")
    for p, g in df.groupby("particle", sort=False):
        if not (np.diff(g["t"].to_numpy()) >= 0).all():
            raise ValueError(f"event table: times of particle {p} are not sorted")
        if not (g["bounce"].to_numpy() == np.arange(len(g))).all():
            raise ValueError(f"event table: bounce numbers of particle {p} are not 0..n-1")
        last = g.iloc[-1]
        if np.isfinite(last["flight_time"]):
            raise ValueError(f"event table: last event of particle {p} must have NaN flight columns")
