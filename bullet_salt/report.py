"""``bullet-salt reproduce`` and ``bullet-salt validate``: the paper's figures and the cross-validation report.

Both commands run the same study (:func:`run_study`) on every particle of a scene file:

1. a short *pilot* reference run per particle measures the share of events that are resolved
   bounces and the mean time per event, so that each *sample* (one particle from a random drop,
   after ``skip`` transient events) holds about ``target_bounces`` resolved bounces, like the
   paper's "200 simulated datasets";
2. PyBullet: ``bullet_particles`` samples in one batched world per particle kind;
3. reference: ``ref_groups x bullet_particles`` samples of the same length, i.e. ``ref_groups``
   disjoint groups shaped exactly like the PyBullet batch (used for the KS noise floor);
4. (validate only) the single-impact fidelity grid of :mod:`bullet_salt.fidelity`, and optional
   report sections from providers (:data:`SECTION_PROVIDERS`).

Independent runs go to a process pool (``--workers``, each worker its own pybullet client).
``reproduce`` writes Figures 1-8 (PNG + SVG) and ``numbers.json``; ``validate`` writes the same
figures, a self-contained ``report.html`` and ``summary.json``. See ``docs/report.md``.
"""
from __future__ import annotations

import base64
import html
import importlib
import json
import math
import os
import platform
import re
import sys
import time
from collections import Counter
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .io import json_clean
from .stats import Resolution

QUANTITIES = ("height", "distance", "incident_vy", "phase", "rebound_vx", "mean_vx", "rise", "flight_time")

#: What the paper's text reports (SI units; phases in the paper's φ). Figure -> particle -> marks.
PAPER = {
    "fig1": {"A": {"height": 6e-3, "distance": (-0.8e-3, 1.6e-3)},
             "B": {"height": 1.7e-3, "distance": (-0.1e-3, 1.0e-3)},
             "C": {"height": 0.3e-3, "distance": (0.1e-3, 0.6e-3)}},
    "height": {"A": {"range": (0.0, 8e-3)}, "B": {"range": (0.0, 2e-3)}, "C": {"range": (0.0, 0.3e-3)}},
    "distance": {"A": {"range": (-2e-3, 5e-3)}, "B": {"range": (-0.3e-3, 1.2e-3)}, "C": {"range": (0.0, 0.6e-3)}},
    "incident_vy": {"A": {"range": (0.0, 0.5), "median": 0.18}, "B": {"range": (0.0, 0.18), "median": 0.10},
                    "C": {"range": (0.0, 0.08), "median": 0.05}},
    "phase": {"A": {"range": (0.0, 2 * math.pi)}, "B": {"range": (0.0, 2 * math.pi)},
              "C": {"range": (0.75 * math.pi, 1.75 * math.pi)}},
    "rebound_vx": {"A": {"range": (-0.045, 0.062), "median": 0.015}, "B": {"range": (-0.018, 0.062), "median": 0.019},
                   "C": {"range": (0.0, 0.062), "median": 0.037}},
    "mean_vx": {"A": {"range": (-0.045, 0.062), "median": 0.015}, "B": {"range": (-0.013, 0.035), "median": 0.010},
                "C": {"range": (0.0, 0.062), "median": 0.033}},
    "backward_fraction": {"A": 0.33, "B": 0.21, "C": 0.0},
    "down_fraction": {"A": 0.33, "B": 0.23, "C": 0.16},
    "fig7_threshold": {"A": 0.029, "B": 0.011, "C": 0.003},
}
#: Fig. 7 plate velocity (v_sx = v_sy = -30 mm/s, Section 3.4)
FIG7_VS = -0.03

#: (figure, statistic label, spread key, paper lookup (quantity, part), unit, SI -> unit factor)
REPORTED = (
    ("Fig. 2", "height, min", "resolved.height.min", ("height", "lo"), "mm", 1e3),
    ("Fig. 2", "height, max", "resolved.height.max", ("height", "hi"), "mm", 1e3),
    ("Fig. 3", "distance, min", "resolved.distance.min", ("distance", "lo"), "mm", 1e3),
    ("Fig. 3", "distance, max", "resolved.distance.max", ("distance", "hi"), "mm", 1e3),
    ("Fig. 3/6, Table 3", "N_back/N_total", "resolved.backward_fraction", ("backward_fraction", None), "", 1.0),
    ("Fig. 4", "|v_py1|, min", "resolved.incident_vy.min", ("incident_vy", "lo"), "mm/s", 1e3),
    ("Fig. 4", "|v_py1|, max", "resolved.incident_vy.max", ("incident_vy", "hi"), "mm/s", 1e3),
    ("Fig. 4", "|v_py1|, median", "resolved.incident_vy.median", ("incident_vy", "median"), "mm/s", 1e3),
    ("Fig. 5", "impact phase φ, min", "resolved.phase.min", ("phase", "lo"), "rad", 1.0),
    ("Fig. 5", "impact phase φ, max", "resolved.phase.max", ("phase", "hi"), "rad", 1.0),
    ("Fig. 5, Table 3", "N_down/N_total", "resolved.down_fraction", ("down_fraction", None), "", 1.0),
    ("Fig. 6", "v_px2, min", "resolved.rebound_vx.min", ("rebound_vx", "lo"), "mm/s", 1e3),
    ("Fig. 6", "v_px2, max", "resolved.rebound_vx.max", ("rebound_vx", "hi"), "mm/s", 1e3),
    ("Fig. 6", "v_px2, median", "resolved.rebound_vx.median", ("rebound_vx", "median"), "mm/s", 1e3),
    ("Fig. 7", "backward threshold v_px1", "fig7_threshold", ("fig7_threshold", None), "mm/s", 1e3),
    ("Fig. 8", "mean v_x, min", "resolved.mean_vx.min", ("mean_vx", "lo"), "mm/s", 1e3),
    ("Fig. 8", "mean v_x, max", "resolved.mean_vx.max", ("mean_vx", "hi"), "mm/s", 1e3),
    ("Fig. 8", "mean v_x, median", "resolved.mean_vx.median", ("mean_vx", "median"), "mm/s", 1e3),
)

