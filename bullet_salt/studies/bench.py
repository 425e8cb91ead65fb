"""Speed against error of the time-stepping engines (``bullet-salt bench``): PyBullet and, with
its optional extra, MuJoCo, on the same Pareto plot.

For each particle and each setting (backend; PyBullet: stepping mode, time step, solver
iterations, plate velocity lag, drag coupling; MuJoCo: time step, friction correction) one run
measures, in the same process:

- cost: wall time per simulated sphere-second [s/s], for 1 sphere and for a batch, each the
  median of repeats (whole ``simulate`` call, world construction included);
- single-impact error: median and max of |Δv|/(Aω), |Δv| = hypot(Δvx, Δvy), over the
  :mod:`bullet_salt.fidelity` grid;
- statistics distance: two-sample KS distance of each resolved-bounce distribution (height,
  distance, rebound_vx, incident_vy, mean_vx) from a large independent reference sample. The
  batch repeats are the sample; they start from reference states on the attractor (after
  ``settle`` seconds), so no transient has to be simulated. The reference run with the same
  starts and duration gives the reference-vs-reference KS at the same sample size (its row).

The exact reference is measured the same way (its cost is the floor of the plot). A setting
the engine refuses before the run (:class:`bullet_salt.errors.RefusedSetting`, e.g. MuJoCo
with k dt above ``max_kdt``) is a row with NaN costs and errors and the message in ``refused``.
The non-dominated front is taken over both engines' settings; the default rule
(:func:`choose_default`) picks among PyBullet's. Pure helpers: :func:`pareto_front`,
:func:`choose_default`.
"""
from __future__ import annotations

import json
import math
import os
import statistics
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

from ..errors import InputError, RefusedSetting
from ..params import Scene, load_scene
from .fidelity import settled_starts
from .plans import QuickFull
from ..backends import get
from ..stats import Resolution, quantity_values
from .fidelity import SLIPS, case_phases, single_impact
from ..simulate import simulate
from ..io import default_scene
from ..backends import get as get_backend
from ..io import pyplot
from ..io import atomic_write, write_json

__all__ = ["KS_QUANTITIES", "MAX_ERROR", "KS_FACTOR", "ENGINES", "Setting", "Plan", "FULL_PLAN",
           "QUICK_PLAN", "PLANS", "available_engines", "default_grid", "pareto_front",
           "choose_default", "ks_distances", "LEADS", "impact_grid", "measure", "setting_weight",
           "run_bench", "plot_pareto", "write_outputs", "markdown_table"]

#: resolved-bounce quantities compared by KS distance
KS_QUANTITIES = ("height", "distance", "rebound_vx", "incident_vy", "mean_vx")
#: default rule: single-impact max |Δv| <= MAX_ERROR Aω and max KS <= KS_FACTOR x the
#: reference-vs-reference max KS at the same sample size, for every particle; cheapest wins
MAX_ERROR = 0.01
KS_FACTOR = 2.0
#: the time-stepping engines on the plot (MuJoCo only when its optional extra is installed)
ENGINES = ("bullet", "mujoco")


@dataclass(frozen=True)
class Setting:
    """One point of the sweep: a backend and its options (``solver_iterations`` and
    ``plate_velocity_lag`` are PyBullet's; ``friction_correction`` is MuJoCo's, whose only
    stepping is fixed)."""
    backend: str = "bullet"
    stepping: str = "fixed"
    dt: float = 1e-5
    solver_iterations: int = 10
    plate_velocity_lag: float = 0.5
    drag_coupling: str = "exact"
    friction_correction: bool = True

    @property
    def label(self) -> str:
        if self.backend == "reference":
            return "reference"
        if self.backend == "mujoco":
            s = f"mujoco dt={self.dt:g}"
            if not self.friction_correction:
                s += " uncorrected"
            if self.drag_coupling != "exact":
                s += f" drag={self.drag_coupling}"
            return s
        s = f"{self.stepping} dt={self.dt:g} it={self.solver_iterations}"
        if self.plate_velocity_lag != 0.5:
            s += f" lag={self.plate_velocity_lag:g}"
        if self.drag_coupling != "exact":
            s += f" drag={self.drag_coupling}"
        return s

    def options(self) -> dict[str, Any]:
        """Keyword options of :func:`bullet_salt.simulate` for this setting."""
        if self.backend == "reference":
            return {}
        if self.backend == "mujoco":
            return {"dt": self.dt, "drag_coupling": self.drag_coupling,
                    "friction_correction": self.friction_correction}
        # lazy: the engine (pybullet, numba) only when the bench sets it up
        from ..backends.bullet import BulletSettings
        st = BulletSettings(solver_iterations=self.solver_iterations,
                            plate_velocity_lag=self.plate_velocity_lag)
        return {"dt": self.dt, "settings": st, "drag_coupling": self.drag_coupling,
                "stepping": self.stepping}


