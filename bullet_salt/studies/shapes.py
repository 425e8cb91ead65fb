"""The effective mass point of a grain (``bullet-salt shapes``; a ``validate`` section through
:mod:`bullet_salt.report.shapes_section`; docs/grains.md).

For each grain of :data:`GRAINS` (every one of the volume of particle A of the scene, its
density, e and μ) on each plate of :data:`SETTINGS` (the paper's plate and an industrial
conveyor: 50 Hz, a 0.5 mm stroke at 30° to the trough) a time-stepping engine (PyBullet by
default: it runs every shape with sliding friction within its fixed-step floor) runs a batch
of grains from seeded random drops and orientations; the table becomes what a camera records
(:func:`bullet_salt.studies.calibrate.camera_table`: the centre of mass's bounces), its
quantiles the targets (:func:`~bullet_salt.studies.calibrate.measured_targets`), and the mass
point's (e, μ) are fitted to them with the exact reference
(:func:`~bullet_salt.studies.calibrate.fit`, the grain's D_v and density). Reported per grain
and plate: the fitted (e, μ) ± σ (the fit's curvature σ, and its seed-replicate spread when the
plan has replicates), χ²/dof (about 1: a mass point describes the grain; much larger: no mass
point does), and the conveying velocity (mean net x drift over the batch ± s.e.) against the
engine's rotating solid sphere of the same volume ("sphere"). The engine's mass point (the
sphere without rotation, "mass point") is the method's control: its fit must give back the
input (e, μ) with χ²/dof near 1.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import RefusedSetting
from ..io import atomic_write, pyplot, write_json
from ..params import Particle, Plate, Scene, load_scene
from ..simulate import simulate
from . import calibrate as cal
from .plans import QuickFull

__all__ = ["GRAINS", "PLANS", "SETTINGS", "ShapesPlan", "grain_particle", "stage_cost", "study",
           "summary_rows", "write_outputs"]

#: grain name -> (shape keywords in units of the sphere's diameter D, except counts and seeds);
#: every grain is scaled to the sphere's volume (D_v = D)
GRAINS = {
    "mass point": {"mass_point": True},
    "sphere": {},
    "cube": {"shape": "box", "size": (1.0, 1.0, 1.0)},
    "rod 3:1": {"shape": "capsule", "size": (3.0, 1.0)},
    "ellipsoid 2:1:1": {"shape": "ellipsoid", "size": (2.0, 1.0, 1.0)},
    "agglomerate 8": {"shape": "clump", "size": (1.0,), "clump_count": 8, "clump_seed": 3},
}
#: plate name -> (Plate, time step [s])
SETTINGS = {
    "paper plate": (None, 1e-5),
    "conveyor 50 Hz": (Plate(ax=0.5e-3 * math.cos(math.radians(30.0)), ay=0.5e-3 * math.sin(math.radians(30.0)),
                             frequency=50.0), 2e-5),
}


@dataclass(frozen=True)
class ShapesPlan:
    """Sizes of the study: grains and plates run, grains per batch, simulated time per grain
    [s], transient events skipped per grain, the engine, and the mass-point fit's settings."""
    grains: tuple[str, ...]
    settings: tuple[str, ...]
    n_grains: int
    t_sim: float
    skip: int
    backend: str
    fit: cal.FitSettings


#: the smoke fit of ``--quick`` and the report's quick section: a 2 x 1 grid and a few
#: Nelder-Mead steps (about a dozen reference evaluations; too small for conclusions). Every
#: plan fits the Nelder-Mead point with central differences (``surface=False``), as measured in
#: docs/grains.md: the calibration's response surface is not tried on grains yet
QUICK_FIT = cal.FitSettings(n_samples=3, grid_e=(0.6, 0.9), grid_mu=(0.1,), max_evals=4,
                            n_replicates=0, surface=False)
FULL_FIT = cal.FitSettings(n_samples=10, grid_e=(0.4, 0.7, 0.85, 0.95), grid_mu=(0.03, 0.1, 0.2, 0.35),
                           max_evals=40, n_replicates=2, surface=False)
#: the reduced plan ``validate`` runs by default (no --quick, no --full): the control, the sphere
#: and two grains on the paper's plate, 8 grains x 1 s, a 3 x 3 grid and 20 Nelder-Mead steps
DEFAULT_FIT = cal.FitSettings(n_samples=6, grid_e=(0.7, 0.85, 0.95), grid_mu=(0.05, 0.1, 0.3), max_evals=20,
                              n_replicates=0, surface=False)
