"""Simulated samples: the reference runs ``n_samples`` seeded particles (common random numbers);
each particle's first ``n_bounces`` resolved bounces form one sample, like the paper's 200
bounces, and every target's statistic is computed per sample (:func:`evaluate`)."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import pandas as pd

from ... import stats, theory
from ...params import Scene
from ...simulate import simulate
from .settings import FitSettings
from .targets import FIG7_PLATE_VELOCITY, Target, check_height_reference

__all__ = ["MAX_EVENTS", "first_resolved", "sample_values", "simulate_samples", "evaluate"]

#: Largest number of events simulated per particle while looking for n_bounces resolved bounces.
MAX_EVENTS = 20000


def first_resolved(g: pd.DataFrame, n: int, resolution: stats.Resolution,
                   definition: str = "flight") -> pd.DataFrame:
    """Rows of one particle up to the start of its ``n``-th resolved bounce (all rows if fewer).

    ``definition="landing"``: up to the visible landing that closes its ``n``-th bounce
    (:func:`bullet_salt.stats.landing_keep_mask`). ``g`` may also be a :class:`_Rows` view
    (the result is then one too).
    """
    if stats.check_definition(definition) == "landing":
        keep = stats.landing_keep_mask(g, n, resolution)
        return g.take(keep) if isinstance(g, _Rows) else g[keep]
    rm = stats.resolved_mask(g, resolution)
    before = np.cumsum(rm) - rm
    keep = int(np.searchsorted(before, n, side="left"))
    return g.head(keep) if isinstance(g, _Rows) else g.iloc[:keep]


class _Rows(dict):
    """One particle's rows as {column: ndarray} views of a table's columns (``len`` = rows):
    what the statistics' selections read (``bullet_salt.stats._col``), without pandas'
    per-access cost, which was most of a calibration's time (same values, bit for bit)."""

    def __init__(self, cols: dict[str, np.ndarray], n: int):
        super().__init__(cols)
        self.n = n

    def __len__(self) -> int:
        return self.n

    def take(self, mask: np.ndarray) -> "_Rows":
        return _Rows({c: v[mask] for c, v in self.items()}, int(np.count_nonzero(mask)))

    def head(self, k: int) -> "_Rows":
        return _Rows({c: v[:k] for c, v in self.items()}, min(k, self.n))


#: the columns the per-sample statistics read
_SAMPLE_COLUMNS = ("particle", "kind", "t", "x", "y", "contact", "flight_time", "rise", "height",
                   "distance", "mean_vx", "vx_out", "vy_in", "phase", "plate_down")


def _particle_rows(df: pd.DataFrame) -> list[_Rows]:
    """The rows of each particle in ascending particle order, in table order within a particle
    (as ``df.groupby("particle", sort=True)``), as :class:`_Rows` views."""
    df = df.copy(deep=False)
    df.attrs = {}  # pandas deep-copies attrs on every column access: slow with the run record
    pid = df["particle"].to_numpy()
    order = np.argsort(pid, kind="stable")
    sorted_ = bool((order == np.arange(len(pid))).all())
    cols = {c: df[c].to_numpy() for c in _SAMPLE_COLUMNS}
    if not sorted_:
        cols = {c: v[order] for c, v in cols.items()}
    p = cols["particle"]
    cuts = np.flatnonzero(p[1:] != p[:-1]) + 1
    bounds = np.r_[0, cuts, len(p)] if len(p) else np.zeros(1, dtype=np.int64)
    return [_Rows({c: v[a:b] for c, v in cols.items()}, int(b - a)) for a, b in zip(bounds[:-1], bounds[1:])]


def _statistic(t: Target, vals: dict[str, np.ndarray], rat: dict[str, float], scene: Scene) -> float:
    if t.statistic in ("backward_fraction", "down_fraction"):
        return float(rat[t.statistic])
    v = vals[t.quantity]
    if not len(v):
        return math.nan
    if t.statistic == "median":
        return float(np.median(v))
    if t.statistic == "min":
        return float(v.min())
    if t.statistic == "max":
        return float(v.max())
    if t.statistic == "quantile":
        if np.isfinite(v).all():          # np.quantile's value bit for bit, without its per-call cost
            return stats.linear_quantiles(np.sort(v), (t.q,))[0]
        return float(np.quantile(v, t.q))
    if t.statistic == "gap_fraction":
        return float(np.mean((v < t.window[0]) | (v > t.window[1])))
    # fig7_threshold: Eq. (11.1) threshold at the sample's median incident speed
    p = scene.particle
    vy1 = -float(np.median(v))
    return theory.backward_threshold(FIG7_PLATE_VELOCITY, FIG7_PLATE_VELOCITY, vy1, p.restitution, p.friction)


