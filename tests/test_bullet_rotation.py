"""PyBullet rotating sphere (rotation=True): axis/sign mapping, exact spin decay, the 5/7
sticking impact, single impacts against the rotating reference, energy, options."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pybullet as pb
import pytest

from bullet_salt import check_table, simulate
from bullet_salt.studies import fidelity as F
from bullet_salt.backends.bullet import BulletSettings, BulletWorld, choose_units
from bullet_salt.backends.reference import impact_law_spin, rotation_rates

from conftest import still_scene

DT = 1e-5


def start(t=0.0, x=0.0, y=0.0, vx=0.0, vy=0.0, spin=None):
    out = {"t": [t], "x": [x], "y": [y], "vx": [vx], "vy": [vy]}
    if spin is not None:
        out["spin"] = [spin]
    return out


def test_inertia_and_damping_read_back(paper_scenes):
    """I = c m r² on every axis, angular damping 1 - e^{-k_r dt}, no rolling/spinning friction."""
    sc = paper_scenes["B"]
    u = choose_units(sc, DT, BulletSettings())
    kr = rotation_rates(sc, 0.4)[1]
    with BulletWorld(sc, 1, DT, BulletSettings(), u, inertia_factor=0.4) as w:
        info = w.dynamics_info(w.spheres[0])
        i_si = 0.4 * sc.particle.mass * (0.5 * sc.particle.diameter) ** 2
        assert info[2] == pytest.approx((i_si / (u.mass * u.length ** 2),) * 3, rel=1e-12)
        assert info[6] == 0.0 and info[7] == 0.0
        assert w.angular_damping == pytest.approx(-math.expm1(-kr * DT), rel=1e-12)


def test_spin_axis_is_bullet_plus_y(paper_scenes):
    """The paper's clockwise-positive spin (x right, y up) is Bullet's +ω_y: a sphere rolling
    forward (v_x > 0) after a sticking impact has ω_y > 0, and its bottom point is at rest."""
    sc = still_scene(e=0.5, mu=1.0)
    u = choose_units(sc, DT, BulletSettings())
    with BulletWorld(sc, 1, DT, BulletSettings(), u, inertia_factor=0.4) as w:
        w.set_sphere(0, 0.0, 1.0, 0.0, 0.0, spin=0.01)
        assert pb.getBaseVelocity(w.spheres[0], physicsClientId=w.cid)[1] == (0.0, 0.01, 0.0)
        assert w.sphere_spin(0) == 0.01
    df = simulate(sc, backend="bullet", n_bounces=1, initial_state=start(y=1e-4, vx=0.01, vy=-0.05),
                  rotation=True)
    r = df.iloc[0]
    assert r.spin_out > 0
    # rolling: contact-point velocity v_x - ω r = 0 (to the solver's convergence)
    assert abs(r.vx_out - r.spin_out * 0.5 * sc.particle.diameter) < 1e-9 * r.vx_in


@pytest.mark.parametrize("drag", [False, True])
@pytest.mark.parametrize("spin0", [0.0, 300.0, -300.0])
def test_sticking_impact_on_still_plate(spin0, drag):
    """μ = 1 makes every impact stick: v_x2 = v_x1 - u/(1+Q), ω2 r = ω1 r + Q u/(1+Q); spin 0
    gives the rolling 5/7. The cap does not involve the normal impulse, so Bullet's normal
    error does not enter: without drag it is exact to the solver's round-off (measured ~1e-10
    relative). With drag, Bullet solves with velocities damped over the s <= 1.5 dt between
    the impact and the step's velocity time (v_x at rate k, ω r at k_r), so the slip it
    removes is off by at most 1.5 dt (k |v_x1| + k_r |ω1 r|) and its carry-back by
    1.5 dt |k_r - k| |ω r|: the bound used here (measured: 5.5e-7 m/s for a 1.2e-5 bound)."""
    sc = still_scene(e=0.5, mu=1.0, drag=drag, diameter=200e-6)
    r_s = 0.5 * sc.particle.diameter
    k = sc.kdrag
    kr = rotation_rates(sc, 0.4)[1]
    df = simulate(sc, backend="bullet", n_bounces=1,
                  initial_state=start(y=1e-4, vx=0.01, vy=-0.05, spin=spin0), rotation=True)
    r = df.iloc[0]
    wr1 = r.spin_in * r_s
    vx2, _, wr2 = impact_law_spin(r.vx_in, r.vy_in, wr1, 0.0, 0.0, 0.5, 1.0, 2.5)
    tol = 1e-10 * (abs(r.vx_in) + abs(wr1)) + 1.5 * DT * (k * abs(r.vx_in) + kr * abs(wr1)
                                                         + abs(kr - k) * abs(wr2))
    assert abs(r.vx_out - vx2) <= tol
    assert abs(r.spin_out * r_s - wr2) <= tol
    assert abs(vx2 - r.vx_in) > 100 * tol          # the impulse is much larger than the error
    if spin0 == 0.0:
        assert r.vx_out / r.vx_in == pytest.approx(5 / 7, rel=1e-8)


@pytest.mark.parametrize("coupling", ["exact", "force"])
def test_spin_decays_like_the_reference_in_flight(coupling):
    """A ~20 ms flight of a D = 50 µm sphere (k_r = 10/3 k ≈ 170/s: the spin decays by e^-3):
    the incoming spin at the impact equals the reference's to round-off with the exact coupling
    (angular damping), and to the explicit-Euler error n (k_r dt)²/2 = t k_r² dt/2 with the
    force coupling (a drag torque per step)."""
    sc = still_scene(e=0.5, mu=0.3, drag=True, diameter=50e-6)
    kr = rotation_rates(sc, 0.4)[1]
    st = start(y=0.5e-3, vx=0.01, vy=0.05, spin=400.0)
    b = simulate(sc, backend="bullet", n_bounces=1, initial_state=st, rotation=True, drag_coupling=coupling)
    r = simulate(sc, backend="reference", n_bounces=1, initial_state=st, rotation=True)
    t = r.t.iloc[0]
    assert kr * t > 2.0                          # the decay is substantial
    if coupling == "exact":
        # the impact time carries the known O(k² dt²) position drift of the flight (measured
        # 3.4e-10 s here); the spin error is that time error times k_r, plus round-off
        assert b.t.iloc[0] == pytest.approx(t, rel=1e-7)
        err = abs(b.spin_in.iloc[0] / r.spin_in.iloc[0] - 1)
        assert err <= kr * abs(b.t.iloc[0] - t) * 1.01 + 1e-9
    else:
        euler = t * kr ** 2 * DT / 2
        err = abs(b.spin_in.iloc[0] / r.spin_in.iloc[0] - 1)
        # the impact time also moves (explicit linear drag): allow its kr Δt on top
        assert err < 1.5 * euler + kr * abs(b.t.iloc[0] - t)
        assert err > 1e-6                         # it is not silently the exact coupling


#: the single-impact grid of the targets below (4 phases x 2 approach speeds x 3 slips x
#: incident ω r = 0, ±Aω)
GRID = dict(n_phases=4, normal_speeds=(0.3, 3.0), inertia_factor=0.4)


@pytest.fixture(scope="module")
def grid_a(paper_scenes):
    """Particle A's 72 cases at dt = 1e-5 s, shared by the two tests that read them (each case
    is its own single-impact run, so a subset of spins is the grid run with those spins)."""
    return F.impact_errors(paper_scenes["A"], dt=DT, spins=(0.0, 1.0, -1.0), **GRID)


@pytest.mark.xdist_group("bullet_rotation_grid_a")      # one worker builds grid_a once
@pytest.mark.parametrize("name", ["A", "B", "C"])
def test_single_impacts_meet_the_mass_point_targets(paper_scenes, grid_a, name):
    """Issue 7 targets at dt = 1e-5 s: median |Δv|/(Aω) <= 0.005, max <= 0.02 for v_x, v_y and
    the spin surface speed ω r, on 72 cases (4 phases x 2 approach speeds x 3 slips x
    incident ω r = 0, ±Aω). Incoming flight and spin are exact (round-off)."""
    e = grid_a if name == "A" else F.impact_errors(paper_scenes[name], dt=DT, spins=(0.0, 1.0, -1.0), **GRID)
    s = F.summarize(e)
    assert s["n_cases"] == 72
    for c in ("dvx", "dvy", "dspin"):
        assert s[f"median_{c}"] <= 0.005 and s[f"max_{c}"] <= 0.02, (c, s)
    assert e.dspin_in.abs().max() < 1e-9 and e.dvx_in.abs().max() < 1e-9
    assert s["max_dt_impact"] < 1e-11


@pytest.mark.xdist_group("bullet_rotation_grid_a")
def test_spin_error_is_the_friction_impulse_error_and_shrinks_with_dt(paper_scenes, grid_a):
    """The spin error is the tangential impulse error seen through the lever: Δ(ω r) = -Q Δv_x
    (Q = 2.5), and that follows the first-order normal-impulse error: halving dt halves the
    largest error (particle A, incident ω r = 0 and +Aω; medians over this small grid depend on
    where t_c falls in the step, so the max is compared)."""
    e1 = grid_a[grid_a.spin.isin([0.0, 1.0])].reset_index(drop=True)       # the dt = 1e-5 s cases
    assert len(e1) == 48
    s1 = F.summarize(e1)
    s2 = F.summarize(F.impact_errors(paper_scenes["A"], dt=5e-6, spins=(0.0, 1.0), **GRID))
    assert 1.6 < s1["max_dspin"] / s2["max_dspin"] < 2.5
    big = e1[e1.dvx.abs() > 2e-4]
    assert len(big) > 24
    assert np.allclose(big.dspin, -2.5 * big.dvx, rtol=0.2)


def test_reference_passes_the_rotating_harness(paper_scenes):
    e = F.impact_errors(paper_scenes["C"], backend="reference", n_phases=3, inertia_factor=0.4,
                        spins=(0.0, 0.5))
    s = F.summarize(e)
    assert s["max_dvx"] < 1e-12 and s["max_dvy"] < 1e-12 and s["max_dspin"] < 1e-12
    # the slip classes, scaled by 1 + Q, still mean slide / stick for the rotating sphere
    sc = paper_scenes["C"]
    r_s = 0.5 * sc.particle.diameter
    for slip, sign in (("forward", 1.0), ("backward", -1.0), ("cap", 0.0)):
        c = F.impact_case(sc, 1.0, 1.0, slip, inertia_factor=0.4, spin=0.5)
        u2 = c["vx2"] - c["spin2"] * r_s - c["vsx"]
        assert np.sign(round(u2 / sc.plate.speed_amplitude, 12)) == sign


@pytest.mark.parametrize("e", [1.0, 0.8])
def test_energy_never_grows_on_still_plate_with_rotation(e):
    """Still plate, no drag, spinning start: friction may only remove the tangential +
    rotational energy at each impact; the normal part can gain at most Bullet's normal error
    (|v_out| - e|v_in| = (1+e) g (frac - 1/2) dt, docs/bullet.md); for e < 1 the total falls."""
    sc = still_scene(e=e, mu=0.3, drag=False)
    df = simulate(sc, backend="bullet", n_bounces=60, t_end=0.3, rotation=True,
                  initial_state=start(y=2e-3, vx=0.05, spin=-300.0))
    check_table(df)
    imp = df[df.kind == "impact"]
    assert len(imp) >= 6
    m, r = sc.particle.mass, 0.5 * sc.particle.diameter
    inertia = 0.4 * m * r * r
    et_in = 0.5 * m * imp.vx_in ** 2 + 0.5 * inertia * imp.spin_in ** 2
    et_out = 0.5 * m * imp.vx_out ** 2 + 0.5 * inertia * imp.spin_out ** 2
    assert (et_out <= et_in * (1 + 1e-9)).all()
    # the initial slip is removed (here at the first impact: 94 % of the tangential + spin
    # energy goes); rolling then keeps the rest unchanged, to round-off
    assert et_out.iloc[-1] < 0.1 * et_in.iloc[0]
    assert et_out.iloc[-1] == pytest.approx(et_out.iloc[1], rel=1e-6)
    dvn = imp.vy_out - e * np.abs(imp.vy_in)
    assert (dvn <= (1 + e) * 9.81 * DT / 2 * 1.01).all()
    if e < 1:
        tot = 0.5 * m * (imp.vx_out ** 2 + imp.vy_out ** 2) + 0.5 * inertia * imp.spin_out ** 2
        # falls at every impact except by the normal error's gain m e |v_in| (1+e) g dt/2
        # (visible only in the final chatter, where the dissipation ~ m v² is smaller)
        gain = m * e * np.abs(imp.vy_in.to_numpy()[1:]) * (1 + e) * 9.81 * DT / 2
        assert (np.diff(tot.to_numpy()) <= 1.01 * gain).all()
        assert tot.iloc[-1] < 0.1 * tot.iloc[0]


def test_rotation_options_schema_and_attrs(paper_scenes):
    sc = paper_scenes["C"]
    b = simulate(sc, backend="bullet", n_bounces=8, n_particles=2, seed=1, skip=2, rotation=True)
    r = simulate(sc, backend="reference", n_bounces=8, n_particles=2, seed=1, skip=2, rotation=True)
    check_table(b)
    assert list(b.columns) == list(r.columns)
    assert (b.dtypes == r.dtypes).all()
    assert b.attrs["rotation"] == r.attrs["rotation"]
    assert b.attrs["rotation"]["inertia_factor"] == 0.4
    assert np.isfinite(b[["spin_in", "spin_out"]].to_numpy()).all()
    mp = simulate(sc, backend="bullet", n_bounces=3, seed=1)
    assert "spin_out" not in mp and mp.attrs["rotation"]["enabled"] is False
    with pytest.raises(ValueError, match="stepping"):
        simulate(sc, backend="bullet", rotation=True, stepping="event")
    with pytest.raises(ValueError, match="rotation"):
        simulate(sc, backend="bullet", initial_state=start(y=1e-3, spin=10.0))
    with pytest.raises(ValueError, match="inertia_factor"):
        simulate(sc, backend="bullet", rotation=True, inertia_factor=-1.0)


def test_batch_equals_one_by_one_with_spin(paper_scenes):
    """Spheres of a batch do not interact (rotation included): same events as run alone."""
    sc = paper_scenes["A"]
    st = pd.DataFrame({"t": [0.0, 0.0], "x": [0.0, 0.0], "y": [1e-3, 0.6e-3], "vx": [0.0, 0.01],
                       "vy": [0.0, 0.0], "spin": [100.0, -50.0]})
    both = simulate(sc, backend="bullet", n_bounces=3, initial_state=st, rotation=True)
    aw = sc.plate.speed_amplitude
    r_s = 0.5 * sc.particle.diameter
    for i in range(2):
        one = simulate(sc, backend="bullet", n_bounces=3, initial_state=st.iloc[[i]], rotation=True)
        part = both[both.particle == i]
        assert np.abs(part.t.to_numpy() - one.t.to_numpy()).max() < 1e-9
        assert np.abs(part.spin_out.to_numpy() - one.spin_out.to_numpy()).max() * r_s < 1e-7 * aw
