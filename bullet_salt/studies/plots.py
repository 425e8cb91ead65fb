"""Figure pieces the studies share (``bullet-salt rotation`` and ``bullet-salt assumptions``)."""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..io import pyplot

__all__ = ["Series", "ratio_bars"]

#: one bar series: (legend label, hatch, particle -> (ratios, standard errors) per quantity)
Series = tuple[str, str, Callable[[str], tuple[Sequence[float], Sequence[float]]]]


def ratio_bars(path: Path, particles: Sequence[str], labels: Sequence[str], series: Sequence[Series],
               ylabel: str) -> None:
    """One panel per particle: for each quantity (``labels``) a bar per series with ±1 s.e.,
    the ratio 1 marked; written to ``path`` (PNG, 120 dpi)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(particles), figsize=(4 * len(particles), 4), sharey=True, squeeze=False)
    x = np.arange(len(labels))
    width = 0.8 / len(series)
    for ax, p in zip(axes[0], particles):
        for j, (name, hatch, ratios) in enumerate(series):
            vals, errs = ratios(p)
            ax.bar(x + (j - (len(series) - 1) / 2) * width, vals, width, yerr=errs, capsize=2, label=name,
                   hatch=hatch, color=f"C{j}")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_xticks(x, labels, rotation=35, ha="right", fontsize=7)
        ax.set_title(f"particle {p}")
    axes[0][0].set_ylabel(ylabel)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
