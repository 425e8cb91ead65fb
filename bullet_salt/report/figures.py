"""The paper's Figures 1-8 from plain data: arrays and dicts in, ``matplotlib.figure.Figure`` out.

No pyplot and no global state: every function builds its own ``Figure`` (Agg canvas), so the
functions are safe in worker processes and tests. Inputs are SI; axes use the paper's units
(mm, mm/s, rad). Every backend of a study goes on the same axes, each in its
:func:`backend_style` (reference solid black, PyBullet dashed red, others a fallback), the
values the paper's text reports are drawn as a shaded range and a dotted median line, and every
statistic is over resolved bounces (:class:`bullet_salt.stats.Resolution`), as the captions say.
:func:`build_figures` / :func:`write_figures` draw a whole :class:`bullet_salt.report.study.Study`.

``marks`` arguments map a particle name to {"range": (lo, hi), "median": m} in SI (either key
optional); particles without marks are drawn without them.
"""
from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.layout_engine import PlaceHolderLayoutEngine

from ..events import DISTANCE_TIE
from ..physics import flight
from ..stats import Resolution
from ..theory import phase_cdf
from ..io import atomic_write
from .compare import fig7_data
from .paper import PAPER
from .record import Study
from .styles import BACKEND_STYLE, PAPER_STYLE, backend_style  # noqa: F401 (BACKEND_STYLE: importable here too)

__all__ = ["QUANTITY_AXES", "PI_TICKS", "resolution_text", "ecdf_curve", "ecdf_figure",
           "resolved_rows", "trajectory_window", "trajectory_segments", "fig1_trajectories",
           "fig5_phase", "fig7_impulse", "save_figure", "FIGURES", "ECDF_FIGURES", "pooled_values",
           "build_figures", "write_figures", "backend_style"]

#: quantity -> (axis label, SI -> axis unit factor)
QUANTITY_AXES = {
    "height": ("bounce height $h$ [mm]", 1e3),
    "rise": ("rise above launch point [mm]", 1e3),
    "distance": ("bounce distance $\\Delta x$ [mm]", 1e3),
    "incident_vy": ("vertical incident velocity $|v_{py1}|$ [mm/s]", 1e3),
    "rebound_vx": ("horizontal rebound velocity $v_{px2}$ [mm/s]", 1e3),
    "mean_vx": ("mean horizontal velocity per bounce [mm/s]", 1e3),
    "flight_time": ("flight time [ms]", 1e3),
    "phase": ("paper phase angle $\\varphi$ [rad]", 1.0),
}
PI_TICKS = ([0, math.pi / 2, math.pi, 1.5 * math.pi, 2 * math.pi], ["0", "π/2", "π", "3π/2", "2π"])


def resolution_text(res: Resolution, definition: str = "flight") -> str:
    """Caption fragment naming the bounce resolution (and, for ``"landing"``, the definition)."""
    if definition == "landing":
        return (f"landing-to-landing bounces (visible landings end a flight of ≥ {res.min_flight_time * 1e3:g} ms "
                f"and ≥ {res.min_rise * 1e6:g} µm rise; chatter and contact in between belong to the bounce)")
    return (f"resolved bounces only (flight time ≥ {res.min_flight_time * 1e3:g} ms and "
            f"rise ≥ {res.min_rise * 1e6:g} µm)")


def ecdf_curve(values: Any, max_points: int = 600) -> tuple[np.ndarray, np.ndarray]:
    """ECDF (x, F) of the finite values; above ``max_points`` values it is sampled at
    ``max_points`` evenly spaced F (exact quantiles), which keeps SVGs small."""
    v = np.sort(np.asarray(values, dtype=float))
    v = v[np.isfinite(v)]
    n = len(v)
    if n == 0:
        return np.array([]), np.array([])
    if n <= max_points:
        return v, np.arange(1, n + 1) / n
    F = np.linspace(1.0 / n, 1.0, max_points)
    idx = np.minimum(np.ceil(F * n).astype(int) - 1, n - 1)
    return v[idx], F


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _caption(fig: Figure, text: str, bottom: float = 0.07) -> None:
    """A 7.5 pt caption under the axes, wrapped to the figure's width here (matplotlib's
    ``wrap=True`` measures the text word by word on every draw: ~20 % of a report's figure time)."""
    fig.get_layout_engine().set(rect=(0, bottom, 1, 1 - bottom))
    chars = max(20, int(0.98 * fig.get_figwidth() * 72 / (7.5 * 0.6)))   # 0.6 em per character
    wrapped = "\n".join(textwrap.fill(part, chars) for part in text.split("\n"))
    fig.text(0.01, 0.01, wrapped, fontsize=7.5, ha="left", va="bottom")


