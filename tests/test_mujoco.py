"""MuJoCo backend: settings pinned and read back, schema, restitution and the sliding flaw on a
still plate, the friction correction, exact free flight with drag, single-impact fidelity, the
spin sign, determinism, batches, run ends, refusals, internal units."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

mujoco = pytest.importorskip("mujoco", reason="the MuJoCo backend needs the extra: pip install 'bullet-salt[mujoco]'")

from bullet_salt import check_table, simulate  # noqa: E402
from bullet_salt.backends.mujoco import (DEFAULT_DT, MujocoSettings, MujocoWorld,  # noqa: E402
                                         choose_units, free_flight)
from bullet_salt.errors import InputError, RefusedSetting  # noqa: E402
from bullet_salt.physics import flight as flight_state  # noqa: E402
from bullet_salt.physics import impact_law, impact_law_spin, rotation_rates  # noqa: E402
from bullet_salt.plausibility import CHECKS as PLAUSIBILITY_CHECKS  # noqa: E402
from bullet_salt.studies import fidelity as F  # noqa: E402

from conftest import still_scene  # noqa: E402

DT = DEFAULT_DT

#: Every engine setting, pinned: a change here must be deliberate (and re-measured).
PINNED = {
    "integrator": "Euler", "solver": "Newton", "cone": "elliptic", "iterations": 50,
    "tolerance": 0.0, "ls_iterations": 50, "ls_tolerance": 0.01, "impratio": 1.0,
    "noslip_iterations": 0, "warmstart": False, "eulerdamp": False,
    "solimp": [0.9999, 0.9999, 0.001, 0.5, 2.0], "friction_timescale": 1.0, "margin": 0.0,
    "penetration_recovery": True, "recovery_residual": 1e-12, "plate_mass_ratio": 1e9,
    "plate_half_extent": 2e4, "plate_half_thickness": 1.0, "recenter_distance": 1e4,
    "plate_velocity_lag": 0.5, "gravity_offset": 1.0, "max_kdt": 2e-3,
    "length_unit": None, "time_unit": None, "mass_unit": None,
}


def start(t=0.0, x=0.0, y=0.0, vx=0.0, vy=0.0, spin=None):
    out = {"t": [t], "x": [x], "y": [y], "vx": [vx], "vy": [vy]}
    if spin is not None:
        out["spin"] = [spin]
    return out


# --- settings ---------------------------------------------------------------------------------

def test_settings_pinned_and_read_back(paper_scenes):
    st = MujocoSettings()
    assert st.to_dict() == PINNED
    assert DT == 1e-5
    assert mujoco.__version__.split(".")[0] == "4"     # measured with 4.1: re-measure on upgrade
    sc = paper_scenes["B"]
    u = choose_units(sc, DT, st)
    assert (u.length, u.time, u.mass) == (sc.particle.diameter, DT, sc.particle.mass)
    w = MujocoWorld(sc, 2, DT, st, u)
    m = w.model
    o = m.opt
    assert o.timestep == 1.0                               # T = dt: MuJoCo's step is 1
    assert o.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert o.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and o.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert (o.iterations, o.tolerance, o.noslip_iterations, o.impratio) == (50, 0.0, 0, 1.0)
    assert o.viscosity == 0.0 and o.density == 0.0
    for flag in (mujoco.mjtDisableBit.mjDSBL_WARMSTART, mujoco.mjtDisableBit.mjDSBL_EULERDAMP):
        assert o.disableflags & int(flag)
    assert not o.disableflags & int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
    k, g = sc.kdrag * DT, sc.gravity * DT ** 2 / u.length
    assert o.gravity[2] == pytest.approx(-g * -math.expm1(-k) / k, rel=1e-14)
    assert m.npair == 2 and m.ngeom == 4 and m.nv == 2 * 2 + 2 * 3
    assert (m.geom_contype == 0).all() and (m.geom_conaffinity == 0).all()   # explicit pairs only
    e, mu = sc.particle.restitution, sc.particle.friction
    for p in range(2):
        assert m.pair_dim[p] == 3
        assert list(m.pair_solref[p]) == [0.0, -(1.0 + e * math.exp(-w.k * w.dt))]
        assert list(m.pair_solreffriction[p]) == [0.0, -1.0]
        assert list(m.pair_solimp[p]) == PINNED["solimp"]
        assert list(m.pair_friction[p][:2]) == [mu, mu] and m.pair_margin[p] == 0.0
    plate = m.body("plate0")
    sphere = m.body("sphere0")
    assert plate.mass[0] == pytest.approx(1e9) and m.body_gravcomp[plate.id] == 1.0
    assert sphere.mass[0] == pytest.approx(1.0) and m.body_gravcomp[sphere.id] == 0.0
    assert list(sphere.inertia) == pytest.approx([1 / 6] * 3)      # inertia box of side D
    assert m.dof_damping[4:7] == pytest.approx([-math.expm1(-k)] * 3, rel=1e-14)
    assert (m.dof_damping[:4] == 0).all()
    df = simulate(sc, backend="mujoco", n_bounces=2, seed=0, skip=0)
    assert df.attrs["solver"]["settings"] == PINNED
    assert df.attrs["solver"]["dt"] == DT and df.attrs["solver"]["friction_correction"] is True
    assert df.attrs["solver"]["mujoco_version"] == mujoco.__version__


def test_bad_settings_and_options_are_input_errors(paper_scenes):
    """Bad values are InputErrors (one line, exit 2 in the CLI), checked by the Backend contract
    before the run."""
    sc = paper_scenes["A"]
    with pytest.raises(InputError, match="dt"):
        simulate(sc, backend="mujoco", dt=-1.0)
    with pytest.raises(InputError, match="1/20 of the plate period"):
        simulate(sc, backend="mujoco", dt=1e-3)
    with pytest.raises(InputError, match="drag_coupling"):
        simulate(sc, backend="mujoco", drag_coupling="magic")
    with pytest.raises(InputError, match="friction_correction"):
        simulate(sc, backend="mujoco", friction_correction="yes")
    with pytest.raises(InputError, match="MujocoSettings.cone"):
        MujocoSettings(cone="round")
    with pytest.raises(InputError, match="MujocoSettings.iterations"):
        MujocoSettings(iterations=0)
    with pytest.raises(InputError, match="plate_mass_ratio"):
        MujocoSettings(plate_mass_ratio=10.0)
    with pytest.raises(InputError, match="needs rotation=True"):
        simulate(sc, backend="mujoco", n_bounces=1, initial_spin=10.0)


def test_refusals_name_the_limit_and_the_way_out(paper_scenes):
    """k dt above 2e-3 is refused for either drag coupling: the contact step cancels the drag
    over the whole step (measured on B's 36-case grid scaled to D = 10 µm, k dt = 7.8e-3: median
    |Δvy| 0.0099, max 0.026 Aω; D = 20 µm, k dt = 2e-3: 0.0044, 0.013). The message names dt, τ,
    the limit and the way out."""
    # particle B as fitted under "flight" (issue 16 refitted it: τ = 33.8 ms), explicit so the
    # message's numbers are pinned
    sc = paper_scenes["B"].replace(**{"particle.density": 4161.896})   # τ = 32 ms
    for coupling in ("exact", "viscosity"):
        with pytest.raises(RefusedSetting) as exc:
            simulate(sc, backend="mujoco", dt=1e-4, drag_coupling=coupling)
        msg = str(exc.value)
        assert "dt = 0.0001 s" in msg and "τ = 0.03211 s" in msg and "dt <= 6.423e-05 s" in msg
        assert "reference backend" in msg
        assert ("explicitly" in msg) == (coupling == "viscosity")
    micron = sc.replace(**{"particle.diameter": 1e-6})
    with pytest.raises(RefusedSetting, match="drag time"):
        simulate(micron, backend="mujoco", n_bounces=1)
    with pytest.raises(RefusedSetting, match="rotational τ_r"):             # k_r = 3.3 k for c = 0.4
        simulate(sc, backend="mujoco", dt=5e-5, rotation=True)
    assert simulate(sc, backend="mujoco", dt=5e-5, n_bounces=2, seed=0, skip=0).attrs["steps"] > 0
    with pytest.raises(RefusedSetting, match="0.775"):
        simulate(sc, backend="mujoco", drag_coupling="viscosity", rotation=True)
    with pytest.raises(RefusedSetting, match="cone='elliptic'"):
        simulate(sc, backend="mujoco", settings=MujocoSettings(cone="pyramidal"))
    # the uncorrected pyramidal cone runs
    df = simulate(sc, backend="mujoco", n_bounces=2, seed=0, skip=0, friction_correction=False,
                  settings=MujocoSettings(cone="pyramidal"))
    assert len(df) == 2


# --- schema and run ends ----------------------------------------------------------------------

def test_schema_same_as_reference(paper_scenes):
    for name, sc in paper_scenes.items():
        m = simulate(sc, backend="mujoco", n_bounces=15, n_particles=2, seed=1, skip=3)
        r = simulate(sc, backend="reference", n_bounces=15, n_particles=2, seed=1, skip=3)
        check_table(m)
        assert list(m.columns) == list(r.columns)
        assert (m.dtypes == r.dtypes).all()
        assert m.groupby("particle").size().tolist() == [15, 15]
        assert m.attrs["ended_by"] == ["n_bounces", "n_bounces"]
        assert m.attrs["unbracketed_impacts"] == 0
        assert m.attrs["backend"] == "mujoco"
        imp = m[m.kind == "impact"]
        assert np.allclose(imp.y, sc.plate.ay * np.sin(imp.phase), atol=1e-12 * sc.plate.ay)
        assert (imp.vy_in < imp.vsy).all()


def test_t_end_and_n_bounces_end_the_run(paper_scenes):
    sc = paper_scenes["C"]
    df = simulate(sc, backend="mujoco", n_bounces=10 ** 6, t_end=0.03, n_particles=2, seed=0, skip=0)
    assert df.attrs["ended_by"] == ["t_end", "t_end"]
    assert df.t.max() <= 0.03
    df = simulate(sc, backend="mujoco", n_bounces=4, n_particles=2, seed=0, skip=2)
    assert df.attrs["ended_by"] == ["n_bounces", "n_bounces"]
    assert df.groupby("particle").size().tolist() == [4, 4]
    capped = simulate(sc, backend="mujoco", n_bounces=10 ** 6, seed=0, skip=0, max_steps=1000)
    assert capped.attrs["ended_by"] == ["t_end"] and capped.attrs["steps"] == 1000


# --- the contact on a still plate -------------------------------------------------------------

def _one_impact(sc, vx, vy, **options):
    """First impact of a sphere started 3.37 steps of fall above a still plate at t = 0 (the
    run ends 10 steps later: with g ~ 0 the sphere never comes back)."""
    y0 = -vy * 3.37 * DT
    return simulate(sc, backend="mujoco", n_bounces=1, initial_state=start(y=y0, vx=vx, vy=vy),
                    t_end=10 * DT, **options).iloc[0]


@pytest.mark.parametrize("speed", [1e-3, 0.05, 2.0])
def test_velocity_level_restitution_is_exact_without_gravity(speed):
    """solref = (0, -(1+e)/dt) with zero stiffness: the relative normal velocity is reversed with
    factor e exactly, for any impact speed and any sub-step phase (g ~ 0, no drag)."""
    sc = still_scene(e=0.7, mu=0.3).replace(gravity=1e-9)
    for frac in (0.1, 0.5, 0.9):
        y0 = speed * (2.0 + frac) * DT
        r = simulate(sc, backend="mujoco", n_bounces=1, t_end=10 * DT,
                     initial_state=start(y=y0, vy=-speed)).iloc[0]
        assert r.vy_out == pytest.approx(0.7 * speed, rel=1e-7)
        assert r.t == pytest.approx(y0 / speed, rel=1e-9)


def test_sliding_flaw_and_its_correction():
    """A sliding impact on a still plate (g ~ 0). Uncorrected, MuJoCo's convex elliptic cone
    projects the unreachable "stop the slip" friction reference onto the cone: the normal
    impulse grows by μ (u_stop - μ P)/(1 + μ²) (P the normal velocity change, u_stop the slip
    the friction row asks to remove), i.e. extra rebound μ|u_after|/(1 + μ²), and friction
    removes μ times that much more slip. Corrected: Coulomb's law exactly (the impact law)."""
    e, mu, vy, u = 0.88, 0.12, -0.05, 0.1
    sc = still_scene(e=e, mu=mu).replace(gravity=1e-9)
    p = (1 + e) * -vy
    extra = mu * (u - mu * p) / (1 + mu * mu)
    raw = _one_impact(sc, u, vy, friction_correction=False)
    assert raw.vy_out - e * -vy == pytest.approx(extra, rel=1e-6)
    assert u - raw.vx_out == pytest.approx(mu * (p + extra), rel=1e-6)
    fixed = _one_impact(sc, u, vy)
    vx2, vy2 = impact_law(fixed.vx_in, fixed.vy_in, 0.0, 0.0, e, mu)
    assert abs(fixed.vy_out - vy2) < 1e-8 * p and abs(fixed.vx_out - vx2) < 1e-8 * p
    # a sticking impact is MuJoCo's own solve either way: the slip is stopped
    for corr in (True, False):
        r = _one_impact(sc, 0.2 * mu * p, vy, friction_correction=corr)
        assert abs(r.vx_out) < 1e-8 * p and abs(r.vy_out - e * -vy) < 1e-8 * p


