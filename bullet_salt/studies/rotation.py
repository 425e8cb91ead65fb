"""Rotation vs the paper's mass-point assumption (``bullet-salt rotation``; a ``validate`` section
through :mod:`bullet_salt.report.rotation_section`).

For particles A, B, C the same scene runs twice in the exact reference: as the paper's mass
point and as a rotating solid sphere (I = c m r², c = 0.4; docs/rotation.md). Each statistic
comes with its sampling noise (spread over 200-event blocks, :func:`stats.sampling_spread`;
transport velocity: standard error over independent particles). A map of the transport
velocity ratio rotating / mass point over restitution e × friction μ shows where the
assumption breaks, and the paper's conclusions are re-tested with and without rotation.
The same two models also run in each engine of :data:`ENGINES` that is installed (PyBullet,
and MuJoCo with its optional extra: fewer, shorter trajectories started on the reference's
attractor, the plan's ``bullet_*`` sizes, fixed stepping at :data:`BULLET_DT`), with the same
statistics and noise: a three-way comparison of the rotation effect.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..backends import get as get_backend
from ..errors import InputError
from ..params import Scene, load_scene
from ..simulate import simulate
from ..stats import Resolution, sampling_spread, spread_of
from ..stats import key as stat_key
from .fidelity import settled_starts as fidelity_settled_starts
from .plans import QuickFull
from .plots import ratio_bars
from ..io import pyplot
from ..io import atomic_write, write_json

__all__ = ["SOLID_SPHERE", "BACKWARD", "DOWN", "RISE", "STATS", "BLOCK", "RotationPlan", "PLANS",
           "ENGINES", "ENGINE_LABELS", "BULLET_DT", "BULLET_SETTLE", "BULLET_SKIP", "model_options",
           "transport_velocities", "mean_sem", "ratio_with_error", "case_summary", "run_model",
           "settled_starts", "available_engines", "run_bullet", "compare_models", "compare_particles",
           "compare_bullet", "backend_agreement", "engine_study", "ratio_map", "paper_conclusions",
           "conclusion_table", "stage_costs", "study", "figure_comparison", "ratio_keys",
           "figure_backends", "figure_map", "summary_rows", "markdown", "bullet_markdown",
           "write_outputs", "summary"]

SOLID_SPHERE = 0.4
#: statistics compared (sampling-spread keys, checked by stats.key) and their labels / SI units
BACKWARD = stat_key("resolved", "backward_fraction")
DOWN = stat_key("resolved", "down_fraction")
RISE = stat_key("resolved", "rise", "median")
STATS = {
    BACKWARD: ("backward-bounce ratio N_back/N_total", "-"),
    DOWN: ("collisions with the plate moving down N_down/N_total", "-"),
    RISE: ("median bounce rise", "m"),
    stat_key("resolved", "distance", "median"): ("median bounce distance", "m"),
    stat_key("resolved", "rebound_vx", "median"): ("median rebound v_px2", "m/s"),
    stat_key("resolved", "incident_vy", "median"): ("median incident speed -v_py1", "m/s"),
}
#: events per block of the reference's block statistics
BLOCK = 200


@dataclass(frozen=True)
class RotationPlan:
    """Sizes of the rotation study.

    Reference: ``n_particles`` independent seeds × ``n_events`` recorded events per model and
    particle; the transport-ratio map over ``e`` × ``mu`` (particle A) with ``map_particles``
    × ``map_events`` per cell. Each engine (PyBullet, MuJoCo; fixed stepping, dt = ``BULLET_DT``):
    ``bullet_particles`` × ``bullet_t_sim`` simulated seconds [s] per model, started from
    reference states after ``BULLET_SETTLE`` s, block statistics over ``bullet_block``-event
    blocks (shorter runs than the reference's).
    """
    n_particles: int
    n_events: int
    map_particles: int
    map_events: int
    e: tuple[float, ...]
    mu: tuple[float, ...]
    bullet_particles: int
    bullet_t_sim: float
    bullet_block: int


#: --quick and the full study
PLANS = QuickFull(
    full=RotationPlan(n_particles=24, n_events=2000, map_particles=8, map_events=1000,
                      e=(0.1, 0.3, 0.5, 0.7, 0.9), mu=(0.05, 0.1, 0.2, 0.4, 0.8),
                      bullet_particles=8, bullet_t_sim=8.0, bullet_block=50),
    quick=RotationPlan(n_particles=6, n_events=600, map_particles=4, map_events=400,
                       e=(0.2, 0.5, 0.9), mu=(0.05, 0.2, 0.8),
                       bullet_particles=3, bullet_t_sim=2.0, bullet_block=20))
#: the engines compared with the reference, in column order (an engine whose optional extra is
#: missing is left out: :func:`available_engines`)
ENGINES = ("bullet", "mujoco")
#: display names
ENGINE_LABELS = {"bullet": "PyBullet", "mujoco": "MuJoCo"}
#: engine runs: time step [s], reference settling time of the starts [s], events dropped
BULLET_DT = 1e-5
BULLET_SETTLE = 1.0
BULLET_SKIP = 5


def model_options(rotating: bool, inertia_factor: float = SOLID_SPHERE) -> dict[str, Any]:
    """Backend options of the mass point (``{}``) or the rotating sphere."""
    return {"rotation": True, "inertia_factor": inertia_factor} if rotating else {}


def transport_velocities(df: pd.DataFrame) -> np.ndarray:
    """Net x drift per particle [m/s]: (x_last - x_first)/(t_last - t_first) over its events."""
    g = df.groupby("particle", sort=True)
    dx = g["x"].last() - g["x"].first()
    dt = g["t"].last() - g["t"].first()
    v = (dx / dt).to_numpy(dtype=float)
    return v[np.isfinite(v)]


def mean_sem(values: np.ndarray) -> dict[str, float]:
    """Mean, standard error of the mean and count of independent values."""
    v = np.asarray(values, dtype=float)
    n = len(v)
    sem = float(v.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    return {"mean": float(v.mean()) if n else math.nan, "sem": sem, "n": n}


def ratio_with_error(a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
    """a/b of two independent means with first-order propagated standard error."""
    r = a["mean"] / b["mean"] if b["mean"] else math.nan
    err = abs(r) * math.hypot(a["sem"] / a["mean"], b["sem"] / b["mean"]) if a["mean"] and b["mean"] else math.nan
    return {"ratio": r, "sem": err}


def case_summary(df: pd.DataFrame, resolution: Resolution = Resolution(), block: int = BLOCK
                 ) -> dict[str, Any]:
    """Transport velocity, the :data:`STATS` with their spread over ``block``-event blocks,
    and the spin scale."""
    spread = sampling_spread(df, resolution, n_events=block, block=True)
    stats = {k: spread_of(spread, k) for k in STATS}
    for s in stats.values():
        s["sem"] = s["std"] / math.sqrt(s["n"]) if s.get("n", 0) > 1 else math.nan
    out = {"transport_velocity": mean_sem(transport_velocities(df)), "stats": stats,
           "n_samples": spread["n_samples"], "n_events": int(len(df)),
           "contact_fraction": float(df["contact"].mean())}
    if "spin_out" in df:
        out["median_abs_spin_rad_s"] = float(np.median(np.abs(df["spin_out"])))
    return out


def run_model(scene: Scene, rotating: bool, n_particles: int, n_events: int, seed: int = 0
              ) -> pd.DataFrame:
    """Reference run of the mass point or the rotating solid sphere (seeded random drops)."""
    return simulate(scene, backend="reference", n_bounces=n_events, n_particles=n_particles,
                    seed=seed, **model_options(rotating))


def settled_starts(scene: Scene, rotating: bool, n: int, settle: float = BULLET_SETTLE,
                   seed: int = 0) -> pd.DataFrame:
    """``n`` reference states (with ``spin`` if rotating) at t = ``settle`` [s]
    (:func:`bullet_salt.studies.fidelity.settled_starts`)."""
    return fidelity_settled_starts(scene, n, settle, seed, **model_options(rotating))


def available_engines() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(engines of :data:`ENGINES` that can run here, one note per engine left out naming why)."""
    engines, notes = [], []
    for e in ENGINES:
        try:
            get_backend(e)
        except InputError as exc:
            notes.append(f"no {e} runs: {exc}")
            continue
        engines.append(e)
    return tuple(engines), tuple(notes)


def run_bullet(scene: Scene, rotating: bool, n_particles: int, t_sim: float, seed: int = 0,
               backend: str = "bullet") -> pd.DataFrame:
    """Engine run (PyBullet by default; any time-stepping engine with rotation, e.g.
    ``backend="mujoco"``) of the mass point or the rotating solid sphere for ``t_sim`` [s] from
    :func:`settled_starts` (the first ``BULLET_SKIP`` events dropped), dt = :data:`BULLET_DT`."""
    st = settled_starts(scene, rotating, n_particles, seed=seed)
    t0 = float(st["t"].max())
    return simulate(scene, backend=backend, initial_state=st, t_end=t0 + t_sim, n_bounces=10 ** 7,
                    skip=BULLET_SKIP, dt=BULLET_DT, **model_options(rotating))


def compare_models(scenes: dict[str, Scene], run, resolution: Resolution = Resolution(),
                   block: int = BLOCK) -> dict[str, Any]:
    """Mass point vs rotating sphere for every scene (``run(scene, rotating)`` -> event table):
    summaries and rotating/mass-point ratios."""
    out = {}
    for name, sc in scenes.items():
        mp = case_summary(run(sc, False), resolution, block)
        rot = case_summary(run(sc, True), resolution, block)
        out[name] = {"mass_point": mp, "rotating": rot,
                     "transport_ratio": ratio_with_error(rot["transport_velocity"], mp["transport_velocity"])}
    return out


def compare_particles(scenes: dict[str, Scene], n_particles: int, n_events: int,
                      resolution: Resolution = Resolution()) -> dict[str, Any]:
    """Mass point vs rotating sphere in the exact reference for every scene."""
    return compare_models(scenes, lambda sc, rot: run_model(sc, rot, n_particles, n_events), resolution)


def compare_bullet(scenes: dict[str, Scene], n_particles: int, t_sim: float, block: int,
                   resolution: Resolution = Resolution(), backend: str = "bullet") -> dict[str, Any]:
    """Mass point vs rotating sphere in an engine (PyBullet by default) for every scene
    (``block``-event blocks)."""
    return compare_models(scenes, lambda sc, rot: run_bullet(sc, rot, n_particles, t_sim, backend=backend),
                          resolution, block)


def backend_agreement(ref: dict[str, Any], bul: dict[str, Any], engine: str = "bullet") -> list[dict[str, Any]]:
    """Per particle: the rotating/mass-point transport ratio in the reference and the engine
    (``<engine>_ratio``, also as ``engine_ratio``), their difference in combined standard
    errors, and the backward-bounce ratios of both models in both."""
    rows = []
    for p in ref:
        a, b = ref[p]["transport_ratio"], bul[p]["transport_ratio"]
        d = b["ratio"] - a["ratio"]
        s = math.hypot(a["sem"], b["sem"])
        back = {f"{be}_{m}": r[p][m]["stats"][BACKWARD]["mean"]
                for be, r in (("reference", ref), (engine, bul)) for m in ("mass_point", "rotating")}
        rows.append({"particle": p, "engine": engine, "reference_ratio": a, f"{engine}_ratio": b,
                     "engine_ratio": b, "difference": d, "z": d / s if s > 0 else math.nan, **back})
    return rows


def engine_study(res: dict[str, Any], scenes: dict[str, Scene], plan: RotationPlan, engine: str) -> dict[str, Any]:
    """One engine's part of the study: both models, the paper's conclusions, the agreement of
    the rotation effect with the reference's (``res``), the sizes and the wall time."""
    t_wall = time.perf_counter()
    bul = compare_bullet(scenes, plan.bullet_particles, plan.bullet_t_sim, plan.bullet_block, backend=engine)
    return {"engine": engine, "label": ENGINE_LABELS.get(engine, engine), "particles": bul,
            "conclusions": conclusion_table(paper_conclusions(bul)),
            "agreement": backend_agreement(res, bul, engine),
            "sizes": {"n_particles": plan.bullet_particles, "t_sim": plan.bullet_t_sim,
                      "block": plan.bullet_block, "dt": BULLET_DT, "settle_s": BULLET_SETTLE,
                      "skip": BULLET_SKIP},
            "wall_time_s": time.perf_counter() - t_wall}


def ratio_map(scene: Scene, e_values, mu_values, n_particles: int, n_events: int) -> dict[str, Any]:
    """Transport-velocity ratio rotating / mass point over e × μ (reference, other fields kept)."""
    ratio = np.full((len(e_values), len(mu_values)), np.nan)
    err = np.full_like(ratio, np.nan)
    v_mp = np.full_like(ratio, np.nan)
    for i, e in enumerate(e_values):
        for j, mu in enumerate(mu_values):
            sc = scene.replace(**{"particle.restitution": e, "particle.friction": mu})
            a = mean_sem(transport_velocities(run_model(sc, True, n_particles, n_events)))
            b = mean_sem(transport_velocities(run_model(sc, False, n_particles, n_events)))
            r = ratio_with_error(a, b)
            ratio[i, j], err[i, j], v_mp[i, j] = r["ratio"], r["sem"], b["mean"]
    return {"e": list(map(float, e_values)), "mu": list(map(float, mu_values)),
            "ratio": ratio.tolist(), "ratio_sem": err.tolist(), "mass_point_velocity": v_mp.tolist(),
            "n_particles": n_particles, "n_events": n_events}


def _differs(a: dict[str, float], b: dict[str, float], key_err: str = "sem") -> tuple[float, float]:
    """Difference a - b and its combined standard error."""
    return a["mean"] - b["mean"], math.hypot(a[key_err], b[key_err])


def paper_conclusions(res: dict[str, Any], z: float = 2.0) -> list[dict[str, Any]]:
    """The paper's conclusions (Sect. 4) re-tested for each model; a claim holds when the
    measured difference exceeds ``z`` combined standard errors."""
    claims = []

    def stat(p, model, key):
        return res[p][model]["stats"][key]

    for model in ("mass_point", "rotating"):
        a_back = stat("A", model, BACKWARD)
        c_back = stat("C", model, BACKWARD)
        d, s = _differs(a_back, c_back)
        claims.append({"claim": "A (high e) moves forward and backward; C (low e) only forward "
                                "(backward ratio A > C, C below 0.02)",
                       "model": model, "holds": bool(d > z * s and c_back["mean"] < 0.02),
                       "evidence": f"backward ratio A {a_back['mean']:.3f}±{a_back['sem']:.3f}, "
                                   f"C {c_back['mean']:.3f}±{c_back['sem']:.3f}"})
        a_rise, c_rise = stat("A", model, RISE), stat("C", model, RISE)
        d, s = _differs(a_rise, c_rise)
        claims.append({"claim": "A bounces higher than C (median rise)", "model": model,
                       "holds": bool(d > z * s),
                       "evidence": f"A {a_rise['mean'] * 1e6:.1f}±{a_rise['sem'] * 1e6:.1f} µm, "
                                   f"C {c_rise['mean'] * 1e6:.1f}±{c_rise['sem'] * 1e6:.1f} µm"})
        a_dn, c_dn = stat("A", model, DOWN), stat("C", model, DOWN)
        d, s = _differs(a_dn, c_dn)
        claims.append({"claim": "C collides less often with the plate moving down than A",
                       "model": model, "holds": bool(d > z * s),
                       "evidence": f"N_down/N_total A {a_dn['mean']:.3f}±{a_dn['sem']:.3f}, "
                                   f"C {c_dn['mean']:.3f}±{c_dn['sem']:.3f}"})
        va, vc = res["A"][model]["transport_velocity"], res["C"][model]["transport_velocity"]
        d, s = _differs(vc, va)
        claims.append({"claim": "the low-restitution particle C is transported faster than A",
                       "model": model, "holds": bool(d > z * s),
                       "evidence": f"v_C {vc['mean'] * 1e3:.2f}±{vc['sem'] * 1e3:.2f} mm/s, "
                                   f"v_A {va['mean'] * 1e3:.2f}±{va['sem'] * 1e3:.2f} mm/s"})
    return claims


def conclusion_table(claims: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per claim: holds for the mass point, for the rotating sphere, survives."""
    rows: dict[str, dict[str, Any]] = {}
    for c in claims:
        r = rows.setdefault(c["claim"], {"claim": c["claim"]})
        r[c["model"]] = c["holds"]
        r[f"{c['model']}_evidence"] = c["evidence"]
    for r in rows.values():
        r["survives_rotation"] = bool(r.get("mass_point") and r.get("rotating"))
    return list(rows.values())


# ------------------------------------------------------------------------------ study + output

def stage_costs(plan: RotationPlan, engines: tuple[str, ...]) -> dict[str, float]:
    """Estimated CPU cost of each stage of :func:`study` in bare PyBullet steps
    (:func:`bullet_salt.studies.plans.bare_step_seconds`; fitted to one run of each plan size):
    the reference comparison, the map, and each engine's runs (batched sphere-steps plus a fixed
    part for its settled starts and worlds)."""
    out = {"reference": 9.0 * 6 * plan.n_particles * plan.n_events,
           "map": 1.7 * 2 * len(plan.e) * len(plan.mu) * plan.map_particles * plan.map_events}
    for e in engines:
        out[e] = 0.5 * 6 * plan.bullet_particles * plan.bullet_t_sim / BULLET_DT + 1.4e6
    return out


def study(scene_path: str | Path, quick: bool = False, plan: RotationPlan | None = None,
          engines: tuple[str, ...] | None = None, progress=None) -> dict[str, Any]:
    """Run the whole study (particles A, B, C of ``scene_path``, map on particle A) with
    ``plan`` (default: :data:`PLANS` ``.pick(quick)``) and each of ``engines`` (default: the
    installed ones of :data:`ENGINES`; ``notes`` says which were left out). The result has one
    entry per engine under its backend name (``result["bullet"]``, ``result["mujoco"]``).
    ``progress``: called as ``progress(stage, cost)`` after each stage of :func:`stage_costs`."""
    plan = plan or PLANS.pick(quick)
    notes: tuple[str, ...] = ()
    if engines is None:
        engines, notes = available_engines()
    cost = stage_costs(plan, tuple(engines))
    step = progress or (lambda stage, c: None)
    scenes = {p: load_scene(scene_path, p) for p in "ABC"}
    res = compare_particles(scenes, plan.n_particles, plan.n_events)
    step("reference", cost["reference"])
    claims = paper_conclusions(res)
    cmap = ratio_map(scenes["A"], plan.e, plan.mu, plan.map_particles, plan.map_events)
    step("map", cost["map"])
    sizes = {"n_particles": plan.n_particles, "n_events": plan.n_events, "map_particles": plan.map_particles,
             "map_events": plan.map_events, "e": list(plan.e), "mu": list(plan.mu)}
    out = {"scene": str(scene_path), "quick": quick, "inertia_factor": SOLID_SPHERE,
           "sizes": sizes,
           "block_events": BLOCK, "particles": res, "conclusions": conclusion_table(claims),
           "map": cmap, "map_particle": "A", "backends": ["reference", *engines], "engines": list(engines),
           "notes": list(notes)}
    for e in engines:
        out[e] = engine_study(res, scenes, plan, e)
        step(e, cost[e])
    return out


def figure_comparison(res: dict[str, Any], path: Path) -> None:
    """Bars: rotating / mass-point ratio of each statistic per particle, ±1 standard error."""
    plt = pyplot()
    keys, labels = ratio_keys()
    fig, ax = plt.subplots(figsize=(9, 4))
    width = 0.8 / len(res)
    for j, (name, r) in enumerate(res.items()):
        vals, errs = _ratios(r, keys)
        x = np.arange(len(keys)) + (j - (len(res) - 1) / 2) * width
        ax.bar(x, vals, width, yerr=errs, capsize=2, label=f"particle {name}")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(np.arange(len(keys)), labels, rotation=25, ha="right", fontsize=8)
    ax.set_ylabel("rotating sphere / mass point")
    ax.set_title("Rotation vs mass point (exact reference, ±1 s.e.)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def ratio_keys() -> tuple[list[str], list[str]]:
    """Compared quantities (transport velocity + :data:`STATS`) and their short labels."""
    return (["transport_velocity"] + list(STATS),
            ["transport velocity"] + [STATS[k][0].split(" N_")[0] for k in STATS])


def _ratios(r: dict[str, Any], keys: list[str]) -> tuple[list[float], list[float]]:
    """Rotating / mass-point ratio of each quantity of one particle's result, with its s.e."""
    vals, errs = [], []
    for k in keys:
        a = r["rotating"]["transport_velocity"] if k == "transport_velocity" else r["rotating"]["stats"][k]
        b = r["mass_point"]["transport_velocity"] if k == "transport_velocity" else r["mass_point"]["stats"][k]
        q = ratio_with_error(a, b)
        vals.append(q["ratio"])
        errs.append(q["sem"])
    return vals, errs


def figure_backends(ref: dict[str, Any], engines: dict[str, dict[str, Any]], path: Path) -> None:
    """Rotating / mass-point ratios per particle: exact reference next to each engine
    (``engines``: display name -> that engine's per-particle results), ±1 s.e."""
    keys, labels = ratio_keys()
    runs = [("reference", ref, "")] + [(n, r, h) for (n, r), h in zip(engines.items(), ("//", "..", "xx"))]
    series = [(name, hatch, lambda p, res=res: _ratios(res[p], keys)) for name, res, hatch in runs]
    ratio_bars(path, list(ref), labels, series, "rotating sphere / mass point")


def figure_map(cmap: dict[str, Any], path: Path) -> None:
    """Heat map of the transport-velocity ratio rotating / mass point over e × μ."""
    plt = pyplot()
    r = np.asarray(cmap["ratio"], dtype=float)
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    im = ax.imshow(r, origin="lower", cmap="coolwarm_r", vmin=0.0, vmax=2.0, aspect="auto")
    for i in range(r.shape[0]):
        for j in range(r.shape[1]):
            ax.text(j, i, f"{r[i, j]:.2f}\n±{cmap['ratio_sem'][i][j]:.2f}", ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(cmap["mu"])), [f"{m:g}" for m in cmap["mu"]])
    ax.set_yticks(range(len(cmap["e"])), [f"{e:g}" for e in cmap["e"]])
    ax.set_xlabel("friction μ")
    ax.set_ylabel("restitution e")
    ax.set_title("transport velocity: rotating / mass point")
    fig.colorbar(im, ax=ax)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fmt(s: dict[str, float], unit: str) -> str:
    scale, u = (1e6, "µm") if unit == "m" else (1e3, "mm/s") if unit == "m/s" else (1.0, "")
    return f"{s['mean'] * scale:.4g} ± {s['sem'] * scale:.2g} {u}".strip()


