"""The paper's other idealisations (``bullet-salt assumptions``; a ``validate`` section through
:mod:`bullet_salt.report.assumptions_section`): drag beyond Stokes, inclined troughs,
elliptical drives (docs/assumptions.md).

1. **Drag law.** For particles A, B, C of the scene the same scene runs with the paper's Stokes
   drag and with Schiller-Naumann drag, in the exact reference (``n_particles`` seeds ×
   ``n_events`` events) and in PyBullet (``bullet_particles`` trajectories × ``bullet_t_sim``
   seconds from reference states on the attractor). Each statistic comes with its sampling
   noise (standard error over ``BLOCK``-event blocks; transport velocity: over independent
   particles), as in :mod:`bullet_salt.studies.rotation`; the Schiller-Naumann / Stokes ratio
   per backend, its agreement between the backends, and the Reynolds numbers met.
2. **Map.** The transport velocity of particle A with Stokes drag on the scene's plate over
   inclination α × drive phase φ_x (reference), with the uphill stall line: per φ_x, the α at
   which the transport velocity crosses zero (linear interpolation between grid points). Rows
   with tan α > μ are marked as runaway: friction, at most μ g cos α on average (the mean
   normal force is g cos α), cannot hold the particle against g sin α in any regime, so it
   accelerates downhill and its "transport velocity" grows with the run's length.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..params import Scene, load_scene
from ..simulate import simulate
from ..periods import find_periods
from ..stats import Resolution
from .fidelity import settled_starts
from .plans import QuickFull
from .plots import ratio_bars
from .rotation import (BLOCK, BULLET_DT, BULLET_SETTLE, BULLET_SKIP, STATS, case_summary, mean_sem,
                       ratio_keys, ratio_with_error, transport_velocities)
from ..io import pyplot
from ..io import atomic_write, write_json

__all__ = ["LAWS", "LAW_LABELS", "AssumptionsPlan", "PLANS", "law_scene", "run_reference",
           "run_bullet", "reynolds_summary", "compare_laws", "backend_agreement", "law_effects",
           "transport_map", "stall_line", "stage_costs", "study", "effect_rows", "reynolds_rows",
           "map_rows", "phase_label", "markdown", "figure_drag", "figure_map", "write_outputs",
           "summary"]

#: the two drag laws compared (scene replacements)
LAWS = {"stokes": {"fluid.drag_law": "stokes"}, "schiller-naumann": {"fluid.drag_law": "schiller-naumann"}}
LAW_LABELS = {"stokes": "Stokes", "schiller-naumann": "Schiller-Naumann"}


@dataclass(frozen=True)
class AssumptionsPlan:
    """Sizes of the study. Reference: ``n_particles`` seeds × ``n_events`` recorded events per
    law and particle. PyBullet (fixed stepping, dt = ``BULLET_DT``): ``bullet_particles`` ×
    ``bullet_t_sim`` [s] per law from reference states after ``BULLET_SETTLE`` s, block
    statistics over ``bullet_block`` events. Map (particle A, Stokes): ``inclination_deg`` [°]
    × ``phase_x`` [rad], ``map_particles`` × ``map_events`` per cell."""
    n_particles: int
    n_events: int
    bullet_particles: int
    bullet_t_sim: float
    bullet_block: int
    inclination_deg: tuple[float, ...]
    phase_x: tuple[float, ...]
    map_particles: int
    map_events: int


_PHASES = tuple(round(k * math.pi / 4, 12) for k in range(-3, 5))      # -3π/4 .. π
PLANS = QuickFull(
    full=AssumptionsPlan(n_particles=24, n_events=2000, bullet_particles=8, bullet_t_sim=8.0,
                         bullet_block=50, inclination_deg=(-4.0, -2.0, 0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0),
                         phase_x=_PHASES, map_particles=8, map_events=1000),
    quick=AssumptionsPlan(n_particles=6, n_events=400, bullet_particles=3, bullet_t_sim=1.5,
                          bullet_block=20, inclination_deg=(-2.0, 0.0, 2.0, 4.0),
                          phase_x=(-math.pi / 2, 0.0, math.pi / 2), map_particles=3, map_events=300))


def law_scene(scene: Scene, law: str) -> Scene:
    """``scene`` with drag law ``law``."""
    return scene.replace(**LAWS[law])


def run_reference(scene: Scene, n_particles: int, n_events: int, seed: int = 0) -> pd.DataFrame:
    """Reference run (seeded random drops)."""
    return simulate(scene, backend="reference", n_bounces=n_events, n_particles=n_particles, seed=seed)


def run_bullet(scene: Scene, n_particles: int, t_sim: float, seed: int = 0) -> pd.DataFrame:
    """PyBullet run for ``t_sim`` [s] from reference states of the same scene after
    ``BULLET_SETTLE`` s (:func:`bullet_salt.studies.fidelity.settled_starts`), the first
    ``BULLET_SKIP`` events dropped."""
    st = settled_starts(scene, n_particles, BULLET_SETTLE, seed)
    t0 = float(st["t"].max())
    return simulate(scene, backend="bullet", initial_state=st, t_end=t0 + t_sim, n_bounces=10 ** 7,
                    skip=BULLET_SKIP, dt=BULLET_DT)


def reynolds_summary(df: pd.DataFrame, scene: Scene) -> dict[str, float]:
    """Largest Re met (``attrs["reynolds"]``) and the median Re at impact (incident speed)."""
    imp = df[df["kind"] == "impact"]
    v_in = np.hypot(imp["vx_in"].to_numpy(), imp["vy_in"].to_numpy())
    return {"max": float(df.attrs["reynolds"]["max"]),
            "median_at_impact": scene.reynolds(float(np.median(v_in))) if len(v_in) else math.nan}


def compare_laws(scenes: dict[str, Scene], run, resolution: Resolution = Resolution(),
                 block: int = BLOCK) -> dict[str, Any]:
    """Stokes vs Schiller-Naumann for every scene (``run(scene)`` -> event table): summaries,
    Reynolds numbers and the Schiller-Naumann / Stokes transport ratio."""
    out = {}
    for name, sc in scenes.items():
        r: dict[str, Any] = {}
        for law in LAWS:
            s = law_scene(sc, law)
            df = run(s)
            rec = find_periods(df)
            r[law] = {**case_summary(df, resolution, block), "reynolds": reynolds_summary(df, s),
                      "periodic_particles": rec.n_periodic, "particles": int(df["particle"].nunique())}
        r["transport_ratio"] = ratio_with_error(r["schiller-naumann"]["transport_velocity"],
                                                r["stokes"]["transport_velocity"])
        out[name] = r
    return out


def backend_agreement(ref: dict[str, Any], bul: dict[str, Any]) -> list[dict[str, Any]]:
    """Per particle: the Schiller-Naumann / Stokes transport ratio in both backends and their
    difference in combined standard errors."""
    rows = []
    for p in ref:
        a, b = ref[p]["transport_ratio"], bul[p]["transport_ratio"]
        d = b["ratio"] - a["ratio"]
        s = math.hypot(a["sem"], b["sem"])
        rows.append({"particle": p, "reference_ratio": a, "bullet_ratio": b, "difference": d,
                     "z": d / s if s > 0 else math.nan})
    return rows


def law_effects(res: dict[str, Any], z: float = 2.0) -> list[dict[str, Any]]:
    """Per particle and quantity: Stokes, Schiller-Naumann, their difference in combined
    standard errors and whether the drag law matters (|difference| > ``z`` s.e.)."""
    rows = []
    for p, r in res.items():
        for key in ["transport_velocity", *STATS]:
            a = r["stokes"]["transport_velocity"] if key == "transport_velocity" else r["stokes"]["stats"][key]
            b = (r["schiller-naumann"]["transport_velocity"] if key == "transport_velocity"
                 else r["schiller-naumann"]["stats"][key])
            d, s = b["mean"] - a["mean"], math.hypot(a["sem"], b["sem"])
            zz = d / s if s > 0 else math.nan
            rows.append({"particle": p, "quantity": key, "stokes": a, "schiller_naumann": b,
                         "ratio": ratio_with_error(b, a), "z": zz,
                         "matters": bool(math.isfinite(zz) and abs(zz) > z)})
    return rows


# --- the map -----------------------------------------------------------------------------------

def transport_map(scene: Scene, inclination_deg, phase_x, n_particles: int, n_events: int) -> dict[str, Any]:
    """Transport velocity (mean ± s.e. over particles) over inclination [°] × phase_x [rad]
    (reference, Stokes drag), the uphill stall line (:func:`stall_line`) and per inclination
    whether it is a runaway (tan |α| > μ: the particle accelerates downhill, module docstring)."""
    base = law_scene(scene, "stokes")
    v = np.full((len(inclination_deg), len(phase_x)), np.nan)
    err = np.full_like(v, np.nan)
    for i, a in enumerate(inclination_deg):
        for j, ph in enumerate(phase_x):
            sc = base.replace(**{"plate.inclination": math.radians(a), "plate.phase_x": float(ph)})
            m = mean_sem(transport_velocities(run_reference(sc, n_particles, n_events)))
            v[i, j], err[i, j] = m["mean"], m["sem"]
    return {"inclination_deg": list(map(float, inclination_deg)), "phase_x": list(map(float, phase_x)),
            "velocity": v.tolist(), "velocity_sem": err.tolist(),
            "stall_inclination_deg": stall_line(inclination_deg, v),
            "runaway": [bool(math.tan(abs(math.radians(a))) > base.particle.friction) for a in inclination_deg],
            "friction": base.particle.friction,
            "n_particles": n_particles, "n_events": n_events}


def stall_line(inclination_deg, velocity) -> list[float]:
    """Per phase_x column: the inclination [°] where the transport velocity first falls
    through zero going uphill (linear interpolation; NaN if it does not in the grid)."""
    a = np.asarray(inclination_deg, dtype=float)
    v = np.asarray(velocity, dtype=float)
    out = []
    for j in range(v.shape[1]):
        col, hit = v[:, j], math.nan
        for i in range(len(a) - 1):
            if col[i] > 0.0 and col[i + 1] <= 0.0:
                hit = float(a[i] + (a[i + 1] - a[i]) * col[i] / (col[i] - col[i + 1]))
                break
        out.append(hit)
    return out


# --- study + output ------------------------------------------------------------------------------

def stage_costs(plan: AssumptionsPlan) -> dict[str, float]:
    """Estimated CPU cost of each stage of :func:`study` in bare PyBullet steps
    (:func:`bullet_salt.studies.plans.bare_step_seconds`; fitted to one run of each plan size):
    the reference under both laws (Schiller-Naumann flights are integrated), PyBullet under both
    laws (batched sphere-steps plus a fixed part), the map."""
    return {"reference": 16.0 * 6 * plan.n_particles * plan.n_events,
            "bullet": 1.0 * 6 * plan.bullet_particles * plan.bullet_t_sim / BULLET_DT + 1.6e6,
            "map": 1.7 * len(plan.inclination_deg) * len(plan.phase_x) * plan.map_particles * plan.map_events}


def study(scene_path: str | Path, quick: bool = False, plan: AssumptionsPlan | None = None,
          progress=None) -> dict[str, Any]:
    """Run the whole study (particles A, B, C of ``scene_path``; map on particle A) with
    ``plan`` (default :data:`PLANS` ``.pick(quick)``). ``progress``: called as
    ``progress(stage, cost)`` after each stage of :func:`stage_costs`."""
    plan = plan or PLANS.pick(quick)
    cost = stage_costs(plan)
    step = progress or (lambda stage, c: None)
    scenes = {p: load_scene(scene_path, p) for p in "ABC"}
    t0 = time.perf_counter()
    ref = compare_laws(scenes, lambda sc: run_reference(sc, plan.n_particles, plan.n_events))
    step("reference", cost["reference"])
    t1 = time.perf_counter()
    bul = compare_laws(scenes, lambda sc: run_bullet(sc, plan.bullet_particles, plan.bullet_t_sim),
                       block=plan.bullet_block)
    step("bullet", cost["bullet"])
    t2 = time.perf_counter()
    cmap = transport_map(scenes["A"], plan.inclination_deg, plan.phase_x, plan.map_particles, plan.map_events)
    step("map", cost["map"])
    t3 = time.perf_counter()
    return {"scene": str(scene_path), "quick": quick, "plan": asdict(plan), "block_events": BLOCK,
            "reference": ref, "bullet": bul, "effects": law_effects(ref), "bullet_effects": law_effects(bul),
            "agreement": backend_agreement(ref, bul), "map": cmap, "map_particle": "A",
            "bullet_sizes": {"dt": BULLET_DT, "settle_s": BULLET_SETTLE, "skip": BULLET_SKIP},
            "wall_time_s": {"reference": t1 - t0, "bullet": t2 - t1, "map": t3 - t2}}


def _fmt(s: dict[str, float], unit: str) -> str:
    scale, u = (1e6, "µm") if unit == "m" else (1e3, "mm/s") if unit == "m/s" else (1.0, "")
    return f"{s['mean'] * scale:.4g} ± {s['sem'] * scale:.2g} {u}".strip()


def _label(key: str) -> tuple[str, str]:
    return ("transport velocity", "m/s") if key == "transport_velocity" else STATS[key]


def effect_rows(effects: list[dict[str, Any]]) -> list[list[str]]:
    """Table rows: particle, quantity, Stokes, Schiller-Naumann, ratio, z, matters."""
    rows = []
    for e in effects:
        label, unit = _label(e["quantity"])
        r, z = e["ratio"], e["z"]
        rows.append([e["particle"], label, _fmt(e["stokes"], unit), _fmt(e["schiller_naumann"], unit),
                     f"{r['ratio']:.3f} ± {r['sem']:.3f}" if math.isfinite(r["ratio"]) else "–",
                     f"{z:+.1f}" if math.isfinite(z) else "–", "yes" if e["matters"] else "no"])
    return rows


def reynolds_rows(result: dict[str, Any]) -> list[list[str]]:
    """Table rows: particle, backend, law, largest Re met, median Re at impact, and how many
    particles ended on an exactly periodic orbit (their block noise understates the spread of
    the statistics: docs/recurrence.md)."""
    rows = []
    for be in ("reference", "bullet"):
        for p, r in result[be].items():
            for law in LAWS:
                re = r[law]["reynolds"]
                rows.append([p, "reference" if be == "reference" else "PyBullet", LAW_LABELS[law],
                             f"{re['max']:.3g}", f"{re['median_at_impact']:.3g}",
                             f"{r[law].get('periodic_particles', 0)} of {r[law].get('particles', '?')}"])
    return rows


def map_rows(cmap: dict[str, Any]) -> list[list[str]]:
    """Rows of the map table: inclination, then mean ± s.e. [mm/s] per phase_x."""
    rows = []
    run = cmap.get("runaway", [False] * len(cmap["inclination_deg"]))
    for i, a in enumerate(cmap["inclination_deg"]):
        rows.append([f"{a:g}°" + (" (runaway: tan α > μ)" if run[i] else "")] + [f"{cmap['velocity'][i][j] * 1e3:.2f} ± {cmap['velocity_sem'][i][j] * 1e3:.2f}"
                                   for j in range(len(cmap["phase_x"]))])
    rows.append(["stall α"] + [("–" if not math.isfinite(s) else f"{s:.2f}°") for s in cmap["stall_inclination_deg"]])
    return rows


def phase_label(ph: float) -> str:
    """phase_x as a multiple of π/4 when it is one (e.g. "π/2", "-3π/4")."""
    q = ph / (math.pi / 4)
    if abs(q - round(q)) > 1e-9:
        return f"{ph:.3g}"
    n = int(round(q))
    if n == 0:
        return "0"
    num, den = (n, 4) if n % 2 else ((n // 2, 2) if n % 4 else (n // 4, 1))
    s = "-" if num < 0 else ""
    num = abs(num)
    return f"{s}{'' if num == 1 else num}π" + ("" if den == 1 else f"/{den}")


def markdown(result: dict[str, Any]) -> str:
    """assumptions.md: drag-law tables (both backends), Reynolds numbers, agreement, the map."""
    pl = result["plan"]
    lines = ["# The paper's other idealisations: drag beyond Stokes, inclined troughs, elliptical drives", "",
             f"Scene `{result['scene']}`. Reference: {pl['n_particles']} particles × {pl['n_events']} events per "
             f"law; PyBullet: {pl['bullet_particles']} particles × {pl['bullet_t_sim']:g} s per law (dt = "
             f"{result['bullet_sizes']['dt']:g} s, from reference states after {result['bullet_sizes']['settle_s']:g} s). "
             f"Noise: standard error (transport: over particles; others: over {result['block_events']}-event blocks, "
             f"PyBullet {pl['bullet_block']}). z = (Schiller-Naumann − Stokes) / combined s.e.; "
             "'matters' when |z| > 2.", "",
             "## Drag law, exact reference", "",
             "| particle | quantity | Stokes | Schiller-Naumann | SN / Stokes | z | matters |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {' | '.join(r)} |" for r in effect_rows(result["effects"])]
    lines += ["", "## Drag law, PyBullet", "",
              "| particle | quantity | Stokes | Schiller-Naumann | SN / Stokes | z | matters |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {' | '.join(r)} |" for r in effect_rows(result["bullet_effects"])]
    lines += ["", "## Transport ratio Schiller-Naumann / Stokes in both backends", "",
              "| particle | reference | PyBullet | difference / s.e. |", "|---|---|---|---|"]
    for a in result["agreement"]:
        lines.append(f"| {a['particle']} | {a['reference_ratio']['ratio']:.3f} ± {a['reference_ratio']['sem']:.3f} | "
                     f"{a['bullet_ratio']['ratio']:.3f} ± {a['bullet_ratio']['sem']:.3f} | {a['z']:+.1f} |")
    lines += ["", "## Reynolds numbers (Re = ρ_f |v| D / η) and periodic orbits", "",
              "| particle | backend | drag law | largest Re met | median Re at impact | periodic particles |",
              "|---|---|---|---|---|---|"]
    lines += [f"| {' | '.join(r)} |" for r in reynolds_rows(result)]
    m = result["map"]
    lines += ["", f"## Transport velocity [mm/s] over inclination × phase_x (particle {result['map_particle']}, "
                  f"Stokes, reference; {m['n_particles']} particles × {m['n_events']} events per cell)", "",
              "| α \\ φ_x | " + " | ".join(phase_label(p) for p in m["phase_x"]) + " |",
              "|---" * (len(m["phase_x"]) + 1) + "|"]
    lines += [f"| {' | '.join(r)} |" for r in map_rows(m)]
    if any(m.get("runaway", ())):
        lines += ["", f"Runaway rows: tan α > μ = {m['friction']:g}. On average the friction is at most "
                      "μ g cos α (the mean normal force is g cos α), less than g sin α: the particle "
                      "accelerates downhill in any regime, and the value grows with the run's length."]
    lines += ["", "Figures: assumptions_drag.png, assumptions_map.png.", ""]
    return "\n".join(lines)


def figure_drag(result: dict[str, Any], path: Path) -> None:
    """Bars: Schiller-Naumann / Stokes ratio of each quantity per particle, reference next to
    PyBullet, ±1 standard error."""
    keys, labels = ratio_keys()

    def ratios(eff):
        def of(p):
            rows = {e["quantity"]: e for e in eff if e["particle"] == p}
            return [rows[k]["ratio"]["ratio"] for k in keys], [rows[k]["ratio"]["sem"] for k in keys]
        return of
    ratio_bars(path, list(result["reference"]), labels,
               [("reference", "", ratios(result["effects"])), ("PyBullet", "//", ratios(result["bullet_effects"]))],
               "Schiller-Naumann / Stokes")


def figure_map(cmap: dict[str, Any], path: Path) -> None:
    """Heat map of the transport velocity over inclination × phase_x with the stall line."""
    plt = pyplot()
    v = np.asarray(cmap["velocity"], dtype=float) * 1e3
    a = np.asarray(cmap["inclination_deg"], dtype=float)
    fig, ax = plt.subplots(figsize=(6.5, 4.6))
    run = np.asarray(cmap.get("runaway", [False] * len(a)), dtype=bool)
    held = v[~run] if (~run).any() else v                 # runaway rows would swamp the scale
    lim = float(np.nanmax(np.abs(held))) if np.isfinite(held).any() else 1.0
    im = ax.imshow(v, origin="lower", cmap="coolwarm_r", vmin=-lim, vmax=lim, aspect="auto")
    for i in range(v.shape[0]):
        for j in range(v.shape[1]):
            ax.text(j, i, f"{v[i, j]:.1f}", ha="center", va="center", fontsize=7)
    stall = np.asarray(cmap["stall_inclination_deg"], dtype=float)
    rows = np.interp(stall, a, np.arange(len(a)))       # inclination -> row coordinate
    ok = np.isfinite(stall)
    ax.plot(np.arange(len(stall))[ok], rows[ok], "k-o", ms=4, lw=1.5, label="uphill stall (v = 0)")
    ax.set_xticks(range(len(cmap["phase_x"])), [phase_label(p) for p in cmap["phase_x"]])
    ax.set_yticks(range(len(a)), [f"{x:g}°" + (" run-\naway" if r else "") for x, r in zip(a, run)])
    ax.set_xlabel("drive phase φ_x (x leads y)")
    ax.set_ylabel("inclination α (+x uphill)")
    ax.set_title("transport velocity [mm/s], particle A, Stokes (reference)")
    ax.legend(fontsize=7, loc="upper right")
    fig.colorbar(im, ax=ax)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_outputs(result: dict[str, Any], out_dir: Path) -> dict[str, Path]:
    """assumptions.json, assumptions.md and the two figures in ``out_dir`` (atomic writes)."""
    out_dir = Path(out_dir)
    paths = {"json": out_dir / "assumptions.json", "md": out_dir / "assumptions.md",
             "drag": out_dir / "assumptions_drag.png", "map": out_dir / "assumptions_map.png"}
    write_json(paths["json"], result)
    atomic_write(paths["md"], lambda p: p.write_text(markdown(result)))
    atomic_write(paths["drag"], lambda p: figure_drag(result, p))
    atomic_write(paths["map"], lambda p: figure_map(result["map"], p))
    return paths


def summary(result: dict[str, Any]) -> dict[str, Any]:
    """Headline numbers: transport ratio SN/Stokes per particle and backend, the quantities
    the drag law changes, the largest Re, the stall inclinations."""
    return {"transport_ratio": {p: v["transport_ratio"] for p, v in result["reference"].items()},
            "bullet_transport_ratio": {p: v["transport_ratio"] for p, v in result["bullet"].items()},
            "law_matters": sorted({f"{e['particle']}: {_label(e['quantity'])[0]}" for e in result["effects"]
                                   if e["matters"]}),
            "max_reynolds": {p: v["stokes"]["reynolds"]["max"] for p, v in result["reference"].items()},
            "stall_inclination_deg": dict(zip(map(phase_label, result["map"]["phase_x"]),
                                              result["map"]["stall_inclination_deg"]))}