@dataclass(frozen=True)
class Plan:
    """Sizes of one bench run (per particle). Times in s."""
    settle: float = 2.0                  # reference time to the attractor before the starts
    t_single: float = 0.3                # simulated time of the 1-sphere cost run (fixed stepping)
    t_single_event: float = 3.0          # ... for event stepping and the reference
    repeats: int = 3                     # repeats of the 1-sphere and batch cost runs
    batch: int = 32                      # spheres per batch repeat
    t_batch: dict | None = None          # simulated time per batch repeat, per particle
    skip: int = 2                        # events discarded per sphere of a batch
    n_phases: int = 12                   # single-impact grid
    normal_speeds: tuple = (0.3, 1.0, 3.0)
    ref_spheres: int = 64                # independent reference sample
    ref_time: dict | None = None         # its simulated time per sphere, per particle

    def batch_time(self, particle: str) -> float:
        return (self.t_batch or {}).get(particle, 0.5)

    def reference_time(self, particle: str) -> float:
        return (self.ref_time or {}).get(particle, 10.0)


FULL_PLAN = Plan(batch=32, t_batch={"A": 0.4, "B": 0.2, "C": 0.15},
                 ref_time={"A": 30.0, "B": 10.0, "C": 10.0})
QUICK_PLAN = Plan(settle=0.3, t_single=0.03, t_single_event=0.2, repeats=2, batch=4,
                  t_batch={"A": 1.0, "B": 0.3, "C": 0.3}, n_phases=2, normal_speeds=(1.0,),
                  ref_spheres=16, ref_time={"A": 2.0, "B": 1.0, "C": 1.0})
#: --quick and the full bench
PLANS = QuickFull(full=FULL_PLAN, quick=QUICK_PLAN)


def available_engines() -> tuple[str, ...]:
    """The engines of :data:`ENGINES` that can run here (MuJoCo needs its optional extra)."""
    out = []
    for e in ENGINES:
        try:
            get(e)
        except InputError:
            continue
        out.append(e)
    return tuple(out)


def default_grid(quick: bool = False, engines: Sequence[str] | None = None) -> list[Setting]:
    """The settings swept. PyBullet: fixed dt 1e-4..1e-6, solver iterations, plate lag and
    drag coupling at 1e-5, event stepping at 1e-4..1e-6. MuJoCo (if in ``engines``, default
    :func:`available_engines`): dt 1e-4..1e-6 and the uncorrected cone at 1e-5. The reference
    last."""
    engines = available_engines() if engines is None else tuple(engines)
    mj = "mujoco" in engines
    if quick:
        g = [Setting(dt=1e-4), Setting(dt=3e-5), Setting(stepping="event", dt=1e-4)]
        if mj:
            g += [Setting(backend="mujoco", dt=1e-4)]
        return g + [Setting(backend="reference")]
    g = [Setting(dt=dt) for dt in (1e-4, 3e-5, 1e-5, 3e-6, 1e-6)]
    g += [Setting(dt=1e-5, solver_iterations=1), Setting(dt=1e-5, solver_iterations=3),
          Setting(dt=1e-5, plate_velocity_lag=0.0), Setting(dt=1e-5, drag_coupling="force")]
    g += [Setting(stepping="event", dt=dt) for dt in (1e-4, 1e-5, 1e-6)]
    g += [Setting(stepping="event", dt=1e-4, solver_iterations=1)]
    if mj:
        g += [Setting(backend="mujoco", dt=dt) for dt in (1e-4, 3e-5, 1e-5, 3e-6, 1e-6)]
        g += [Setting(backend="mujoco", dt=1e-5, friction_correction=False)]
    return g + [Setting(backend="reference")]