def summary_rows(res: dict[str, Any]) -> list[list[str]]:
    """Table rows: particle, quantity, mass point, rotating (mean ± standard error)."""
    rows = []
    for name, r in res.items():
        rows.append([name, "transport velocity", _fmt(r["mass_point"]["transport_velocity"], "m/s"),
                     _fmt(r["rotating"]["transport_velocity"], "m/s")])
        for k, (label, unit) in STATS.items():
            rows.append([name, label, _fmt(r["mass_point"]["stats"][k], unit), _fmt(r["rotating"]["stats"][k], unit)])
    return rows


def markdown(result: dict[str, Any]) -> str:
    """rotation.md: the comparison table, the conclusions and the map."""
    lines = ["# Rotation vs the mass-point assumption", "",
             f"Exact reference, scene `{result['scene']}`, rotating solid sphere c = {result['inertia_factor']}; "
             f"{result['sizes']['n_particles']} particles × {result['sizes']['n_events']} events per case; "
             f"noise = standard error (transport: over particles; others: over {result['block_events']}-event blocks). "
             f"Engines (PyBullet, MuJoCo): see the last sections.", "",
             "| particle | quantity | mass point | rotating sphere |", "|---|---|---|---|"]
    lines += [f"| {' | '.join(r)} |" for r in summary_rows(result["particles"])]
    lines += ["", "## The paper's conclusions with rotation", "",
              "| claim | mass point | rotating | survives | evidence (mass point; rotating) |", "|---|---|---|---|---|"]
    for c in result["conclusions"]:
        lines.append(f"| {c['claim']} | {c['mass_point']} | {c['rotating']} | {c['survives_rotation']} | "
                     f"{c['mass_point_evidence']}; {c['rotating_evidence']} |")
    m = result["map"]
    lines += ["", f"## Transport-velocity ratio rotating / mass point (particle {result['map_particle']}, "
                  f"{m['n_particles']} particles × {m['n_events']} events per cell)", "",
              "| e \\ μ | " + " | ".join(f"{x:g}" for x in m["mu"]) + " |",
              "|---" * (len(m["mu"]) + 1) + "|"]
    for i, e in enumerate(m["e"]):
        lines.append(f"| {e:g} | " + " | ".join(f"{m['ratio'][i][j]:.2f} ± {m['ratio_sem'][i][j]:.2f}"
                                               for j in range(len(m["mu"]))) + " |")
    for e in result.get("engines", ["bullet"]):
        lines += bullet_markdown(result[e])
    lines += [f"Note: {n}" for n in result.get("notes", [])]
    lines += ["", "Figures: rotation_comparison.png, rotation_map.png, rotation_backends.png.", ""]
    return "\n".join(lines)


