"""The hard-case checks (:data:`CHECKS`): each a plain function ``check(run, tol) -> (measured,
limit, detail)`` of a :class:`CaseRun`, holding one physical law against its exact answer.

A check fails when ``measured > limit`` or when it raises :class:`CheckFailed` (a structural
violation such as "no release row at all", or a scene the check does not apply to). Every
tolerance is in the unit its :class:`Check` states; velocities in units of the plate speed
amplitude Aω. The table carries the law at each event; what it cannot show (sliding, energy
between events) comes from the engines' probes (:mod:`.probes`). SI units.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
from scipy.optimize import brentq

from ...backends.engine_limits import transport_error
from ...events import check_table
from ...params import Scene
from ...physics import flight, impact_law
from ...simulate import simulate
from ...theory import inelastic_conveyor_velocity
from .exact import coulomb_slide, coulomb_stop_time, normal_force_zero_phase, transport_velocity, wrap_phase
from .probes import bullet_still_bounces, slide_trace
from .records import CaseRun, Check, CheckFailed
from .start import initial_state

__all__ = ["CHECKS"]


# ---------------------------------------------------------------------------- helpers

def _aw(scene: Scene) -> float:
    aw = scene.plate.speed_amplitude
    return aw if aw > 0 else 1.0


def _imp(df: pd.DataFrame, free_only: bool = False) -> pd.DataFrame:
    m = df["kind"] == "impact"
    if free_only:
        m &= ~df["contact"]
    return df[m]


def _require(rows: pd.DataFrame, what: str) -> None:
    if len(rows) == 0:
        raise CheckFailed(f"no {what} in the table")


def _max(values: Any) -> float:
    a = np.asarray(values, dtype=float)
    return float(np.max(a)) if a.size else 0.0


# ---------------------------------------------------------------------------- checks

def _finite(run: CaseRun, tol: float | None):
    df = run.df
    try:
        check_table(df)
    except ValueError as exc:
        raise CheckFailed(str(exc)) from None
    _require(df, "event")
    num = df[["t", "x", "y", "vx_in", "vy_in", "vx_out", "vy_out", "vsx", "vsy"]].to_numpy()
    if not np.isfinite(num).all():
        raise CheckFailed("non-finite values in the event columns")
    inner = df[df["bounce"] < df.groupby("particle")["bounce"].transform("max")]
    if not np.isfinite(inner[["flight_time", "height", "rise", "distance"]].to_numpy()).all():
        raise CheckFailed("non-finite flight columns before a particle's last event")
    ends = df.attrs.get("ended_by", [])
    if not ends or any(e not in ("n_bounces", "t_end", "at_rest") for e in ends):
        raise CheckFailed(f"unexpected ended_by {ends!r}")
    if run.wall_s > run.plan.max_wall_s:
        raise CheckFailed(f"took {run.wall_s:.1f} s > max_wall_s = {run.plan.max_wall_s} s")
    return 0.0, 0.0, f"{len(df)} events in {run.wall_s:.2f} s wall, ended by {ends[0]}"


def _impact_law_normal(run: CaseRun, tol: float | None):
    e = run.scene.particle.restitution
    rows = _imp(run.df, free_only=True)
    _require(rows, "free impact")
    err = (rows.vy_out - rows.vsy + e * (rows.vy_in - rows.vsy)).abs() / _aw(run.scene)
    return _max(err), tol, f"max |vy_out - vsy + e (vy_in - vsy)| / Aω over {len(rows)} impacts"


def _impact_law_tangential(run: CaseRun, tol: float | None):
    q = run.scene.particle
    rows = _imp(run.df)
    _require(rows, "impact")
    want = np.array([impact_law(a, b, c, d, q.restitution, q.friction)[0]
                     for a, b, c, d in zip(rows.vx_in, rows.vy_in, rows.vsx, rows.vsy)])
    err = np.abs(rows.vx_out.to_numpy() - want) / _aw(run.scene)
    return _max(err), tol, f"max |vx_out - Eqs. 11-12| / Aω over {len(rows)} impacts"


def _impact_columns_equal(run: CaseRun, tol: float | None, got: str, want: str):
    """max |got - want| / Aω over the impact rows (two event-table columns)."""
    rows = _imp(run.df)
    _require(rows, "impact")
    err = (rows[got] - rows[want]).abs() / _aw(run.scene)
    return _max(err), tol, f"max |{got} - {want}| / Aω over {len(rows)} impacts"


def _mu_zero_keeps_vx(run: CaseRun, tol: float | None):
    if run.scene.particle.friction != 0.0:
        raise CheckFailed("mu_zero_keeps_vx needs μ = 0")
    return _impact_columns_equal(run, tol, "vx_out", "vx_in")


def _slip_stopped(run: CaseRun, tol: float | None):
    q = run.scene.particle
    rows = _imp(run.df, free_only=True)
    _require(rows, "free impact")
    cap = q.friction * (1 + q.restitution) * (rows.vsy - rows.vy_in)
    stop = cap >= (rows.vx_in - rows.vsx).abs()
    _require(rows[stop], "impact whose slip friction can stop")
    err = (rows.vx_out - rows.vsx)[stop].abs() / _aw(run.scene)
    return _max(err), tol, (f"max |vx_out - vsx| / Aω over the {int(stop.sum())} of {len(rows)} impacts "
                            f"where μ(1+e)|Δvy| >= |slip|")


def _vx_constant_in_flight(run: CaseRun, tol: float | None):
    if run.scene.drag:
        raise CheckFailed("vx_constant_in_flight needs drag = false")
    df = run.df
    nxt = df.shift(-1)
    m = (~df["contact"]) & (nxt["particle"] == df["particle"]) & (nxt["kind"] == "impact")
    _require(df[m], "free flight ending in an impact")
    err = (nxt["vx_in"][m] - df["vx_out"][m]).abs() / _aw(run.scene)
    return _max(err), tol, f"max |vx_in(next) - vx_out| / Aω over {int(m.sum())} flights"


def _locks(run: CaseRun, tol: float | None):
    if run.scene.particle.restitution != 0.0:
        raise CheckFailed("locks needs e = 0")
    return _impact_columns_equal(run, tol, "vy_out", "vsy")


def _release_at_zero_normal_force(run: CaseRun, tol: float | None):
    rel = run.df[run.df["kind"] == "release"]
    _require(rel, "release")
    th = normal_force_zero_phase(run.scene)
    err = np.abs(wrap_phase(rel.phase.to_numpy() - th))
    return _max(err), tol, f"max |phase - θ_N=0| [rad] over {len(rel)} releases (θ_N=0 = {th:.6f})"


def _thrown_each_cycle(run: CaseRun, tol: float | None):
    df = run.df
    c = df[df["contact"] & df["flight_time"].notna()]
    _require(c, "contact interval")
    nxt_kind = df.shift(-1)["kind"][c.index]
    if not (nxt_kind == "release").all():
        raise CheckFailed("a contact interval does not end in a release")
    longest = float(c.flight_time.max()) / run.scene.plate.period
    return longest, 1.0, f"longest of {len(c)} contact intervals, in plate periods (must be < 1)"


def _never_leaves(run: CaseRun, tol: float | None):
    df = run.df
    first = np.flatnonzero(df["contact"].to_numpy())
    if len(first) == 0:
        raise CheckFailed("the particle never settled on the plate")
    after = df.iloc[first[0]:]
    n_rel = int((after["kind"] == "release").sum())
    if not df["contact"].iloc[-1]:
        raise CheckFailed("the last event is not a contact: the particle is not on the plate")
    return float(n_rel), 0.0, f"release rows after settling at event {first[0]} (Γ = {run.scene.plate.gamma(run.scene.gravity):.3g})"


def _terminal_velocity_at_impact(run: CaseRun, tol: float | None):
    sc = run.scene
    df = run.df
    vt = sc.gravity * sc.tau
    nxt = df.shift(-1)
    m = (~df["contact"]) & (df["flight_time"] > 40 * sc.tau) & (nxt["kind"] == "impact")
    _require(df[m], "flight longer than 40 τ")
    err = (nxt["vy_in"][m] + vt).abs() / vt
    return _max(err), tol, f"max |vy_in + gτ| / gτ over {int(m.sum())} flights > 40 τ (τ = {sc.tau:.3g} s)"


def _grazing_hit(run: CaseRun, tol: float | None):
    sc = run.scene
    if sc.drag:
        raise CheckFailed("grazing_hit needs drag = false")
    st, _ = initial_state(run.case)
    p, g = sc.plate, sc.gravity
    t0, y0, vy0 = st["t"][0], st["y"][0], st["vy"][0]

    def gap(t: float) -> float:
        return y0 + vy0 * (t - t0) - 0.5 * g * (t - t0) ** 2 - p.ay * math.sin(p.omega * t + p.phase)

    t_apex = t0 + vy0 / g
    # the gap is positive a quarter period before the crest and negative at the crest
    t_hit = brentq(gap, t_apex - 0.25 * p.period, t_apex, xtol=1e-17, rtol=1e-15)
    first = run.df.iloc[0]
    if first.kind != "impact":
        raise CheckFailed("the first event is not an impact")
    return abs(first.t - t_hit), tol, f"|t_first - t_exact| [s], t_exact = {t_hit:.9f} s (brentq on the gap)"


def _impacts_approach(run: CaseRun, tol: float | None):
    rows = _imp(run.df)
    _require(rows, "impact")
    gap_rate = (rows.vy_in - rows.vsy) / _aw(run.scene)
    worst = int(np.argmax(gap_rate.to_numpy()))
    return _max(gap_rate), tol, (f"max (vy_in - vsy) / Aω over {len(rows)} impacts (must be <= 0: an "
                                 f"impact approaches the plate); worst at t = {rows.t.iloc[worst]:.6g} s")


def _impacts_on_plate(run: CaseRun, tol: float | None):
    p = run.scene.plate
    rows = _imp(run.df)
    _require(rows, "impact")
    err = (rows.y - p.ay * np.sin(rows.phase)).abs() / max(p.ay, 1e-300)
    return _max(err), tol, f"max |y - ay sin(phase)| / ay over {len(rows)} impacts"


def _phase_consistent(run: CaseRun, tol: float | None):
    p = run.scene.plate
    d = np.abs(wrap_phase(p.omega * run.df.t.to_numpy() + p.phase - run.df.phase.to_numpy()))
    return _max(d), tol, f"max |ωt + φ - phase| [rad] over {len(run.df)} events (t up to {run.df.t.max():.4g} s)"


def _flights_land_on_plate(run: CaseRun, tol: float | None):
    sc = run.scene
    df = run.df
    nxt = df.shift(-1)
    m = ((~df["contact"]) & (nxt["particle"] == df["particle"])).to_numpy()
    _require(df[m], "free flight")
    a, b = df[m], nxt[m]
    y_end = np.array([flight(s, 0.0, y, 0.0, v, sc.gravity, sc.kdrag)[1]
                      for s, y, v in zip(a.flight_time, a.y, a.vy_out)])
    err = np.abs(y_end - b.y.to_numpy())
    return _max(err), tol, f"max |y(re-flown) - y_next| [m] over {int(m.sum())} flights"


def _coulomb_sliding(run: CaseRun, tol: float | None):
    sc = run.scene
    if sc.plate.ax != 0.0 or sc.plate.ay != 0.0:
        raise CheckFailed("coulomb_sliding needs a still plate (ax = ay = 0)")
    st, _ = initial_state(run.case)
    v0 = st["vx"][0]
    q = sc.particle
    t_stop = coulomb_stop_time(sc, v0)
    if not math.isfinite(t_stop):
        raise CheckFailed("coulomb_sliding needs μ > 0")
    times = np.linspace(0.0, 1.3 * t_stop, 14)[1:]
    x_b, v_b = slide_trace(run, times)
    x_c, v_c = coulomb_slide(sc, v0, times)
    err = float(np.max(np.abs(v_b - v_c)))
    xerr = float(np.max(np.abs(x_b - x_c)))
    return err, tol, (f"max |vx - Coulomb| [m/s] at {len(times)} times to 1.3 t_stop "
                      f"(t_stop = {t_stop:.4g} s, μ g = {q.friction * sc.gravity:.4g} m/s²); "
                      f"max |x - Coulomb| = {xerr:.3g} m, stop distance {x_c[-1]:.6g} m")


def _energy_conserved(run: CaseRun, tol: float | None):
    sc = run.scene
    if sc.plate.ax or sc.plate.ay or sc.particle.restitution != 1.0 or sc.drag:
        raise CheckFailed("energy_conserved needs a still plate, e = 1 and no drag")
    st, _ = initial_state(run.case)
    g, h0 = sc.gravity, st["y"][0]
    e0 = g * h0 + 0.5 * (st["vx"][0] ** 2 + st["vy"][0] ** 2)
    if run.backend == "reference":
        imp = _imp(run.df)
        e = (0.5 * (imp.vx_out ** 2 + imp.vy_out ** 2) + g * imp.y).to_numpy()
        gain = np.diff(np.r_[e0, e]) / e0
        return _max(gain), tol, (f"largest energy gain per bounce / E0 over {len(e)} bounces "
                                 f"(table); drift after the last {e[-1] / e0 - 1:.3g}")
    dt = run.plan.options.get("dt", 1e-5)
    pr = bullet_still_bounces(sc, h0, run.plan.n_bounces, dt, run.backend)
    gain = np.diff(np.r_[e0, pr["energy"]]) / e0
    return _max(gain), tol, (f"largest energy gain per bounce / E0 of {run.backend}'s state over "
                             f"{len(pr['energy'])} bounces; mean change per bounce {np.mean(gain):.3g}, "
                             f"total {pr['energy'][-1] / e0 - 1:.3g}; max penetration "
                             f"{pr['max_penetration']:.3g} m = {pr['max_penetration'] / sc.particle.diameter:.3g} D")


def _plausible(run: CaseRun, tol: float | None):
    counts = run.df.attrs.get("plausibility")
    if counts is None:
        raise CheckFailed("the table has no attrs['plausibility']")
    return float(sum(counts.values())), 0.0, f"plausibility monitor counts {counts}"


def _first_impact_vs_reference(run: CaseRun, tol: float | None):
    """First impact of the run against the exact reference's from the same start."""
    state, seed = initial_state(run.case)
    if state is None:
        raise CheckFailed("first_impact_vs_reference needs an explicit start")
    ref = simulate(run.scene, n_bounces=1, initial_state=state, t_end=run.plan.t_end)
    a, b = _imp(run.df), _imp(ref)
    _require(a, "impact")
    _require(b, "reference impact")
    a, b = a.iloc[0], b.iloc[0]
    dt = run.plan.options.get("dt", 1e-5)
    if abs(a.t - b.t) > 2.0 * dt:
        raise CheckFailed(f"first impacts differ: t = {a.t!r} s vs the reference's {b.t!r} s")
    err = max(abs(a.vx_out - b.vx_out), abs(a.vy_out - b.vy_out)) / _aw(run.scene)
    return err, tol, (f"max |Δvx_out|, |Δvy_out| / Aω of the first impact against the reference "
                      f"(t = {b.t:.6g} s, |Δt| = {abs(a.t - b.t):.2g} s)")


