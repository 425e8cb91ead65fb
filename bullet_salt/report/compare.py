"""Comparisons of a study: KS distances of each engine against the reference with the
reference's own noise floor, and every number the paper reports (paper, reference, engines)."""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from ..stats import DEFINITIONS, key, spread_of
from ..theory import backward_threshold, fig7_analysis
from .paper import FIG7_THRESHOLD, FIG7_VS, PAPER, QUANTITIES, REPORTED
from .record import Study

__all__ = ["ks_distances", "ks_table", "reported_numbers", "reported_by_definition", "phase_gap",
           "fig7_data"]


#: the reference statistic the Fig. 7 threshold is derived from
_MEDIAN_INCIDENT = key("resolved", "incident_vy", "median")


def ks_distances(engine: Mapping[str, np.ndarray], ref_groups: Sequence[Mapping[str, np.ndarray]],
                 quantity: str, backend: str = "bullet") -> dict[str, Any]:
    """KS distance of an engine's sample to each reference group (median reported) and the
    noise floor.

    The noise floor is the KS distance between disjoint pairs of reference groups (group 2i vs
    2i+1), each shaped like the engine's sample; ``exceeds_noise`` is True when the median
    engine-reference distance is above the 95 % quantile of the noise distances. Keys name the
    engine: ``n_<backend>``, ``ks_<backend>_reference``, ``ks_<backend>_reference_range``.
    """
    # lazy: scipy.stats is slow to import (docs/architecture.md, Imports)
    from scipy.stats import ks_2samp
    b = np.asarray(engine[quantity], dtype=float)
    b = b[np.isfinite(b)]
    gs = [np.asarray(g[quantity], dtype=float) for g in ref_groups]
    gs = [g[np.isfinite(g)] for g in gs]
    d_b = [ks_2samp(b, g, method="asymp").statistic for g in gs if len(g) and len(b)]
    noise = [ks_2samp(gs[2 * i], gs[2 * i + 1], method="asymp").statistic for i in range(len(gs) // 2)
             if len(gs[2 * i]) and len(gs[2 * i + 1])]
    q95 = float(np.quantile(noise, 0.95)) if noise else math.nan
    med = float(np.median(d_b)) if d_b else math.nan
    return {"backend": backend, "quantity": quantity, f"n_{backend}": int(len(b)),
            "n_reference_group": int(np.median([len(g) for g in gs])),
            "n_groups": len(gs), f"ks_{backend}_reference": med,
            f"ks_{backend}_reference_range": [float(min(d_b)), float(max(d_b))] if d_b else [math.nan, math.nan],
            "noise_median": float(np.median(noise)) if noise else math.nan, "noise_q95": q95,
            "noise_max": float(max(noise)) if noise else math.nan, "n_noise_pairs": len(noise),
            "exceeds_noise": bool(med > q95) if d_b and noise else None}


def ks_table(study: Study) -> list[dict[str, Any]]:
    """KS rows for every particle, engine and quantity (resolved bounces / impacts)."""
    rows = []
    for name, p in study.particles.items():
        ref_groups = p["reference"].groups
        for engine in study.engines:
            values = {q: p[engine].pooled(q) for q in QUANTITIES}
            for q in QUANTITIES:
                rows.append({"particle": name, **ks_distances(values, ref_groups, q, engine)})
    return rows


def _threshold_spread(s: Mapping[str, float], scene) -> dict[str, float]:
    """Fig. 7 threshold from the per-sample spread of the median |v_py1| (the threshold is
    linear and increasing in it: Δ = μ(1+e)(v_sy + |v_py1|))."""
    e, mu = scene.particle.restitution, scene.particle.friction

    def f(v: float) -> float:
        return backward_threshold(FIG7_VS, FIG7_VS, -v, e, mu) if math.isfinite(v) else math.nan

    return {"n": s["n"], "mean": f(s["mean"]), "std": mu * (1 + e) * s["std"], "q05": f(s["q05"]), "q95": f(s["q95"])}


def reported_numbers(study: Study) -> list[dict[str, Any]]:
    """One row per number the paper's text reports and particle: paper, reference and each
    engine (mean, std, 5-95 % over samples, under the backend's name), ``z_<engine>_reference``
    = (engine - reference) / standard error of the difference of means, and whether the
    paper's value lies in the reference's 5-95 % sample band."""
    rows = []
    for name, p in study.particles.items():
        scene = study.scenes[name]
        for item in REPORTED:
            vals = {}
            for backend in study.backends:
                spread = p[backend].spread
                if item.key == FIG7_THRESHOLD:
                    vals[backend] = _threshold_spread(spread_of(spread, _MEDIAN_INCIDENT), scene)
                else:
                    vals[backend] = spread_of(spread, item.key)
            r = vals["reference"]
            paper = item.paper_value(name)
            inband = None if paper is None or not math.isfinite(r["q05"]) else bool(r["q05"] <= paper <= r["q95"])
            row = {"particle": name, "figure": item.figure, "statistic": item.label, "key": item.key,
                   "unit": item.unit, "scale": item.scale, "paper": paper, **vals}
            for engine in study.engines:
                b = vals[engine]
                se = math.sqrt((r["std"] ** 2 / r["n"] if r["n"] > 1 else math.nan)
                               + (b["std"] ** 2 / b["n"] if b["n"] > 1 else math.nan))
                row[f"z_{engine}_reference"] = (b["mean"] - r["mean"]) / se if se > 0 else math.nan
            row["paper_in_reference_band"] = inband
            rows.append(row)
    return rows


def reported_by_definition(study: Study) -> list[dict[str, Any]]:
    """One row per particle and reported number: the paper's value against the reference under
    every bounce definition (mean, std, 5-95 % over samples, z = (mean - paper)/std of one sample,
    and whether the paper's value lies in the 5-95 % band); empty without
    ``Analysis.spread_by_definition``."""
    rows = []
    for name, p in study.particles.items():
        by = p["reference"].spread_by_definition
        if not by:
            continue
        scene = study.scenes[name]
        for item in REPORTED:
            paper = item.paper_value(name)
            row = {"particle": name, "figure": item.figure, "statistic": item.label, "key": item.key,
                   "unit": item.unit, "scale": item.scale, "paper": paper}
            for d in DEFINITIONS:
                if item.key == FIG7_THRESHOLD:
                    s = _threshold_spread(spread_of(by[d], _MEDIAN_INCIDENT), scene)
                else:
                    s = spread_of(by[d], item.key)
                z = ((s["mean"] - paper) / s["std"] if paper is not None and s["n"] > 1 and s["std"] > 0
                     else math.nan)
                inband = (None if paper is None or not math.isfinite(s["q05"])
                          else bool(s["q05"] <= paper <= s["q95"]))
                row[d] = {**s, "z_paper": z, "paper_in_band": inband}
            rows.append(row)
    return rows


def phase_gap(study: Study) -> list[dict[str, Any]]:
    """Share of each backend's resolved impacts in the phase gap Fig. 5's text reports for C
    (none in 0-3π/4 and 7π/4-2π, i.e. outside ``PAPER["phase"]["C"]["range"]``), for every
    particle: ``gap_fraction`` pooled over all samples, ``se`` its standard error from the
    spread over the independent particle groups, ``n_impacts``; ``paper`` 0 for C (A and B
    "collided at all phase angles": no number)."""
    lo, hi = PAPER["phase"]["C"]["range"]
    rows = []
    for name, p in study.particles.items():
        for b in study.backends:
            per = [float(np.mean((g["phase"] < lo) | (g["phase"] > hi))) for g in p[b].groups if len(g["phase"])]
            phi = p[b].pooled("phase")
            frac = float(np.mean((phi < lo) | (phi > hi))) if len(phi) else math.nan
            se = float(np.std(per, ddof=1) / math.sqrt(len(per))) if len(per) > 1 else math.nan
            rows.append({"particle": name, "backend": b, "gap_fraction": frac, "se": se, "n_impacts": int(len(phi)),
                         "paper": 0.0 if name == "C" else None})
    return rows


def fig7_data(study: Study, backend: str | None) -> dict[str, Any]:
    """``theory.fig7_analysis`` with each particle's e, μ and v_py1 = -(median |v_py1|) of a
    backend's resolved impacts (``backend`` None: the paper's medians of Fig. 4)."""
    parts = {}
    for name, sc in study.scenes.items():
        if backend is None:
            m = (PAPER["incident_vy"].get(name) or {}).get("median")
        else:
            m = study.particles[name][backend].statistics["resolved"]["incident_vy"]["median"]
        if m is not None and math.isfinite(m):
            parts[name] = (sc.particle.restitution, sc.particle.friction, -float(m))
    return fig7_analysis(parts, FIG7_VS, FIG7_VS, np.linspace(-0.03, 0.06, 181))
