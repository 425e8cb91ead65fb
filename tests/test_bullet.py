"""PyBullet backend: engine settings pinned, schema, exact free flight, units, impact fidelity,
determinism, batches, energy on a still plate."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pybullet as pb
import pytest

from bullet_salt import check_table, load_scene, simulate
from bullet_salt.studies import fidelity as F
from bullet_salt.backends.bullet import (DEFAULT_DT, BulletSettings, BulletWorld, choose_units,
                                         free_flight)
from bullet_salt.physics import flight

SCENE = Path(__file__).resolve().parent.parent / "models" / "paper.toml"


@pytest.fixture(scope="module")
def scenes():
    return {n: load_scene(SCENE, n) for n in "ABC"}


# --- settings -------------------------------------------------------------------------------

#: Every engine setting, pinned: a change here must be deliberate (and re-measured).
PINNED = {
    "solver_iterations": 10, "solver_residual_threshold": 0.0,
    "restitution_velocity_threshold": 0.0, "use_split_impulse": True,
    "split_impulse_penetration_threshold": 1e30, "contact_slop": 0.0, "contact_erp": 1.0,
    "erp": 0.2, "friction_erp": 0.2, "global_cfm": 0.0, "warm_starting_factor": 0.0,
    "enable_cone_friction": False, "deterministic_overlapping_pairs": True,
    "contact_breaking_threshold": 0.02, "contact_processing_threshold": 0.0,
    "allowed_ccd_penetration": 0.0, "num_sub_steps": 0, "plate_margin": 0.0,
    "plate_mass_ratio": 1e12, "plate_half_extent": 2e4, "plate_half_thickness": None,
    "recenter_distance": 1e4,
    "plate_velocity_lag": 0.5, "watch_margin": 0.1, "watch_lead_steps": 3, "sphere_spacing": 3.0,
    "length_unit": None, "time_unit": None, "mass_unit": None,
}


def test_settings_pinned_and_read_back(scenes):
    st = BulletSettings()
    assert st.to_dict() == PINNED
    assert DEFAULT_DT == 1e-5
    assert pb.getAPIVersion() == 202010061  # pybullet 3.2.x API: re-measure on upgrade
    sc = scenes["B"]
    u = choose_units(sc, DEFAULT_DT, st)
    with BulletWorld(sc, 2, DEFAULT_DT, st, u) as w:
        par = w.engine_parameters()
        assert par["fixedTimeStep"] == 1.0            # T = dt: Bullet's step is 1
        assert par["numSolverIterations"] == 10 and par["numSubSteps"] == 0
        assert par["gravityAccelerationZ"] == pytest.approx(-w.g_bullet, rel=1e-15)
        info = w.dynamics_info(w.spheres[0])
        assert info[0] == pytest.approx(1.0)           # mass unit = particle mass
        assert info[1] == pytest.approx(sc.particle.friction)
        assert info[2] == (0.0, 0.0, 0.0)               # zero inertia: a mass point
        # pybullet 3.2.7 reports restitution 0 for maximal-coordinate bodies although the solver
        # uses the value set (the impact tests measure it); pinned so an upgrade is noticed
        assert info[5] == 0.0
        assert info[6] == 0.0 and info[7] == 0.0        # rolling, spinning friction
        assert info[11] == pytest.approx(w.radius)      # a Bullet sphere's margin is its radius
        plate = w.dynamics_info(w.plate)
        assert plate[0] == pytest.approx(1e12) and plate[1] == 1.0
        assert plate[11] == 0.0                          # box margin
    df = simulate(sc, backend="bullet", n_bounces=2, seed=0, skip=0)
    assert df.attrs["solver"]["settings"] == PINNED
    assert df.attrs["solver"]["dt"] == DEFAULT_DT


def test_bad_options_are_value_errors(scenes):
    with pytest.raises(ValueError, match="dt"):
        simulate(scenes["A"], backend="bullet", dt=-1.0)
    with pytest.raises(ValueError, match="drag_coupling"):
        simulate(scenes["A"], backend="bullet", drag_coupling="magic")
    with pytest.raises(ValueError, match="solver_iterations"):
        BulletSettings(solver_iterations=0)


def test_restitution_applies_to_slow_impacts(scenes):
    """Bullet's default restitution threshold (0.2 in Bullet units, 0.7 m/s here) would zero e
    for every impact of this scene (an e·w = 0.5 Aω error for w = Aω, e = 0.5); the plate's
    e = 1 makes the product rule give the sphere's e."""
    sc = scenes["C"].replace(**{"particle.restitution": 0.5, "drag": False})
    for w in (0.01, 1.0):
        r = F.single_impact(sc, phase=0.3, normal_speed=w, slip="cap")
        # error model (1+e)|a_s + g| dt / 2 / (Aω) <= 0.013 at dt = 1e-5
        assert abs(r["dvy"]) < 0.013
    bad = F.single_impact(sc, phase=0.3, normal_speed=1.0, slip="cap",
                          settings=BulletSettings(restitution_velocity_threshold=0.2))
    assert abs(bad["dvy"]) > 0.4