#: Sample sizes. bullet_particles samples per particle kind in one PyBullet world; the reference
#: runs ref_groups times as many; spread_samples reference samples enter the sampling spread and
#: the attractor check (each bounce_statistics call costs ~20 ms).
PLANS = {
    "full": {"target_bounces": 200, "bullet_particles": 48, "ref_groups": 40, "spread_samples": 1024,
             "skip": 100, "event_margin": 1.1, "ref_event_margin": 2.0, "pilot_particles": 64, "pilot_events": 2000, "dt": 1e-5, "t_end_factor": 3.0,
             "fidelity": {"n_phases": 12, "normal_speeds": (0.3, 1.0, 3.0),
                          "slips": ("forward", "backward", "cap")}},
    "quick": {"target_bounces": 30, "bullet_particles": 4, "ref_groups": 8, "spread_samples": 32,
              "skip": 20, "event_margin": 1.1, "ref_event_margin": 2.0, "pilot_particles": 8, "pilot_events": 300, "dt": 1e-5, "t_end_factor": 3.0,
              "fidelity": {"n_phases": 2, "normal_speeds": (1.0,), "slips": ("forward", "cap")}},
}

#: Modules that may add a section to the validate report: ``report_section(scene_path, quick,
#: out_dir) -> (title, html_fragment, summary_dict)``; skipped when the module or function is absent.
SECTION_PROVIDERS = ("bullet_salt.studies.rotation",)

SECTIONS = (("scene", "Scene and parameters"), ("reported", "Reported numbers: paper vs reference vs PyBullet"),
            ("distributions", "Distributions and KS distances"), ("theory", "Theory: Fig. 5, Fig. 7, Tables 2 and 3"),
            ("fidelity", "Single-impact fidelity"), ("attractors", "Attractors"),
            ("settings", "Settings, versions, seeds and wall times"))


# ------------------------------------------------------------------------------ small helpers

def _log(msg: str, t0: float) -> None:
    print(f"[{time.perf_counter() - t0:7.1f} s] {msg}", file=sys.stderr, flush=True)


def events_per_sample(pilot, res: Resolution, target_bounces: int, margin: float = 1.0) -> tuple[int, float, float]:
    """Events per sample so that it holds ``margin`` x ``target_bounces`` resolved bounces on average.

    Returns (n_events, resolved share of events, mean simulated time per event [s]) measured
    on a pilot event table; the share is floored at 2 % (at most 50x the target).
    """
    from .stats import resolved_mask
    share = float(resolved_mask(pilot, res).sum()) / max(len(pilot), 1)
    span = pilot.groupby("particle")["t"].agg(["min", "max"])
    per_event = float((span["max"] - span["min"]).sum()) / max(len(pilot) - len(span), 1)
    return int(math.ceil(margin * target_bounces / max(share, 0.02))), share, per_event


def truncate_to_bounces(df, res: Resolution, n_bounces: int):
    """Each particle's rows up to (and including) the row that starts its ``n_bounces``-th
    resolved bounce, so every sample holds exactly ``n_bounces`` resolved bounces whatever the
    backend's share of unresolved events; particles with fewer keep all their rows."""
    from .stats import resolved_mask
    rm = resolved_mask(df, res).astype(np.int64)
    pid = df["particle"].to_numpy()
    count = group_cumsum(pid, rm)
    before = count - rm                      # resolved bounces started before this row
    return df[before < n_bounces].reset_index(drop=True)