# --- free flight ------------------------------------------------------------------------------

@pytest.mark.parametrize("diameter,dt", [(1e-6, 1e-5), (1e-6, 1e-4), (50e-6, 1e-5), (500e-6, 1e-5)])
def test_free_fall_with_drag_matches_closed_form(paper_scenes, diameter, dt):
    """Exact drag coupling: velocities are the exact flight to round-off for any dt/τ (1 µm:
    k dt = 1.3 and 13); positions carry the midpoint-rule error of the staggered scheme (the
    PyBullet backend's bound: the same reading)."""
    sc = paper_scenes["B"].replace(**{"particle.diameter": diameter})
    n = 3000
    v0x, v0y = 0.02, 0.05
    out = free_flight(sc, 0.0, 1e-3, v0x, v0y, n, dt)
    ex = np.array([flight_state(t, 0.0, 1e-3, v0x, v0y, sc.gravity, sc.kdrag) for t in out["t"]])
    vscale = abs(v0y) + sc.gravity * min(sc.tau, n * dt)
    assert np.abs(out["vy"] - ex[:, 3]).max() <= 1e-12 * vscale
    assert np.abs(out["vx"] - ex[:, 2]).max() <= 1e-12 * vscale
    k = sc.kdrag
    e1 = -math.expm1(-k * dt) / k
    bound = (abs(v0y) + sc.gravity * sc.tau + sc.gravity * dt) * abs(dt * math.exp(-0.5 * k * dt) - e1) \
        / -math.expm1(-k * dt)
    assert np.abs(out["y"] - ex[:, 1]).max() <= 1.5 * bound + 1e-15 + 1e-14 * np.abs(ex[:, 1]).max()