PLANS = QuickFull(
    default=ShapesPlan(("mass point", "sphere", "cube", "rod 3:1"), ("paper plate",), 8, 1.0, 5, "bullet",
                       DEFAULT_FIT),
    # 24 grains: a grain's own drift is heavy-tailed (it can tumble forward for a second), so
    # 8 grains x 2 s gave a cube's transport 10 ± 5 mm/s in one engine and 38 ± 6 in the other
    # from the same seed, and 12-20 ± 5-10 in both from other seeds and steps (docs/grains.md)
    full=ShapesPlan(tuple(GRAINS), tuple(SETTINGS), 24, 2.0, 5, "bullet", FULL_FIT),
    # a smoke run (CI): the sphere and a cube on the paper's plate, 3 grains x 0.3 s
    quick=ShapesPlan(("sphere", "cube"), ("paper plate",), 3, 0.3, 3, "bullet", QUICK_FIT),
)


#: bare PyBullet steps (:func:`bullet_salt.studies.plans.bare_step_seconds`) per engine
#: grain-step and per reference event of a fit (scripts/bench_grains.py; one full study's CPU
#: time, 2026-12-22: about 4 min for 12 cases)
GRAIN_STEP_COST, REFERENCE_EVENT_COST = 1.5, 1.0
#: resolved bounces per grain and simulated second (particle A's volume, measured: 17-48)
BOUNCES_PER_GRAIN_SECOND = 35.0


def stage_cost(plan: ShapesPlan) -> float:
    """Estimated CPU cost of :func:`study` at ``plan`` in bare PyBullet steps (for the report's
    progress line): each grain's engine steps, and each fit's reference evaluations (grid,
    Nelder-Mead, Jacobian, validation, refits), each of ``n_samples`` samples as long as the
    camera table (about two events per resolved bounce)."""
    f = plan.fit
    n_evals = len(f.grid_e) * len(f.grid_mu) + f.max_evals + 8 + f.n_replicates * (f.max_evals + 1)
    total = 0.0
    for sname in plan.settings:
        dt = SETTINGS[sname][1]
        engine = plan.n_grains * plan.t_sim / dt * GRAIN_STEP_COST
        fit = n_evals * f.n_samples * 2.0 * BOUNCES_PER_GRAIN_SECOND * plan.n_grains * plan.t_sim * REFERENCE_EVENT_COST
        total += len(plan.grains) * (engine + fit)
    return total


def grain_particle(sphere: Particle, name: str) -> Particle:
    """The grain ``name`` of :data:`GRAINS` with ``sphere``'s volume, density, e and μ."""
    spec = dict(GRAINS[name])
    if not spec or spec.get("mass_point"):
        return sphere
    d = sphere.diameter
    size = tuple(x * d for x in spec.pop("size"))
    q = Particle(density=sphere.density, restitution=sphere.restitution, friction=sphere.friction,
                 size=size, **spec)
    k = d / q.diameter                           # scale every dimension to the sphere's volume
    return Particle(density=sphere.density, restitution=sphere.restitution, friction=sphere.friction,
                    size=tuple(x * k for x in size), **spec)


def transport(df: pd.DataFrame) -> tuple[float, float]:
    """Conveying velocity [m/s]: per grain (x_last - x_first)/(t_last - t_first), mean and s.e."""
    g = df.groupby("particle")
    v = ((g.x.last() - g.x.first()) / (g.t.last() - g.t.first())).to_numpy()
    v = v[np.isfinite(v)]
    return float(v.mean()), float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else math.nan


def _run_engine(scene: Scene, plan: ShapesPlan, dt: float, seed: int,
                mass_point: bool = False) -> tuple[pd.DataFrame, float]:
    opts: dict[str, Any] = {"dt": dt}
    if scene.particle.is_sphere and not mass_point:
        opts.update(rotation=True, inertia_factor=0.4)
    t0 = time.perf_counter()
    df = simulate(scene, plan.backend, n_bounces=None, t_end=plan.t_sim, n_particles=plan.n_grains, seed=seed,
                  skip=plan.skip, **opts)
    return df, time.perf_counter() - t0