# --- schema ---------------------------------------------------------------------------------

def test_schema_same_as_reference(scenes):
    for n, sc in scenes.items():
        b = simulate(sc, backend="bullet", n_bounces=15, n_particles=2, seed=1, skip=3)
        r = simulate(sc, backend="reference", n_bounces=15, n_particles=2, seed=1, skip=3)
        check_table(b)
        check_table(r)
        assert list(b.columns) == list(r.columns)
        assert (b.dtypes == r.dtypes).all()
        assert b.groupby("particle").size().tolist() == [15, 15]
        assert b.attrs["ended_by"] == ["n_bounces", "n_bounces"]
        assert b.attrs["unbracketed_impacts"] == 0
        # impacts sit on the plate surface and the rebound leaves it
        imp = b[b.kind == "impact"]
        ys = sc.plate.ay * np.sin(imp.phase)
        assert np.allclose(imp.y, ys, atol=1e-12 * sc.plate.ay + 1e-18)
        assert (imp.vy_in < imp.vsy).all()


def test_t_end_stops_the_run(scenes):
    df = simulate(scenes["C"], backend="bullet", n_bounces=10 ** 6, t_end=0.05, seed=0, skip=0)
    assert df.attrs["ended_by"] == ["t_end"]
    assert df.t.max() <= 0.05


# --- free flight ----------------------------------------------------------------------------

def _flight_bound(sc, dt, v0):
    """Position error bound of semi-implicit Euler with exact velocities: per step
    |ΔV| |dt e^{-k dt/2} - E1(dt)| summed geometrically, ΔV = |v0 - v_terminal| + g dt."""
    k = sc.kdrag
    if k * dt < 1e-9:
        return 1e-15
    e1 = -math.expm1(-k * dt) / k
    dv = abs(v0) + sc.gravity * sc.tau + sc.gravity * dt
    return dv * abs(dt * math.exp(-0.5 * k * dt) - e1) / -math.expm1(-k * dt)


@pytest.mark.parametrize("diameter,dt", [(1e-6, 1e-5), (1e-6, 1e-4), (50e-6, 1e-5), (500e-6, 1e-5)])
def test_free_fall_with_drag_matches_closed_form(scenes, diameter, dt):
    sc = scenes["B"].replace(**{"particle.diameter": diameter})
    n = 3000
    v0x, v0y = 0.02, 0.05
    out = free_flight(sc, 0.0, 1e-3, v0x, v0y, n, dt)
    ex = np.array([flight(t, 0.0, 1e-3, v0x, v0y, sc.gravity, sc.kdrag) for t in out["t"]])
    vscale = abs(v0y) + sc.gravity * min(sc.tau, n * dt)
    assert np.abs(out["vy"] - ex[:, 3]).max() <= 1e-12 * vscale
    assert np.abs(out["vx"] - ex[:, 2]).max() <= 1e-12 * vscale
    tol_y = 1.5 * _flight_bound(sc, dt, v0y) + 1e-15 + 1e-14 * np.abs(ex[:, 1]).max()
    assert np.abs(out["y"] - ex[:, 1]).max() <= tol_y
    assert np.abs(out["x"] - ex[:, 0]).max() <= 1.5 * _flight_bound(sc, dt, v0x) + 1e-15