def test_drops_exact_with_drag_and_viscosity_within_its_bound(paper_scenes):
    """1 mm drops onto a still plate: the exact coupling gives the PyBullet backend's numbers
    (the same exact velocity map); MuJoCo's explicit fluid model errs by up to k dt/2."""
    for name in "BC":
        sc = paper_scenes[name]
        m = F.drop_drift(sc, backend="mujoco")
        b = F.drop_drift(sc, backend="bullet")
        assert abs(m["impact_speed_rel_error"]) < 1e-8
        assert abs(m["fall_time_error_s"]) < 1e-9
        assert m["fall_time_error_s"] == pytest.approx(b["fall_time_error_s"], rel=1e-3, abs=1e-14)
        v = F.drop_drift(sc, backend="mujoco", drag_coupling="viscosity")
        assert 1e-7 < abs(v["impact_speed_rel_error"]) <= 0.5 * sc.kdrag * DT


def test_viscosity_option_is_stokes_drag(paper_scenes):
    """diaginertia m D²/6 makes MuJoCo's inertia-box fluid force exactly -3πηD v."""
    sc = paper_scenes["A"]
    u = choose_units(sc, DT, MujocoSettings())
    w = MujocoWorld(sc, 1, DT, MujocoSettings(), u, drag_coupling="viscosity")
    w.set_sphere(0, 0.0, 100.0, 1e-3, -2e-3)
    mujoco.mj_forward(w.model, w.data)
    f = w.data.qfrc_passive[2:5] * u.mass * u.acceleration          # N
    v = np.array([1e-3, 0.0, -2e-3]) * u.velocity
    stokes = -3 * math.pi * sc.fluid.viscosity * sc.particle.diameter * v
    assert f == pytest.approx(stokes, rel=1e-12, abs=1e-30)