def one(scene: Scene, name: str, plan: ShapesPlan, dt: float, seed: int = 11) -> dict[str, Any]:
    """One grain on one plate: the engine's table, its camera table, the mass-point fit."""
    df, wall = _run_engine(scene, plan, dt, seed, bool(GRAINS[name].get("mass_point")))
    cam = cal.camera_table(df, plan.fit.resolution, plan.fit.definition)
    targets = cal.measured_targets(cam, name)
    mp = Scene(scene.plate, Particle(scene.particle.diameter, scene.particle.density,
                                     scene.particle.restitution, scene.particle.friction),
               scene.fluid, scene.gravity, scene.drag)
    t0 = time.perf_counter()
    res = cal.fit(mp, targets, ("e", "mu"), plan.fit)
    v, v_se = transport(df)
    worst = sorted(res["residuals"], key=lambda t: -abs(t["residual"]) if t["fitted"] else 0.0)[:3]
    return {"grain": name, "shape": scene.particle.shape, "n_events": int(len(df)),
            "n_bounces": int(len(cam)), "e": res["params"]["e"], "mu": res["params"]["mu"],
            "sigma_e": res["sigma_curvature"]["e"], "sigma_mu": res["sigma_curvature"]["mu"],
            "sigma_seeds_e": res["sigma_seeds"]["e"], "sigma_seeds_mu": res["sigma_seeds"]["mu"],
            "chi2": res["chi2"], "dof": res["dof"], "chi2_dof": res["chi2"] / max(res["dof"], 1),
            "transport": v, "transport_se": v_se, "plausibility": df.attrs["plausibility"],
            # the targets that make the χ²: which statistic of the grain no mass point matches
            "worst_targets": [{"target": t["target"].split(".", 1)[1], "measured": t["paper"],
                               "mass_point": t["simulated"], "sigma": t["sigma"], "residual": t["residual"]}
                              for t in worst],
            "engine_wall_s": wall, "fit_wall_s": time.perf_counter() - t0,
            "grain_attrs": df.attrs.get("grain")}


def study(scene_path: str | Path, quick: bool = False, plan: ShapesPlan | None = None,
          particle: str = "A", backend: str | None = None, log=lambda s: None) -> dict[str, Any]:
    """Every grain of the plan on every plate (module docstring); returns plain data.
    ``backend``: the engine instead of the plan's ("bullet" or "mujoco")."""
    plan = plan or PLANS.pick(quick)
    if backend is not None:
        plan = replace(plan, backend=backend)
    base = load_scene(scene_path, particle)
    out: dict[str, Any] = {"particle": particle, "input": {"e": base.particle.restitution,
                                                           "mu": base.particle.friction,
                                                           "d": base.particle.diameter},
                           "plan": {"grains": list(plan.grains), "settings": list(plan.settings),
                                    "n_grains": plan.n_grains, "t_sim": plan.t_sim, "skip": plan.skip,
                                    "backend": plan.backend}, "rows": [], "refused": []}
    for sname in plan.settings:
        plate, dt = SETTINGS[sname]
        sc0 = base if plate is None else base.replace(plate=plate)
        for g in plan.grains:
            sc = replace(sc0, particle=grain_particle(base.particle, g)) if g != "sphere" else sc0
            try:
                r = one(sc, g, plan, dt)
            except RefusedSetting as exc:          # the engine cannot run this grain accurately
                out["refused"].append({"setting": sname, "grain": g, "reason": str(exc)})
                log(f"{sname}, {g}: refused by {plan.backend}: {exc}")
                continue
            r["setting"] = sname
            r["dt"] = dt
            out["rows"].append(r)
            log(f"{sname}, {g}: e = {r['e']:.3f} ± {r['sigma_e']:.3f}, mu = {r['mu']:.3f} ± {r['sigma_mu']:.3f}, "
                f"chi2/dof = {r['chi2_dof']:.2f}, transport {1e3 * r['transport']:.2f} mm/s")
    for r in out["rows"]:
        sph = next((s for s in out["rows"] if s["setting"] == r["setting"] and s["grain"] == "sphere"), None)
        if sph is not None and sph["transport"]:
            ratio = r["transport"] / sph["transport"]
            rel = math.hypot(r["transport_se"] / r["transport"], sph["transport_se"] / sph["transport"])
            r["transport_ratio"], r["transport_ratio_se"] = ratio, abs(ratio) * rel
    return out


COLUMNS = ("setting", "grain", "n_bounces", "e", "sigma_e", "mu", "sigma_mu", "chi2_dof", "dof",
           "transport_mm_s", "transport_ratio", "largest_residual")


def _worst(r: dict[str, Any]) -> str:
    """The target with the largest residual, e.g. ``height.q10 (+25.1σ)``."""
    w = r.get("worst_targets") or []
    return f"{w[0]['target']} ({w[0]['residual']:+.1f}σ)" if w else ""


