"""Beds of many grains against the two classical models (``bullet-salt bed``; issue 25,
docs/beds.md): when does a bed move like one mass point, and when like single grains?

For the paper's plate with particles A and B and for one industrial conveyor (50 Hz, a 0.5 mm
stroke at 30°, Γ = 2.5, a 500 µm sugar crystal: :data:`SUGAR`), beds of rising coverage, from
one grain to several layers, run in PyBullet (MuJoCo at a few coverages as the cross-check) on
the sweep machinery (:func:`bullet_salt.studies.sweep.run_pool` with this module's
:func:`run_bed_chunk`, or :func:`~bullet_salt.studies.sweep.run_dask`). Each run gives the bed's
conveying velocity (the slope of the grains' mean unwrapped x after a transient, with its
sampling noise from the spread of block slopes over blocks and seeds) and its height. One chart
per setting compares them with the single-particle reference (the exact reference backend, mean
transport velocity of independent particles ± its standard error) and with the classical
perfectly inelastic mass point (:func:`bullet_salt.theory.inelastic_conveyor_velocity` when the
installed version has it; otherwise the curve is left out and the result says so). The
crossovers: the first coverage whose velocity differs from the single particle's by more than
twice the combined noise, and the first from which it lies within twice the noise of the
classical mass point.
"""
from __future__ import annotations

import io as _io
import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any
import traceback

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .. import theory
from ..events import bed_state
from ..io import TABLE_META_KEY, atomic_write, pyplot, write_json
from ..params import Bed, Particle, Plate, Scene, bed_coverage, bed_layers, load_scene
from ..simulate import simulate
from .plans import QuickFull
from .rotation import mean_sem, transport_velocities
from .sweep import Task, TaskResult, run_dask, run_pool, task_id
from ..backends import names
from ..backends import get
from ..errors import InputError

__all__ = ["ENGINES", "PLANS", "SUGAR", "BedPlan", "bed_scene", "bed_summary", "case_scenes",
           "classical_velocity", "crossovers", "make_tasks", "plot_chart", "reference_transport",
           "run_bed_chunk", "run_bed_task", "study", "summary", "write_outputs"]

#: the industrial trough (issue 23's): stroke amplitude [m], angle β [°], frequency [Hz], Γ, and
#: its sugar crystal
SUGAR_STROKE_DEG, SUGAR_FREQUENCY, SUGAR_GAMMA = 30.0, 50.0, 2.5
SUGAR = Particle(diameter=500e-6, density=1590.0, restitution=0.5, friction=0.4)
#: the engines of the study (MuJoCo when its extra is installed) and their labels
ENGINES = {"bullet": "PyBullet", "mujoco": "MuJoCo"}


@dataclass(frozen=True)
class BedPlan:
    """Sizes of the bed study. ``coverages``: the bed runs (0: a single grain on the strip);
    ``length_d`` × ``width_d``: the strip [D]; ``seeds``: independent beds per point; per
    setting (``t_sim`` [plate periods]) the run after the drive's start, of which the first
    ``t_skip`` periods are the transient; ``blocks``: block slopes per run (the noise);
    ``mujoco_coverages``: the MuJoCo cross-check on the first setting (empty: none); the single-particle reference:
    ``ref_particles`` × ``ref_events``; ``dt`` per setting [s]."""
    coverages: tuple[float, ...]
    length_d: float
    width_d: float
    seeds: tuple[int, ...]
    t_sim: float
    t_skip: float
    blocks: int
    mujoco_coverages: tuple[float, ...]
    ref_particles: int
    ref_events: int
    cases: tuple[str, ...] = ("A", "B", "sugar")
    dt: tuple[tuple[str, float], ...] = (("A", 1e-5), ("B", 1e-5), ("sugar", 2e-5))


