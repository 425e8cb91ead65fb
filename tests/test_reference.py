"""The exact reference backend against analytic cases, conservation laws and scipy."""
import math

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from bullet_salt import Particle, Plate, Scene, check_table, simulate
from bullet_salt.physics import flight
from bullet_salt.simulate import random_starts

from conftest import still_scene

G = 9.81
PAPER_PLATE = Plate(35e-6, 35e-6, 280.0)


def plate_y(scene, t):
    p = scene.plate
    return p.ay * np.sin(p.omega * np.asarray(t) + p.phase)


def start(t=0.0, x=0.0, y=0.0, vx=0.0, vy=0.0):
    return {"t": [t], "x": [x], "y": [y], "vx": [vx], "vy": [vy]}


# ---------------------------------------------------------------- closed-form flight

@pytest.mark.parametrize("k", [0.0, 0.518, 51.8, 1.3e5])
def test_flight_matches_ode(k):
    y0 = np.array([0.0, 1e-3, 0.05, 0.3])

    def rhs(t, u):
        return [u[2], u[3], -k * u[2], -G - k * u[3]]

    for s in (1e-6, 1e-3, 2e-2):
        sol = solve_ivp(rhs, (0, s), y0, rtol=1e-12, atol=1e-16, method="DOP853")
        got = flight(s, *y0, G, k)
        np.testing.assert_allclose(got, sol.y[:, -1], rtol=1e-9, atol=1e-15)


# ---------------------------------------------------------------- first impact from a drop

def test_drop_on_still_plate_no_drag():
    sc = still_scene(e=0.5, drag=False)
    h = 1e-3
    df = simulate(sc, initial_state=start(y=h), n_bounces=1)
    row = df.iloc[0]
    assert row.t == pytest.approx(math.sqrt(2 * h / G), rel=1e-12)
    assert row.vy_in == pytest.approx(-math.sqrt(2 * G * h), rel=1e-12)
    assert row.vy_out == pytest.approx(0.5 * math.sqrt(2 * G * h), rel=1e-12)


@pytest.mark.parametrize("diameter", [1e-6, 50e-6, 500e-6])
def test_drop_with_drag_matches_root_of_closed_form(diameter):
    sc = still_scene(e=0.5, drag=True, diameter=diameter)
    k, h = sc.kdrag, 1e-4
    df = simulate(sc, initial_state=start(y=h), n_bounces=1)
    t_exact = brentq(lambda t: flight(t, 0, h, 0, 0, G, k)[1], 1e-9, 1e3, xtol=1e-15, rtol=1e-15)
    assert df.t.iloc[0] == pytest.approx(t_exact, rel=1e-10)
    assert df.vy_in.iloc[0] == pytest.approx(flight(t_exact, 0, h, 0, 0, G, k)[3], rel=1e-9)


# ---------------------------------------------------------------- the impact law

def eq11(vx1, vy1, vsx, vsy, e, mu):
    """Literal Eqs. (6), (11.1)-(11.3), (12) of the paper."""
    vy2 = vsy - e * (vy1 - vsy)
    if vx1 > vsx:
        vx2 = vx1 - mu * (vsy - vy1) * (e + 1)
        vx2 = max(vx2, vsx)
    elif vx1 < vsx:
        vx2 = vx1 + mu * (vsy - vy1) * (e + 1)
        vx2 = min(vx2, vsx)
    else:
        vx2 = vx1
    return vx2, vy2


@pytest.mark.parametrize("e, mu", [(0.9, 0.1), (0.57, 0.1), (0.2, 0.125), (0.0, 0.5), (1.0, 10.0)])
def test_single_impacts_follow_eqs_6_to_12(paper_scenes, e, mu):
    sc = paper_scenes["A"].replace(**{"particle.restitution": e, "particle.friction": mu}, drag=False)
    p = sc.plate
    aw = p.speed_amplitude
    n_checked = 0
    for phase in np.linspace(0, 2 * np.pi, 12, endpoint=False):
        t0 = phase / p.omega
        vsy = p.ay * p.omega * math.cos(phase)
        vsx = p.ax * p.omega * math.cos(phase)
        for vy_rel in (-0.05 * aw, -1.0 * aw, -4.0 * aw):
            for vx_rel in (+0.5 * aw, -0.5 * aw, +1e-3 * aw):  # forward, backward, capped
                st = start(t=t0, y=p.ay * math.sin(phase), vx=vsx + vx_rel, vy=vsy + vy_rel)
                row = simulate(sc, initial_state=st, n_bounces=1).iloc[0]
                assert row.t == pytest.approx(t0, abs=1e-15)
                want = eq11(row.vx_in, row.vy_in, row.vsx, row.vsy, e, mu)
                assert row.vx_out == pytest.approx(want[0], abs=1e-15)
                assert row.vy_out == pytest.approx(want[1], abs=1e-15)
                # slip never reverses (Eq. 12)
                assert (row.vx_out - row.vsx) * (row.vx_in - row.vsx) >= -1e-30
                n_checked += 1
    assert n_checked == 108