def bullet_markdown(bullet: dict[str, Any]) -> list[str]:
    """One engine's part of rotation.md (PyBullet, MuJoCo): statistics, agreement with the
    reference, conclusions."""
    z = bullet["sizes"]
    name, engine = bullet.get("label", "PyBullet"), bullet.get("engine", "bullet")
    lines = ["", f"## {name} (fixed stepping, dt = {z['dt']:g} s; {z['n_particles']} particles × "
                 f"{z['t_sim']:g} s per model from reference states after {z['settle_s']:g} s; noise over "
                 f"{z['block']}-event blocks; {bullet['wall_time_s']:.0f} s wall)", "",
             "| particle | quantity | mass point | rotating sphere |", "|---|---|---|---|"]
    lines += [f"| {' | '.join(r)} |" for r in summary_rows(bullet["particles"])]
    lines += ["", f"### Rotation effect in the reference and {name}", "",
              f"| particle | transport ratio reference | transport ratio {name} | difference / s.e. | "
              f"backward ratio mass point (ref; {name}) | backward ratio rotating (ref; {name}) |",
              "|---|---|---|---|---|---|"]
    for a in bullet["agreement"]:
        lines.append(f"| {a['particle']} | {a['reference_ratio']['ratio']:.3f} ± {a['reference_ratio']['sem']:.3f} | "
                     f"{a['engine_ratio']['ratio']:.3f} ± {a['engine_ratio']['sem']:.3f} | {a['z']:+.1f} | "
                     f"{a['reference_mass_point']:.3f}; {a[engine + '_mass_point']:.3f} | "
                     f"{a['reference_rotating']:.3f}; {a[engine + '_rotating']:.3f} |")
    lines += ["", f"### The paper's conclusions with rotation, in {name}", "",
              "| claim | mass point | rotating | survives |", "|---|---|---|---|"]
    lines += [f"| {c['claim']} | {c['mass_point']} | {c['rotating']} | {c['survives_rotation']} |"
              for c in bullet["conclusions"]]
    return lines


