"""The report's verdict, per particle and engine, before any table: "within the noise floor",
or which distributions are above it and the reason the report's own evidence gives; and the
words for degenerate comparisons (a statistic without sampling spread has no z-score).

Rules, in order, for an engine with distributions above the noise floor (KS rows of
:func:`bullet_salt.report.compare.ks_table`):

1. the reference's samples sit on one periodic orbit (every sample periodic and robust to the
   recurrence kicks, or no sampling spread in most reported numbers): the exact model has a
   single attractor there, and the engine's per-impact error moves it off it
   (docs/bullet_vs_reference_C.md);
2. the engine's tables fail the plausibility monitor (docs/plausibility.md);
3. its single-impact error is above the target of docs/bullet.md;
4. so few rows are above that chance explains them (binomial P >= 0.05 for k of n rows above a
   95 % level);
5. otherwise: not explained by the report's checks (docs/report.md, "How to read the KS table").
"""
from __future__ import annotations

import html
import math
from typing import Any, Mapping

from ..plausibility import CHECKS as PLAUSIBILITY_CHECKS
from .markup import label
from .record import Study


__all__ = ["FIDELITY_TARGET", "NO_SPREAD", "NO_SPREAD_ORBIT", "chance_probability", "no_spread",
           "noise_floors", "periodic_reference", "spread_note", "verdict_html", "verdict_lines", "verdicts"]

#: single-impact targets of docs/bullet.md [Aω]
FIDELITY_TARGET = {"median_dvy": 0.005, "max_dvy": 0.02}
#: what a degenerate comparison says instead of a z-score
NO_SPREAD_ORBIT = "periodic orbit: no sampling spread"
NO_SPREAD = "no sampling spread"
#: the share of rows above a 95 % noise level expected by chance
CHANCE_RATE = 0.05
#: relative std below which a statistic has no sampling spread (round-off of one orbit)
SPREAD_RTOL = 1e-9


def no_spread(s: Mapping[str, Any]) -> bool:
    """Whether a sampling spread {n, mean, std, ...} has none: several samples, all equal to
    round-off (std <= 1e-9 |mean|)."""
    n, std, mean = s.get("n") or 0, s.get("std"), s.get("mean")
    if n < 2 or std is None or mean is None or not (math.isfinite(std) and math.isfinite(mean)):
        return False
    return std <= SPREAD_RTOL * abs(mean)


def periodic_reference(study: Study, particle: str) -> bool:
    """Whether the reference's samples of ``particle`` sit on one periodic orbit: every sample
    periodic and none fragile, or most reported numbers without sampling spread."""
    p = study.particles[particle]
    rec = p["reference"].recurrence or {}
    if rec.get("n_particles") and rec.get("n_periodic") == rec["n_particles"] and not rec.get("n_fragile"):
        return True
    rows = [r for r in study.reported if r["particle"] == particle and (r["reference"].get("n") or 0) > 1]
    return bool(rows) and sum(no_spread(r["reference"]) for r in rows) > len(rows) / 2


def spread_note(study: Study, particle: str, s: Mapping[str, Any]) -> str | None:
    """The words for a statistic without sampling spread (None when it has some)."""
    if not no_spread(s):
        return None
    return NO_SPREAD_ORBIT if periodic_reference(study, particle) else NO_SPREAD


def chance_probability(k: int, n: int, rate: float = CHANCE_RATE) -> float:
    """P(X >= k) for X ~ Binomial(n, rate): how often k of n independent rows would exceed a
    95 % level by chance (the rows of one particle are correlated, so this is a guide)."""
    return float(sum(math.comb(n, j) * rate ** j * (1 - rate) ** (n - j) for j in range(k, n + 1)))


def noise_floors(study: Study) -> dict[str, dict[str, Any]]:
    """Per particle the smallest KS distance the report resolves: the 95 % quantile of the
    reference-vs-reference KS distances (min and max over the distributions), the number of
    noise pairs and the bounces per engine sample set."""
    out: dict[str, dict[str, Any]] = {}
    for r in study.ks:
        q = r.get("noise_q95")
        if q is None or not math.isfinite(q):
            continue
        d = out.setdefault(r["particle"], {"min": math.inf, "max": -math.inf, "n_noise_pairs": r["n_noise_pairs"],
                                           "bounces_per_group": r["n_reference_group"]})
        d["min"], d["max"] = min(d["min"], q), max(d["max"], q)
    return out