PLANS = QuickFull(
    full=BedPlan(coverages=(0.0, 0.1, 0.5, 1.5, 3.0), length_d=8.0, width_d=4.0,
                 seeds=(0,), t_sim=40.0, t_skip=10.0, blocks=6, mujoco_coverages=(0.5, 1.5),
                 ref_particles=8, ref_events=3000, dt=(("A", 1e-5), ("B", 1e-5), ("sugar", 4e-5))),
    quick=BedPlan(coverages=(0.0, 0.5, 2.0), length_d=6.0, width_d=3.0, seeds=(0,), t_sim=6.0,
                  t_skip=2.0, blocks=3, mujoco_coverages=(), ref_particles=4, ref_events=200,
                  cases=("A", "sugar"), dt=(("A", 1e-5), ("B", 1e-5), ("sugar", 4e-5))))


def case_scenes(scene_path: str | Path) -> dict[str, Scene]:
    """The study's settings: the paper's plate with particles A and B (``scene_path``) and the
    industrial trough with :data:`SUGAR` (a_y = Γ g / ω², a_x = a_y / tan β)."""
    out = {p: load_scene(scene_path, p) for p in "AB"}
    w = 2.0 * math.pi * SUGAR_FREQUENCY
    ay = SUGAR_GAMMA * 9.81 / w ** 2
    out["sugar"] = Scene(Plate(ax=ay / math.tan(math.radians(SUGAR_STROKE_DEG)), ay=ay,
                               frequency=SUGAR_FREQUENCY), SUGAR)
    return out


def bed_scene(scene: Scene, coverage: float, plan: BedPlan) -> Scene:
    """``scene`` with a bed of ``coverage`` on the plan's strip (coverage 0: one grain)."""
    d = scene.particle.diameter
    length, width = plan.length_d * d, plan.width_d * d
    bed = (Bed(grains=1, length=length, width=width) if coverage <= 0.0
           else Bed.for_coverage(coverage, d, length, width))
    return scene.replace(bed=bed)


def make_tasks(scenes: dict[str, Scene], plan: BedPlan, engines: tuple[str, ...]) -> list[Task]:
    """One sweep :class:`~bullet_salt.studies.sweep.Task` per (setting, engine, coverage, seed)."""
    dts = dict(plan.dt)
    tasks = []
    for case in plan.cases:
        sc = scenes[case]
        t_end = plan.t_sim * sc.plate.period + sc.plate.period     # the drive starts within a period
        for engine in engines:
            # MuJoCo: the cross-check at a few coverages, on the first setting only
            covs = plan.coverages if engine == "bullet" else (plan.mujoco_coverages if case == plan.cases[0] else ())
            for cov in covs:
                for seed in plan.seeds:
                    payload = {"scene": bed_scene(sc, cov, plan).to_dict(), "backend": engine,
                               "options": {"dt": dts[case]}, "seed": seed, "n_bounces": None,
                               "n_particles": 1, "skip": 0, "t_end": t_end}
                    tid = task_id(payload)
                    tasks.append(Task(tid, payload, points={"bed": {"case": case, "coverage": cov,
                                                                    "t_skip": plan.t_skip,
                                                                    "blocks": plan.blocks}}))
    return tasks