def group_cumsum(groups: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Cumulative sum of ``values`` within runs of equal ``groups`` (rows sorted by group)."""
    c = np.cumsum(values)
    start = np.r_[True, groups[1:] != groups[:-1]]
    offset = np.maximum.accumulate(np.where(start, np.arange(len(values)), 0))
    base = np.where(offset > 0, c[offset - 1], 0)
    return c - base


# ------------------------------------------------------------------------------ worker tasks

def _attrs_summary(df) -> dict[str, Any]:
    a = df.attrs
    keep = ("backend", "seed", "n_particles", "n_bounces", "t_end", "skip", "wall_time_s", "steps",
            "loop_time_s", "contact_queries", "forced_roots")
    out = {k: a[k] for k in keep if k in a}
    out["ended_by"] = dict(Counter(a.get("ended_by", [])))
    out["solver"] = a.get("solver")
    out["n_rows"] = int(len(df))
    return out


def analyze_table(df, scene, res: Resolution, group_size: int, spread_samples: int,
                  n_bounces: int | None = None) -> dict[str, Any]:
    """Everything the report needs from one backend's event table (plain data, picklable).

    With ``n_bounces`` each particle is first cut to that many resolved bounces
    (:func:`truncate_to_bounces`). ``groups``: resolved quantity values of consecutive groups of ``group_size`` particles (for
    the KS tables); ``spread``: :func:`stats.sampling_spread` over the first ``spread_samples``
    particles (each particle one sample, all its events); ``attractors`` over the same samples;
    pooled ``statistics``, Tables 2-3 and the first rows of particle 0 for Fig. 1.
    """
    from . import stats, theory
    attrs = _attrs_summary(df)
    df = df.copy()
    df.attrs = {}        # pandas deep-copies attrs on every column access: drop them for speed
    if n_bounces is not None:
        df = truncate_to_bounces(df, res, n_bounces)
    per = stats.resolved_mask(df, res).astype(int)
    counts = np.bincount(df["particle"].to_numpy(), weights=per)[np.sort(df["particle"].unique())]
    attrs["resolved_bounces_per_sample"] = {"min": int(counts.min()), "median": float(np.median(counts)),
                                            "max": int(counts.max()),
                                            "short_samples": int((counts < (n_bounces or 0)).sum())}
    attrs["n_rows_used"] = int(len(df))
    ids = np.sort(df["particle"].unique())
    groups = []
    for g in range(max(len(ids) // group_size, 1)):
        sel = df[df["particle"].isin(ids[g * group_size:(g + 1) * group_size])]
        vals = stats.quantity_values(sel, res, True)
        groups.append({q: vals[q] for q in QUANTITIES})
    sub = df[df["particle"].isin(ids[:spread_samples])]
    first = df[df["particle"] == ids[0]].head(400)
    return {
        "groups": groups,
        "spread": stats.sampling_spread(sub, res, n_events=None),
        "attractors": stats.attractors(sub, res, n_events=None),
        "statistics": stats.bounce_statistics(df, res),
        "table2": theory.table2_from_events(scene, df, res),
        "table3": theory.table3(df, res),
        "trajectory": first.to_dict("records"),
        "attrs": attrs,
    }


def task_simulate(scene_dict: dict, backend: str, n_particles: int, n_events: int, skip: int,
                  t_end: float, seed: int, res: dict, group_size: int, spread_samples: int,
                  options: dict, target: int | None = None) -> dict[str, Any]:
    """Worker: simulate one particle kind on one backend, cut each particle to ``target``
    resolved bounces and analyse it (:func:`analyze_table`)."""
    from .params import Scene
    from .simulate import simulate
    t0, c0 = time.perf_counter(), time.process_time()
    scene = Scene.from_dict(scene_dict)
    df = simulate(scene, backend=backend, n_bounces=n_events, t_end=t_end, n_particles=n_particles,
                  seed=seed, skip=skip, **options)
    t1 = time.perf_counter()
    out = analyze_table(df, scene, Resolution(**res), group_size, spread_samples, target)
    out["wall_simulate_s"] = t1 - t0
    out["wall_analyze_s"] = time.perf_counter() - t1
    out["cpu_s"] = time.process_time() - c0
    return out


def task_fidelity(scene_dict: dict, dt: float, grid: dict) -> dict[str, Any]:
    """Worker: the single-impact fidelity grid of PyBullet against the exact impact law."""
    from .studies.fidelity import impact_errors, summarize
    from .params import Scene
    t0, c0 = time.perf_counter(), time.process_time()
    err = impact_errors(Scene.from_dict(scene_dict), backend="bullet", dt=dt, n_phases=grid["n_phases"],
                        normal_speeds=grid["normal_speeds"], slips=grid["slips"])
    by_slip = {s: {"median_dvy": float(g["dvy"].abs().median()), "max_dvy": float(g["dvy"].abs().max()),
                   "median_dvx": float(g["dvx"].abs().median()), "max_dvx": float(g["dvx"].abs().max()),
                   "n": int(len(g))} for s, g in err.groupby("slip")}
    return {"summary": summarize(err), "by_slip": by_slip, "dt": dt, "grid": grid,
            "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}


def task_section(module: str, scene_path: str, quick: bool, out_dir: str) -> dict[str, Any]:
    """Worker: one optional report section; failures are returned, not raised."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        title, frag, summ = importlib.import_module(module).report_section(scene_path, quick, out_dir)
        return {"module": module, "title": str(title), "html": str(frag), "summary": summ,
                "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
    except Exception as exc:  # the report shows the failure instead of losing everything else
        return {"module": module, "title": f"{module} (failed)", "html": "", "summary": {},
                "error": f"{type(exc).__name__}: {exc}", "wall_s": time.perf_counter() - t0}


def section_providers(names: Sequence[str] | None = None) -> list[str]:
    """The provider modules (default :data:`SECTION_PROVIDERS`) that exist and define ``report_section``."""
    from .cli import optional_module
    found = []
    for name in SECTION_PROVIDERS if names is None else names:
        mod = optional_module(name)
        if mod is not None and callable(getattr(mod, "report_section", None)):
            found.append(name)
    return found


def run_tasks(tasks: Sequence[tuple[str, Callable, tuple]], workers: int, t0: float) -> dict[str, Any]:
    """Run (key, function, args) tasks, in a spawn process pool when ``workers`` > 1; log progress."""
    results: dict[str, Any] = {}
    n = len(tasks)
    if workers <= 1:
        for i, (key, fn, args) in enumerate(tasks):
            _log(f"running {key} ({i + 1}/{n})", t0)
            results[key] = fn(*args)
        return results
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(fn, *args): key for key, fn, args in tasks}
        _log(f"{n} tasks submitted to {workers} worker processes", t0)
        for i, fut in enumerate(as_completed(futures)):
            results[futures[fut]] = fut.result()
            _log(f"done {futures[fut]} ({i + 1}/{n})", t0)
    return results


# ------------------------------------------------------------------------------ the study

def load_particles(scene_path: str | Path) -> dict[str, Any]:
    """Every particle's Scene of a scene file (raises InputError naming the file if it is bad)."""
    from .params import load_scene, scene_particles
    return {name: load_scene(scene_path, name) for name in scene_particles(scene_path)}


def run_study(scene_path: str | Path, quick: bool = False, workers: int = 2, seed: int = 0,
              fidelity: bool = True, sections: bool = True, out_dir: str | Path | None = None,
              res: Resolution = Resolution()) -> dict[str, Any]:
    """Pilot, PyBullet, reference, fidelity and optional sections for every particle of a scene.

    Seeds: pilot ``seed + 2``, reference ``seed``, PyBullet ``seed + 1`` (independent drops).
    Returns plain data (see :func:`summary` for the JSON form).
    """
    from .simulate import simulate
    t0 = time.perf_counter()
    plan = PLANS["quick" if quick else "full"]
    scenes = load_particles(scene_path)
    walls: dict[str, float] = {}
    pilots = {}
    for name, sc in scenes.items():
        pilot = simulate(sc, n_bounces=plan["pilot_events"], n_particles=plan["pilot_particles"],
                         seed=seed + 2, skip=plan["skip"])
        n_ev, share, per_event = events_per_sample(pilot, res, plan["target_bounces"], plan["event_margin"])
        t_end = plan["t_end_factor"] * (plan["skip"] + n_ev) * per_event + 20 * sc.plate.period
        n_ref = int(math.ceil(n_ev * plan["ref_event_margin"] / plan["event_margin"]))
        pilots[name] = {"n_events": n_ev, "n_events_reference": n_ref, "resolved_share": share,
                        "time_per_event_s": per_event, "t_end_s": t_end,
                        "t_end_reference_s": t_end * n_ref / n_ev}
        _log(f"pilot {name}: {share:.3f} of events are resolved bounces -> {n_ev} events per sample, "
             f"t_end {t_end:.3g} s", t0)
    walls["pilot_s"] = time.perf_counter() - t0
    nb, ng = plan["bullet_particles"], plan["ref_groups"]
    rd = asdict(res)
    tasks: list[tuple[str, Callable, tuple]] = []
    order = sorted(scenes, key=lambda n: -pilots[n]["t_end_s"])
    for name in order:
        p = pilots[name]
        tasks.append((f"bullet {name}", task_simulate,
                      (scenes[name].to_dict(), "bullet", nb, p["n_events"], plan["skip"], p["t_end_s"],
                       seed + 1, rd, nb, nb, {"dt": plan["dt"]}, plan["target_bounces"])))
    prov = section_providers() if sections else []
    for mod in prov:
        tasks.append((f"section {mod}", task_section, (mod, str(scene_path), quick, str(out_dir))))
    for name in order:
        p = pilots[name]
        tasks.append((f"reference {name}", task_simulate,
                      (scenes[name].to_dict(), "reference", nb * ng, p["n_events_reference"], plan["skip"],
                       p["t_end_reference_s"], seed, rd, nb, plan["spread_samples"], {}, plan["target_bounces"])))
    if fidelity:
        for name in order:
            tasks.append((f"fidelity {name}", task_fidelity, (scenes[name].to_dict(), plan["dt"], plan["fidelity"])))
    t1 = time.perf_counter()
    load0 = os.getloadavg()[0]
    results = run_tasks(tasks, workers, t0)
    walls["tasks_s"] = time.perf_counter() - t1
    walls["task_cpu_s"] = {k: v.get("cpu_s") for k, v in results.items()}
    walls["load_average_1min"] = {"before_tasks": load0, "after_tasks": os.getloadavg()[0]}
    study = {"scene_path": str(scene_path), "quick": quick, "seed": seed, "workers": workers,
             "plan": plan, "resolution": rd, "pilots": pilots, "scenes": scenes,
             "particles": {n: {"reference": results[f"reference {n}"], "bullet": results[f"bullet {n}"],
                               "fidelity": results.get(f"fidelity {n}")} for n in scenes},
             "sections": [results[f"section {m}"] for m in prov], "walls": walls}
    t2 = time.perf_counter()
    study["ks"] = ks_table(study)
    study["reported"] = reported_numbers(study)
    walls["compare_s"] = time.perf_counter() - t2
    return study


# ------------------------------------------------------------------------------ comparisons

def ks_distances(bullet: Mapping[str, np.ndarray], ref_groups: Sequence[Mapping[str, np.ndarray]],
                 quantity: str) -> dict[str, Any]:
    """KS distance of PyBullet to each reference group (median reported) and the noise floor.

    The noise floor is the KS distance between disjoint pairs of reference groups (group 2i vs
    2i+1), each shaped like the PyBullet sample; ``exceeds_noise`` is True when the median
    PyBullet-reference distance is above the 95 % quantile of the noise distances.
    """
    from scipy.stats import ks_2samp
    b = np.asarray(bullet[quantity], dtype=float)
    b = b[np.isfinite(b)]
    gs = [np.asarray(g[quantity], dtype=float) for g in ref_groups]
    gs = [g[np.isfinite(g)] for g in gs]
    d_b = [ks_2samp(b, g, method="asymp").statistic for g in gs if len(g) and len(b)]
    noise = [ks_2samp(gs[2 * i], gs[2 * i + 1], method="asymp").statistic for i in range(len(gs) // 2)
             if len(gs[2 * i]) and len(gs[2 * i + 1])]
    q95 = float(np.quantile(noise, 0.95)) if noise else math.nan
    med = float(np.median(d_b)) if d_b else math.nan
    return {"quantity": quantity, "n_bullet": int(len(b)), "n_reference_group": int(np.median([len(g) for g in gs])),
            "n_groups": len(gs), "ks_bullet_reference": med,
            "ks_bullet_reference_range": [float(min(d_b)), float(max(d_b))] if d_b else [math.nan, math.nan],
            "noise_median": float(np.median(noise)) if noise else math.nan, "noise_q95": q95,
            "noise_max": float(max(noise)) if noise else math.nan, "n_noise_pairs": len(noise),
            "exceeds_noise": bool(med > q95) if d_b and noise else None}


def ks_table(study: Mapping[str, Any]) -> list[dict[str, Any]]:
    """KS rows for every particle and quantity (resolved bounces / impacts)."""
    rows = []
    for name, p in study["particles"].items():
        bullet = {q: np.concatenate([g[q] for g in p["bullet"]["groups"]]) for q in QUANTITIES}
        for q in QUANTITIES:
            rows.append({"particle": name, **ks_distances(bullet, p["reference"]["groups"], q)})
    return rows


def _paper_value(name: str, lookup: tuple[str, str | None]) -> float | None:
    table = PAPER.get(lookup[0], {}).get(name)
    if table is None:
        return None
    if lookup[1] is None:
        return float(table)
    if lookup[1] in ("lo", "hi"):
        rng = table.get("range")
        return None if rng is None else float(rng[0 if lookup[1] == "lo" else 1])
    v = table.get(lookup[1])
    return None if v is None else float(v)


def _threshold_spread(s: Mapping[str, float], scene) -> dict[str, float]:
    """Fig. 7 threshold from the per-sample spread of the median |v_py1| (the threshold is
    linear and increasing in it: Δ = μ(1+e)(v_sy + |v_py1|))."""
    from .theory import backward_threshold
    e, mu = scene.particle.restitution, scene.particle.friction
    f = lambda v: backward_threshold(FIG7_VS, FIG7_VS, -v, e, mu) if math.isfinite(v) else math.nan
    return {"n": s["n"], "mean": f(s["mean"]), "std": mu * (1 + e) * s["std"], "q05": f(s["q05"]), "q95": f(s["q95"])}


def reported_numbers(study: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per number the paper's text reports: paper, reference and PyBullet (mean, std,
    5-95 % over samples), z = (PyBullet - reference) / standard error of the difference of means,
    and whether the paper's value lies in the reference's 5-95 % sample band."""
    rows = []
    for name, p in study["particles"].items():
        scene = study["scenes"][name]
        for fig, label, key, lookup, unit, scale in REPORTED:
            vals = {}
            for backend in ("reference", "bullet"):
                st = p[backend]["spread"]["stats"]
                if key == "fig7_threshold":
                    s = _threshold_spread(st["resolved.incident_vy.median"], scene)
                else:
                    s = st.get(key, {"n": 0, "mean": math.nan, "std": math.nan, "q05": math.nan, "q95": math.nan})
                vals[backend] = dict(s)
            r, b = vals["reference"], vals["bullet"]
            se = math.sqrt((r["std"] ** 2 / r["n"] if r["n"] > 1 else math.nan)
                           + (b["std"] ** 2 / b["n"] if b["n"] > 1 else math.nan))
            z = (b["mean"] - r["mean"]) / se if se > 0 else math.nan
            paper = _paper_value(name, lookup)
            inband = None if paper is None or not math.isfinite(r["q05"]) else bool(r["q05"] <= paper <= r["q95"])
            rows.append({"particle": name, "figure": fig, "statistic": label, "key": key, "unit": unit,
                         "scale": scale, "paper": paper, "reference": r, "bullet": b, "z_bullet_reference": z,
                         "paper_in_reference_band": inband})
    return rows


def fig7_data(study: Mapping[str, Any], backend: str | None) -> dict[str, Any]:
    """``theory.fig7_analysis`` with each particle's e, μ and v_py1 = -(median |v_py1|) of a
    backend's resolved impacts (``backend`` None: the paper's medians of Fig. 4)."""
    from .theory import fig7_analysis
    parts = {}
    for name, sc in study["scenes"].items():
        if backend is None:
            m = (PAPER["incident_vy"].get(name) or {}).get("median")
        else:
            m = study["particles"][name][backend]["statistics"]["resolved"]["incident_vy"]["median"]
        if m is not None and math.isfinite(m):
            parts[name] = (sc.particle.restitution, sc.particle.friction, -float(m))
    return fig7_analysis(parts, FIG7_VS, FIG7_VS, np.linspace(-0.03, 0.06, 181))


# ------------------------------------------------------------------------------ figures

FIGURES = (("fig1_trajectories", "Fig. 1"), ("fig2_height", "Fig. 2"), ("fig3_distance", "Fig. 3"),
           ("fig4_incident_velocity", "Fig. 4"), ("fig5_phase", "Fig. 5"), ("fig6_rebound_velocity", "Fig. 6"),
           ("fig7_impulse", "Fig. 7"), ("fig8_mean_velocity", "Fig. 8"))


def pooled_values(study: Mapping[str, Any], quantity: str) -> dict[str, dict[str, np.ndarray]]:
    """{particle: {backend: all resolved values of ``quantity``}} (reference: every group)."""
    return {n: {b: np.concatenate([g[quantity] for g in p[b]["groups"]]) for b in ("reference", "bullet")}
            for n, p in study["particles"].items()}


def build_figures(study: Mapping[str, Any]) -> dict[str, Any]:
    """The eight figures as ``matplotlib.figure.Figure`` objects keyed by file stem."""
    from . import figures as F
    res = Resolution(**study["resolution"])
    aw = {n: sc.plate.ay * sc.plate.omega for n, sc in study["scenes"].items()}
    ratios = {n: p["reference"]["statistics"]["resolved"]["incident_vy"]["median"] / aw[n]
              for n, p in study["particles"].items()}
    any_scene = next(iter(study["scenes"].values()))
    traj = {n: {b: p[b]["trajectory"] for b in ("reference", "bullet")} for n, p in study["particles"].items()}
    ecdf = {"fig2_height": ("height", "Fig. 2: cumulative distributions of bounce heights"),
            "fig3_distance": ("distance", "Fig. 3: cumulative distributions of bounce distances"),
            "fig4_incident_velocity": ("incident_vy", "Fig. 4: cumulative distributions of vertical incident velocities"),
            "fig6_rebound_velocity": ("rebound_vx", "Fig. 6: cumulative distributions of horizontal rebound velocities"),
            "fig8_mean_velocity": ("mean_vx", "Fig. 8: cumulative distributions of mean horizontal velocity per bounce")}
    out = {"fig1_trajectories": F.fig1_trajectories(traj, study["scenes"], PAPER["fig1"], res)}
    for stem, (q, title) in ecdf.items():
        out[stem] = F.ecdf_figure(pooled_values(study, q), q, PAPER.get(q, {}), res, title)
    out["fig5_phase"] = F.fig5_phase(pooled_values(study, "phase"), ratios, any_scene.plate.ay, PAPER["phase"], res)
    out["fig7_impulse"] = F.fig7_impulse({"reference": fig7_data(study, "reference"),
                                          "bullet": fig7_data(study, "bullet")}, PAPER["fig7_threshold"])
    return {stem: out[stem] for stem, _ in FIGURES}


def write_figures(study: Mapping[str, Any], out_dir: Path) -> dict[str, dict[str, Path]]:
    """Build and write every figure as PNG and SVG under ``out_dir/figures``."""
    from .figures import save_figure
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(exist_ok=True)
    return {stem: save_figure(fig, fig_dir, stem) for stem, fig in build_figures(study).items()}


# ------------------------------------------------------------------------------ summary.json

def versions() -> dict[str, Any]:
    """Python, numpy, scipy, pandas, matplotlib, numba and pybullet API versions; machine."""
    import matplotlib
    import numba
    import pandas
    import pybullet
    import scipy
    return {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "pandas": pandas.__version__, "matplotlib": matplotlib.__version__, "numba": numba.__version__,
            "pybullet_api": pybullet.getAPIVersion(), "platform": platform.platform(),
            "cpu_count": os.cpu_count()}


def scene_info(scene_path: str | Path) -> dict[str, Any]:
    """The scene file's tables including the free-text provenance strings."""
    from .params import read_scene_file
    return read_scene_file(scene_path)


def summary(study: Mapping[str, Any]) -> dict[str, Any]:
    """The JSON form of a study (no raw values): every reported number, KS rows, fidelity,
    Tables 2-3, attractors, settings, versions, seeds and wall times."""
    parts = {}
    for n, p in study["particles"].items():
        parts[n] = {b: {"attrs": p[b]["attrs"], "statistics": p[b]["statistics"], "table2": p[b]["table2"],
                        "table3": p[b]["table3"], "attractors": p[b]["attractors"],
                        "spread_samples": p[b]["spread"]["n_samples"],
                        "wall_simulate_s": p[b]["wall_simulate_s"], "wall_analyze_s": p[b]["wall_analyze_s"]}
                    for b in ("reference", "bullet")}
        if p.get("fidelity"):
            parts[n]["fidelity"] = p["fidelity"]
        parts[n]["scene"] = study["scenes"][n].to_dict()
    fig7 = {b: {n: v["threshold"] for n, v in fig7_data(study, b)["particles"].items()}
            for b in ("reference", "bullet")}
    return json_clean({
        "scene_file": study["scene_path"], "scene_tables": scene_info(study["scene_path"]),
        "quick": study["quick"], "seeds": {"reference": study["seed"], "bullet": study["seed"] + 1,
                                          "pilot": study["seed"] + 2},
        "plan": study["plan"], "resolution": study["resolution"], "pilots": study["pilots"],
        "reported": study["reported"], "ks": study["ks"], "fig7_thresholds": fig7, "particles": parts,
        "sections": [{k: v for k, v in s.items() if k != "html"} for s in study["sections"]],
        "versions": versions(), "wall_times_s": study["walls"],
    })


# ------------------------------------------------------------------------------ HTML

CSS = """body{font-family:sans-serif;max-width:1200px;margin:1em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0;font-size:0.85em}td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}
th{background:#eee}td.l,th.l{text-align:left}.bad{background:#fdd}.ok{background:#dfd}img{max-width:100%}
nav a{margin-right:1em}pre{background:#f6f6f6;padding:0.5em;font-size:0.8em;overflow-x:auto}"""


def _fmt(v: Any, scale: float = 1.0, digits: int = 4) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v) * scale:.{digits}g}"