def _transport_theory(run: CaseRun, tol: float | None):
    sc = run.scene
    if sc.particle.restitution != 0.0 or sc.drag:
        raise CheckFailed("transport_theory needs the classical theory's scene: e = 0, drag off")
    v, th = transport_velocity(run.df), inelastic_conveyor_velocity(sc)
    return abs(v / th - 1.0), tol, (f"|v / v_theory - 1|: v = {v:.6g} m/s, theory {th:.6g} m/s "
                                    f"(theory.inelastic_conveyor; the reference's error is C(Γ)/μ)")


def _reference_transport(run: CaseRun, t0: float) -> float:
    state, seed = initial_state(run.case)
    ref = simulate(run.scene, n_bounces=run.plan.n_bounces, t_end=run.plan.t_end, seed=seed,
                   skip=run.plan.skip, initial_state=state)
    return transport_velocity(ref, t0)


def _transport_within_rule(run: CaseRun, tol: float | None):
    """The engine's transport velocity against the reference's from the same start over the same
    window (after the first quarter of the run: the drop's transient), held to the step rule's
    expected error at the plan's dt (:func:`bullet_salt.backends.engine_limits.transport_error`)
    times ``tol`` (a safety factor, 1 = the rule itself)."""
    t_end = run.plan.t_end or float(run.df["t"].max())
    t0 = 0.25 * t_end
    v, vr = transport_velocity(run.df, t0), _reference_transport(run, t0)
    dt = run.plan.options.get("dt", 1e-5)
    bound = transport_error(run.scene, dt) * (1.0 if tol is None else tol)
    return abs(v / vr - 1.0), bound, (f"|v / v_reference - 1| (v = {v:.6g}, reference {vr:.6g} m/s) against "
                                      f"the step rule's {bound:.3g} at dt = {dt:g} s")