def test_force_coupling_breaks_beyond_two_tau(scenes):
    """Explicit applyExternalForce drag diverges for dt > 2τ (1 µm: τ = 7.7 µs, dt = 1e-4 s)."""
    sc = scenes["B"].replace(**{"particle.diameter": 1e-6})
    assert DEFAULT_DT < 2 * sc.tau < 1e-4
    out = free_flight(sc, 0.0, 1e-3, 0.0, 0.0, 200, 1e-4, drag_coupling="force")
    v_term = sc.gravity * sc.tau
    bad = ~np.isfinite(out["vy"]) | (np.abs(out["vy"]) > 1e3 * v_term)
    assert bad.any()
    ok = free_flight(sc, 0.0, 1e-3, 0.0, 0.0, 200, 1e-4, drag_coupling="exact")
    assert abs(ok["vy"][-1] + v_term) < 1e-12 * v_term


# --- units ----------------------------------------------------------------------------------

def test_results_do_not_depend_on_internal_units(scenes):
    sc = scenes["A"]
    st = {"t": [1.23e-3], "x": [0.0], "y": [sc.plate.ay + 0.5e-3], "vx": [0.01], "vy": [0.0]}
    a = simulate(sc, backend="bullet", n_bounces=3, initial_state=st)
    other = BulletSettings(length_unit=1e-6, time_unit=1.0 / sc.plate.omega, mass_unit=1e-3)
    b = simulate(sc, backend="bullet", n_bounces=3, initial_state=st, settings=other)
    assert b.attrs["solver"]["units"]["length"] == 1e-6
    aw = sc.plate.speed_amplitude
    assert np.abs(a.t - b.t).max() < 1e-12
    for c in ("vx_in", "vy_in", "vx_out", "vy_out"):
        assert np.abs(a[c] - b[c]).max() < 1e-9 * aw
    assert np.abs(a.x - b.x).max() < 1e-9 * sc.plate.ax


# --- impact fidelity --------------------------------------------------------------------------

def test_single_impact_targets_and_linear_in_dt(scenes):
    sc = scenes["A"]              # e = 0.9: the largest (1 + e) error factor of the three
    e1 = F.impact_errors(sc, dt=1e-5, n_phases=6)
    s1 = F.summarize(e1)
    assert s1["n_cases"] == 54
    assert s1["median_dvy"] <= 0.005 and s1["max_dvy"] <= 0.02
    assert s1["max_dvx"] <= 0.02
    # incoming flight and impact time are exact flight + root: round-off level
    assert e1.dvy_in.abs().max() < 1e-9 and e1.dvx_in.abs().max() < 1e-9
    assert s1["max_dt_impact"] < 1e-12
    e2 = F.impact_errors(sc, dt=5e-6, n_phases=6)
    s2 = F.summarize(e2)
    # first-order scheme: halving dt halves the error (model: (1+e)|a_s+g|(frac-1/2) dt)
    assert 1.6 < s1["median_dvy"] / s2["median_dvy"] < 2.5
    assert 1.6 < s1["max_dvy"] / s2["max_dvy"] < 2.5


def test_reference_passes_the_harness(scenes):
    e = F.impact_errors(scenes["B"], backend="reference", n_phases=3)
    s = F.summarize(e)
    assert s["max_dvy"] < 1e-12 and s["max_dvx"] < 1e-12


# --- determinism and batches ----------------------------------------------------------------

def test_seed_gives_identical_tables(scenes):
    a = simulate(scenes["B"], backend="bullet", n_particles=3, n_bounces=12, seed=5, skip=2)
    b = simulate(scenes["B"], backend="bullet", n_particles=3, n_bounces=12, seed=5, skip=2)
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    c = simulate(scenes["B"], backend="bullet", n_particles=3, n_bounces=12, seed=6, skip=2)
    assert not np.array_equal(a.t.to_numpy(), c.t.to_numpy())