def html_table(header: Sequence[str], rows: Sequence[Sequence[Any]], classes: Sequence[str] | None = None) -> str:
    """A plain HTML table; cells are escaped strings; ``classes`` one CSS class per row (or '')."""
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in header)
    body = []
    for i, r in enumerate(rows):
        cls = f" class='{classes[i]}'" if classes and classes[i] else ""
        body.append(f"<tr{cls}>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>")
    return f"<table><tr>{h}</tr>{''.join(body)}</table>"


def embed_png(path: Path, alt: str) -> str:
    """An ``<img>`` with the PNG inlined as base64."""
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return f"<img alt='{html.escape(alt)}' src='data:image/png;base64,{data}'>"


def inline_images(fragment: str, folder: Path) -> str:
    """Replace ``src`` of ``<img>`` tags that name a local PNG/SVG file in ``folder`` by a data URI,
    so that a provider's section stays self-contained."""
    def repl(m: re.Match) -> str:
        q, src = m.group(1), m.group(2)
        if src.startswith("data:"):
            return m.group(0)
        path = (folder / src)
        if not path.is_file():
            return m.group(0)
        mime = "image/svg+xml" if path.suffix.lower() == ".svg" else "image/png"
        return f"src={q}data:{mime};base64,{base64.b64encode(path.read_bytes()).decode()}{q}"
    return re.sub(r"src=(['\"])([^'\"]+)\1", repl, fragment)