# ---------------------------------------------------------------- conservation

@pytest.mark.parametrize("e", [0.3, 0.8, 1.0])
def test_energy_never_grows_on_still_plate(e):
    sc = still_scene(e=e, mu=0.3, drag=True)
    df = simulate(sc, initial_state=start(y=2e-3, vx=0.05), n_bounces=60)
    m = sc.particle.mass
    energy_out = 0.5 * m * (df.vx_out ** 2 + df.vy_out ** 2) + m * G * df.y
    energy_in = 0.5 * m * (df.vx_in ** 2 + df.vy_in ** 2) + m * G * df.y
    assert (np.diff(energy_out.to_numpy()) <= 1e-18).all()
    assert (energy_out <= energy_in + 1e-18).all()


def test_elastic_bounce_on_still_plate_is_exactly_periodic():
    sc = still_scene(e=1.0, mu=0.1, drag=False)
    h = 1e-3
    df = simulate(sc, initial_state=start(y=h), n_bounces=20000)
    energy = 0.5 * df.vy_out ** 2 + G * df.y  # per unit mass
    assert np.abs(energy / (G * h) - 1).max() < 1e-9
    assert np.abs(df.height[:-1] / h - 1).max() < 1e-9
    period = 2 * math.sqrt(2 * h / G)
    assert np.abs(df.flight_time[:-1] / period - 1).max() < 1e-9
    assert (df.kind == "impact").all() and not df.contact.any()


# ---------------------------------------------------------------- hard cases

def test_inelastic_particle_locks_and_is_thrown_each_cycle(paper_scenes):
    sc = paper_scenes["A"].replace(**{"particle.restitution": 0.0}, drag=False)
    df = simulate(sc, n_bounces=400, seed=3)
    check_table(df)
    rel = df[df.kind == "release"]
    assert len(rel) > 50
    # released where N = m (g + a_sy) falls through zero: sin θ = g / (ay ω²), cos θ > 0
    theta_r = math.asin(G / (sc.plate.ay * sc.plate.omega ** 2))
    np.testing.assert_allclose(rel.phase, theta_r, atol=1e-9)
    assert (df.vy_out[df.kind == "impact"] - df.vsy[df.kind == "impact"]).abs().max() < 1e-15


def test_weak_plate_never_releases(paper_scenes):
    p = paper_scenes["B"].plate
    weak = paper_scenes["B"].replace(plate=Plate(p.ax, 0.5 * 9.81 / p.omega ** 2, p.frequency))
    assert weak.plate.gamma() < 1
    df = simulate(weak, initial_state=start(y=weak.plate.ay + 2e-4), n_bounces=10000, t_end=0.5)
    check_table(df)
    assert (df.kind == "impact").all()
    assert df.contact.iloc[-1]
    assert df.attrs["ended_by"] == ["t_end"]
    assert df.attrs["final_state"][0]["t"] == pytest.approx(0.5)
    # without t_end the run ends at rest instead of hanging
    df2 = simulate(weak, initial_state=start(y=weak.plate.ay + 2e-4), n_bounces=10000)
    assert df2.attrs["ended_by"] == ["at_rest"]