# --- impact fidelity --------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["A", "B", "C"])
def test_single_impact_targets(paper_scenes, name):
    """Issue targets at dt = 1e-5 (median <= 0.005 Aω, max <= 0.02 Aω for v_x and v_y, impact
    time within 2 dt) on a 4-phase grid. The v_y error is the step model (docs/mujoco.md)
    (1+e)(a_sy + g)(s - dt/2) + k [v_y2 (s + dt/2) - e v_y1 (dt/2 - s)] - k dt (v_y2 - v_sy)
    to second order (s = t_n - t_c: the impact's place in its step; the k terms are the drag
    the contact step does not apply and the row's e e^{-k dt} that compensates it on the
    relative rebound, docs/mujoco_particle_b.md). Without the correction the sliding cases miss
    the targets by the cone's extra normal velocity; sticking cases are the same solve either
    way."""
    sc = paper_scenes[name]
    e = F.impact_errors(sc, backend="mujoco", dt=DT, n_phases=4)
    s = F.summarize(e)
    assert s["n_cases"] == 36
    assert s["median_dvy"] <= 0.005 and s["max_dvy"] <= 0.02
    assert s["median_dvx"] <= 0.005 and s["max_dvx"] <= 0.02
    assert e.dt_impact_steps.abs().max() <= 2.0
    assert e.dvy_in.abs().max() < 1e-9 and e.dvx_in.abs().max() < 1e-9
    p, q, aw, k = sc.plate, sc.particle, sc.plate.speed_amplitude, sc.kdrag
    for r in e.itertuples():
        case = F.impact_case(sc, r.phase, r.normal_speed, r.slip)
        s_in = math.ceil(case["t_c"] / DT) * DT - case["t_c"]
        asy = -p.ay * p.omega ** 2 * math.sin(r.phase)
        model = ((1 + q.restitution) * (asy + sc.gravity) * (s_in - 0.5 * DT)
                 + k * (case["vy2"] * (s_in + 0.5 * DT) - q.restitution * case["vy1"] * (0.5 * DT - s_in))
                 - k * DT * (case["vy2"] - case["vsy"])) / aw
        assert abs(r.dvy - model) < 1e-4
    raw = F.impact_errors(sc, backend="mujoco", dt=DT, n_phases=4, friction_correction=False)
    sliding = raw[raw.slip != "cap"]
    assert sliding.dvy.abs().max() > 0.05
    assert (raw[raw.slip == "cap"].dvy == e[e.slip == "cap"].dvy).all()