def _spin_kept(run: CaseRun, tol: float | None):
    """No drag: the spin is constant in flight, and the first impact arrives with the start's spin."""
    df = run.df
    if "spin_in" not in df.columns:
        raise CheckFailed("spin_kept needs a rotating run (spin columns)")
    if run.scene.drag:
        raise CheckFailed("spin_kept needs drag off")
    spin0 = float(run.plan.options.get("initial_spin", 0.0))
    scale = max(abs(spin0), float(df["spin_out"].abs().max()), 1e-30)
    nxt = df.shift(-1)
    m = (~df["contact"]) & (nxt["particle"] == df["particle"])
    err = float((nxt["spin_in"][m] - df["spin_out"][m]).abs().max()) if m.any() else 0.0
    first = abs(float(df["spin_in"].iloc[0]) - spin0)
    return max(err, first) / scale, tol, (f"max |Δspin| in flight and |spin_in(first) - initial_spin| "
                                          f"over the largest spin {scale:.3g} rad/s")


CHECKS: dict[str, Check] = {
    "finite": Check(_finite, "", "table passes check_table, finite values, bounded wall time"),
    "impact_law_normal": Check(_impact_law_normal, "Aω", "vy_out - vsy = -e (vy_in - vsy) at free impacts"),
    "impact_law_tangential": Check(_impact_law_tangential, "Aω", "vx_out follows Eqs. 11-12 at every impact"),
    "mu_zero_keeps_vx": Check(_mu_zero_keeps_vx, "Aω", "μ = 0: vx_out = vx_in at every impact"),
    "slip_stopped": Check(_slip_stopped, "Aω", "vx_out = vsx wherever friction can stop the slip"),
    "vx_constant_in_flight": Check(_vx_constant_in_flight, "Aω", "no drag: vx unchanged in flight"),
    "locks": Check(_locks, "Aω", "e = 0: every impact leaves with the plate's normal velocity"),
    "release_at_zero_normal_force": Check(_release_at_zero_normal_force, "rad",
                                          "releases at the phase where N = 0 falls through zero"),
    "thrown_each_cycle": Check(_thrown_each_cycle, "", "each contact ends in a release within a period"),
    "never_leaves": Check(_never_leaves, "", "Γ < 1: once on the plate, never released"),
    "terminal_velocity_at_impact": Check(_terminal_velocity_at_impact, "gτ",
                                         "stiff drag: flights > 40 τ land at the terminal speed gτ"),
    "grazing_hit": Check(_grazing_hit, "s", "a grazing first contact is found at the exact root"),
    "impacts_approach": Check(_impacts_approach, "Aω", "every impact approaches the plate: vy_in <= vsy"),
    "impacts_on_plate": Check(_impacts_on_plate, "ay", "impact y = plate y at the impact phase"),
    "phase_consistent": Check(_phase_consistent, "rad", "phase column = ωt + φ mod 2π (no drift)"),
    "flights_land_on_plate": Check(_flights_land_on_plate, "m", "re-flown flights end at the next event"),
    "coulomb_sliding": Check(_coulomb_sliding, "m/s", "still plate: slip decays at μg (+ drag) and sticks"),
    "energy_conserved": Check(_energy_conserved, "E0", "still plate, e = 1: no energy gain per bounce"),
    "plausible": Check(_plausible, "", "every plausibility-monitor count is 0 (bullet_salt.plausibility)"),
    "first_impact_vs_reference": Check(_first_impact_vs_reference, "Aω",
                                       "first rebound = the exact reference's from the same start"),
    "transport_theory": Check(_transport_theory, "", "conveying velocity = the classical theory's (e = 0, no slip)"),
    "transport_within_rule": Check(_transport_within_rule, "",
                                   "engine transport within the step rule's error of the reference's"),
    "spin_kept": Check(_spin_kept, "", "no drag: spin constant in flight, first impact has the start's spin"),
}