# --- pure helpers ---------------------------------------------------------------------------

def pareto_front(cost: Sequence[float], error: Sequence[float]) -> np.ndarray:
    """Mask of non-dominated points (lower is better in both). A point is dominated if another
    is no worse in both and better in one; points with a NaN are never on the front."""
    c = np.asarray(cost, dtype=float)
    e = np.asarray(error, dtype=float)
    ok = np.isfinite(c) & np.isfinite(e)
    front = ok.copy()
    for i in np.flatnonzero(ok):
        dom = ok & (c <= c[i]) & (e <= e[i]) & ((c < c[i]) | (e < e[i]))
        front[i] = not dom.any()
    return front


def choose_default(table: pd.DataFrame, max_error: float = MAX_ERROR, ks_factor: float = KS_FACTOR,
                   cost: str = "cost_1_s") -> dict[str, Any]:
    """The cheapest Bullet setting (largest per-particle ``cost`` minimised) whose max
    single-impact |Δv|/(Aω) <= ``max_error`` and whose max KS distance <= ``ks_factor`` x the
    reference-vs-reference max KS, for every particle in ``table``. Returns the label and why."""
    ref = table[table.backend == "reference"].set_index("particle")["ks_max"]
    bul = table[table.backend == "bullet"]
    particles = sorted(table.particle.unique())
    best = None
    for label, grp in bul.groupby("label", sort=False):
        g = grp.set_index("particle")
        if sorted(g.index) != particles:
            continue
        ok = all(g.at[p, "err_max"] <= max_error and g.at[p, "ks_max"] <= ks_factor * ref[p]
                 for p in particles)
        worst = float(g[cost].max())
        if ok and (best is None or worst < best[1]):
            best = (label, worst)
    rule = (f"cheapest setting (max over particles of {cost}) with single-impact max |dv| <= "
            f"{max_error:g} A*omega and max KS <= {ks_factor:g} x reference-vs-reference KS, "
            f"for every particle")
    return {"label": None if best is None else best[0], "cost": None if best is None else best[1],
            "rule": rule}


def ks_distances(sample: pd.DataFrame, reference: pd.DataFrame, resolution=None) -> dict[str, float]:
    """KS distance of each resolved-bounce quantity of ``sample`` from ``reference``, and their
    max (``ks_max``) and the sample's resolved-bounce count (``n_resolved``)."""
    # lazy: scipy.stats is slow to import (docs/architecture.md, Imports)
    from scipy.stats import ks_2samp
    res = resolution or Resolution()
    a = quantity_values(sample, res, True)
    b = quantity_values(reference, res, True)
    out = {}
    for q in KS_QUANTITIES:
        out[f"ks_{q}"] = (float(ks_2samp(a[q], b[q]).statistic)
                          if min(len(a[q]), len(b[q])) >= 20 else math.nan)
    vals = [out[f"ks_{q}"] for q in KS_QUANTITIES]
    out["ks_max"] = max(vals) if all(np.isfinite(vals)) else math.nan
    out["n_resolved"] = int(len(a["height"]))
    return out


# --- measurements ---------------------------------------------------------------------------

#: start leads [steps] tried per single-impact case: at dt = 1e-4 s the exact incoming flight
#: of a slow approach is below the plate 3.37 steps before some impacts
LEADS = (3.37, 2.37, 1.37, 0.87)


def impact_grid(scene: Scene, setting: Setting, n_phases: int,
                normal_speeds: Sequence[float]) -> pd.DataFrame:
    """The :mod:`bullet_salt.fidelity` grid for ``setting``; each case starts ``LEADS[0]``
    steps before its impact, or the next shorter lead if that start is below the plate."""
    opts = setting.options()
    dt = opts.pop("dt", 1e-5)
    rows = []
    for phase in case_phases(n_phases):
        for w in normal_speeds:
            for sl in SLIPS:
                for lead in LEADS:
                    try:
                        r = single_impact(scene, phase, w, sl, backend=setting.backend, dt=dt,
                                          lead_steps=lead, **opts)
                    except InputError:      # this lead starts below the plate
                        continue
                    rows.append({**r, "lead_steps": lead})
                    break
                else:
                    raise RuntimeError(f"no usable start for phase {phase}, w {w}, slip {sl}")
    return pd.DataFrame(rows)