# --- rotation -------------------------------------------------------------------------------

def test_spin_sign_convention_against_the_reference(paper_scenes):
    """The paper's clockwise-positive spin is the hinge's +ω about MuJoCo y: set/read back, and
    single impacts (sliding and sticking, incident spin 0 and ±Aω/r) against the rotating
    reference's impact law within the targets (docs/rotation.md)."""
    sc = paper_scenes["B"]
    w = MujocoWorld(sc, 1, DT, MujocoSettings(), choose_units(sc, DT, MujocoSettings()),
                    inertia_factor=0.4)
    w.set_sphere(0, 0.0, 1.0, 0.0, 0.0, spin=0.01)
    assert w.data.qvel[-1] == 0.01 and w.sphere_spin(0) == 0.01
    kr = rotation_rates(sc, 0.4)[1]
    assert w.model.dof_damping[-1] == pytest.approx(w.inertia * -math.expm1(-kr * DT), rel=1e-14)
    for slip in ("forward", "backward", "cap"):
        for spin in (0.0, 1.0, -1.0):
            r = F.single_impact(sc, 1.1, 1.0, slip, backend="mujoco", inertia_factor=0.4, spin=spin)
            assert abs(r["dvx"]) < 0.01 and abs(r["dvy"]) < 0.02 and abs(r["dspin"]) < 0.01
            assert abs(r["dspin_in"]) < 1e-9


