"""``bullet-salt conveyor``: the classical conveyor design rule against real particles
(docs/conveyor.md; a ``validate`` section through :mod:`bullet_salt.report.conveyor_section`).

The classical theory (:func:`bullet_salt.theory.inelastic_conveyor`: e = 0, no slip, no drag)
gives the conveying velocity ratio v / (A ω cos β) as a function of the throw number Γ alone.
The study puts next to it, on the same trough family (stroke at β, frequency f, A from Γ):

1. **The theory's own scene** (e = 0, μ = 1e3, drag off) in every backend: the reference
   (exact; 1/μ from the theory, docs/conveyor_theory.md) and each engine at its default step.
   A backend whose engine limit the scene hits (PyBullet: μ > 10,
   :mod:`bullet_salt.backends.engine_limits`) is recorded as refused, not run; PyBullet runs
   the scene at μ = 10, its cap, as its own series.
2. **The paper's particles** A, B, C with their real e, μ and drag (the scene file), in the
   reference, and in the engines at a few Γ (their error at the step used).
3. **What carries the difference**: each particle with one idealisation switched on at a
   time (e → 0, μ → 1e3, drag off) and all three (the theory's particle), reference only.
4. **The stroke angle**: the same at fixed Γ over β (the theory's ratio does not depend on β).
5. **The engineer's scene**: the industrial trough of issue 23 (50 Hz, 0.5 mm at 30°, a 500 µm
   sugar crystal, e 0.5, μ 0.4) over Γ, reference, and the engines at Γ = 2.5.

Every run is a sweep task (:class:`bullet_salt.studies.sweep.Task`, ``store = "statistics"``)
run on the sweep's executors (process pool, Dask or this process); its transport velocity is
the sweep summary's (Σ displacement / Σ time over the task's particles). Seeds give the
standard error. The design rule "holds" where |v / v_theory − 1| <= ``HOLDS`` (10 %).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable
import os
import json

import numpy as np
import pandas as pd

from .. import theory
from ..backends import engine_limits
from ..io import atomic_write, pyplot, write_json
from ..params import Particle, Plate, Scene, load_scene
from .plans import QuickFull
from .sweep import Task, run_dask, run_pool, run_serial, task_id

__all__ = ["HOLDS", "NO_SLIP_MU", "VARIANTS", "IDEAL_PARTICLE", "SUGAR_BETA_DEG", "SUGAR_FREQUENCY",
           "SUGAR", "ConveyorPlan", "PLANS", "trough", "Point", "points", "refusal", "make_tasks",
           "run_tasks", "collect", "holds_range", "attribution", "study", "COLORS", "ENGINE_MARKERS",
           "VARIANT_STYLE", "figure_chart", "rule_error", "figure_attribution", "markdown",
           "result_from_json", "write_outputs", "summary"]

#: the design rule "holds" for a particle where its velocity is within this of the theory's
HOLDS = 0.10
#: μ standing for "no slip" (the largest Particle accepts; the reference's error is C(Γ)/μ)
NO_SLIP_MU = 1e3
#: the idealisations switched on one at a time: name -> scene changes
VARIANTS = {"real": {}, "e=0": {"particle.restitution": 0.0},
            "no slip": {"particle.friction": NO_SLIP_MU}, "no drag": {"drag": False},
            "ideal": {"particle.restitution": 0.0, "particle.friction": NO_SLIP_MU, "drag": False}}
#: the theory's own particle (the mass point carries no size without drag)
IDEAL_PARTICLE = Particle(diameter=500e-6, density=2500.0, restitution=0.0, friction=NO_SLIP_MU)
#: the industrial trough of issue 23 (stroke angle [°], frequency [Hz]) and its sugar crystal
SUGAR_BETA_DEG, SUGAR_FREQUENCY = 30.0, 50.0
SUGAR = Particle(diameter=500e-6, density=1590.0, restitution=0.5, friction=0.4)


@dataclass(frozen=True)
class ConveyorPlan:
    """Sizes of the study (one of :data:`PLANS`). Simulated time per task in drive periods;
    ``skip``: events skipped per particle (transient); engines run ``engine_periods`` per task
    at ``engine_dt``."""
    gammas: tuple[float, ...]
    beta_deg: float = 45.0
    frequency: float = 280.0
    betas_deg: tuple[float, ...] = (15.0, 30.0, 45.0, 60.0, 75.0)
    beta_gamma: float = 2.0
    seeds: tuple[int, ...] = (0, 1, 2)
    n_particles: int = 4
    periods: int = 3000
    skip: int = 50
    particles: tuple[str, ...] = ("A", "B", "C")
    engines: tuple[str, ...] = ("bullet", "mujoco")
    engine_gammas: tuple[float, ...] = (1.2, 2.0, 3.0, 11.05)
    engine_scenes: tuple[str, ...] = ("ideal", "A", "B", "C")
    engine_particles: int = 2
    engine_periods: int = 2000
    engine_dt: float = 1e-5
    sugar_gammas: tuple[float, ...] = (1.2, 1.5, 2.0, 2.5, 3.0)
    sugar_engine_gamma: float | None = 2.5
    sugar_engine_periods: int = 100
    theory_points: int = 400


PLANS = QuickFull(
    full=ConveyorPlan(gammas=(1.05, 1.2, 1.5, 2.0, 2.5, 3.0, 3.25, 3.5, 4.0, 5.0, 7.0, 9.0, 11.05)),
    quick=ConveyorPlan(gammas=(1.2, 2.0, 3.0), betas_deg=(30.0, 60.0), seeds=(0,), n_particles=2,
                       periods=400, skip=20, particles=("A",), engine_gammas=(2.0,),
                       engine_scenes=("ideal",), engine_particles=1, engine_periods=150,
                       sugar_gammas=(2.5,), sugar_engine_gamma=None, theory_points=60),
)


def trough(gamma: float, beta_deg: float, frequency: float, particle: Particle, base: Scene | None = None,
           ) -> Scene:
    """The trough of throw number Γ (horizontal): x_s = A cos β sin ωt, y_s = A sin β sin ωt with
    A = Γ g / (ω² sin β); fluid and gravity from ``base`` (default air, 9.81)."""
    g = 9.81 if base is None else base.gravity
    beta = math.radians(beta_deg)
    w = 2.0 * math.pi * frequency
    a = gamma * g / (w * w * math.sin(beta))
    kw = {} if base is None else {"fluid": base.fluid, "gravity": base.gravity, "drag": base.drag}
    return Scene(Plate(ax=a * math.cos(beta), ay=a * math.sin(beta), frequency=frequency),
                 particle, **kw)


@dataclass(frozen=True)
class Point:
    """One series point of the chart: what is run (scene, backend, options) and its labels."""
    series: str                 # "ideal", "particle", "beta", "sugar"
    particle: str               # "ideal", "A", "B", "C", "sugar"
    variant: str                # a VARIANTS key
    backend: str
    gamma: float
    beta_deg: float
    frequency: float
    scene: Scene
    options: dict[str, Any] = field(default_factory=dict)
    n_particles: int = 4
    periods: int = 1000
    label: str = ""             # e.g. "PyBullet at μ = 10 (its cap)"

    def key(self) -> tuple:
        return (self.series, self.particle, self.variant, self.backend, self.label, self.gamma,
                self.beta_deg, self.frequency)


def points(scene_path: str | Path, plan: ConveyorPlan) -> list[Point]:
    """Every point of the study (module docstring, 1-5)."""
    out: list[Point] = []
    base = {p: load_scene(scene_path, p) for p in plan.particles}
    f, b = plan.frequency, plan.beta_deg
    for g in plan.gammas:
        ideal = trough(g, b, f, IDEAL_PARTICLE).replace(drag=False)
        out.append(Point("ideal", "ideal", "ideal", "reference", g, b, f, ideal, n_particles=plan.n_particles,
                         periods=plan.periods))
        for p, sc in base.items():
            real = trough(g, b, f, sc.particle, sc)
            for v, change in VARIANTS.items():
                out.append(Point("particle", p, v, "reference", g, b, f, real.replace(**change) if change else real,
                                 n_particles=plan.n_particles, periods=plan.periods))
    for g in plan.engine_gammas:
        ideal = trough(g, b, f, IDEAL_PARTICLE).replace(drag=False)
        for e in plan.engines:
            opt = {"dt": plan.engine_dt}
            kw = dict(n_particles=plan.engine_particles, periods=plan.engine_periods)
            if "ideal" in plan.engine_scenes:
                out.append(Point("ideal", "ideal", "ideal", e, g, b, f, ideal, opt, **kw))
                if e == "bullet":
                    capped = ideal.replace(**{"particle.friction": engine_limits.BULLET_MAX_FRICTION})
                    out.append(Point("ideal", "ideal", "ideal", e, g, b, f, capped, opt,
                                     label="μ = 10 (its cap)", **kw))
            for p, sc in base.items():
                if p in plan.engine_scenes:
                    out.append(Point("particle", p, "real", e, g, b, f, trough(g, b, f, sc.particle, sc), opt, **kw))
    for bd in plan.betas_deg:
        g = plan.beta_gamma
        out.append(Point("beta", "ideal", "ideal", "reference", g, bd, f,
                         trough(g, bd, f, IDEAL_PARTICLE).replace(drag=False),
                         n_particles=plan.n_particles, periods=plan.periods))
        for p, sc in base.items():
            out.append(Point("beta", p, "real", "reference", g, bd, f, trough(g, bd, f, sc.particle, sc),
                             n_particles=plan.n_particles, periods=plan.periods))
    for g in plan.sugar_gammas:
        sc = trough(g, SUGAR_BETA_DEG, SUGAR_FREQUENCY, SUGAR)
        out.append(Point("sugar", "sugar", "real", "reference", g, SUGAR_BETA_DEG, SUGAR_FREQUENCY, sc,
                         n_particles=plan.n_particles, periods=max(plan.periods // 10, 60)))
    if plan.sugar_engine_gamma is not None:
        g = plan.sugar_engine_gamma
        sc = trough(g, SUGAR_BETA_DEG, SUGAR_FREQUENCY, SUGAR)
        for e in plan.engines:
            out.append(Point("sugar", "sugar", "real", e, g, SUGAR_BETA_DEG, SUGAR_FREQUENCY, sc,
                             {"dt": plan.engine_dt}, n_particles=plan.engine_particles,
                             periods=plan.sugar_engine_periods))
    return out


def refusal(point: Point) -> str | None:
    """Why an engine cannot run the point as given (:mod:`~bullet_salt.backends.engine_limits`),
    or None. Checked here so that no engine runs a clamped value silently, whether or not the
    backend refuses it itself."""
    if point.backend not in engine_limits.ENGINES:
        return None
    hits = engine_limits.limits(point.backend, point.scene, dt=point.options.get("dt", 1e-5))
    return engine_limits.refusal_message(hits) if hits else None


def make_tasks(pts: Iterable[Point], plan: ConveyorPlan) -> tuple[list[Task], dict[str, list[Point]]]:
    """One sweep task per (point, seed) that is not refused; returns the tasks and, per task
    id, the points it serves."""
    tasks: dict[str, Task] = {}
    serves: dict[str, list[Point]] = {}
    for pt in pts:
        if refusal(pt) is not None:
            continue
        for seed in plan.seeds:
            payload = {"scene": pt.scene.to_dict(), "backend": pt.backend, "options": dict(pt.options),
                       "seed": int(seed), "n_bounces": None, "n_particles": pt.n_particles,
                       "skip": plan.skip, "t_end": pt.periods / pt.frequency,
                       "store": "statistics", "definition": "flight"}
            tid = task_id(payload)
            tasks.setdefault(tid, Task(tid, payload, points={"conveyor": {"gamma": pt.gamma}}))
            serves.setdefault(tid, []).append(pt)
    return list(tasks.values()), serves


def run_tasks(tasks: list[Task], workers: int, scheduler: str | None = None):
    """The sweep executors: Dask (``scheduler``), a local pool (``workers`` >= 1) or this
    process (0). Yields :class:`bullet_salt.studies.sweep.TaskResult`."""
    if not tasks:
        return iter(())
    if scheduler:
        return run_dask(tasks, scheduler, "stream")
    if workers == 0:
        return run_serial(tasks, "stream")
    return run_pool(tasks, min(workers, len(tasks)), "stream")


def _theory_ratio(scene: Scene) -> float:
    c = theory.conveyor_parameters(scene)
    if c["throw_number"] <= 1.0:
        return 0.0
    return theory.inelastic_conveyor(c["throw_number"], c["vibration_angle"], c["inclination"]).velocity_ratio


def collect(pts: list[Point], plan: ConveyorPlan, results: Iterable, serves: dict[str, list[Point]]
            ) -> pd.DataFrame:
    """One row per point: velocity [m/s] (mean over seeds) and its standard error, the ratio
    v / (A ω cos β), the theory's ratio, the relative difference to the theory and, for the
    engines, to the reference's same scene; refused points with the reason."""
    per: dict[tuple, list[float]] = {}
    errors: dict[tuple, str] = {}
    for res in results:
        for pt in serves.get(res.id, []):
            if res.ok:
                per.setdefault(pt.key(), []).append(float(res.summary["transport_velocity"]))
            else:
                errors[pt.key()] = res.error or "failed"
    rows = []
    for pt in pts:
        c = theory.conveyor_parameters(pt.scene)
        vs = np.asarray(per.get(pt.key(), []), dtype=float)
        why = refusal(pt) or errors.get(pt.key())
        v = float(vs.mean()) if len(vs) else math.nan
        sem = float(vs.std(ddof=1) / math.sqrt(len(vs))) if len(vs) > 1 else math.nan
        th = _theory_ratio(pt.scene)
        rows.append({"series": pt.series, "particle": pt.particle, "variant": pt.variant,
                     "backend": pt.backend, "label": pt.label, "gamma": pt.gamma, "beta_deg": pt.beta_deg,
                     "frequency": pt.frequency, "dt": pt.options.get("dt"),
                     "restitution": pt.scene.particle.restitution, "friction": pt.scene.particle.friction,
                     "drag": pt.scene.drag, "n_seeds": int(len(vs)), "velocity": v, "velocity_sem": sem,
                     "ratio": v / c["speed_scale"], "ratio_sem": sem / c["speed_scale"],
                     "theory_ratio": th, "vs_theory": v / c["speed_scale"] / th - 1.0 if th > 0 else math.nan,
                     "refused": why or ""})
    df = pd.DataFrame(rows)
    # engines against the reference's same scene (same series, particle, variant, Γ, β, f)
    ref = df[df.backend == "reference"].set_index(["series", "particle", "variant", "gamma", "beta_deg", "frequency"])
    vs_ref, vs_ref_sem = [], []
    for r in df.itertuples():
        k = (r.series, r.particle, r.variant, r.gamma, r.beta_deg, r.frequency)
        if r.backend == "reference" or k not in ref.index:
            vs_ref.append(math.nan), vs_ref_sem.append(math.nan)
            continue
        rv, rs = float(ref.loc[k, "velocity"]), float(ref.loc[k, "velocity_sem"])
        vs_ref.append(r.velocity / rv - 1.0)
        vs_ref_sem.append(abs(r.velocity / rv) * math.hypot(r.velocity_sem / r.velocity if r.velocity else 0.0,
                                                               rs / rv if rv else 0.0))
    df["vs_reference"], df["vs_reference_sem"] = vs_ref, vs_ref_sem
    return df


