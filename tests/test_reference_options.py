"""The exact reference with the scene options of issue 15 (inclination, phase_x,
Schiller-Naumann drag) against independent solutions: solve_ivp, the closed-form slide on a
still inclined plate, the bouncing ball's period-1 orbit, PyBullet on single impacts."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bullet_salt import Particle, Plate, Scene, simulate
from bullet_salt import nonlinear_flight as nlf
from bullet_salt.errors import RefusedSetting
from bullet_salt.studies import fidelity as FID

SN = {"fluid.drag_law": "schiller-naumann"}


def rhs_of(F):
    gx, gn, k, c = F[nlf.FGX], F[nlf.FGN], F[nlf.FK], F[nlf.FC]

    def rhs(t, z):
        kf = k * (1.0 + 0.15 * (c * math.hypot(z[2], z[3])) ** 0.687)
        return [z[2], z[3], gx - kf * z[2], -gn - kf * z[3]]
    return rhs


@pytest.mark.parametrize("name, t0, alpha", [("A", 0.0012, 0.0), ("A", 0.0, 0.1), ("B", 0.0031, 0.0)])
def test_drop_with_schiller_naumann_matches_solve_ivp(paper_scenes, name, t0, alpha):
    """Drop from rest 1 mm above the moving plate: impact time and speed of the reference's
    first event equal solve_ivp's (DOP853, rtol 1e-13) to rtol 1e-10; on an inclined plate the
    tangential gravity couples both axes through |v|."""
    sc = paper_scenes[name].replace(**SN, **{"plate.inclination": alpha})
    p = sc.plate
    F = nlf.scene_flight_params(sc)

    def gap(t, z):
        return z[1] - p.ay * math.sin(p.omega * (t0 + t) + p.phase)
    gap.terminal, gap.direction = True, -1
    r = solve_ivp(rhs_of(F), (0, 1), [0.0, 1e-3, 0.0, 0.0], method="DOP853", rtol=1e-13,
                  atol=1e-20, events=gap)
    te, ze = r.t_events[0][0], r.y_events[0][0]
    df = simulate(sc, backend="reference", n_bounces=1,
                  initial_state={"t": [t0], "x": [0.0], "y": [1e-3], "vx": [0.0], "vy": [0.0]})
    row = df.iloc[0]
    assert row.t - t0 == pytest.approx(te, rel=1e-10)
    assert math.hypot(row.vx_in, row.vy_in) == pytest.approx(math.hypot(ze[2], ze[3]), rel=1e-10)
    if alpha:
        assert row.vx_in == pytest.approx(ze[2], rel=1e-9)
    assert df.attrs["reynolds"]["drag_law"] == "schiller-naumann"


def _slide(sc, v0, t_end):
    """Final state (x, vx, in_contact) at t_end of a particle put on the still plate at x = 0
    with tangential velocity v0 at t = 0."""
    df = simulate(sc, backend="reference", t_end=t_end, n_bounces=10,
                  initial_state={"t": [0.0], "x": [0.0], "y": [0.0], "vx": [v0], "vy": [0.0]})
    f = df.attrs["final_state"][0]
    return f["x"], f["vx"], f["in_contact"]


@pytest.mark.parametrize("alpha_deg, mu, drag", [(5.0, 0.3, False), (20.0, 0.2, False), (10.0, 0.3, True)])
def test_slide_on_a_still_inclined_plate(alpha_deg, mu, drag):
    """Uphill slide: a = -g (sin α + μ cos α) (- k v with Stokes drag) until it stops; then it
    stays put if tan α <= μ, else it slides back down at a = -g (sin α - μ cos α) (- k v)."""
    a = math.radians(alpha_deg)
    sc = Scene(Plate(0.0, 0.0, 280.0, inclination=a), Particle(100e-6, 2500.0, 0.0, mu), drag=drag)
    g, k, v0 = sc.gravity, sc.kdrag, 0.05
    up, down = g * (math.sin(a) + mu * math.cos(a)), g * (math.sin(a) - mu * math.cos(a))
    if drag:
        t_stop = math.log1p(k * v0 / up) / k
        v_up = lambda t: (v0 + up / k) * math.exp(-k * t) - up / k
        x_up = lambda t: (v0 + up / k) * -math.expm1(-k * t) / k - up * t / k
    else:
        t_stop = v0 / up
        v_up = lambda t: v0 - up * t
        x_up = lambda t: v0 * t - 0.5 * up * t * t
    for t in (0.3 * t_stop, 0.8 * t_stop):
        x, v, on = _slide(sc, v0, t)
        assert on
        assert v == pytest.approx(v_up(t), rel=0, abs=1e-12 * v0)
        assert x == pytest.approx(x_up(t), rel=0, abs=1e-12 * v0 * t_stop)
    x_stop = x_up(t_stop)
    t = 3.0 * t_stop
    x, v, on = _slide(sc, v0, t)
    assert on
    if math.tan(a) <= mu:
        assert v == 0.0 and x == pytest.approx(x_stop, rel=1e-11)         # at rest: no creep
    else:
        s = t - t_stop
        if drag:
            v_dn = -down / k * -math.expm1(-k * s)
            x_dn = -down / k * (s + math.expm1(-k * s) / k)
        else:
            v_dn, x_dn = -down * s, -0.5 * down * s * s
        assert v == pytest.approx(v_dn, rel=1e-10)
        assert x == pytest.approx(x_stop + x_dn, rel=1e-10)


@pytest.mark.parametrize("ax, phase_x", [(0.0, math.pi / 2), (1.0, math.pi / 2), (1.0, -math.pi / 2)])
def test_elliptical_drive_columns_and_period_one_orbit(ax, phase_x):
    """Bouncing ball (no drag, e = 0.5, Γ = a_y ω²/g = 1.3) started at the apex of its stable
    period-1 orbit: impact phase θ* with cos θ* = π(1 - e)/((1 + e) Γ), takeoff speed g π/ω,
    flight time one period, for ax = 0 and, the mass point's normal motion not depending on x,
    for an elliptical drive too; vsx = ax ω cos(θ + φ_x) and vsy = ay ω cos θ at every event."""
    e, f, gam = 0.5, 280.0, 1.3
    sc = Scene(Plate(0.0, 1.0, f, phase_x=phase_x), Particle(500e-6, 2500.0, e, 0.3), drag=False)
    w, g = sc.plate.omega, sc.gravity
    ay = gam * g / w ** 2
    sc = sc.replace(**{"plate.ay": ay, "plate.ax": ax * ay})
    th = math.acos(math.pi * (1 - e) / ((1 + e) * gam))
    v = g * math.pi / w
    df = simulate(sc, backend="reference", n_bounces=40,
                  initial_state={"t": [th / w + 0.5 / f], "x": [0.0], "y": [ay * math.sin(th) + v * v / (2 * g)],
                                 "vx": [0.0], "vy": [0.0]})
    assert len(df) == 40 and (df["kind"] == "impact").all()
    assert np.abs(df["phase"] - th).max() < 1e-12
    assert np.abs(np.diff(df["t"]) * f - 1.0).max() < 1e-12
    assert np.abs(df["vy_out"] / v - 1.0).max() < 1e-12
    p = sc.plate
    assert np.allclose(df["vsx"], p.ax * w * np.cos(df["phase"] + phase_x), rtol=0, atol=1e-15)
    assert np.allclose(df["vsy"], p.ay * w * np.cos(df["phase"]), rtol=0, atol=1e-15)
    # the friction impulse stops the slip at every impact (μ(1 + e)|Δv_y| exceeds it): the
    # particle leaves with the plate's v_sx and keeps it (no drag), x advancing by v_sx / f
    assert (df["vx_out"] == df["vsx"]).all()
    assert np.allclose(np.diff(df["x"]), df["vsx"].to_numpy()[:-1] / f, rtol=1e-12, atol=1e-18)


def test_elliptical_drive_columns_in_a_chaotic_run(paper_scenes):
    sc = paper_scenes["A"].replace(**{"plate.phase_x": math.pi / 2, "plate.inclination": 0.02})
    df = simulate(sc, backend="reference", n_bounces=300, n_particles=2, seed=3)
    p = sc.plate
    th = df["phase"].to_numpy()
    assert np.allclose(df["vsx"], p.ax * p.omega * np.cos(th + p.phase_x), rtol=0, atol=1e-15)
    assert np.allclose(df["vsy"], p.ay * p.omega * np.cos(th), rtol=0, atol=1e-15)
    assert df.attrs["forced_roots"] == 0


@pytest.mark.parametrize("name, opts", [
    ("B", {"plate.inclination": 0.1, "plate.phase_x": math.pi / 2}),
    ("A", {"plate.phase_x": -math.pi / 2, **SN}),
])
def test_single_impacts_reference_and_bullet_agree_with_options(paper_scenes, name, opts):
    """The single-impact harness with the options on: the reference is exact (impact law of
    Eqs. 6-12 on the scene's flight), PyBullet meets its usual targets (median |Δv_y| <= 0.005 Aω,
    max 0.02 Aω, docs/bullet.md) and the two agree within them, case by case."""
    sc = paper_scenes[name].replace(**opts)
    ref = FID.impact_errors(sc, backend="reference", n_phases=4)
    s = FID.summarize(ref)
    assert s["max_dvy"] < 1e-12 and s["max_dvx"] < 1e-12
    assert ref.dvx_in.abs().max() < 1e-9 and ref.dvy_in.abs().max() < 1e-9
    bul = FID.impact_errors(sc, backend="bullet", n_phases=4)
    sb = FID.summarize(bul)
    assert sb["median_dvy"] <= 0.005 and sb["max_dvy"] <= 0.02 and sb["max_dvx"] <= 0.02
    assert np.abs(bul.dvy - ref.dvy).max() <= 0.02 and np.abs(bul.dvx - ref.dvx).max() <= 0.02


def test_rotation_with_an_option_is_refused_naming_the_way_out(paper_scenes):
    sc = paper_scenes["A"].replace(**{"plate.inclination": 0.05})
    with pytest.raises(RefusedSetting, match="rotation=False.*bullet"):
        simulate(sc, backend="reference", n_bounces=2, rotation=True)


def test_mujoco_refuses_the_options_before_the_run(paper_scenes):
    pytest.importorskip("mujoco")
    for opts in ({"plate.inclination": 0.05}, {"plate.phase_x": 1.0}, SN):
        with pytest.raises(RefusedSetting, match="mujoco.*reference or the bullet backend"):
            simulate(paper_scenes["B"].replace(**opts), backend="mujoco", n_bounces=2)


@pytest.mark.parametrize("alpha_deg, mu", [(10.0, 0.3), (20.0, 0.2)])
def test_slide_on_a_still_inclined_plate_with_schiller_naumann_matches_solve_ivp(alpha_deg, mu):
    """The same slide under Schiller-Naumann drag (no closed form): dv/dt = -g sin α
    - k f(|v|) v ∓ μ g cos α against solve_ivp (rtol 1e-12), through the stop; then at rest
    if tan α <= μ, else sliding back down."""
    a = math.radians(alpha_deg)
    sc = Scene(Plate(0.0, 0.0, 280.0, inclination=a), Particle(100e-6, 2500.0, 0.0, mu),
               drag=True).replace(**SN)
    g, k, c, v0 = sc.gravity, sc.kdrag, sc.fluid.reynolds_per_speed(100e-6), 0.05

    def rhs(sign):
        return lambda t, z: [z[1], -g * math.sin(a) - k * (1 + 0.15 * (c * abs(z[1])) ** 0.687) * z[1]
                             - sign * mu * g * math.cos(a)]
    stop = lambda t, z: z[1]
    stop.terminal = True
    up = solve_ivp(rhs(1.0), (0, 1), [0.0, v0], method="DOP853", rtol=1e-13, atol=1e-18, events=stop,
                   dense_output=True)
    t_stop, x_stop = up.t_events[0][0], up.y_events[0][0][0]
    for t in (0.3 * t_stop, 0.8 * t_stop):
        x, v, on = _slide(sc, v0, t)
        xe, ve = up.sol(t)
        assert on and v == pytest.approx(ve, rel=1e-10) and x == pytest.approx(xe, rel=1e-10)
    t = 3.0 * t_stop
    x, v, on = _slide(sc, v0, t)
    if math.tan(a) <= mu:
        assert v == 0.0 and x == pytest.approx(x_stop, rel=1e-10)
    else:
        dn = solve_ivp(rhs(-1.0), (t_stop, t), [x_stop, 0.0], method="DOP853", rtol=1e-13, atol=1e-18)
        assert v == pytest.approx(dn.y[1, -1], rel=1e-9) and x == pytest.approx(dn.y[0, -1], rel=1e-9)


def test_integrated_riding_with_zero_fluid_density_is_the_closed_form_kernel(paper_scenes):
    """Schiller-Naumann with ρ_f = 0 runs the integrated flight and the stick/slide searches
    of nonlinear_flight on the Stokes ODE: the table equals the closed-form kernel's to 1e-9
    over 300 events of a contact-heavy scene (particle C at Γ = 1.5, inclined, elliptical
    drive; releases from sliding contact), far beyond the few events chaos allows (A, B)."""
    sc = paper_scenes["C"]
    ay = 1.5 * sc.gravity / sc.plate.omega ** 2
    sc = sc.replace(**{"plate.ay": ay, "plate.ax": 3 * ay, "plate.inclination": 0.03, "plate.phase_x": 0.7})
    a = simulate(sc, backend="reference", n_bounces=300, seed=2, skip=0)
    b = simulate(sc.replace(**SN, **{"fluid.density": 0.0}), backend="reference", n_bounces=300, seed=2, skip=0)
    assert (a["kind"] == "release").sum() >= 20
    cols = ["t", "x", "vx_in", "vy_in", "vx_out", "vy_out"]
    assert np.allclose(a[cols].to_numpy(), b[cols].to_numpy(), rtol=0, atol=1e-9)
    assert (a["kind"] == b["kind"]).all() and (a["contact"] == b["contact"]).all()


def test_inclination_and_phase_x_mirror_exactly(paper_scenes):
    """x -> -x maps the scene (α, φ_x) to (-α, φ_x + π): the mass point's normal motion does
    not depend on x (Stokes drag), so the event times are identical and x, v_x, v_sx change
    sign (to round-off of sin(θ + φ_x + π)): a check of both options' sign conventions."""
    sc = paper_scenes["A"]
    for a, ph in ((0.03, 0.0), (0.02, -math.pi / 2)):
        d1 = simulate(sc.replace(**{"plate.inclination": a, "plate.phase_x": ph}), n_bounces=1000, seed=0)
        d2 = simulate(sc.replace(**{"plate.inclination": -a, "plate.phase_x": ph + math.pi}), n_bounces=1000, seed=0)
        assert np.array_equal(d1["t"], d2["t"]) and np.array_equal(d1["kind"], d2["kind"])
        for c in ("x", "vx_out", "vsx"):
            assert np.allclose(d1[c], -d2[c], rtol=1e-9, atol=1e-15 * np.abs(d1[c]).max()), c