def bed_summary(df: pd.DataFrame, t_skip_periods: float, blocks: int) -> dict[str, Any]:
    """A bed run's numbers (SI): the block slopes of the mean unwrapped x after ``t_skip_periods``
    plate periods past the drive's start (``blocks`` equal blocks), the time means of the bed's
    height (mean centre height above the plate, top), its expansion and granular temperature,
    grain-grain collisions per grain and second, the plausibility counts and the run's cost."""
    scene = Scene.from_dict(df.attrs["scene"])
    st = bed_state(df)
    bed = df.attrs["bed"]
    t0 = bed["drive_start_s"] + t_skip_periods * scene.plate.period
    w = st[st["t"] >= t0]
    edges = np.linspace(w["t"].iloc[0], w["t"].iloc[-1], blocks + 1)
    xs = np.interp(edges, w["t"], w["x_mean"])
    slopes = np.diff(xs) / np.diff(edges)
    span = edges[-1] - edges[0]
    coll = (w["grain_collisions"].iloc[-1] - w["grain_collisions"].iloc[0]) / (bed["grains"] * span)
    return {"grains": bed["grains"], "coverage": bed["coverage"], "layers": bed_layers(scene),
            "block_slopes": slopes.tolist(), "velocity": float((xs[-1] - xs[0]) / span),
            "height_mean": float(w["height_mean"].mean()), "height_top": float(w["height_top"].mean()),
            "expansion": float(w["expansion"].mean()), "temperature": float(w["temperature"].mean()),
            "collisions_per_grain_s": float(coll), "seam_contacts": float(w["seam_contacts"].mean()),
            "plausibility": df.attrs["plausibility"], "twin_overflow": bed["twins"]["overflow"],
            "max_overlap_d": bed["max_overlap_m"] / scene.particle.diameter,
            "settle_s": bed["settle"]["time_s"], "steps": df.attrs["steps"],
            "loop_s": df.attrs["loop_time_s"], "wall_s": df.attrs["wall_time_s"],
            "grain_seconds": bed["grains"] * (df.attrs["steps"] * df.attrs["solver"]["dt"])}


def run_bed_task(task: Task) -> TaskResult:
    """Run one bed task in this process and reduce it to :func:`bed_summary` (never raises for
    the task's own failure)."""
    p, pt = task.payload, task.points["bed"]
    res = TaskResult(task.id, pid=os.getpid(), start=time.time())
    t0 = time.perf_counter()
    try:
        df = simulate(Scene.from_dict(p["scene"]), backend=p["backend"], n_bounces=p["n_bounces"],
                      t_end=p["t_end"], n_particles=1, seed=p["seed"], skip=p["skip"], **p["options"])
        res.sim_s = time.perf_counter() - t0
        res.summary = {**bed_summary(df, pt["t_skip"], pt["blocks"]), "case": pt["case"],
                       "target_coverage": pt["coverage"], "engine": p["backend"], "seed": p["seed"]}
        res.ok = True
    except Exception as exc:  # a task's failure is data, not a crash of the study
        res.error, res.traceback = f"{type(exc).__name__}: {exc}", traceback.format_exc()
    res.task_s = time.perf_counter() - t0
    res.end = time.time()
    return res


def run_bed_chunk(tasks: list[Task], out: str | None = None) -> list[TaskResult]:
    """The pool's call (:func:`bullet_salt.studies.sweep.run_pool`): :func:`run_bed_task` per task."""
    results = [run_bed_task(t) for t in tasks]
    for r in results:
        r.chunk = len(tasks)
    return results


def _from_table_bytes(res: TaskResult) -> TaskResult:
    """A Dask worker's :class:`TaskResult` (its table as Parquet bytes, the generic sweep task)
    reduced to :func:`bed_summary` here."""
    if not res.ok or res.table is None:
        return res
    table = pq.read_table(pa.BufferReader(res.table))
    df = table.to_pandas()
    df.attrs = json.loads(table.schema.metadata[TABLE_META_KEY])
    task = df.attrs["sweep_task"]
    pt = task["points"]["bed"]
    res.summary = {**bed_summary(df, pt["t_skip"], pt["blocks"]), "case": pt["case"],
                   "target_coverage": pt["coverage"], "engine": task["payload"]["backend"],
                   "seed": task["payload"]["seed"]}
    res.table = None
    return res


def run_tasks(tasks: list[Task], workers: int = 0, scheduler: str | None = None) -> list[TaskResult]:
    """The tasks in this process (``workers=0``), on a process pool or on a Dask cluster."""
    if scheduler:
        return [_from_table_bytes(r) for r in run_dask(tasks, scheduler, False)]
    if workers > 0:
        return list(run_pool(tasks, workers, False, None, call=run_bed_chunk))
    return [run_bed_task(t) for t in tasks]