def _mark_paper(ax, mark: Mapping[str, Any] | None, scale: float, vertical: bool = True) -> None:
    if not mark:
        return
    if mark.get("range") is not None:
        lo, hi = mark["range"]
        span = ax.axvspan if vertical else ax.axhspan
        span(lo * scale, hi * scale, **PAPER_STYLE, label="paper: range")
    if mark.get("median") is not None:
        m = mark["median"] * scale
        line = ax.axvline if vertical else ax.axhline
        line(m, color="tab:blue", ls=":", lw=1.3, label="paper: median")
        if vertical:
            ax.plot([m], [0.5], "o", color="tab:blue", ms=4)


def ecdf_figure(values: Mapping[str, Mapping[str, Any]], quantity: str,
                marks: Mapping[str, Mapping[str, Any]], res: Resolution, title: str,
                definition: str = "flight") -> Figure:
    """One panel per particle: ECDF of ``quantity`` for each backend, paper range and median.

    ``values``: {particle: {backend: array [SI]}}.
    """
    label, scale = QUANTITY_AXES[quantity]
    names = list(values)
    fig = _new_figure(3.6 * len(names), 3.4)
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    for ax, name in zip(axes, names):
        _mark_paper(ax, marks.get(name), scale)
        for backend, v in values[name].items():
            x, F = ecdf_curve(v)
            st = backend_style(backend)
            st["label"] = f"{st['label']} (n = {int(np.isfinite(np.asarray(v, dtype=float)).sum())})"
            if len(x):
                ax.step(x * scale, F, where="post", **st)
        ax.set_title(f"particle {name}")
        ax.set_xlabel(label)
        ax.set_ylim(0, 1.02)
        ax.grid(alpha=0.3)
        if quantity == "phase":
            ax.set_xticks(*PI_TICKS)
    axes[0].set_ylabel("cumulative distribution $F$")
    axes[0].legend(fontsize=7, loc="lower right")
    fig.suptitle(title, fontsize=10)
    _caption(fig, f"Statistics over {resolution_text(res, definition)}. Shaded: range reported in the paper's text; "
                  "dotted line and dot: the paper's median. Solid black: exact reference; other line "
                  "styles: the engines in the legend.")
    return fig


# --- Fig. 1: trajectories ------------------------------------------------------------------------

def resolved_rows(rows: Sequence[Mapping[str, Any]], res: Resolution) -> np.ndarray:
    """Boolean array: which event rows start a resolved bounce (same rule as ``stats``)."""
    out = []
    for r in rows:
        ft, rise = r["flight_time"], r["rise"]
        out.append((not r["contact"]) and math.isfinite(ft) and ft >= res.min_flight_time
                   and rise >= res.min_rise)
    return np.array(out, dtype=bool)


def trajectory_window(rows: Sequence[Mapping[str, Any]], res: Resolution, n_bounces: int = 5) -> tuple[int, int]:
    """Row range [i0, i1) spanning the first ``n_bounces`` consecutive resolved bounces of one
    particle (unresolved chatter and contact in between included); the whole table if shorter."""
    ok = np.flatnonzero(resolved_rows(rows, res))
    if len(ok) == 0:
        return 0, len(rows)
    last = ok[min(n_bounces, len(ok)) - 1]
    return int(ok[0]), int(min(last + 2, len(rows)))


def trajectory_segments(rows: Sequence[Mapping[str, Any]], gravity: float, kdrag: float,
                        n_points: int = 80) -> list[dict[str, Any]]:
    """Polylines between consecutive events: the closed-form flight (``physics.flight``) for a
    flight, a straight segment along the plate for a contact interval. Each segment carries
    x, y [m], ``backward`` (distance < 0) and ``contact``."""
    segs = []
    for a, b in zip(rows[:-1], rows[1:]):
        if a["contact"] or not math.isfinite(a["flight_time"]):
            xs, ys = np.array([a["x"], b["x"]]), np.array([a["y"], b["y"]])
        else:
            s = np.linspace(0.0, a["flight_time"], n_points)
            pts = [flight(si, a["x"], a["y"], a["vx_out"], a["vy_out"], gravity, kdrag) for si in s]
            xs, ys = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
        segs.append({"x": xs, "y": ys, "backward": bool(b["x"] - a["x"] < -DISTANCE_TIE), "contact": bool(a["contact"])})
    return segs


