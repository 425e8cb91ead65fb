"""Parameter maps: a grid's points × backend (seed means and spreads of the map quantities,
:func:`map_table`), their heat maps or curves (:func:`plot_map`), and the results a sweep
writes (:func:`write_results`: summary.csv/.parquet, maps.csv, plots/<grid>.png)."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ...io import atomic_write
from ...stats import key as stat_key
from .spec import Sweep
from .store import summary_table
from ...io import pyplot

__all__ = ["MAP_QUANTITIES", "map_table", "plot_map", "write_results"]

#: Summary columns plotted for each 2-D map: column -> (label, scale to plot units).
MAP_QUANTITIES = {"transport_velocity": ("transport velocity [mm/s]", 1e3),
                  stat_key("resolved", "backward_fraction"): ("N_back / N_total (resolved)", 1.0),
                  stat_key("resolved", "height", "median"): ("median height [mm] (resolved)", 1e3)}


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
    for flag in FLAGS:  # share of the point's seeds on a fragile exact recurrence
        if flag in sub:
            agg[f"{flag}.mean"] = sub.groupby(keys, sort=True)[flag].mean()
    agg = agg.reset_index().rename(columns={f"axis:{a}": a for a in axes})
    agg.insert(0, "grid", grid)
    return agg


#: per-task flags averaged over a point's seeds and marked on the maps: a fragile exact
#: recurrence (kicks of 1e-12 change the orbit: red ×) and an orbit that a changed lock_velocity
#: of the reference leaves (orange +)
FLAGS = ("knife_edge", "tolerance_fragile")
_MARKS = {"knife_edge": ("x", "×", "red", "knife-edge (fragile recurrence)"),
          "tolerance_fragile": ("+", "+", "darkorange", "orbit moves with lock_velocity")}


def _tick(v: Any) -> str:
    """An axis value as a tick label (numbers to 3 digits; strings such as drag laws as they are)."""
    return v if isinstance(v, str) else f"{v:.3g}"


def plot_map(maps: pd.DataFrame, grid: str, axes: list[str], path: Path) -> None:
    """Heat maps (2 axes) or curves (1 axis) of the seed-mean map quantities, one row per backend;
    points where some seed sits on a fragile exact recurrence (``knife_edge.mean`` > 0) are
    marked with a red ×, points whose orbit moves with the reference's lock_velocity
    (``tolerance_fragile.mean`` > 0) with an orange +."""
    plt = pyplot()
    backends = list(dict.fromkeys(maps["backend"]))
    nq = len(MAP_QUANTITIES)
    fig, axs = plt.subplots(len(backends), nq, figsize=(4.6 * nq, 3.8 * len(backends)), squeeze=False)
    for i, b in enumerate(backends):
        m = maps[maps["backend"] == b]
        for j, (q, (label, scale)) in enumerate(MAP_QUANTITIES.items()):
            ax = axs[i][j]
            marks = {f: m[f"{f}.mean"].fillna(0).to_numpy() > 0 for f in FLAGS if f"{f}.mean" in m}
            if len(axes) == 1:
                ax.errorbar(m[axes[0]], m[f"{q}.mean"] * scale, yerr=m[f"{q}.std"].fillna(0) * scale, marker="o")
                for f, on in marks.items():
                    if on.any():
                        sym, _txt, colour, text = _MARKS[f]
                        ax.plot(m[axes[0]][on], m[f"{q}.mean"][on] * scale, sym, color=colour, ms=10,
                                label=text)
                if any(on.any() for on in marks.values()):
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
                for k, (f, on) in enumerate(marks.items()):
                    if on.any():
                        _sym, txt, colour, _text = _MARKS[f]
                        kp = m.pivot_table(index=axes[1], columns=axes[0], values=f"{f}.mean").to_numpy()
                        for yi, xi in zip(*np.nonzero(np.nan_to_num(kp) > 0)):
                            ax.text(xi + 0.25 * k, yi, txt, color=colour, ha="center", va="center",
                                    fontsize=12)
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