def assert_batch_equals_singles(sc, st: pd.DataFrame, n_bounces: int = 3) -> None:
    """One world of len(st) spheres against as many single runs, over the first impacts.
    Measured: 1e-13 s and 5e-12 m/s (the shared 1e12-mass plate couples the spheres at 1e-12);
    the limits, 1e-11 s and 1e-9 Aω, leave 30-100x of margin."""
    batch = simulate(sc, backend="bullet", n_bounces=n_bounces, n_particles=len(st), initial_state=st)
    aw = sc.plate.speed_amplitude
    for i in range(len(st)):
        one = simulate(sc, backend="bullet", n_bounces=n_bounces, initial_state=st.iloc[[i]])
        part = batch[batch.particle == i].reset_index(drop=True)
        assert len(part) == len(one) == n_bounces
        assert np.abs(part.t - one.t).max() < 1e-11
        for c in ("vx_out", "vy_out"):
            assert np.abs(part[c] - one[c]).max() < 1e-9 * aw


def test_batch_equals_one_by_one(scenes):
    """Same start time, different heights and x velocities."""
    sc = scenes["A"]
    st = pd.DataFrame({"t": [2e-3] * 4, "x": [0.0, 1e-3, -2e-3, 0.0],
                       "y": sc.plate.ay + np.array([0.2e-3, 0.5e-3, 0.8e-3, 0.35e-3]),
                       "vx": [0.0, 0.01, -0.02, 0.03], "vy": [0.0, 0.0, 0.05, -0.02]})
    assert_batch_equals_singles(sc, st)


def test_batch_with_spread_start_times_equals_one_by_one(scenes):
    """Seeded starts spread over one plate period. At 100 Hz (Γ = 11) a particle flown back
    from its start to the batch's earliest start would cross the plate (0.5 mm of fall in
    10 ms), which once made these runs fail. Each sphere now enters the world at its own time
    step, so its run in the batch is the one it has alone."""
    from bullet_salt.simulate import random_starts
    sc = scenes["A"].replace(**{"plate.frequency": 100.0})
    ay = 11.0 * sc.gravity / sc.plate.omega ** 2
    sc = sc.replace(**{"plate.ax": ay, "plate.ay": ay})
    st = random_starts(sc, 4, seed=0)
    assert st.t.max() - st.t.min() > 0.5 * sc.plate.period
    assert_batch_equals_singles(sc, st)


# --- energy ---------------------------------------------------------------------------------

def test_still_plate_elastic_gains_no_energy(scenes):
    sc = scenes["A"].replace(**{"plate.ax": 0.0, "plate.ay": 0.0, "particle.restitution": 1.0,
                                "particle.friction": 0.0, "drag": False})
    h0 = 1e-3
    df = simulate(sc, backend="bullet", n_bounces=40, dt=1e-5,
                  initial_state={"t": [0.0], "x": [0.0], "y": [h0], "vx": [0.0], "vy": [0.0]})
    assert len(df) == 40 and (df.kind == "impact").all()
    g, dt = sc.gravity, 1e-5
    # each impact: |v_out| - |v_in| = 2 g (frac - 1/2) dt, zero mean, bounded by g dt
    dv = df.vy_out.to_numpy() - np.abs(df.vy_in.to_numpy())
    assert np.abs(dv).max() <= g * dt * (1 + 1e-6)
    heights = df.height.to_numpy()[:-1]
    v0 = math.sqrt(2 * g * h0)
    assert np.abs(heights - h0).max() <= 40 * v0 * g * dt / g * 1.01  # bounded random walk
    assert abs(np.mean(dv)) < 0.5 * g * dt


def test_contact_watch_misses_nothing(scenes):
    """Reading contacts only when a sphere can touch gives the same table, bit for bit, as
    reading them on every step (watch margin 1e12 L)."""
    sc = scenes["C"]
    a = simulate(sc, backend="bullet", n_bounces=60, n_particles=2, seed=1, skip=5)
    b = simulate(sc, backend="bullet", n_bounces=60, n_particles=2, seed=1, skip=5,
                 settings=BulletSettings(watch_margin=1e12))
    assert a.attrs["contact_queries"] < 0.5 * b.attrs["contact_queries"]
    assert b.attrs["contact_queries"] == b.attrs["steps"]
    pd.testing.assert_frame_equal(a, b, check_exact=True, check_like=False)


# --- event stepping -------------------------------------------------------------------------