def fig1_trajectories(trajectories: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]],
                      scenes: Mapping[str, Any], marks: Mapping[str, Mapping[str, Any]],
                      res: Resolution, n_bounces: int = 5) -> Figure:
    """Fig. 1: x-y trajectories of a few consecutive resolved bounces, one column per particle,
    one row per backend. Forward bounces solid, backward dashed, circles at impacts; the grey
    band is the plate stroke (±A_y). ``marks[name]``: {"height": max height, "distance": (lo, hi)}."""
    names = list(trajectories)
    backends = list(dict.fromkeys(b for n in names for b in trajectories[n]))
    fig = _new_figure(3.8 * len(names), 2.7 * len(backends) + 0.4)
    axes = fig.subplots(len(backends), len(names), squeeze=False)
    for j, name in enumerate(names):
        sc = scenes[name]
        for i, backend in enumerate(backends):
            ax = axes[i][j]
            rows = trajectories[name].get(backend)
            if not rows:
                ax.set_axis_off()
                continue
            i0, i1 = trajectory_window(rows, res, n_bounces)
            win = list(rows[i0:i1])
            x0 = win[0]["x"]
            style = backend_style(backend)
            color = style["color"]
            for seg in trajectory_segments(win, sc.gravity, sc.kdrag):
                ax.plot((seg["x"] - x0) * 1e3, seg["y"] * 1e3, color=color, lw=1.1,
                        ls="--" if seg["backward"] else "-")
            imp = [r for r in win if r["kind"] == "impact"]
            ax.plot([(r["x"] - x0) * 1e3 for r in imp], [r["y"] * 1e3 for r in imp], "o", mfc="none",
                    color=color, ms=4)
            ay = sc.plate.ay * 1e3
            ax.axhspan(-ay, ay, color="0.6", alpha=0.5, lw=0)
            flights = [r for r in win[:-1] if not r["contact"] and math.isfinite(r["flight_time"])]
            resolved = [r for r, ok in zip(win[:-1], resolved_rows(win[:-1], res)) if ok]
            hmax = max((r["height"] for r in flights), default=math.nan)
            d = [r["distance"] for r in resolved]
            txt = f"here: h ≤ {hmax * 1e3:.2f} mm"
            if d:
                txt += f", Δx {min(d) * 1e3:.2f}–{max(d) * 1e3:.2f} mm"
            m = marks.get(name) or {}
            if m.get("height") is not None:
                ax.axhline(m["height"] * 1e3, color="tab:blue", ls=":", lw=1.2)
                txt += f"\npaper: h ≤ {m['height'] * 1e3:g} mm"
                if m.get("distance") is not None:
                    lo, hi = m["distance"]
                    txt += f", Δx {lo * 1e3:g}–{hi * 1e3:g} mm"
            ax.text(0.02, 0.97, txt, transform=ax.transAxes, fontsize=7, va="top",
                    bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})
            ax.set_title(f"particle {name} — {style['label']}", fontsize=9)
            ax.set_xlabel("horizontal displacement $x$ [mm]")
            ax.set_ylabel("vertical displacement $y$ [mm]")
            ax.grid(alpha=0.3)
    fig.suptitle("Fig. 1: simulated trajectories (mass point; zero y = centre of the oscillation)", fontsize=10)
    _caption(fig, f"First {n_bounces} consecutive {resolution_text(res)} of one particle, with the chatter and "
                  "contact between them. Solid: forward; dashed: backward; circles: impacts; grey band: plate "
                  "stroke ±A_y; dotted: the paper's maximum height (Section 3.1). Reconstructed from the event "
                  "table with the closed-form flight between events.")
    return fig


# --- Fig. 5: collision phase ---------------------------------------------------------------------