def _timed(fn: Callable[[], pd.DataFrame]) -> tuple[float, float, pd.DataFrame]:
    """(stepping-loop seconds, whole-call seconds, table) of one run: the loop is the backend's
    ``loop_time_s`` (Bullet: world built, table not yet) or ``wall_time_s`` (reference kernel)."""
    t0 = time.perf_counter()
    df = fn()
    call = time.perf_counter() - t0
    return float(df.attrs.get("loop_time_s", df.attrs["wall_time_s"])), call, df


def measure(scene: Scene, setting: Setting, plan: Plan, particle: str, starts: pd.DataFrame,
            reference: pd.DataFrame) -> dict[str, Any]:
    """One CSV row: costs, single-impact errors and KS distances of ``setting``."""
    opts = setting.options()
    t0 = float(starts["t"].iloc[0])
    ref = setting.backend == "reference"

    def run(st: pd.DataFrame, t_sim: float, skip: int) -> pd.DataFrame:
        nb = int(3000 * t_sim) + 100 if ref else 10 ** 9
        return simulate(scene, backend=setting.backend, n_particles=len(st), initial_state=st,
                        t_end=t0 + t_sim, n_bounces=nb, skip=skip, **opts)

    fixed = setting.backend != "reference" and setting.stepping == "fixed"
    t1 = plan.t_single if fixed else plan.t_single_event
    run(starts.iloc[[0]], 0.05 * t1, 0)          # warm-up (JIT loading, caches), not timed
    runs1 = [_timed(lambda: run(starts.iloc[[0]], t1, 0)) for _ in range(plan.repeats)]
    walls1 = [r[0] for r in runs1]
    tb = plan.batch_time(particle)
    wallsb, callsb, tables = [], [], []
    for r in range(plan.repeats):
        sub = starts.iloc[r * plan.batch:(r + 1) * plan.batch].reset_index(drop=True)
        w, c, df = _timed(lambda: run(sub, tb, plan.skip))
        wallsb.append(w)
        callsb.append(c)
        df = df.copy()
        df["particle"] = df["particle"] + r * plan.batch
        tables.append(df)
    sample = pd.concat(tables, ignore_index=True)
    aw = scene.plate.speed_amplitude
    e = impact_grid(scene, setting, plan.n_phases, plan.normal_speeds)
    dv = np.hypot(e["dvx"].to_numpy(), e["dvy"].to_numpy())
    row = {"particle": particle, "label": setting.label, **asdict(setting),
           "cost_1_s": statistics.median(walls1) / t1,
           "cost_batch_s": statistics.median(wallsb) / (plan.batch * tb),
           "cost_1_repeats": json.dumps([round(w / t1, 6) for w in walls1]),
           "overhead_1_s": statistics.median(r[1] - r[0] for r in runs1),
           "overhead_batch_s": statistics.median(c - w for c, w in zip(callsb, wallsb)),
           "cost_batch_repeats": json.dumps([round(w / (plan.batch * tb), 6) for w in wallsb]),
           "err_median": float(np.median(dv)), "err_max": float(dv.max()),
           "dvx_max": float(e["dvx"].abs().max()), "dvy_max": float(e["dvy"].abs().max()),
           "n_impact_cases": int(len(e)), "impact_lead_steps_min": float(e["lead_steps"].min()),
           **ks_distances(sample, reference),
           "sample_events": int(len(sample)), "aw_m_s": aw}
    if ref:
        row.update(dt=math.nan, stepping="", solver_iterations=0, plate_velocity_lag=math.nan,
                   drag_coupling="")
    return row


def setting_weight(st: Setting) -> float:
    """A setting's relative cost in the bench (fixed stepping at dt = 1e-5 s is 1: the cost
    goes as 1/dt; event stepping and the reference are cheap), for the progress line."""
    if st.backend == "reference":
        return 0.01
    return 0.05 if st.stepping == "event" else 1e-5 / st.dt