def _spread_cell(s: Mapping[str, Any], scale: float) -> str:
    if not s or not s.get("n"):
        return "–"
    return f"{_fmt(s['mean'], scale)} ± {_fmt(s['std'], scale, 2)} [{_fmt(s['q05'], scale, 3)}, {_fmt(s['q95'], scale, 3)}]"


def section_scene(study, summ) -> str:
    tables = summ["scene_tables"]
    pl = tables.get("plate", {})
    sc0 = next(iter(study["scenes"].values()))
    head = (f"<p>Scene file <code>{html.escape(study['scene_path'])}</code>: "
            f"{html.escape(str(tables.get('description', '')))}</p>"
            f"<p>Plate: A_x = {_fmt(pl.get('ax'), 1e6)} µm, A_y = {_fmt(pl.get('ay'), 1e6)} µm, "
            f"f = {_fmt(pl.get('frequency'))} Hz, phase {_fmt(pl.get('phase', 0.0))} rad; "
            f"Aω = {sc0.plate.speed_amplitude * 1e3:.4g} mm/s, Γ = {sc0.plate.gamma(sc0.gravity):.4g}. "
            f"Fluid η = {sc0.fluid.viscosity:.3g} Pa s, g = {sc0.gravity:g} m/s², drag {'on' if sc0.drag else 'off'}.</p>")
    rows = []
    for n, sc in study["scenes"].items():
        q = sc.particle
        prov = tables["particles"][n].get("provenance", tables["particles"][n].get("calibration", ""))
        rows.append([n, _fmt(q.diameter, 1e6), _fmt(q.density), _fmt(q.restitution), _fmt(q.friction),
                     _fmt(sc.tau, 1e3), str(prov)])
    res = study["resolution"]
    return (head + html_table(["particle", "D [µm]", "ρ [kg/m³]", "e", "μ", "τ [ms]", "provenance"], rows)
            + f"<p>Resolution (what counts as a bounce, <code>stats.Resolution</code>): flight time ≥ "
              f"{res['min_flight_time'] * 1e3:g} ms and rise ≥ {res['min_rise'] * 1e6:g} µm. Every statistic "
              f"below is over resolved bounces (impact statistics over impacts ending one).</p>")