def fig5_phase(values: Mapping[str, Mapping[str, Any]], ratios: Mapping[str, float], ay: float,
               marks: Mapping[str, Mapping[str, Any]], res: Resolution) -> Figure:
    """Fig. 5: (a) plate displacement y_s = -A_y sin φ vs paper phase; (b) impact-phase CDFs of
    both backends and the theoretical CDF (Eqs. 17-18, corrected) at each particle's ratio
    r = median |v_py1| / (A_y ω) (dashed, thin). ``marks[name]["range"]``: the paper's
    collision range (shaded)."""
    fig = _new_figure(10.5, 4.0)
    ax_a, ax_b = fig.subplots(1, 2, width_ratios=[1, 1.6])
    phi = np.linspace(0, 2 * math.pi, 400)
    ax_a.plot(phi, -ay * np.sin(phi) * 1e6, color="black")
    ax_a.axvspan(math.pi / 2, 1.5 * math.pi, color="tab:green", alpha=0.1, label="plate moving up")
    ax_a.set_xticks(*PI_TICKS)
    ax_a.set_xlabel("paper phase angle $\\varphi$ [rad]")
    ax_a.set_ylabel("plate displacement $y_s$ [µm]")
    ax_a.set_title("(a)")
    ax_a.legend(fontsize=7)
    ax_a.grid(alpha=0.3)
    colors = {}
    for k, name in enumerate(values):
        c = f"C{k}"
        colors[name] = c
        for backend, v in values[name].items():
            x, F = ecdf_curve(v)
            if len(x):
                st = backend_style(backend)
                ax_b.step(x, F, where="post", color=c, ls=st["ls"], lw=st["lw"],
                          label=f"{name}: {st['label']}")
        r = ratios.get(name)
        if r is not None and math.isfinite(r) and r > 0:
            ax_b.plot(phi, phase_cdf(phi, r), color=c, ls=(0, (2, 2)), lw=0.9, alpha=0.8,
                      label=f"{name}: theory, $v_{{py1}}/A_y\\omega$ = {r:.2f}")
        m = marks.get(name) or {}
        if m.get("range") is not None and tuple(m["range"]) != (0.0, 2 * math.pi):
            lo, hi = m["range"]
            ax_b.axvspan(0, lo, color=c, alpha=0.07, lw=0)
            ax_b.axvspan(hi, 2 * math.pi, color=c, alpha=0.07, lw=0,
                         label=f"{name}: no collision (paper)")
    ax_b.set_xticks(*PI_TICKS)
    ax_b.set_xlim(0, 2 * math.pi)
    ax_b.set_ylim(0, 1.02)
    ax_b.set_xlabel("paper phase angle $\\varphi$ [rad]")
    ax_b.set_ylabel("cumulative distribution $F(\\varphi)$")
    ax_b.set_title("(b)")
    ax_b.grid(alpha=0.3)
    ax_b.legend(fontsize=6.5, loc="upper left", ncol=1)
    fig.suptitle("Fig. 5: collision phase (φ = θ + π, docs/conventions.md)", fontsize=10)
    _caption(fig, f"Impacts that end {resolution_text(res)}. Thin dashed: constant-speed theory "
                  "(Eqs. 17-18 with the corrected Eq. 18) at the reference's median incident speed. "
                  "Shaded (b): phases where the paper reports no collision.")
    return fig


# --- Fig. 7: impulse analysis --------------------------------------------------------------------