def reference_transport(scene: Scene, plan: BedPlan) -> dict[str, float]:
    """The single-particle reference: mean transport velocity [m/s] of ``ref_particles``
    independent particles (exact reference, ``ref_events`` events each) ± its standard error."""
    df = simulate(scene, backend="reference", n_bounces=plan.ref_events, n_particles=plan.ref_particles, seed=0)
    return mean_sem(transport_velocities(df))


def classical_velocity(scene: Scene) -> float | None:
    """The classical perfectly inelastic, non-slipping mass point's conveying velocity [m/s]
    (:func:`bullet_salt.theory.inelastic_conveyor_velocity`), or None when the installed
    version does not have it yet (the chart then leaves the curve out)."""
    fn = getattr(theory, "inelastic_conveyor_velocity", None)
    return None if fn is None else float(fn(scene))


def _points(results: list[TaskResult]) -> pd.DataFrame:
    """One row per (case, engine, target coverage): block slopes of every seed pooled."""
    rows = []
    ok = [r.summary for r in results if r.ok and r.summary]
    by: dict[tuple, list[dict]] = {}
    for s in ok:
        by.setdefault((s["case"], s["engine"], s["target_coverage"]), []).append(s)
    for (case, engine, cov), group in sorted(by.items()):
        slopes = np.concatenate([g["block_slopes"] for g in group])
        n = len(slopes)
        mean = lambda k: float(np.mean([g[k] for g in group]))   # noqa: E731
        rows.append({"case": case, "engine": engine, "target_coverage": cov, "grains": group[0]["grains"],
                     "coverage": group[0]["coverage"], "layers": group[0]["layers"], "seeds": len(group),
                     "velocity": float(slopes.mean()),
                     "velocity_sem": float(slopes.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
                     "height_mean": mean("height_mean"), "height_top": mean("height_top"),
                     "expansion": mean("expansion"), "temperature": mean("temperature"),
                     "collisions_per_grain_s": mean("collisions_per_grain_s"),
                     "max_overlap_d": max(g["max_overlap_d"] for g in group),
                     "implausible": int(sum(sum(g["plausibility"].values()) for g in group)),
                     "twin_overflow": int(sum(g["twin_overflow"] for g in group)),
                     "loop_s_per_grain_s": float(sum(g["loop_s"] for g in group)
                                                 / sum(g["grain_seconds"] for g in group))})
    return pd.DataFrame(rows)


def crossovers(points: pd.DataFrame, ref: dict[str, float], classical: float | None, engine: str = "bullet"
               ) -> dict[str, Any]:
    """Where each model holds within the sampling noise (2 σ, σ the combined standard errors):
    ``single_holds`` / ``classical_holds``: the coverages at which the bed's velocity agrees with
    the single particle's / the classical mass point's; ``departs_single``: the first coverage
    that does not agree with the single particle (the crossover), ``reaches_classical``: the
    first from which every larger one agrees with the classical mass point (None: never)."""
    p = points[points["engine"] == engine].sort_values("coverage")
    cov, v, s = p["coverage"].to_numpy(), p["velocity"].to_numpy(), p["velocity_sem"].to_numpy()
    single = np.abs(v - ref["mean"]) <= 2.0 * np.hypot(s, ref["sem"])
    out: dict[str, Any] = {"single_holds": cov[single].tolist(),
                           "departs_single": float(cov[~single][0]) if (~single).any() else None}
    # the same against the engine's own single grain (the one-grain bed: the engine's error apart)
    one = (p["grains"] == 1).to_numpy()
    if one.any():
        own = np.abs(v - v[one][0]) <= 2.0 * np.hypot(s, s[one][0])
        out["engine_single_holds"] = cov[own].tolist()
        out["departs_engine_single"] = float(cov[~own][0]) if (~own).any() else None
    if classical is None:
        out.update({"classical_holds": None, "reaches_classical": None})
        return out
    cl = np.abs(v - classical) <= 2.0 * s
    out["classical_holds"] = cov[cl].tolist()
    reach = None
    for i in range(len(cov)):
        if cl[i:].all():
            reach = float(cov[i])
            break
    out["reaches_classical"] = reach
    return out


def study(scene_path: str | Path, quick: bool = False, workers: int = 0, scheduler: str | None = None,
          engines: tuple[str, ...] | None = None) -> dict[str, Any]:
    """Run the bed study (module docstring); returns the plan, every run's summary, the points
    per (setting, engine, coverage), the references and the crossovers per setting."""
    plan = PLANS.pick(quick)
    if engines is None:
        engines = tuple(e for e in ENGINES if e in names() and _available(e))
        if not plan.mujoco_coverages:
            engines = tuple(e for e in engines if e == "bullet")
    scenes = case_scenes(scene_path)
    t0 = time.perf_counter()
    results = run_tasks(make_tasks(scenes, plan, engines), workers, scheduler)
    points = _points(results)
    cases = {}
    notes = []
    for case in plan.cases:
        sc = scenes[case]
        ref = reference_transport(sc, plan)
        cl = classical_velocity(sc)
        if cl is None:
            notes.append("the classical mass point's curve is left out: this version has no "
                         "bullet_salt.theory.inelastic_conveyor_velocity yet")
        cases[case] = {"scene": sc.to_dict(), "gamma": sc.plate.gamma(sc.gravity),
                       "speed_amplitude": sc.plate.speed_amplitude, "reference": ref, "classical": cl,
                       "crossovers": crossovers(points[points["case"] == case], ref, cl)}
    failed = [f"{r.id}: {r.error}" for r in results if not r.ok]
    return {"plan": asdict(plan), "quick": bool(quick), "engines": list(engines),
            "runs": [r.summary for r in results if r.ok], "failed": failed,
            "points": points.to_dict(orient="records"), "cases": cases,
            "notes": sorted(set(notes)) + [f"task failed: {f}" for f in failed],
            "wall_s": time.perf_counter() - t0}


def _available(engine: str) -> bool:
    try:
        get(engine)
        return True
    except InputError:
        return False


CASE_LABELS = {"A": "paper plate, particle A", "B": "paper plate, particle B",
               "sugar": "50 Hz trough, 0.5 mm at 30°, Γ = 2.5, 500 µm sugar"}


def plot_chart(result: dict[str, Any], path: Path) -> Path:
    """The chart: per setting (columns) the conveying velocity against coverage with the
    single-particle reference (band: ± 2 s.e.) and the classical mass point (top), and the bed's
    mean centre height and top over D (bottom)."""
    plt = pyplot()
    points = pd.DataFrame(result["points"])
    cases = list(result["cases"])
    fig, axes = plt.subplots(2, len(cases), figsize=(4.6 * len(cases), 7.2), squeeze=False)
    for j, case in enumerate(cases):
        c = result["cases"][case]
        d = c["scene"]["particle"]["diameter"]
        ax, bx = axes[0, j], axes[1, j]
        for engine, style in (("bullet", "o-"), ("mujoco", "s")):
            p = points[(points["case"] == case) & (points["engine"] == engine)].sort_values("coverage")
            if len(p):
                ax.errorbar(p["coverage"], 1e3 * p["velocity"], yerr=2e3 * p["velocity_sem"], fmt=style,
                            capsize=3, label=f"bed ({ENGINES[engine]}, ± 2 s.e.)")
                if engine == "bullet":
                    bx.plot(p["coverage"], p["height_mean"] / d, "o-", label="mean centre height")
                    bx.plot(p["coverage"], p["height_top"] / d, "^--", label="top of the bed")
        ref = c["reference"]
        ax.axhspan(1e3 * (ref["mean"] - 2 * ref["sem"]), 1e3 * (ref["mean"] + 2 * ref["sem"]), color="C2",
                   alpha=0.25, label="single particle (reference, ± 2 s.e.)")
        if c["classical"] is not None:
            ax.axhline(1e3 * c["classical"], color="C3", ls=":", label="perfectly inelastic mass point")
        for a in (ax, bx):
            a.set_xscale("symlog", linthresh=0.05)
            a.set_xlabel("coverage (projected grain area / plate area)")
        ax.set_title(CASE_LABELS.get(case, case), fontsize=9)
        ax.set_ylabel("conveying velocity [mm/s]")
        bx.set_ylabel("height above the plate [D]")
        ax.legend(fontsize=7)
        bx.legend(fontsize=7)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)
    return path