def section_reported(study, figs: Mapping[str, Any]) -> str:
    plan = study["plan"]
    rows, cls = [], []
    for r in study["reported"]:
        sc = r["scale"]
        z = r["z_bullet_reference"]
        rows.append([r["particle"], r["figure"], r["statistic"], r["unit"], _fmt(r["paper"], sc),
                     _spread_cell(r["reference"], sc), _spread_cell(r["bullet"], sc), _fmt(z, 1, 2),
                     _fmt(r["paper_in_reference_band"])])
        cls.append("bad" if (isinstance(z, float) and math.isfinite(z) and abs(z) > 3) else "")
    intro = (f"<p>Each sample is one particle from a random drop after {plan['skip']} transient events, "
             f"cut to exactly {plan['target_bounces']} resolved bounces (the paper's 200 datasets; the "
             f"unresolved chatter between them depends on the backend). Cells: mean ± "
             f"std over samples [5 %, 95 %]; reference {study['particles'][next(iter(study['particles']))]['reference']['spread']['n_samples']} "
             f"samples, PyBullet {plan['bullet_particles']} samples per particle. z = (PyBullet − reference)/"
             f"standard error of the difference of the means; rows with |z| > 3 are shaded. "
             f"'paper in band': the paper's number lies within the reference's 5–95 % range of single samples "
             f"(the paper reports one sample).</p>")
    return intro + html_table(["particle", "figure", "statistic", "unit", "paper", "reference", "PyBullet", "z",
                               "paper in band"], rows, cls)