def run_bench(particles: Sequence[str], quick: bool = False, scene_path: str | Path | None = None,
              progress: Callable[[str], None] = lambda s: None, seed: int = 0,
              grid: Sequence[Setting] | None = None, plan: Plan | None = None,
              on_setting: Callable[[Setting], None] = lambda st: None
              ) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Measure every setting of ``grid`` for every particle; returns (table, metadata).
    ``progress`` gets a line per step; ``on_setting`` is called with each setting once it is
    measured or refused."""
    plan = plan or PLANS.pick(quick)
    grid = list(grid or default_grid(quick))
    path = scene_path or default_scene()
    meta = {"loadavg_start": list(os.getloadavg()), "plan": asdict(plan), "quick": quick,
            "particles": list(particles), "seed": seed, "cpu_count": os.cpu_count()}
    t_all = time.perf_counter()
    rows = []
    # warm the reference JIT outside every timing
    simulate(load_scene(path, particles[0]), backend="reference", n_bounces=5, seed=0)
    for st in grid:
        if st.backend != "reference":   # a bad setting fails now (exit 2), not an hour in
            get_backend(st.backend).check_options(st.options())
    for pname in particles:
        scene = load_scene(path, pname)
        n = plan.repeats * plan.batch
        starts = settled_starts(scene, n, plan.settle, seed)
        big_starts = settled_starts(scene, plan.ref_spheres, plan.settle, seed + 1000)
        tr = plan.reference_time(pname)
        reference = simulate(scene, backend="reference", n_particles=len(big_starts),
                             initial_state=big_starts, t_end=float(big_starts.t.iloc[0]) + tr,
                             n_bounces=int(3000 * tr) + 100, skip=plan.skip)
        progress(f"bench {pname}: {len(reference)} reference events, load {os.getloadavg()[0]:.2f}")
        for st in grid:
            t0 = time.perf_counter()
            try:
                row = measure(scene, st, plan, pname, starts, reference)
            except RefusedSetting as exc:   # the engine cannot run it accurately: a row that says so
                rows.append({"particle": pname, "label": st.label, **asdict(st), "refused": str(exc)})
                progress(f"bench {pname} {st.label}: refused: {exc}")
                on_setting(st)
                continue
            rows.append({**row, "refused": ""})
            progress(f"bench {pname} {st.label}: cost {row['cost_1_s'] * 1e3:.3g} ms/sphere-s "
                     f"(batch {row['cost_batch_s'] * 1e3:.3g}), max |dv| {row['err_max']:.2g} Aw, "
                     f"KS max {row['ks_max']:.3f} (n={row['n_resolved']}) "
                     f"[{time.perf_counter() - t0:.1f} s]")
            on_setting(st)
    table = pd.DataFrame(rows)
    table["refused"] = table["refused"].fillna("")
    table["front_1"] = False
    table["front_batch"] = False
    for pname, idx in table.groupby("particle").groups.items():
        sub = table.loc[idx]
        b = (sub.backend != "reference").to_numpy()     # one front over both engines
        for col, flag in (("cost_1_s", "front_1"), ("cost_batch_s", "front_batch")):
            f = np.zeros(len(sub), dtype=bool)
            f[b] = pareto_front(sub[col].to_numpy()[b], sub["err_max"].to_numpy()[b])
            table.loc[idx, flag] = f
    meta["default"] = choose_default(table)
    meta["loadavg_end"] = list(os.getloadavg())
    meta["wall_s"] = time.perf_counter() - t_all
    return table, meta


# --- output ---------------------------------------------------------------------------------

def plot_pareto(table: pd.DataFrame, path: Path, default_label: str | None = None) -> None:
    """Three rows of panels per particle: max single-impact error against 1-sphere cost and
    against batch cost, and max KS distance against batch cost (log-log); PyBullet's fixed and
    event stepping and MuJoCo's settings on the same axes, the front over both engines joined,
    the exact reference's cost the dashed line (refused settings are not drawn)."""
    plt = pyplot()
    parts = sorted(table.particle.unique())
    fig, axes = plt.subplots(3, len(parts), figsize=(5.2 * len(parts), 12), squeeze=False)
    styles = {("bullet", "fixed"): ("o", "C0", "PyBullet fixed stepping"),
              ("bullet", "event"): ("s", "C3", "PyBullet event stepping"),
              ("mujoco", "fixed"): ("^", "C2", "MuJoCo")}
    panels = (("cost_1_s", "err_max", "front_1", "max single-impact |Δv| / Aω"),
              ("cost_batch_s", "err_max", "front_batch", "max single-impact |Δv| / Aω"),
              ("cost_batch_s", "ks_max", None, "max KS distance to reference"))
    for j, pn in enumerate(parts):
        sub = table[table.particle == pn]
        refrow = sub[sub.backend == "reference"].iloc[0]
        bul = sub[(sub.backend != "reference") & sub.cost_1_s.notna()]
        for i, (xc, yc, fc, ylab) in enumerate(panels):
            ax = axes[i][j]
            for (be, mode), (mk, col, name) in styles.items():
                s = bul[(bul.backend == be) & (bul.stepping == mode)]
                if len(s):
                    ax.scatter(s[xc], s[yc].clip(lower=1e-12), marker=mk, c=col, label=name, zorder=3)
            for _, r in bul.iterrows():
                lab = r.label.replace(" it=10", "")
                ax.annotate(lab, (r[xc], max(r[yc], 1e-12)), fontsize=6, xytext=(3, 3),
                            textcoords="offset points")
            if fc is not None:
                fr = bul[bul[fc]].sort_values(xc)
                ax.plot(fr[xc], fr[yc].clip(lower=1e-12), "k-", lw=0.8, label="non-dominated", zorder=2)
                ax.scatter(fr[xc], fr[yc].clip(lower=1e-12), s=90, facecolors="none",
                           edgecolors="k", zorder=4)
            else:
                ax.axhline(refrow.ks_max, color="g", ls=":", label="reference vs reference KS")
            ax.axvline(refrow[xc], color="g", ls="--", label="exact reference cost")
            if default_label is not None:
                d = bul[bul.label == default_label]
                ax.scatter(d[xc], d[yc].clip(lower=1e-12), marker="x", s=120, c="k", zorder=5,
                           label="chosen default")
            ax.set_xscale("log")
            if (sub[yc].to_numpy(dtype=float) > 0).any():
                ax.set_yscale("log")
            ax.set_xlabel(("1-sphere" if xc == "cost_1_s" else "batch") +
                          " wall time per simulated sphere-second [s]")
            ax.set_ylabel(ylab)
            ax.set_title(f"particle {pn}")
            ax.grid(True, which="both", alpha=0.3)
            if j == 0:
                ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_outputs(out: Path, table: pd.DataFrame, meta: dict[str, Any]) -> None:
    """bench.csv, bench.json, pareto.png and pareto.svg in ``out`` (atomic writes)."""
    atomic_write(out / "bench.csv", lambda p: table.to_csv(p, index=False))
    write_json(out / "bench.json", {**meta, "rows": table.to_dict(orient="records")})
    for ext in ("png", "svg"):
        # the temporary name ends in .<ext>, from which matplotlib takes the format
        atomic_write(out / f"pareto.{ext}", lambda p: plot_pareto(table, p, meta["default"]["label"]))


def markdown_table(table: pd.DataFrame) -> str:
    """The bench table as Markdown: costs in ms per simulated sphere-second, errors / Aω."""
    head = ("| particle | setting | 1-sphere ms/sphere-s | batch ms/sphere-s | median abs dv | "
            "max abs dv | KS max | n resolved | front (1 / batch) |")
    lines = [head, "|" + "---|" * 9]
    for r in table.itertuples(index=False):
        front = "" if r.backend == "reference" else (("1" if r.front_1 else "-") + " / " +
                                                     ("b" if r.front_batch else "-"))
        if getattr(r, "refused", ""):
            lines.append(f"| {r.particle} | {r.label} | refused | | | | | | {r.refused} |")
            continue
        lines.append(f"| {r.particle} | {r.label} | {r.cost_1_s * 1e3:.3g} | {r.cost_batch_s * 1e3:.3g} "
                     f"| {r.err_median:.2g} | {r.err_max:.2g} | {r.ks_max:.3f} | {r.n_resolved} "
                     f"| {front} |")
    return "\n".join(lines)