def test_no_tangential_oscillation_keeps_vx_in_flight(paper_scenes):
    sc = paper_scenes["A"].replace(plate=Plate(0.0, 35e-6, 280.0), drag=False)
    df = simulate(sc, initial_state=start(y=1e-3, vx=0.03), n_bounces=300)
    np.testing.assert_array_equal(df.vx_in.to_numpy()[1:], df.vx_out.to_numpy()[:-1])
    assert (df.vsx == 0).all()
    assert (df.vx_out.abs() <= df.vx_in.abs() + 1e-18).all()  # friction only slows the slip
    assert (np.sign(df.vx_out) * np.sign(df.vx_in) >= 0).all()


def sliding_reference_x(sc, t0, x0, v0, t1, dt):
    """Independent first-order integrator of Coulomb sliding on a plate with ay = 0."""
    p = sc.plate
    mu, k, w, ax = sc.particle.friction, sc.kdrag, p.omega, p.ax
    n = int(round((t1 - t0) / dt))
    t, x, v = t0, x0, v0
    for _ in range(n):
        t_new = t + dt
        vs_new = ax * w * math.cos(w * t_new + p.phase)
        v_trial = v - k * v * dt
        slip = v_trial - vs_new
        if abs(slip) <= mu * G * dt:
            v_new = vs_new
        else:
            v_new = v_trial - math.copysign(mu * G * dt, slip)
        x += 0.5 * (v + v_new) * dt
        v, t = v_new, t_new
    return x


@pytest.mark.parametrize("mu", [0.1, 0.5, 3.0])
def test_pure_sliding_matches_independent_coulomb_integration(mu):
    sc = Scene(Plate(35e-6, 0.0, 280.0), Particle(500e-6, 2500.0, 0.0, mu), drag=True)
    t_end = 0.02
    df = simulate(sc, initial_state=start(y=1e-4, vx=0.02), n_bounces=10, t_end=t_end)
    assert len(df) == 1 and df.contact.iloc[0]
    row, fin = df.iloc[0], df.attrs["final_state"][0]
    errs = [abs(sliding_reference_x(sc, row.t, row.x, row.vx_out, t_end, dt) - fin["x"])
            for dt in (2e-7, 1e-7)]
    # first-order scheme: its error halves with dt; both far below the plate amplitude
    assert errs[1] < 2e-9 + 0.7 * errs[0]
    assert errs[1] < 1e-3 * 35e-6


def test_micron_particle_is_stable(paper_scenes):
    sc = paper_scenes["B"].replace(**{"particle.diameter": 1e-6, "particle.density": 2500.0})
    assert sc.tau < 1e-5  # 7.7 µs << plate period 3.6 ms
    df = simulate(sc, n_bounces=3000, seed=1)
    check_table(df)
    fl = df[~df.contact].dropna()
    assert np.isfinite(df.select_dtypes("number").to_numpy()[:-1]).all()
    # a particle that relaxes to the air within τ cannot rise higher than ~ |v|τ + plate stroke
    vmax = df[["vy_out"]].abs().max().item()
    assert (fl.rise <= vmax * sc.tau + 1e-12).all()


def test_grazing_contact_that_a_sampler_misses():
    """The particle's apex sits 1 nm below the plate's crest exactly when the plate peaks."""
    sc = Scene(Plate(35e-6, 35e-6, 280.0), Particle(500e-6, 2500, 0.9, 0.1), drag=False)
    p = sc.plate
    delta, lead = 1e-9, 1e-3
    t_peak = (math.pi / 2) / p.omega
    y_apex = p.ay - delta
    st = start(t=t_peak - lead, y=y_apex - 0.5 * G * lead ** 2, vy=G * lead)
    assert st["y"][0] > plate_y(sc, st["t"][0])
    df = simulate(sc, initial_state=st, n_bounces=2)
    half_window = math.sqrt(2 * delta / (p.ay * p.omega ** 2 - G))  # parabola vs crest, ~4.5 µs
    t_hit = df.t.iloc[0]
    assert t_peak - 1.01 * half_window < t_hit < t_peak - 0.99 * half_window
    # a naive sampler with a 10 µs step (357 samples per plate period) whose grid straddles
    # the crest sees no contact at all: the overlap lasts only 2 x 4.5 µs
    ts = np.arange(st["t"][0] + 0.5e-5, t_peak + lead, 1e-5)
    gap = y_apex - 0.5 * G * (ts - t_peak) ** 2 - plate_y(sc, ts)
    assert (gap > 0).all()