def write_outputs(result: dict[str, Any], out_dir: Path) -> dict[str, Path]:
    """rotation.json, rotation.md and the two figures in ``out_dir`` (atomic writes)."""
    paths = {"json": out_dir / "rotation.json", "md": out_dir / "rotation.md",
             "comparison": out_dir / "rotation_comparison.png", "map": out_dir / "rotation_map.png",
             "backends": out_dir / "rotation_backends.png"}
    write_json(paths["json"], result)
    atomic_write(paths["md"], lambda p: p.write_text(markdown(result)))
    atomic_write(paths["comparison"], lambda p: figure_comparison(result["particles"], p))
    atomic_write(paths["map"], lambda p: figure_map(result["map"], p))
    engines = {result[e].get("label", e): result[e]["particles"] for e in result.get("engines", ["bullet"])}
    atomic_write(paths["backends"], lambda p: figure_backends(result["particles"], engines, p))
    return paths


def summary(result: dict[str, Any]) -> dict[str, Any]:
    """Headline numbers: transport ratio per particle, claims surviving, map range."""
    r = np.asarray(result["map"]["ratio"], dtype=float)
    return {"transport_ratio": {p: v["transport_ratio"] for p, v in result["particles"].items()},
            "conclusions_survive": {c["claim"]: c["survives_rotation"] for c in result["conclusions"]},
            "map_ratio_min": float(np.nanmin(r)), "map_ratio_max": float(np.nanmax(r)),
            "engines": list(result.get("engines", ["bullet"])), "notes": list(result.get("notes", [])),
            **{f"{e}_transport_ratio": {p: v["transport_ratio"] for p, v in result[e]["particles"].items()}
               for e in result.get("engines", ["bullet"])},
            **{f"{e}_conclusions_survive": {c["claim"]: c["survives_rotation"] for c in result[e]["conclusions"]}
               for e in result.get("engines", ["bullet"])}}