def holds_range(df: pd.DataFrame, particle: str) -> dict[str, Any]:
    """Where the design rule holds for ``particle`` (reference, real particle, the Γ grid):
    the Γ values with |v / v_theory − 1| <= HOLDS, and the largest over- and under-prediction
    of the theory (v_theory / v − 1) with the Γ where each occurs."""
    d = df[(df.series == "particle") & (df.particle == particle) & (df.variant == "real")
           & (df.backend == "reference")].sort_values("gamma")
    d = d[np.isfinite(d.vs_theory)]
    if d.empty:
        return {"holds_at": [], "over": math.nan, "over_gamma": math.nan, "under": math.nan,
                "under_gamma": math.nan}
    pred = 1.0 / (1.0 + d.vs_theory.to_numpy()) - 1.0        # theory / real − 1
    i, j = int(np.argmax(pred)), int(np.argmin(pred))
    return {"holds_at": [float(g) for g, x in zip(d.gamma, d.vs_theory) if abs(x) <= HOLDS],
            "over": float(pred[i]), "over_gamma": float(d.gamma.iloc[i]),
            "under": float(pred[j]), "under_gamma": float(d.gamma.iloc[j])}


def attribution(df: pd.DataFrame, particle: str) -> list[dict[str, Any]]:
    """Per Γ: the real velocity ratio, the theory's, and what switching each idealisation on
    alone adds (Δ = ratio with it − real ratio; e = 0, no slip, no drag), and the rest (the
    interaction: theory − real − ΣΔ)."""
    d = df[(df.series == "particle") & (df.particle == particle) & (df.backend == "reference")]
    out = []
    for g, grp in d.groupby("gamma"):
        r = dict(zip(grp.variant, grp.ratio))
        real = r.get("real", math.nan)
        deltas = {v: r.get(v, math.nan) - real for v in ("e=0", "no slip", "no drag")}
        th = float(grp.theory_ratio.iloc[0])
        out.append({"gamma": float(g), "real": real, "theory": th, "ideal_run": r.get("ideal", math.nan),
                    **{f"delta {k}": v for k, v in deltas.items()},
                    "interaction": th - real - sum(deltas.values())})
    return out