def section_distributions(study, figs) -> str:
    parts = []
    for stem, title in (("fig1_trajectories", "Fig. 1"), ("fig2_height", "Fig. 2"), ("fig3_distance", "Fig. 3"),
                        ("fig4_incident_velocity", "Fig. 4"), ("fig6_rebound_velocity", "Fig. 6"),
                        ("fig8_mean_velocity", "Fig. 8")):
        parts.append(f"<h3>{title}</h3>{embed_png(figs[stem]['png'], title)}")
    rows, cls = [], []
    for r in study["ks"]:
        rows.append([r["particle"], r["quantity"], r["n_bullet"], r["n_reference_group"],
                     _fmt(r["ks_bullet_reference"], 1, 3),
                     f"{_fmt(r['ks_bullet_reference_range'][0], 1, 3)}–{_fmt(r['ks_bullet_reference_range'][1], 1, 3)}",
                     _fmt(r["noise_median"], 1, 3), _fmt(r["noise_q95"], 1, 3), _fmt(r["noise_max"], 1, 3),
                     r["n_noise_pairs"], _fmt(r["exceeds_noise"])])
        cls.append("bad" if r["exceeds_noise"] else ("ok" if r["exceeds_noise"] is False else ""))
    n_ex = sum(1 for r in study["ks"] if r["exceeds_noise"])
    n_tot = sum(1 for r in study["ks"] if r["exceeds_noise"] is not None)
    ks = (f"<h3>Two-sample Kolmogorov–Smirnov distances</h3><p>PyBullet vs reference: median over the "
          f"{study['plan']['ref_groups']} reference groups, each shaped like the PyBullet batch (same number of "
          f"particles and events). Noise floor: KS distance between disjoint pairs of reference groups. A row is "
          f"shaded red when the PyBullet distance exceeds the 95 % quantile of the noise; about 1 row in 20 "
          f"would do so by chance if the backends agreed. {n_ex} of {n_tot} rows exceed the noise.</p>"
          + html_table(["particle", "quantity", "n PyBullet", "n reference group", "KS bullet–ref",
                        "range over groups", "noise median", "noise 95 %", "noise max", "noise pairs",
                        "exceeds noise"], rows, cls))
    return "".join(parts) + ks


def section_theory(study, figs) -> str:
    t2 = []
    for n, p in study["particles"].items():
        for b in ("reference", "bullet"):
            r = p[b]["table2"]["resolved"]
            t2.append([n, b, _fmt(r["speed"], 1e3), _fmt(r["reynolds"], 1, 3), _fmt(r["drag_force"], 1, 3),
                       _fmt(r["gravity_force"], 1, 3), _fmt(r["ratio"], 1, 3)])
    from .theory import down_fraction_theory
    t3 = []
    for n, p in study["particles"].items():
        sc = study["scenes"][n]
        r_med = p["reference"]["statistics"]["resolved"]["incident_vy"]["median"] / (sc.plate.ay * sc.plate.omega)
        th = down_fraction_theory(r_med) if math.isfinite(r_med) and r_med > 0 else math.nan
        t3.append([n, _fmt(PAPER["down_fraction"].get(n)), _fmt(p["reference"]["table3"]["resolved"]["down_fraction"], 1, 3),
                   _fmt(p["bullet"]["table3"]["resolved"]["down_fraction"], 1, 3), _fmt(th, 1, 3),
                   _fmt(PAPER["backward_fraction"].get(n)),
                   _fmt(p["reference"]["table3"]["resolved"]["backward_fraction"], 1, 3),
                   _fmt(p["bullet"]["table3"]["resolved"]["backward_fraction"], 1, 3)])
    f7 = []
    for b in ("reference", "bullet", None):
        for n, v in fig7_data(study, b)["particles"].items():
            f7.append([n, b or "paper's v_py1", _fmt(v["vy1"], 1e3), _fmt(v["threshold"], 1e3),
                       _fmt(PAPER["fig7_threshold"].get(n), 1e3)])
    return (f"<h3>Fig. 5</h3>{embed_png(figs['fig5_phase']['png'], 'Fig. 5')}"
            f"<h3>Fig. 7</h3>{embed_png(figs['fig7_impulse']['png'], 'Fig. 7')}"
            + html_table(["particle", "v_py1 from", "v_py1 [mm/s]", "threshold [mm/s]", "paper [mm/s]"], f7)
            + "<h3>Table 2 (at the median |v_py1| of resolved impacts; ρ_air = 1.2 kg/m³)</h3>"
            + html_table(["particle", "backend", "|v_py1| [mm/s]", "Re_p", "F_d [N]", "F_g [N]", "F_d/F_g"], t2)
            + "<h3>Table 3 (pooled over all samples, resolved)</h3>"
            + html_table(["particle", "N_down/N paper", "reference", "PyBullet", "theory at median r",
                          "N_back/N paper", "reference", "PyBullet"], t3))


def section_fidelity(study) -> str:
    rows = []
    for n, p in study["particles"].items():
        f = p.get("fidelity")
        if not f:
            continue
        s = f["summary"]
        rows.append([n, "all", s["n_cases"], _fmt(s["median_dvx"], 1, 2), _fmt(s["max_dvx"], 1, 2),
                     _fmt(s["median_dvy"], 1, 2), _fmt(s["max_dvy"], 1, 2), _fmt(s["median_dt_impact"], 1, 2),
                     _fmt(s["max_dt_impact"], 1, 2)])
        for slip, v in f["by_slip"].items():
            rows.append([n, slip, v["n"], _fmt(v["median_dvx"], 1, 2), _fmt(v["max_dvx"], 1, 2),
                         _fmt(v["median_dvy"], 1, 2), _fmt(v["max_dvy"], 1, 2), "", ""])
    if not rows:
        return "<p>Not run.</p>"
    g = study["plan"]["fidelity"]
    return (f"<p>PyBullet single impacts against the exact impact law (Eqs. 6, 11, 12), dt = "
            f"{study['plan']['dt']:g} s: {g['n_phases']} plate phases × normal approach speeds "
            f"{list(g['normal_speeds'])} Aω × slips {list(g['slips'])} (<code>fidelity.impact_errors</code>). "
            f"Velocity errors in units of Aω; impact time errors in s. docs/bullet.md target: median |Δv_y| ≤ "
            f"0.005 Aω, max ≤ 0.02 Aω.</p>"
            + html_table(["particle", "slip", "cases", "median |Δv_x|", "max |Δv_x|", "median |Δv_y|",
                          "max |Δv_y|", "median |Δt| [s]", "max |Δt| [s]"], rows))


