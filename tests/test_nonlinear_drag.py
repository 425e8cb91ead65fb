"""Schiller-Naumann drag: the force balance, the integrator and its contact search against scipy,
the Reynolds-number record, PyBullet's flight."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from bullet_salt import Fluid, Particle, Plate, Scene, simulate
from bullet_salt import nonlinear_flight as nlf
from bullet_salt.backends.reference import GAP, first_root, params_vector
from bullet_salt.physics import drag_factor, terminal_speed

SN = {"fluid.drag_law": "schiller-naumann"}


def rhs_of(F):
    gx, gn, k, c = F[nlf.FGX], F[nlf.FGN], F[nlf.FK], F[nlf.FC]

    def rhs(t, z):
        kf = k * (1.0 + 0.15 * (c * math.hypot(z[2], z[3])) ** 0.687)
        return [z[2], z[3], gx - kf * z[2], -gn - kf * z[3]]
    return rhs


@pytest.mark.parametrize("name", "ABC")
def test_terminal_speed_is_the_root_of_the_force_balance(paper_scenes, name):
    sc = paper_scenes[name].replace(**SN)
    k, c = sc.kdrag, sc.fluid.reynolds_per_speed(sc.particle.diameter)
    eta, d, m = sc.fluid.viscosity, sc.particle.diameter, sc.particle.mass
    # 3πηDv (1 + 0.15 Re^0.687) = m g, Re = ρ_f v D/η: brentq on the forces themselves
    root = brentq(lambda v: 3 * math.pi * eta * d * v * (1 + 0.15 * (sc.fluid.density * v * d / eta) ** 0.687)
                  - m * sc.gravity, 1e-9, 100.0, xtol=1e-15, rtol=1e-15)
    vt = terminal_speed(sc.gravity, k, c)
    assert vt == pytest.approx(root, rel=1e-13)
    assert vt < sc.gravity / k                                    # slower than Stokes' g τ
    # and the integrated fall reaches it: 20 relaxation times from rest
    F = nlf.scene_flight_params(sc)
    tau_eff = 1.0 / (k * drag_factor(vt, c))
    v = nlf.flight(F, 20 * tau_eff, 0.0, 0.0, 0.0, 0.0)[3]
    assert -v == pytest.approx(vt, rel=1e-8)


@pytest.mark.parametrize("name", "AB")
def test_flight_matches_solve_ivp(paper_scenes, name):
    sc = paper_scenes[name].replace(**SN, **{"plate.inclination": 0.1})
    F = nlf.scene_flight_params(sc)
    for s in (0.004, 0.03, -0.002):
        a = solve_ivp(rhs_of(F), (0, s), [0.0, 0.0, 0.04, 0.3], method="DOP853", rtol=1e-13, atol=1e-20).y[:, -1]
        x, y, vx, vy = nlf.flight(F, s, 0.0, 0.0, 0.04, 0.3)
        assert np.allclose([x, y], a[:2], rtol=0, atol=1e-11 * max(abs(a[0]), abs(a[1])))
        assert np.allclose([vx, vy], a[2:], rtol=0, atol=1e-11 * 0.3)


@pytest.mark.parametrize("name, t0", [("A", 0.0012), ("B", 0.0), ("C", 0.0031)])
def test_drop_onto_the_plate_matches_solve_ivp_in_impact_time_and_speed(paper_scenes, name, t0):
    sc = paper_scenes[name].replace(**SN)
    F = nlf.scene_flight_params(sc)
    p = sc.plate
    th0 = (p.omega * t0) % (2 * math.pi)

    def gap(t, z):
        return z[1] - p.ay * math.sin(th0 + p.omega * t)
    gap.terminal, gap.direction = True, -1
    r = solve_ivp(rhs_of(F), (0, 1), [0.0, 1e-3, 0.0, 0.0], method="DOP853", rtol=1e-13, atol=1e-20,
                  events=gap)
    te, ze = r.t_events[0][0], r.y_events[0][0]
    s, (X, Y, vx, vy) = nlf.next_contact(F, t0, 1e-3, 0.0, 0.0, p.omega, p.phase, 1.0)
    assert s == pytest.approx(te, rel=1e-10)
    assert math.hypot(vx, vy) == pytest.approx(math.hypot(ze[2], ze[3]), rel=1e-10)


def test_zero_fluid_density_integrates_the_stokes_flight(paper_scenes):
    """c = 0: the integrator and its search reproduce the closed-form Stokes search."""
    sc = paper_scenes["A"].replace(**SN, **{"fluid.density": 0.0})
    F, P = nlf.scene_flight_params(sc), params_vector(sc.replace(**{"fluid.drag_law": "stokes"}))
    st = np.zeros(6)
    for th0, y0, vy0 in ((0.3, 1e-3, 0.0), (4.0, 3e-5, 0.25), (1.0, 2e-5, 0.05)):
        nlf.gap_root(F, th0, y0, 0.01, vy0, 0.0, 10.0, 0.0, nlf.work_array(), st)
        s1, _ = first_root(GAP, P, th0, y0, vy0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0)
        assert st[0] == pytest.approx(s1, abs=1e-14)


def test_search_never_misses_a_grazing_contact():
    """A flight whose apex is 10 pm below the top of the plate's stroke just as the plate peaks:
    the overlap lasts ~3 µs (a 10 µs sampler misses it) and is found, at the gap's root; 10 pm
    above the top it is no contact."""
    sc = Scene(Plate(0.0, 50e-6, 100.0), Particle(500e-6, 500.0, 0.5, 0.1), Fluid(drag_law="schiller-naumann"))
    F = nlf.scene_flight_params(sc)
    st = np.zeros(6)
    nlf.apex(F, 0.0, 0.002, 0.0, nlf.work_array(), st)     # rises 0.2 µm in 0.2 ms
    rise, t_up = st[2], st[0]
    w, ay = sc.plate.omega, sc.plate.ay
    th0 = math.pi / 2 - w * t_up
    for dip, hits in ((1e-11, True), (-1e-11, False)):
        y0 = ay - dip - rise
        status = nlf.gap_root(F, th0, y0, 0.0, 0.002, 0.0, 2 * t_up, 0.0, nlf.work_array(), st)
        assert (status == 0) == hits
        if hits:
            # h(τ) ≈ -dip + (ay ω² - |a_p|) τ²/2 around the apex: the first root τ < 0
            half = math.sqrt(2 * dip / (ay * w * w - sc.gravity))
            assert st[0] - t_up == pytest.approx(-half, rel=0.05)
            assert abs(y0 + st[2] - ay * math.sin(th0 + w * st[0])) < 1e-15


def test_every_table_records_the_largest_reynolds_number(paper_scenes):
    sc = paper_scenes["A"]
    df = simulate(sc, n_bounces=50, seed=1)
    re = df.attrs["reynolds"]
    speeds = np.maximum(np.hypot(df.vx_in, df.vy_in), np.hypot(df.vx_out, df.vy_out))
    assert re["max"] == pytest.approx(sc.reynolds(speeds.max()), rel=1e-15)
    assert re["drag_law"] == "stokes" and re["stokes_questionable"] == (re["max"] > 1.0)
    assert re["max"] > 1.0                         # particle A: Stokes is questionable (Re ~ 10)


def test_schiller_naumann_beyond_its_range_is_refused_before_the_run():
    big = Scene(Plate(0.5e-3, 0.5e-3, 280.0), Particle(5e-3, 2500.0, 0.5, 0.1),
                Fluid(drag_law="schiller-naumann"))
    with pytest.raises(ValueError, match="Re"):
        simulate(big, backend="bullet", n_bounces=2)


def test_bullet_schiller_naumann_flight_is_second_order(paper_scenes):
    from bullet_salt.backends.bullet import free_flight
    sc = paper_scenes["B"].replace(**SN)
    F = nlf.scene_flight_params(sc)
    errs = []
    for dt in (2e-5, 4e-5):
        n = int(round(0.01 / dt))
        b = free_flight(sc, 0.0, 0.0, 0.05, 0.3, n, dt=dt)
        v = nlf.flight(F, b["t"][-1], 0.0, 0.0, 0.05, 0.3)
        errs.append(max(abs(b["vx"][-1] - v[2]), abs(b["vy"][-1] - v[3])))
    assert errs[0] < 1e-7 * sc.plate.speed_amplitude
    assert 3.0 < errs[1] / errs[0] < 5.0                 # error ∝ dt²


@pytest.mark.parametrize("opts", [{"stepping": "event"}, {"drag_coupling": "force"}, {"rotation": True}])
def test_bullet_refuses_what_it_cannot_run_with_schiller_naumann(paper_scenes, opts):
    with pytest.raises(ValueError, match="Schiller-Naumann"):
        simulate(paper_scenes["A"].replace(**SN), backend="bullet", n_bounces=2, **opts)


# ---------------------------------------------------------------- riding the plate

def test_stick_search_finds_the_first_slip_or_release(paper_scenes):
    """Sticking particle C (μ = 1.5) on the elliptical paper plate: the end of sticking against
    a dense sampling of min(N, μN - Fs, μN + Fs) refined by brentq."""
    sc = paper_scenes["C"].replace(**SN, **{"particle.friction": 1.5, "plate.phase_x": 0.5})
    F = nlf.scene_flight_params(sc)
    w, mu = F[nlf.FW], F[nlf.FMU]
    for th0 in (3.8, 4.5, 5.5):
        def q(s):
            n, fs, _, _ = nlf.stick_terms(F, th0 + w * s)
            return min(n, mu * n - fs, mu * n + fs)
        assert q(0.0) > 0.0
        s, code, status = nlf.stick_search(F, th0, 1.0)
        grid = np.linspace(0.0, 2.0 / sc.plate.frequency, 40001)
        i = int(np.argmax(np.array([q(x) for x in grid]) <= 0.0))
        ref = brentq(q, grid[i - 1], grid[i], xtol=1e-16)
        assert status == 0 and abs(s - ref) < 1e-13


@pytest.mark.parametrize("th0, dslip, sigma", [(3.5, 0.01, 1.0), (4.5, -0.01, -1.0)])
def test_slide_search_matches_solve_ivp(paper_scenes, th0, dslip, sigma):
    """Particle C sliding on the paper plate with Schiller-Naumann drag: the end of the slide
    (slip stops or release) and the velocity there against solve_ivp with terminal events."""
    sc = paper_scenes["C"].replace(**SN, **{"particle.friction": 0.05, "plate.inclination": 0.05})
    F = nlf.scene_flight_params(sc)
    w, ax, phx = F[nlf.FW], F[nlf.FAX], F[nlf.FPHX]
    vx0 = ax * w * math.cos(th0 + phx) + dslip

    def e1(t, z):
        return sigma * (z[1] - ax * w * math.cos(th0 + w * t + phx))

    def e2(t, z):
        return nlf.slide_accel(F, th0 + w * t, z[1], sigma)[1]
    e1.terminal = e2.terminal = True
    e1.direction = e2.direction = -1
    r = solve_ivp(lambda t, z: [z[1], nlf.slide_accel(F, th0 + w * t, z[1], sigma)[0]], (0, 0.1),
                  [0.0, vx0], method="DOP853", rtol=1e-13, atol=1e-20, events=(e1, e2))
    st = np.zeros(5)
    assert nlf.slide_search(F, th0, vx0, sigma, 1.0, 0.0, nlf.work_array(), st) == 0
    assert st[0] == pytest.approx(r.t[-1], abs=1e-13)
    assert st[2] == pytest.approx(r.y[1][-1], abs=1e-12)
    assert st[1] == pytest.approx(r.y[0][-1], abs=1e-15)