def summary(result: dict[str, Any]) -> dict[str, Any]:
    """The chart's numbers per setting: the points (coverage, grains, velocity ± s.e., heights),
    the references and the crossovers."""
    points = pd.DataFrame(result["points"])
    out = {}
    for case, c in result["cases"].items():
        p = points[points["case"] == case]
        out[case] = {"reference_mm_s": [1e3 * c["reference"]["mean"], 1e3 * c["reference"]["sem"]],
                     "classical_mm_s": None if c["classical"] is None else 1e3 * c["classical"],
                     "crossovers": c["crossovers"],
                     "points": [{"engine": r.engine, "coverage": round(r.coverage, 4), "grains": int(r.grains),
                                 "velocity_mm_s": round(1e3 * r.velocity, 3),
                                 "sem_mm_s": round(1e3 * r.velocity_sem, 3),
                                 "height_mean_d": round(r.height_mean / c["scene"]["particle"]["diameter"], 3),
                                 "height_top_d": round(r.height_top / c["scene"]["particle"]["diameter"], 3)}
                                for r in p.sort_values(["engine", "coverage"]).itertuples()]}
    return {"cases": out, "notes": result["notes"], "engines": result["engines"]}


def markdown(result: dict[str, Any]) -> str:
    """The result as a Markdown table per setting, with the crossovers."""
    s = summary(result)
    lines = ["# Beds of many grains (bullet-salt bed)", ""]
    for case, c in s["cases"].items():
        ref, cl = c["reference_mm_s"], c["classical_mm_s"]
        lines += [f"## {CASE_LABELS.get(case, case)}", "",
                  f"Single particle (exact reference): {ref[0]:.3f} ± {ref[1]:.3f} mm/s; classical "
                  f"inelastic mass point: {'n/a' if cl is None else f'{cl:.3f} mm/s'}.", "",
                  "| engine | coverage | grains | velocity [mm/s] | ± s.e. | mean height [D] | top [D] |",
                  "|---|---|---|---|---|---|---|"]
        lines += [f"| {p['engine']} | {p['coverage']} | {p['grains']} | {p['velocity_mm_s']} | {p['sem_mm_s']} | "
                  f"{p['height_mean_d']} | {p['height_top_d']} |" for p in c["points"]]
        x = c["crossovers"]
        lines += ["", f"Single-particle model (exact reference) holds (2 σ) at coverages {x['single_holds']}; "
                      f"first departure {x['departs_single']}; against the engine's own single grain: holds at "
                      f"{x.get('engine_single_holds')}, first departure {x.get('departs_engine_single')}; classical "
                      f"mass point within 2 σ at {x['classical_holds']}, from {x['reaches_classical']} on.", ""]
    lines += [f"Note: {n}" for n in s["notes"]]
    return "\n".join(lines) + "\n"


def write_outputs(result: dict[str, Any], out: Path) -> dict[str, Path]:
    """``bed.json`` (everything), ``bed_points.csv``, ``bed_chart.png``, ``bed.md``."""
    out = Path(out)
    paths = {"json": out / "bed.json", "csv": out / "bed_points.csv", "chart": out / "bed_chart.png",
             "md": out / "bed.md"}
    write_json(paths["json"], result)
    buf = _io.StringIO()
    pd.DataFrame(result["points"]).to_csv(buf, index=False)
    atomic_write(paths["csv"], lambda tmp: tmp.write_text(buf.getvalue()))
    plot_chart(result, paths["chart"])
    atomic_write(paths["md"], lambda tmp: tmp.write_text(markdown(result)))
    return paths