def study(scene_path: str | Path, quick: bool = False, plan: ConveyorPlan | None = None,
          workers: int | None = None, scheduler: str | None = None) -> dict[str, Any]:
    """Run the study; returns ``plan``, the ``table`` (:func:`collect`), the dense ``theory``
    curve, per particle ``holds`` and ``attribution``, and the ``engines`` rows."""
    plan = PLANS.pick(quick) if plan is None else plan
    if workers is None:
        workers = 0 if quick else max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                                      else (os.cpu_count() or 1))
    pts = points(scene_path, plan)
    tasks, serves = make_tasks(pts, plan)
    results = run_tasks(tasks, workers, scheduler)
    try:
        df = collect(pts, plan, results, serves)
    finally:
        close = getattr(results, "close", None)
        if close:
            close()
    g = np.linspace(1.0, max(plan.gammas) * 1.02, plan.theory_points)
    curve = [{"gamma": float(x), **{k: getattr(r, k) for k in ("regime", "flight_fraction", "velocity_ratio",
                                                             "takeoff_phase")}}
             for x, r in ((x, theory.inelastic_conveyor(float(x))) for x in g)]
    particles = list(plan.particles) + (["sugar"] if plan.sugar_gammas else [])
    return {"plan": asdict(plan), "n_tasks": len(tasks), "table": df, "theory": curve,
            "holds": {p: holds_range(df if p != "sugar" else _sugar_as_particle(df), p) for p in particles},
            "attribution": {p: attribution(df, p) for p in plan.particles},
            "engines": df[df.backend != "reference"].to_dict("records")}