def test_event_stepping_schema_same_as_reference(scenes):
    for n, sc in scenes.items():
        b = simulate(sc, backend="bullet", n_bounces=15, n_particles=2, seed=1, skip=3,
                     stepping="event")
        r = simulate(sc, backend="reference", n_bounces=15, n_particles=2, seed=1, skip=3)
        check_table(b)
        assert list(b.columns) == list(r.columns) and (b.dtypes == r.dtypes).all()
        assert b.groupby("particle").size().tolist() == [15, 15]
        assert b.attrs["solver"]["stepping"] == "event"
        assert b.attrs["missed_contacts"] == 0
        # Bullet saw the intended incoming velocity (post-solve minus its impulse), round-off
        assert b.attrs["presolve_error"] < 1e-9
        imp = b[b.kind == "impact"]
        assert np.allclose(imp.y, sc.plate.ay * np.sin(imp.phase), atol=1e-12 * sc.plate.ay)
        assert (imp.vy_in < imp.vsy).all()
        rel = b[b.kind == "release"]
        assert np.allclose(rel.vy_out, rel.vsy, rtol=0, atol=1e-12)


def test_event_stepping_single_impact_beats_the_floor(scenes):
    """Measured over the 108-case grid: max |Δv| 4e-8 (A), 6e-5 (B), 2e-6 (C) Aω, against
    1.6e-2 for fixed stepping at dt = 1e-5. The first step of a fresh world used to keep the
    solid-sphere inertia (error 5/7 of the slip for stuck cases): the cap cases catch that."""
    for n, sc in scenes.items():
        e = F.impact_errors(sc, dt=1e-5, n_phases=3, stepping="event")
        s = F.summarize(e)
        assert s["max_dvy"] < 1e-4 and s["max_dvx"] < 1e-4, n
        assert e.dvy_in.abs().max() < 1e-9 and s["max_dt_impact"] < 1e-12
    # dt only sets the contact-interval steps: an isolated impact does not depend on it
    big = F.summarize(F.impact_errors(scenes["A"], dt=1e-4, n_phases=2, normal_speeds=(1.0,),
                                      stepping="event"))
    assert big["max_dvy"] < 1e-6 and big["max_dvx"] < 1e-6


def test_event_stepping_exact_flight_and_repeated_impacts(scenes):
    """Still plate, e = 0.9: 40 impacts in one world keep e exactly (the contact manifold is
    dropped between impacts, so Bullet's resting-contact rule never zeroes e) and follow the
    reference (a non-chaotic orbit), flight with drag exact."""
    sc = scenes["A"].replace(**{"plate.ax": 0.0, "plate.ay": 0.0, "particle.diameter": 100e-6})
    st = {"t": [0.0], "x": [0.0], "y": [1e-3], "vx": [0.01], "vy": [0.0]}
    b = simulate(sc, backend="bullet", n_bounces=40, initial_state=st, stepping="event")
    r = simulate(sc, backend="reference", n_bounces=40, initial_state=st)
    assert len(b) == 40 and (b.kind == "impact").all()
    ratio = b.vy_out / -b.vy_in
    assert np.abs(ratio - sc.particle.restitution).max() < 1e-9
    v0 = math.sqrt(2 * sc.gravity * 1e-3)
    assert np.abs(b.t - r.t).max() < 1e-9
    assert np.abs(b.vy_out - r.vy_out).max() < 1e-7 * v0
    d = F.drop_drift(scenes["C"], stepping="event")
    assert abs(d["fall_time_error_s"]) < 1e-13 and abs(d["impact_speed_rel_error"]) < 1e-12


def test_event_stepping_batch_and_options(scenes):
    sc = scenes["C"]
    a = simulate(sc, backend="bullet", n_particles=3, n_bounces=20, seed=4, skip=2, stepping="event")
    for i in range(3):
        from bullet_salt.simulate import random_starts
        st = random_starts(sc, 3, 4).iloc[[i]]
        one = simulate(sc, backend="bullet", n_bounces=20, initial_state=st, skip=2, stepping="event")
        part = a[a.particle == i].reset_index(drop=True)
        assert np.abs(part.t - one.t).max() < 1e-12
    assert (a.kind == "release").any() and a.contact.any()    # C has contact intervals
    t = simulate(sc, backend="bullet", n_bounces=10 ** 6, t_end=0.05, seed=0, skip=0, stepping="event")
    assert t.attrs["ended_by"] == ["t_end"] and t.t.max() <= 0.05
    with pytest.raises(ValueError, match="stepping"):
        simulate(sc, backend="bullet", stepping="magic")
    with pytest.raises(ValueError, match="drag_coupling"):
        simulate(sc, backend="bullet", stepping="event", drag_coupling="force")