def fig7_impulse(analyses: Mapping[str, Mapping[str, Any]], marks: Mapping[str, float]) -> Figure:
    """Fig. 7: v_px2(v_px1) from Eq. (11.1) with the Eq. (12) cap, v_sx = v_sy = -30 mm/s.

    ``analyses``: {label: theory.fig7_analysis(...)} keyed by backend name, each drawn in its
    :func:`backend_style` dash pattern;
    ``marks``: paper thresholds {particle: v_px1 [m/s]}."""
    fig = _new_figure(6.4, 4.6)
    ax = fig.subplots()
    for label, an in analyses.items():
        ls = backend_style(label)["ls"]
        vx1 = np.asarray(an["vx1"]) * 1e3
        for k, (name, p) in enumerate(an["particles"].items()):
            ax.plot(vx1, np.asarray(p["vx2"]) * 1e3, color=f"C{k}", ls=ls, lw=1.3,
                    label=f"{name} ({label}): $v_{{py1}}$ = {p['vy1'] * 1e3:.0f} mm/s, "
                          f"threshold {p['threshold'] * 1e3:.1f} mm/s")
            ax.plot([p["threshold"] * 1e3], [0], "o", color=f"C{k}", ms=4, mfc="none" if label != "reference" else None)
    for k, name in enumerate(next(iter(analyses.values()))["particles"]):
        if name in marks:
            ax.axvline(marks[name] * 1e3, color=f"C{k}", ls=":", lw=0.9, alpha=0.7)
            ax.plot([marks[name] * 1e3], [0], "x", color=f"C{k}", ms=7,
                    label=f"{name}: paper threshold {marks[name] * 1e3:g} mm/s")
    ax.axhline(0, color="0.5", lw=0.8)
    ax.set_xlabel("horizontal incident velocity $v_{px1}$ [mm/s]")
    ax.set_ylabel("horizontal rebound velocity $v_{px2}$ [mm/s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6.3, loc="upper left")
    fig.suptitle("Fig. 7: rebound vs incident horizontal velocity, $v_{sx} = v_{sy}$ = -30 mm/s", fontsize=10)
    _caption(fig, "Eq. (11.1) with the no-reversal cap of Eq. (12), μ and e from the scene file, v_py1 = median "
                  "incident speed of resolved impacts of each backend. Circles: backward threshold "
                  "(v_px2 < 0 left of it); crosses and dotted lines: the thresholds the paper reports.", bottom=0.13)
    return fig


# --- output --------------------------------------------------------------------------------------

def save_figure(fig: Figure, out_dir: str | Path, stem: str, formats: Sequence[str] = ("png", "svg"),
                dpi: int = 130) -> dict[str, Path]:
    """Write ``fig`` as ``out_dir/stem.FORMAT`` atomically (:func:`bullet_salt.io.atomic_write`);
    returns paths."""
    engine = fig.get_layout_engine()
    if len(formats) > 1 and engine is not None and not isinstance(engine, PlaceHolderLayoutEngine):
        fig.draw_without_rendering()     # constrained layout once, not once per format (~25 %)
        fig.set_layout_engine("none")
    paths = {}
    for fmt in formats:
        path = Path(out_dir) / f"{stem}.{fmt}"
        atomic_write(path, lambda tmp, f=fmt: fig.savefig(tmp, format=f, dpi=dpi))
        paths[fmt] = path
    return paths


# --- the figures of a study --------------------------------------------------------------------

#: file stem and title of every figure
FIGURES = (("fig1_trajectories", "Fig. 1"), ("fig2_height", "Fig. 2"), ("fig3_distance", "Fig. 3"),
           ("fig4_incident_velocity", "Fig. 4"), ("fig5_phase", "Fig. 5"), ("fig6_rebound_velocity", "Fig. 6"),
           ("fig7_impulse", "Fig. 7"), ("fig8_mean_velocity", "Fig. 8"))
#: the ECDF figures: stem -> (quantity, title)
ECDF_FIGURES = {
    "fig2_height": ("height", "Fig. 2: cumulative distributions of bounce heights"),
    "fig3_distance": ("distance", "Fig. 3: cumulative distributions of bounce distances"),
    "fig4_incident_velocity": ("incident_vy", "Fig. 4: cumulative distributions of vertical incident velocities"),
    "fig6_rebound_velocity": ("rebound_vx", "Fig. 6: cumulative distributions of horizontal rebound velocities"),
    "fig8_mean_velocity": ("mean_vx", "Fig. 8: cumulative distributions of mean horizontal velocity per bounce"),
}


def pooled_values(study: Study, quantity: str) -> dict[str, dict[str, np.ndarray]]:
    """{particle: {backend: all resolved values of ``quantity``}} for every backend of the study."""
    return {n: {b: p[b].pooled(quantity) for b in study.backends} for n, p in study.particles.items()}


def build_figures(study: Study) -> dict[str, Figure]:
    """The eight figures as ``matplotlib.figure.Figure`` objects keyed by file stem."""
    res = study.resolution
    aw = {n: sc.plate.ay * sc.plate.omega for n, sc in study.scenes.items()}
    ratios = {n: p["reference"].statistics["resolved"]["incident_vy"]["median"] / aw[n]
              for n, p in study.particles.items()}
    any_scene = next(iter(study.scenes.values()))
    traj = {n: {b: p[b].trajectory for b in study.backends} for n, p in study.particles.items()}
    out = {"fig1_trajectories": fig1_trajectories(traj, study.scenes, PAPER["fig1"], res)}
    for stem, (q, title) in ECDF_FIGURES.items():
        out[stem] = ecdf_figure(pooled_values(study, q), q, PAPER.get(q, {}), res, title, study.definition)
    out["fig5_phase"] = fig5_phase(pooled_values(study, "phase"), ratios, any_scene.plate.ay, PAPER["phase"], res)
    out["fig7_impulse"] = fig7_impulse({b: fig7_data(study, b) for b in study.backends}, PAPER["fig7_threshold"])
    return {stem: out[stem] for stem, _ in FIGURES}


def write_figures(study: Study, out_dir: Path) -> dict[str, dict[str, Path]]:
    """Build and write every figure as PNG and SVG under ``out_dir/figures``."""
    fig_dir = Path(out_dir) / "figures"
    fig_dir.mkdir(exist_ok=True)
    return {stem: save_figure(fig, fig_dir, stem) for stem, fig in build_figures(study).items()}