def sample_values(df: pd.DataFrame, targets: Sequence[Target], scene: Scene,
                  resolution: stats.Resolution = stats.Resolution(), definition: str = "flight",
                  height_reference: str = "height") -> np.ndarray:
    """Statistic of every target in every sample: array (n_samples, n_targets).

    A sample is one particle of ``df``, cut to its first ``target.n_bounces`` resolved bounces
    (bounces of ``definition``). ``height_reference``: the quantity a ``height`` target is
    compared with, ``"height"`` (above the oscillation centre) or ``"rise"`` (above the launch
    or landing point); see :data:`HEIGHT_REFERENCES`.
    """
    check_height_reference(height_reference)
    sizes = sorted({t.n_bounces for t in targets})
    out = []
    for g in _particle_rows(df):
        per_size = {}
        for n in sizes:
            s = first_resolved(g, n, resolution, definition)
            vals = stats.quantity_values(s, resolution, True, definition)
            rat = stats.ratios(s, resolution, True, definition)
            if height_reference == "rise":
                vals = {**vals, "height": vals["rise"]}
            per_size[n] = (vals, rat)
        out.append([_statistic(t, *per_size[t.n_bounces], scene) for t in targets])
    return np.array(out, dtype=float).reshape(-1, len(targets))


def simulate_samples(scene: Scene, n_samples: int, seed: int, n_bounces: int,
                     resolution: stats.Resolution, n_events: int = 400,
                     definition: str = "flight") -> pd.DataFrame:
    """Reference run of ``n_samples`` seeded particles, long enough for ``n_bounces`` resolved bounces each.

    Starts with ``n_events`` events per particle and re-runs longer (up to :data:`MAX_EVENTS`)
    while a particle that is still flying has fewer resolved bounces (bounces of ``definition``);
    the first events of a run do not depend on its length, so this keeps common random numbers.
    """
    landing = stats.check_definition(definition) == "landing"
    while True:
        df = simulate(scene, "reference", n_bounces=n_events, n_particles=n_samples, seed=seed)
        if landing:
            rm = np.zeros(len(df), dtype=bool)
            rm[stats.landing_bounces(df, resolution, True)["start"]] = True
        else:
            rm = stats.resolved_mask(df, resolution)
        counts = pd.Series(rm).groupby(df["particle"].to_numpy()).sum()
        rows = df.groupby("particle").size()
        short = (counts < n_bounces) & (rows >= n_events)
        if not short.any() or n_events >= MAX_EVENTS:
            return df
        worst = max(int(counts[short].min()), 1)
        n_events = min(MAX_EVENTS, int(n_events * min(4.0, 1.3 * n_bounces / worst)) + 1)


def evaluate(scene: Scene, targets: Sequence[Target], settings: FitSettings,
             seed: int | None = None) -> dict[str, np.ndarray]:
    """Every target's statistic per sample at ``scene`` (common random numbers) and its mean and std."""
    seed = settings.seed if seed is None else seed
    n_needed = max(t.n_bounces for t in targets)
    df = simulate_samples(scene, settings.n_samples, seed, n_needed, settings.resolution,
                          definition=settings.definition)
    vals = sample_values(df, targets, scene, settings.resolution, settings.definition, settings.height_reference)
    ok = np.isfinite(vals)
    n = ok.sum(axis=0)
    mean = np.array([vals[ok[:, j], j].mean() if n[j] else np.nan for j in range(len(targets))])
    std = np.array([vals[ok[:, j], j].std(ddof=1) if n[j] > 1 else np.nan for j in range(len(targets))])
    return {"mean": mean, "std": std, "n": n, "values": vals}