def section_attractors(study) -> str:
    rows = []
    for n, p in study["particles"].items():
        for b in ("reference", "bullet"):
            a = p[b]["attractors"]
            for c in a["clusters"]:
                rows.append([n, b, a["n_samples"], c["label"], c["n"], _fmt(c["share"], 1, 3),
                             _fmt(c["feature_min"], 1e3, 3), _fmt(c["feature_max"], 1e3, 3)])
    return ("<p>Samples clustered by the log10 of their mean flight time (<code>stats.attractors</code>, "
            "gap 0.5 decade); more than one cluster means coexisting long-time states. Label −1: samples "
            "without any flight (locked on the plate).</p>"
            + html_table(["particle", "backend", "samples", "cluster", "n", "share", "mean flight time min [ms]",
                          "max [ms]"], rows))


def section_settings(study, summ) -> str:
    rows = []
    for n, p in study["particles"].items():
        for b in ("reference", "bullet"):
            a = p[b]["attrs"]
            rb = a.get("resolved_bounces_per_sample", {})
            rows.append([n, b, a.get("seed"), a.get("n_particles"), a.get("n_bounces"), a.get("skip"),
                         _fmt(a.get("t_end"), 1, 3), a.get("n_rows"), a.get("n_rows_used"),
                         f"{rb.get('min')}/{rb.get('median')}/{rb.get('max')}", rb.get("short_samples"),
                         json.dumps(a.get("ended_by")),
                         _fmt(p[b]["wall_simulate_s"], 1, 3), _fmt(p[b]["wall_analyze_s"], 1, 3)])
    bullet_solver = next(iter(study["particles"].values()))["bullet"]["attrs"]["solver"]
    ref_solver = next(iter(study["particles"].values()))["reference"]["attrs"]["solver"]
    return (html_table(["particle", "backend", "seed", "particles", "events each", "skip", "t_end [s]", "rows",
                        "rows used", "resolved bounces/sample min/median/max", "short samples", "ended by",
                        "simulate [s]", "analyse [s]"], rows)
            + "<h3>Pilot runs (sample sizing)</h3><pre>" + html.escape(json.dumps(summ["pilots"], indent=1)) + "</pre>"
            + "<h3>Sample plan</h3><pre>" + html.escape(json.dumps(json_clean(study["plan"]), indent=1)) + "</pre>"
            + "<h3>PyBullet settings (df.attrs['solver'])</h3><pre>"
            + html.escape(json.dumps(json_clean(bullet_solver), indent=1)) + "</pre>"
            + "<h3>Reference settings</h3><pre>" + html.escape(json.dumps(json_clean(ref_solver), indent=1)) + "</pre>"
            + "<h3>Versions</h3><pre>" + html.escape(json.dumps(summ["versions"], indent=1)) + "</pre>"
            + "<h3>Wall times [s]</h3><pre>" + html.escape(json.dumps(summ["wall_times_s"], indent=1)) + "</pre>")


def build_html(study: Mapping[str, Any], summ: Mapping[str, Any], figs: Mapping[str, Any], out_dir: Path) -> str:
    """The whole report as one HTML string (figures inlined, no external files)."""
    body = {"scene": section_scene(study, summ), "reported": section_reported(study, figs),
            "distributions": section_distributions(study, figs), "theory": section_theory(study, figs),
            "fidelity": section_fidelity(study), "attractors": section_attractors(study),
            "settings": section_settings(study, summ)}
    secs = list(SECTIONS)
    for i, s in enumerate(study["sections"]):
        sid = f"extra{i}"
        secs.append((sid, s["title"]))
        body[sid] = (f"<p class='bad'>Section failed: {html.escape(s['error'])}</p>" if s.get("error")
                     else inline_images(s["html"], out_dir))
    nav = "".join(f"<a href='#{sid}'>{html.escape(t)}</a>" for sid, t in secs)
    content = "".join(f"<section id='{sid}'><h2>{html.escape(t)}</h2>{body[sid]}</section>" for sid, t in secs)
    mode = "quick (small samples: smoke test only)" if study["quick"] else "full"
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>bullet-salt validation report</title>"
            f"<style>{CSS}</style></head><body><h1>bullet-salt validation report</h1>"
            f"<p>Kobayakawa et al., particle saltation on an obliquely oscillating plate: the mass-point model in the "
            f"exact event-driven reference and in PyBullet. Mode: {mode}. Total wall time "
            f"{summ['wall_times_s'].get('total_s', float('nan')):.1f} s.</p><nav>{nav}</nav>{content}</body></html>")


# ------------------------------------------------------------------------------ commands

def headline_lines(study: Mapping[str, Any]) -> list[str]:
    """A few lines for the terminal: per particle the backward and down shares and the KS verdict."""
    lines = []
    by = {(r["particle"], r["key"]): r for r in study["reported"]}
    for n in study["particles"]:
        parts = []
        for key, label in (("resolved.backward_fraction", "N_back/N"), ("resolved.down_fraction", "N_down/N")):
            r = by.get((n, key))
            if r:
                parts.append(f"{label} paper {_fmt(r['paper'], 1, 3)} ref {_fmt(r['reference']['mean'], 1, 3)} "
                             f"bullet {_fmt(r['bullet']['mean'], 1, 3)}")
        ex = [r["quantity"] for r in study["ks"] if r["particle"] == n and r["exceeds_noise"]]
        parts.append(f"KS above noise: {', '.join(ex) if ex else 'none'}")
        lines.append(f"particle {n}: " + "; ".join(parts))
    return lines