def test_reused_client_gives_the_results_of_a_fresh_one(scenes):
    """A process keeps one idle DIRECT client between worlds (sweep workers run many tasks).
    After a world with other engine settings, drag coupling, rotation and more spheres, the
    reused client gives the fresh client's table and engine parameters exactly."""
    from bullet_salt.backends.bullet import world as bb          # the client pool lives with the world
    while bb._IDLE_CLIENTS:                                   # start from a fresh connection
        pb.disconnect(physicsClientId=bb._IDLE_CLIENTS.pop()[1])
    sc = scenes["B"]
    kw = dict(backend="bullet", n_bounces=6, n_particles=2, seed=4, skip=2)
    st, u = BulletSettings(), choose_units(sc, DEFAULT_DT, BulletSettings())
    with BulletWorld(sc, 2, DEFAULT_DT, st, u) as w:
        fresh_par, cid = w.engine_parameters(), w.cid
    fresh = simulate(sc, **kw)
    assert [c for _, c in bb._IDLE_CLIENTS] == [cid]
    other = BulletSettings(solver_iterations=50, restitution_velocity_threshold=0.2, use_split_impulse=False,
                           contact_slop=1e-5, warm_starting_factor=0.85, num_sub_steps=2)
    simulate(scenes["A"], backend="bullet", n_bounces=3, n_particles=5, seed=1, skip=0, dt=2e-5,
             settings=other, drag_coupling="force", rotation=True)
    assert [c for _, c in bb._IDLE_CLIENTS] == [cid]          # the same client was reused
    again = simulate(sc, **kw)
    pd.testing.assert_frame_equal(again, fresh, check_exact=True)
    with BulletWorld(sc, 2, DEFAULT_DT, st, u) as w:
        assert w.cid == cid and w.engine_parameters() == fresh_par
        with BulletWorld(sc, 1, DEFAULT_DT, st, u) as w2:    # a second live world gets its own client
            assert w2.cid != cid
    assert len(bb._IDLE_CLIENTS) == 1


def test_length_unit_rule(scenes):
    """L = min(max(ax, ay), D), D for a still plate, or the user's length_unit."""
    st = BulletSettings()
    a = scenes["A"]                                                  # ax = 35 µm < D = 500 µm
    assert choose_units(a, DEFAULT_DT, st).length == a.plate.ay
    big = a.replace(**{"plate.ax": 0.02, "plate.ay": 0.01})        # plate stroke >> D
    assert choose_units(big, DEFAULT_DT, st).length == a.particle.diameter
    still = a.replace(**{"plate.ax": 0.0, "plate.ay": 0.0})
    assert choose_units(still, DEFAULT_DT, st).length == a.particle.diameter
    assert choose_units(a, DEFAULT_DT, BulletSettings(length_unit=1e-3)).length == 1e-3


def test_normal_vibration_gives_no_backward_bounces(scenes):
    """ax = 0: the mass point never moves in x. PyBullet's x round-off (|distance| ~ 1e-13 m)
    must not count as backward or forward bounces (events.DISTANCE_TIE = 10 pm)."""
    from bullet_salt.events import DISTANCE_TIE
    from bullet_salt.stats import ratios
    sc = scenes["A"].replace(**{"plate.ax": 0.0})
    df = simulate(sc, backend="bullet", n_bounces=40, n_particles=2, seed=3, skip=5)
    d = df.distance.dropna().abs()
    assert 0 < d.max() < 0.1 * DISTANCE_TIE             # round-off, not motion
    assert not df.backward.any()
    r = ratios(df, resolved=False)
    assert r["n_bounces"] > 20 and r["n_backward"] == 0 and r["forward_fraction"] == 0.0