def summary_rows(result: dict[str, Any]) -> list[list[str]]:
    """One table row per grain and plate, formatted (:data:`COLUMNS`)."""
    rows = []
    for r in result["rows"]:
        rows.append([r["setting"], r["grain"], str(r["n_bounces"]), f"{r['e']:.3f}", f"{r['sigma_e']:.3f}",
                     f"{r['mu']:.3f}", f"{r['sigma_mu']:.3f}", f"{r['chi2_dof']:.2f}", str(r["dof"]),
                     f"{1e3 * r['transport']:.2f} ± {1e3 * r['transport_se']:.2f}",
                     f"{r.get('transport_ratio', math.nan):.3f} ± {r.get('transport_ratio_se', math.nan):.3f}",
                     _worst(r)])
    return rows


def _err(row: dict[str, Any], key: str) -> float:
    """The error bar of ``row[key]``'s quantity: for e and μ the larger of the curvature σ and
    the seed-refit spread (which is often the larger for grains), else ``row[key]``."""
    sd = row.get(key, 0.0)
    seeds = row.get(key.replace("sigma_", "sigma_seeds_"), math.nan) if key.startswith("sigma_") else math.nan
    return max(sd, seeds) if math.isfinite(seeds) else sd


def plot(result: dict[str, Any], path: Path) -> None:
    """Shape × (effective e, effective μ, χ²/dof, transport / sphere's), one bar group per
    plate, ±1σ (e, μ: the larger of the curvature σ and the seed-refit spread); the input
    (e, μ) and χ²/dof = 1 marked."""
    plt = pyplot()
    settings = result["plan"]["settings"]
    grains = result["plan"]["grains"]
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.8))
    x = np.arange(len(grains))
    width = 0.8 / len(settings)
    panels = (("e", "sigma_e", "effective e", result["input"]["e"]),
              ("mu", "sigma_mu", "effective μ", result["input"]["mu"]),
              ("chi2_dof", None, "χ² / dof (mass point fit)", 1.0),
              ("transport_ratio", "transport_ratio_se", "transport / sphere's", 1.0))
    for ax, (k, sk, title, ref) in zip(axes, panels):
        for j, s in enumerate(settings):
            rows = {r["grain"]: r for r in result["rows"] if r["setting"] == s}
            vals = [rows[g].get(k, math.nan) if g in rows else math.nan for g in grains]
            errs = [_err(rows[g], sk) if (sk and g in rows) else 0.0 for g in grains]
            ax.bar(x + (j - (len(settings) - 1) / 2) * width, vals, width, yerr=np.nan_to_num(errs),
                   capsize=2, label=s, color=f"C{j}")
        ax.axhline(ref, color="k", lw=0.8, ls="--")
        ax.set_xticks(x, grains, rotation=30, ha="right", fontsize=8)
        ax.set_title(title, fontsize=10)
        if k == "chi2_dof":
            ax.set_yscale("log")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"The effective mass point of grains of particle {result['particle']}'s volume "
                 f"(dashed: the sphere's input e, μ; χ²/dof = 1; the sphere's transport; bars ±1σ, "
                 f"e and μ: the larger of the fit's curvature σ and its seed-refit spread)", fontsize=9)
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=120, format="png"))
    plt.close(fig)


def markdown(result: dict[str, Any]) -> str:
    p = result["plan"]
    lines = [f"# The effective mass point of non-spherical grains (particle {result['particle']}'s volume)", "",
             f"Engine: {p['backend']}, {p['n_grains']} grains × {p['t_sim']:g} s per grain and plate, "
             f"{p['skip']} events skipped per grain; fit of the mass point's (e, μ) to the camera quantiles "
             f"(input e = {result['input']['e']:.3f}, μ = {result['input']['mu']:.4f}).", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(r) + " |" for r in summary_rows(result)]
    lines += [""] + [f"Refused by {p['backend']}: {r['setting']}, {r['grain']}: {r['reason']}"
                     for r in result.get("refused", [])]
    return "\n".join(lines) + "\n"


def write_outputs(result: dict[str, Any], out: Path) -> dict[str, Path]:
    """shapes.json, shapes.md and shapes.png in ``out``."""
    out = Path(out)
    paths = {"json": out / "shapes.json", "md": out / "shapes.md", "figure": out / "shapes.png"}
    write_json(paths["json"], result)
    atomic_write(paths["md"], lambda p: p.write_text(markdown(result), encoding="utf-8"))
    plot(result, paths["figure"])
    return paths