def test_long_run_keeps_phase_and_roots(paper_scenes):
    sc = paper_scenes["A"]
    df = simulate(sc, n_bounces=100_000, seed=7)
    check_table(df)
    p = sc.plate
    assert len(df) == 100_000
    # phase bookkeeping agrees with t (t itself rounds at ~1e-16 t)
    ph = np.mod(p.omega * df.t.to_numpy() + p.phase, 2 * np.pi)
    d = np.abs(np.angle(np.exp(1j * (ph - df.phase.to_numpy()))))
    assert d.max() < 1e-8
    # every event time is a root of the gap: re-fly each flight in closed form
    a = df.iloc[:-1]
    _, y_end, _, vy_end = flight(0.0, 0.0, 0.0, 0.0, 0.0, G, 0.0)  # warm
    k = sc.kdrag
    s = a.flight_time.to_numpy()
    e1 = -np.expm1(-k * s) / k
    y_next = a.y.to_numpy() + a.vy_out.to_numpy() * e1 - G * (s - e1) / k
    # flight_time comes from differences of t ~ 4000 s (ulp 1e-12 s): |v| ulp < 2e-12 m
    free = ~a.contact.to_numpy()
    assert free.sum() > 99_900
    assert np.abs(y_next - df.y.to_numpy()[1:])[free].max() < 2e-12
    # no missed contact: the gap stays positive inside the first 3000 flights
    for i in np.flatnonzero(free[:3000]):
        r = a.iloc[i]
        u = np.linspace(0, r.flight_time, 64)[1:-1]
        e1 = -np.expm1(-k * u) / k
        yp = r.y + r.vy_out * e1 - G * (u - e1) / k
        assert (yp - plate_y(sc, r.t + u) > -1e-15).all()


def test_release_rows_have_zero_normal_force(paper_scenes):
    sc = paper_scenes["C"]
    df = simulate(sc, n_bounces=3000, seed=2)
    check_table(df)
    rel = df[df.kind == "release"]
    assert len(rel) > 10
    p = sc.plate
    n_over_m = G - p.ay * p.omega ** 2 * np.sin(rel.phase) + sc.kdrag * rel.vsy
    assert np.abs(n_over_m).max() < 1e-9 * G
    # each release follows a contact interval
    prev = df.shift(1)
    assert prev.loc[rel.index[rel.index > 0], "contact"].all()
    assert (rel.vy_out == rel.vsy).all()


# ---------------------------------------------------------------- scipy cross-check

def scipy_impacts(sc, st, n):
    """Independent integration: solve_ivp with a terminal gap event, impact law applied between."""
    p = sc.plate
    k, e, mu, w = sc.kdrag, sc.particle.restitution, sc.particle.friction, p.omega
    t, u = st["t"][0], np.array([st["x"][0], st["y"][0], st["vx"][0], st["vy"][0]])
    out = []

    def rhs(_, v):
        return [v[2], v[3], -k * v[2], -G - k * v[3]]

    def gap(tt, v):
        return v[1] - p.ay * math.sin(w * tt + p.phase)
    gap.terminal, gap.direction = True, -1
    for _ in range(n):
        t_first = t + 1e-9
        u = solve_ivp(rhs, (t, t_first), u, rtol=1e-13, atol=1e-18, method="DOP853").y[:, -1]
        sol = solve_ivp(rhs, (t_first, t_first + 1.0), u, events=gap, rtol=1e-13, atol=1e-18,
                        method="DOP853")
        t = sol.t_events[0][0]
        u = sol.y_events[0][0].copy()
        vsx, vsy = p.ax * w * math.cos(w * t + p.phase), p.ay * w * math.cos(w * t + p.phase)
        vx2, vy2 = eq11(u[2], u[3], vsx, vsy, e, mu)
        out.append((t, u[2], u[3], vx2, vy2))
        u[1] = p.ay * math.sin(w * t + p.phase)
        u[2], u[3] = vx2, vy2
    return pd.DataFrame(out, columns=["t", "vx_in", "vy_in", "vx_out", "vy_out"])


