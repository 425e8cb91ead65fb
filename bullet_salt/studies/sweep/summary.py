"""A task's table -> its summary row: transport velocity, simulated time, the resolved paper
statistics, the recurrence flags (from the event table, or from a streamed task's statistics and
tails)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from ...recurrence import recurrence, recurrence_of_rows
from ...stats import Resolution, flatten, subset_statistics

__all__ = ["recurrence_row", "statistics_columns", "summary_from_statistics", "summary_row"]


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
    """The task's recurrence flags (:func:`bullet_salt.recurrence.recurrence` of the table with ``attrs``):
    ``periodic`` (some particle repeats exactly), ``period_events``, ``period_cycles`` (most
    common period; None if not periodic), ``robust`` (None: not periodic or not tested),
    ``n_periodic``, ``n_fragile`` (particles), ``knife_edge`` (1.0 when a periodic particle
    is fragile: its statistics are those of one round-off-selected segment, else 0.0),
    ``lock_robust`` (the orbit survives the reference's lock_velocity × 0.1 and × 10; None: not
    tested), ``n_lock_fragile`` and ``tolerance_fragile`` (1.0 when a periodic particle's orbit
    does not survive that change, else 0.0). A
    streamed task (``store`` other than "events") passes its tails, {particle id: raw rows of
    its last :data:`bullet_salt.stream.TAIL_ROWS` events}
    (:func:`bullet_salt.recurrence.recurrence_of_rows`: the same flags as the tail table's,
    no table built) and ``releases``, its last release rows: periods up to half the tail are
    found in the tail, longer ones from a release state that repeats bit for bit."""
    if isinstance(df, dict):
        r = recurrence_of_rows(df, attrs, releases=releases)
    else:
        table = df.copy(deep=False)
        table.attrs = attrs
        r = recurrence(table)
    return {"periodic": r.periodic, "period_events": r.period_events, "period_cycles": r.period_cycles,
            "robust": r.robust, "n_periodic": r.n_periodic, "n_fragile": r.n_fragile,
            "knife_edge": float(r.n_fragile > 0), "lock_robust": r.lock_robust,
            "n_lock_fragile": r.n_lock_fragile, "tolerance_fragile": float(r.n_lock_fragile > 0)}