def test_assumptions_study_cli(tmp_path, monkeypatch):
    """The study with a plan smaller than --quick (suite time): every file is written; C's
    transport under Schiller-Naumann is faster in the reference (measured 1.117 ± 0.001 in
    the full plan, on a periodic orbit), A meets Re > 10; the map marks tan α > μ as runaway
    and obeys the mirror symmetry v(α, φ_x) = -v(-α, φ_x + π)."""
    import json
    from bullet_salt.cli import main
    from bullet_salt.studies import assumptions as AS
    small = AS.AssumptionsPlan(n_particles=3, n_events=300, bullet_particles=1, bullet_t_sim=0.3,
                               bullet_block=10, inclination_deg=(-2.0, 2.0, 8.0), phase_x=(0.0, math.pi),
                               map_particles=2, map_events=200)
    monkeypatch.setattr(AS, "PLANS", AS.QuickFull(full=AS.PLANS.full, quick=small))
    assert main(["assumptions", "--out", str(tmp_path), "--quick"]) == 0
    for f in ("assumptions.json", "assumptions.md", "assumptions_drag.png", "assumptions_map.png"):
        assert (tmp_path / f).stat().st_size > 200
    res = json.loads((tmp_path / "assumptions.json").read_text())
    c = res["reference"]["C"]["transport_ratio"]
    assert c["ratio"] > 1.05, c
    assert res["reference"]["A"]["stokes"]["reynolds"]["max"] > 10
    m = res["map"]
    assert m["runaway"] == [False, False, True]
    v = np.asarray(m["velocity"])
    assert v[1, 0] == pytest.approx(-v[0, 1], rel=1e-9) and v[0, 0] == pytest.approx(-v[1, 1], rel=1e-9)
    assert v[2].max() < -0.1                          # runaway: faster downhill than any held row
    assert "runaway" in (tmp_path / "assumptions.md").read_text()