def test_first_impacts_agree_with_solve_ivp(paper_scenes):
    # explicit particle (the growth rate measured below depends on it, not on Table 1 fits)
    sc = paper_scenes["A"].replace(plate=PAPER_PLATE, **{"particle.restitution": 0.9, "particle.friction": 0.1,
                                                           "particle.density": 2500.0, "particle.diameter": 500e-6})
    st = start(t=0.0011, y=5e-4)
    ref = simulate(sc, initial_state=st, n_bounces=20)
    ivp = scipy_impacts(sc, st, 20)
    assert (ref.kind == "impact").all()
    # The first impact agrees to rounding; the chaotic map then amplifies differences by
    # ~30x per impact (measured: 3e-18 s, 2e-16, 7e-15, 1e-13, 4e-12, ...), so the bound is
    # tight for the first 5 impacts and a geometric envelope (50x per impact) up to the 10th.
    dt = np.abs(ref.t.to_numpy() - ivp.t.to_numpy())
    dv = np.abs(ref.vy_out.to_numpy() - ivp.vy_out.to_numpy()) / sc.plate.speed_amplitude
    assert dt[0] < 1e-15 and dv[0] < 1e-12
    assert dt[:5].max() < 1e-11 and dv[:5].max() < 1e-8
    envelope = 1e-16 * 50.0 ** np.arange(1, 11)
    assert (dt[:10] < envelope).all()


# ---------------------------------------------------------------- table contract

def test_schema_and_units(paper_scenes):
    for name, sc in paper_scenes.items():
        df = simulate(sc, n_bounces=500, n_particles=2, seed=5)
        check_table(df)
        p = sc.plate
        assert (df.y.abs() <= p.ay * (1 + 1e-12)).all()
        assert (df.vsx.abs() <= p.ax * p.omega * (1 + 1e-12)).all()
        assert (df.plate_down == (df.vsy < 0)).all()
        fl = df.dropna(subset=["flight_time"])
        np.testing.assert_allclose(fl.mean_vx, fl.distance / fl.flight_time)
        assert (fl.height >= fl.y - 1e-18).all()
        assert df.attrs["backend"] == "reference" and df.attrs["scene"] == sc.to_dict()
        assert df.groupby("particle").size().tolist() == [500, 500]


def test_seeds_are_reproducible_and_independent(paper_scenes):
    sc = paper_scenes["A"]
    a = simulate(sc, n_bounces=200, seed=11)
    b = simulate(sc, n_bounces=200, seed=11)
    c = simulate(sc, n_bounces=200, seed=12)
    pd.testing.assert_frame_equal(a, b)
    assert not np.allclose(a.t, c.t)
    s3, s5 = random_starts(sc, 3, 4), random_starts(sc, 5, 4)
    pd.testing.assert_frame_equal(s3, s5.iloc[:3])
    batch = simulate(sc, n_bounces=100, n_particles=3, seed=4)
    one = simulate(sc, n_bounces=100, initial_state=s5.iloc[[1]], skip=100)
    np.testing.assert_array_equal(batch[batch.particle == 1].t.to_numpy(), one.t.to_numpy())


def test_t_end_stops_the_run(paper_scenes):
    df = simulate(paper_scenes["A"], n_bounces=10**6, t_end=2.0, seed=1, skip=0)
    assert df.t.max() <= 2.0 and df.attrs["ended_by"] == ["t_end"]
    assert np.isnan(df.flight_time.iloc[-1])


def test_initial_state_below_plate_is_rejected(paper_scenes):
    with pytest.raises(ValueError, match="below the plate"):
        simulate(paper_scenes["A"], initial_state=start(t=0.0, y=-1e-5))


def test_impact_found_from_above_is_first_gap_root(paper_scenes):
    sc = paper_scenes["A"]
    p, k = sc.plate, sc.kdrag
    rng = np.random.default_rng(1)
    for _ in range(50):
        t0, y0, vy0 = rng.random() / p.frequency, p.ay + rng.random() * 2e-3, -rng.random() * 0.1
        row = simulate(sc, initial_state=start(t=t0, y=y0, vy=vy0), n_bounces=1).iloc[0]
        s = row.t - t0
        gap = lambda u: flight(u, 0, y0, 0, vy0, G, k)[1] - plate_y(sc, t0 + u)
        assert abs(gap(s)) < 1e-16
        u = np.linspace(0, s, 2001)[:-1]
        assert min(gap(v) for v in u) > 0