def test_sticking_rotation_on_still_plate():
    """μ = 1 sticks: v_x2 = v_x1 - u/(1+Q), ω2 r = ω1 r + Q u/(1+Q) (rolling 5/7 for spin 0);
    the bottom point then moves with the plate. MuJoCo's soft constraint stops the slip up to
    its regularisation: R = (1 - imp)/imp times its approximate diagonal (1/m, blind to the
    hinge's r²/I), so the slip change overshoots by (1 - imp)(1 - Â/A) = 1e-4 (1 - 1/3.5)
    = 7.1e-5 of the slip (measured); the bound below is 1e-4."""
    sc = still_scene(e=0.5, mu=1.0).replace(gravity=1e-9)
    r_s = 0.5 * sc.particle.diameter
    for spin0 in (0.0, 300.0, -300.0):
        df = simulate(sc, backend="mujoco", n_bounces=1, rotation=True, t_end=10 * DT,
                      initial_state=start(y=0.05 * 3.37 * DT, vx=0.01, vy=-0.05, spin=spin0))
        r = df.iloc[0]
        vx2, _, wr2 = impact_law_spin(r.vx_in, r.vy_in, r.spin_in * r_s, 0.0, 0.0, 0.5, 1.0, 2.5)
        u = abs(r.vx_in - r.spin_in * r_s)
        assert abs(r.vx_out - vx2) < 1e-4 * u and abs(r.spin_out * r_s - wr2) < 1e-4 * u
        assert abs(r.vx_out - r.spin_out * r_s) < 1e-4 * u
    assert df.attrs["rotation"]["enabled"] and "spin_in" in df.columns


# --- determinism, batches, units --------------------------------------------------------------

def test_seed_gives_identical_tables(paper_scenes):
    a = simulate(paper_scenes["C"], backend="mujoco", n_particles=3, n_bounces=12, seed=5, skip=2)
    b = simulate(paper_scenes["C"], backend="mujoco", n_particles=3, n_bounces=12, seed=5, skip=2)
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    c = simulate(paper_scenes["C"], backend="mujoco", n_particles=3, n_bounces=12, seed=6, skip=2)
    assert not np.array_equal(a.t.to_numpy(), c.t.to_numpy())


def test_batch_with_spread_start_times_equals_single_runs_bit_for_bit(paper_scenes):
    """Each sphere has its own plate (its own constraint island) and enters at its own grid
    step: in a batch it runs exactly as alone, also with rotation, at 100 Hz, Γ = 11, where
    start times spread over a period."""
    from bullet_salt.simulate import random_starts
    sc = paper_scenes["A"].replace(**{"plate.frequency": 100.0})
    ay = 11.0 * sc.gravity / sc.plate.omega ** 2
    sc = sc.replace(**{"plate.ax": ay, "plate.ay": ay})
    st = random_starts(sc, 4, seed=0)
    assert st.t.max() - st.t.min() > 0.5 * sc.plate.period
    for opts in ({}, {"rotation": True}):       # (3 impacts each: the PyBullet test's count)
        batch = simulate(sc, backend="mujoco", n_bounces=3, initial_state=st, **opts)
        for i in range(len(st)):
            one = simulate(sc, backend="mujoco", n_bounces=3, initial_state=st.iloc[[i]], **opts)
            part = batch[batch.particle == i].reset_index(drop=True)
            cols = [c for c in one.columns if c != "particle"]
            pd.testing.assert_frame_equal(part[cols], one[cols], check_exact=True)