def _sugar_as_particle(df: pd.DataFrame) -> pd.DataFrame:
    d = df[(df.series == "sugar")].copy()
    d["series"] = "particle"
    return d


# --- outputs -------------------------------------------------------------------------------

COLORS = {"ideal": "k", "A": "tab:blue", "B": "tab:orange", "C": "tab:green", "sugar": "tab:purple"}
ENGINE_MARKERS = {"bullet": "s", "mujoco": "^"}
VARIANT_STYLE = {"real": "-", "e=0": "--", "no slip": ":", "no drag": "-.", "ideal": (0, (6, 2, 1, 2, 1, 2))}


def figure_chart(result: dict[str, Any], path: Path) -> None:
    """Four panels: (a) v/(Aω cos β) against Γ (theory, the e = 0 no-slip scene in every backend,
    A, B, C and the sugar crystal); (b) real / theory with the ±10 % band; (c) against β at fixed
    Γ; (d) the engines' error against the reference at the step used."""
    plt = pyplot()
    df = result["table"]
    fig, ax = plt.subplots(2, 2, figsize=(12, 9))
    a, b, c, d = ax.ravel()
    th = pd.DataFrame(result["theory"])
    a.plot(th.gamma, th.velocity_ratio, "k-", lw=1.2, label="classical theory (e = 0, no slip, no drag)")
    for lim in (theory.SINGLE_FLIGHT_LIMIT, theory.PERIOD_ONE_LIMIT):
        for x in (a, b):
            x.axvline(lim, color="0.7", lw=0.8, ls=":")
    ide = df[(df.series == "ideal") & (df.backend == "reference")].sort_values("gamma")
    a.plot(ide.gamma, ide.ratio, "ko", ms=4, mfc="none", label="e = 0, μ = 1e3 scene: reference")
    for e, m in ENGINE_MARKERS.items():
        for lab, mfc in (("", "none"), ("μ = 10 (its cap)", "k")):
            s = df[(df.series == "ideal") & (df.backend == e) & (df.label == lab) & (df.refused == "")]
            if len(s):
                a.plot(s.gamma, s.ratio, "k" + m, ms=6, mfc=mfc, ls="none",
                       label=f"e = 0 scene: {e}" + (f" at {lab}" if lab else ""))
    for p in [x for x in df.particle.unique() if x not in ("ideal",)]:
        ser = "sugar" if p == "sugar" else "particle"
        s = df[(df.series == ser) & (df.particle == p) & (df.variant == "real") & (df.backend == "reference")]
        s = s.sort_values("gamma")
        lab = (f"sugar crystal (β = {SUGAR_BETA_DEG:g}°, {SUGAR_FREQUENCY:g} Hz)" if p == "sugar"
               else f"particle {p}")
        a.errorbar(s.gamma, s.ratio, yerr=s.ratio_sem, color=COLORS.get(p, "0.5"), marker=".", label=lab, lw=1.0)
        b.plot(s.gamma, 1.0 + s.vs_theory, color=COLORS.get(p, "0.5"), marker=".", label=lab)
        for e, m in ENGINE_MARKERS.items():
            t = df[(df.series == ser) & (df.particle == p) & (df.backend == e) & (df.refused == "")]
            if len(t):
                a.plot(t.gamma, t.ratio, m, color=COLORS.get(p, "0.5"), mfc="none", ls="none")
    a.set_xlabel("throw number Γ = A ω² sin β / g")
    a.set_ylabel("conveying velocity v / (A ω cos β)")
    a.set_title("(a) conveying velocity (markers: engines at the step used)")
    a.legend(fontsize=7)
    b.axhspan(1 - HOLDS, 1 + HOLDS, color="0.9")
    b.axhline(1.0, color="k", lw=0.8)
    b.set_xlabel("Γ")
    b.set_ylabel("v (real particle) / v (theory)")
    b.set_title(f"(b) where the design rule holds (grey: ±{HOLDS:.0%})")
    b.legend(fontsize=7)
    be = df[df.series == "beta"]
    for p, grp in be.groupby("particle"):
        grp = grp.sort_values("beta_deg")
        c.plot(grp.beta_deg, grp.ratio, marker="o" if p == "ideal" else ".", color=COLORS.get(p, "0.5"),
               label="e = 0, μ = 1e3 (reference)" if p == "ideal" else f"particle {p}")
    if len(be):
        c.axhline(float(be.theory_ratio.iloc[0]), color="k", lw=1.0, label="theory (independent of β)")
        c.set_title(f"(c) stroke angle at Γ = {float(be.gamma.iloc[0]):g}")
    c.set_xlabel("stroke angle β [°]")
    c.set_ylabel("v / (A ω cos β)")
    c.legend(fontsize=7)
    eng = df[(df.backend != "reference") & (df.refused == "") & np.isfinite(df.vs_reference)]
    for r in eng.itertuples():
        col = COLORS.get(r.particle, "0.5")
        mfc = "k" if r.label else "none"
        rule = 100 * rule_error(r)
        d.plot([r.gamma, r.gamma], [-rule, rule], color=col, lw=6, alpha=0.15, solid_capstyle="butt")
        d.errorbar(r.gamma, 100 * r.vs_reference, yerr=100 * r.vs_reference_sem if np.isfinite(r.vs_reference_sem) else None,
                   marker=ENGINE_MARKERS.get(r.backend, "o"), color=col, mfc=mfc, ls="none")
    d.axhline(0.0, color="k", lw=0.8)
    d.axhspan(-100 * engine_limits.TRANSPORT_TARGET, 100 * engine_limits.TRANSPORT_TARGET, color="0.9")
    d.set_xlabel("Γ")
    d.set_ylabel("engine − reference [% of the reference]")
    dts = sorted({r.dt for r in eng.itertuples()})
    d.set_title(f"(d) engines at dt = {', '.join(f'{x:g}' for x in dts)} s (■ PyBullet, ▲ MuJoCo; "
                f"bars: step rule; grey ±{engine_limits.TRANSPORT_TARGET:.1%})", fontsize=9)
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)