def _reason(study: Study, particle: str, engine: str, above: list[str], n: int) -> str:
    p = study.particles[particle]
    fid = (p.fidelity.get(engine) or {}).get("summary") or {}
    med, top = fid.get("median_dvy"), fid.get("max_dvy")
    err = f"max single-impact |Δv_y| {top:.2g} Aω" if top is not None else "single-impact error not measured"
    if periodic_reference(study, particle):
        return (f"the exact model sits on one periodic orbit here (no sampling spread); the engine's "
                f"per-impact error ({err}) moves it off that orbit (fixed stepping: "
                f"docs/bullet_vs_reference_C.md)")
    counts = p[engine].attrs.get("plausibility") or {}
    bad = {k: counts[k] for k in PLAUSIBILITY_CHECKS if counts.get(k)}
    if bad:
        return f"the engine's table fails the plausibility monitor ({bad}; docs/plausibility.md)"
    if (med is not None and med > FIDELITY_TARGET["median_dvy"]) or (top is not None and top > FIDELITY_TARGET["max_dvy"]):
        return (f"its single impacts miss the target of docs/bullet.md (median |Δv_y| {med:.2g}, max {top:.2g} Aω "
                f"against {FIDELITY_TARGET['median_dvy']:g} and {FIDELITY_TARGET['max_dvy']:g})")
    pr = chance_probability(len(above), n)
    if pr >= 0.05:
        return (f"consistent with chance: {len(above)} of {n} rows above a 95 % level happen with "
                f"probability {pr:.2f} when the backends agree")
    return (f"not explained by the report's checks (plausibility counts 0, {err} within target, the reference "
            f"not on one periodic orbit): a difference beyond sampling noise (docs/report.md, "
            f"'How to read the KS table')")


def verdicts(study: Study) -> list[dict[str, Any]]:
    """One verdict per particle and engine: ``status`` ("within the noise floor" or "above the
    noise floor"), the distributions ``above`` it, their KS range against the noise floor's
    range, and ``reason`` (None when within)."""
    floors = noise_floors(study)
    out = []
    for name in study.particles:
        for engine in study.engines:
            rows = [r for r in study.ks if r["particle"] == name and r["backend"] == engine
                    and r["exceeds_noise"] is not None]
            above = [r["quantity"] for r in rows if r["exceeds_noise"]]
            ks = [r[f"ks_{engine}_reference"] for r in rows if r["exceeds_noise"]]
            f = floors.get(name, {})
            out.append({"particle": name, "engine": engine, "n_rows": len(rows), "above": above,
                        "status": "above the noise floor" if above else "within the noise floor",
                        "ks_above": [min(ks), max(ks)] if ks else None,
                        "noise_floor": [f.get("min", math.nan), f.get("max", math.nan)],
                        "reason": _reason(study, name, engine, above, len(rows)) if above else None})
    return out


def _ks_range(lo: float, hi: float) -> str:
    return f"KS {lo:.3g}" if f"{lo:.3g}" == f"{hi:.3g}" else f"KS {lo:.3g}–{hi:.3g}"


def verdict_lines(study: Study) -> list[str]:
    """The verdict as plain lines (console and HTML): the power per particle, then one line per
    particle and engine."""
    floors = noise_floors(study)
    lines = []
    for name in study.particles:
        f = floors.get(name)
        if f:
            lines.append(f"particle {name}: the report resolves KS distances above {f['min']:.3g}–{f['max']:.3g} "
                         f"(95 % noise floor, {f['n_noise_pairs']} reference pairs of {f['bounces_per_group']} "
                         f"bounces)")
        for v in (v for v in verdicts(study) if v["particle"] == name):
            head = f"  {label(v['engine'])}: {v['status']}"
            if v["above"]:
                lo, hi = v["ks_above"]
                head += (f" in {len(v['above'])} of {v['n_rows']} distributions ({', '.join(v['above'])}; "
                         f"{_ks_range(lo, hi)}): {v['reason']}")
            lines.append(head)
    return lines


def verdict_html(study: Study) -> str:
    """The verdict as the report's first section: per particle the noise floor it resolves and
    one item per engine (shaded when above the floor)."""
    floors = noise_floors(study)
    parts = ["<p>Each engine's distributions of the resolved bounces (height, distance, |v_py1|, φ, v_px2, "
             "mean v_x, rise, flight time) against the exact reference: two-sample KS distances, against the "
             "95 % level of the KS distances between disjoint groups of reference samples of the same shape "
             "(the noise floor: the smallest difference this report can resolve). Details: "
             "<a href='#distributions'>Distributions and KS distances</a>.</p><ul>"]
    for name in study.particles:
        f = floors.get(name)
        floor = (f"resolves KS above {f['min']:.3g}–{f['max']:.3g} ({f['n_noise_pairs']} reference pairs of "
                 f"{f['bounces_per_group']} bounces)" if f else "no noise floor (too few reference groups)")
        items = []
        for v in (v for v in verdicts(study) if v["particle"] == name):
            if v["above"]:
                lo, hi = v["ks_above"]
                items.append(f"<li class='bad'>{html.escape(label(v['engine']))}: above the noise floor in "
                             f"{len(v['above'])} of {v['n_rows']} distributions ({html.escape(', '.join(v['above']))}; "
                             f"{_ks_range(lo, hi)}): {html.escape(v['reason'])}</li>")
            else:
                items.append(f"<li class='ok'>{html.escape(label(v['engine']))}: within the noise floor in all "
                             f"{v['n_rows']} distributions</li>")
        parts.append(f"<li><b>Particle {html.escape(name)}</b> ({floor})<ul>{''.join(items)}</ul></li>")
    parts.append("</ul>")
    return "".join(parts)