def test_results_do_not_depend_on_internal_units(paper_scenes):
    sc = paper_scenes["A"]
    st = start(t=1.23e-3, y=sc.plate.ay + 0.5e-3, vx=0.01)
    a = simulate(sc, backend="mujoco", n_bounces=3, initial_state=st)
    for other in (MujocoSettings(length_unit=1e-6, time_unit=1.0 / sc.plate.omega, mass_unit=1e-3),
                  MujocoSettings(length_unit=1e-3, time_unit=1e-3, mass_unit=1e-9)):   # mm, ms, µg
        b = simulate(sc, backend="mujoco", n_bounces=3, initial_state=st, settings=other)
        assert np.abs(a.t - b.t).max() < 1e-12
        for c in ("vx_in", "vy_in", "vx_out", "vy_out"):
            assert np.abs(a[c] - b[c]).max() < 1e-9 * sc.plate.speed_amplitude


def test_penetration_recovery_keeps_contact_intervals_whole(paper_scenes):
    """Without recovery (MuJoCo has no split impulse; zero contact stiffness never pushes out)
    a sphere keeps each impact's penetration: particle C's contact intervals fall apart into
    releases and re-impacts that start below the plate (unbracketed gap roots)."""
    sc = paper_scenes["C"]
    unbracketed = [0, 0]
    for seed in (1, 2, 3):          # (measured: releases 17/50, 15/45, 15/49; unbracketed 0/0, 0/3, 0/1)
        good = simulate(sc, backend="mujoco", n_bounces=150, seed=seed, skip=20)
        bad = simulate(sc, backend="mujoco", n_bounces=150, seed=seed, skip=20,
                       settings=MujocoSettings(penetration_recovery=False))
        unbracketed[0] += good.attrs["unbracketed_impacts"]
        unbracketed[1] += bad.attrs["unbracketed_impacts"]
        assert (bad.kind == "release").sum() > 1.5 * (good.kind == "release").sum()
    assert unbracketed[0] == 0 and unbracketed[1] > 0


def test_plausibility_monitor_clean_with_the_correction_trips_without(paper_scenes):
    """simulate's monitor runs on MuJoCo tables too: the corrected backend states its rebound
    tolerance (twice the fixed-step bound plus the drag step's k dt) and stays at zero counts;
    MuJoCo's raw cone (friction_correction=False) returns rebounds above what the plate can
    give (its sliding flaw adds normal velocity), which the monitor counts and strict refuses."""
    from bullet_salt.errors import ImplausibleResult
    # A's high bounces cost 1e6 steps (10 s simulated) for 150 events: 50 events x 2 spheres
    # (3.3 s) still put 100 of its impacts, at phases spread over the cycle, against the tolerance
    for name, n_bounces in (("A", 50), ("B", 150), ("C", 150)):
        df = simulate(paper_scenes[name], backend="mujoco", n_bounces=n_bounces, n_particles=2, seed=2)
        assert df.attrs["plausibility"] == {c: 0 for c in PLAUSIBILITY_CHECKS}, name
        mon = df.attrs["monitor"]
        assert 0 < mon["rebound_tolerance"] < 0.05 * paper_scenes[name].plate.speed_amplitude
    raw = dict(backend="mujoco", n_bounces=150, n_particles=2, seed=2, friction_correction=False)
    assert simulate(paper_scenes["C"], **raw).attrs["plausibility"]["rebound_above_restitution"] > 0
    with pytest.raises(ImplausibleResult, match="rebound_above_restitution"):
        simulate(paper_scenes["C"], strict=True, **raw)