def rule_error(row: Any) -> float:
    """The step rule's expected transport error (:func:`engine_limits.transport_error`) of a
    table row's scene at its dt (the rule reads e, Γ and ω only)."""
    sc = trough(float(row.gamma), float(row.beta_deg), float(row.frequency),
                Particle(diameter=500e-6, density=2500.0, restitution=float(row.restitution),
                         friction=float(row.friction)))
    return engine_limits.transport_error(sc, float(row.dt))


def figure_attribution(result: dict[str, Any], path: Path) -> None:
    """Per particle: v/(Aω cos β) against Γ for the real particle, each idealisation alone and all
    three, with the theory."""
    plt = pyplot()
    df = result["table"]
    parts = [p for p in result["attribution"]]
    fig, axes = plt.subplots(1, max(len(parts), 1), figsize=(5 * max(len(parts), 1), 4), squeeze=False)
    th = pd.DataFrame(result["theory"])
    for ax, p in zip(axes[0], parts):
        ax.plot(th.gamma, th.velocity_ratio, "k-", lw=1.0, label="theory")
        d = df[(df.series == "particle") & (df.particle == p) & (df.backend == "reference")]
        for v, grp in d.groupby("variant"):
            grp = grp.sort_values("gamma")
            ax.plot(grp.gamma, grp.ratio, ls=VARIANT_STYLE.get(v, "-"), marker=".", color=COLORS.get(p, "0.5"),
                    label=v)
        ax.set_title(f"particle {p}: one idealisation at a time")
        ax.set_xlabel("Γ")
        ax.set_ylabel("v / (A ω cos β)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    atomic_write(path, lambda q: fig.savefig(q, dpi=110, format="png"))
    plt.close(fig)


def _pct(x: float) -> str:
    return "n/a" if not np.isfinite(x) else f"{100 * x:+.1f} %"


def _short(text: str, n: int = 80) -> str:
    return text if len(text) <= n else text[:n].rsplit(" ", 1)[0] + " …"


def markdown(result: dict[str, Any]) -> str:
    """The study's summary as Markdown (written to conveyor.md)."""
    df = result["table"]
    lines = ["# Conveyor chart: the classical design rule against real particles", "",
             f"Trough: β = {result['plan']['beta_deg']:g}°, f = {result['plan']['frequency']:g} Hz; "
             f"{result['n_tasks']} sweep tasks (store = statistics). The rule holds where "
             f"|v/v_theory − 1| ≤ {HOLDS:.0%}.", "",
             "| particle | holds at Γ | theory/real − 1: largest (over-prediction) | smallest (under-prediction if < 0) |",
             "|---|---|---|---|"]
    for p, h in result["holds"].items():
        lines.append(f"| {p} | {', '.join(f'{g:g}' for g in h['holds_at']) or 'nowhere on the grid'} | "
                     f"{_pct(h['over'])} at Γ = {h['over_gamma']:g} | {_pct(h['under'])} at Γ = {h['under_gamma']:g} |")
    lines += ["", "What carries the difference (reference; Δ = ratio with the idealisation alone − real):", "",
              "| particle | Γ | real | theory | Δ e=0 | Δ no slip | Δ no drag | interaction |", "|---|---|---|---|---|---|---|---|"]
    for p, rows in result["attribution"].items():
        for r in rows:
            lines.append(f"| {p} | {r['gamma']:g} | {r['real']:.3f} | {r['theory']:.3f} | {r['delta e=0']:+.3f} | "
                         f"{r['delta no slip']:+.3f} | {r['delta no drag']:+.3f} | {r['interaction']:+.3f} |")
    lines += ["", "Engines at the step used, against the reference's same scene:", "",
              "| scene | backend | Γ | dt [s] | v/(Aω cos β) | vs reference | step rule | vs theory | refused |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in df[df.backend != "reference"].itertuples():
        name = r.particle + (f" ({r.label})" if r.label else "")
        lines.append(f"| {name} | {r.backend} | {r.gamma:g} | {r.dt:g} | {r.ratio:.4f} | "
                     f"{_pct(r.vs_reference)} ± {100 * r.vs_reference_sem:.2f} | ±{100 * rule_error(r):.2f} % | "
                     f"{_pct(r.vs_theory)} | {_short(r.refused)} |")
    return "\n".join(lines) + "\n"


def result_from_json(path: str | Path) -> dict[str, Any]:
    """The study's result rebuilt from its conveyor.json (to redraw the figures and tables)."""
    s = json.loads(Path(path).read_text())
    df = pd.DataFrame(s["points"])
    text = ("series", "particle", "variant", "backend", "label", "refused")
    for c in df.columns:
        df[c] = df[c].fillna("") if c in text else pd.to_numeric(df[c].astype(object).where(df[c].notna(), np.nan))
    return {**s, "table": df}


def write_outputs(result: dict[str, Any], out_dir: Path) -> dict[str, Path]:
    """conveyor.csv (every point), conveyor.json (plan, theory curve, holds, attribution),
    conveyor.md, conveyor_chart.png, conveyor_attribution.png."""
    out_dir = Path(out_dir)
    paths = {"csv": out_dir / "conveyor.csv", "json": out_dir / "conveyor.json", "md": out_dir / "conveyor.md",
             "chart": out_dir / "conveyor_chart.png", "attribution": out_dir / "conveyor_attribution.png"}
    atomic_write(paths["csv"], lambda p: result["table"].to_csv(p, index=False))
    write_json(paths["json"], summary(result))
    atomic_write(paths["md"], lambda p: p.write_text(markdown(result), encoding="utf-8"))
    figure_chart(result, paths["chart"])
    figure_attribution(result, paths["attribution"])
    return paths


def summary(result: dict[str, Any]) -> dict[str, Any]:
    """JSON-ready summary: plan, theory curve, holds, attribution, engine rows."""
    return {"plan": result["plan"], "n_tasks": result["n_tasks"], "holds_tolerance": HOLDS,
            "theory": result["theory"], "holds": result["holds"], "attribution": result["attribution"],
            "engines": result["engines"],
            "points": result["table"].to_dict("records")}
