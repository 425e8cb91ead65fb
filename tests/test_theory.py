"""Theory of Sections 3.3-3.4 against quadrature, a direct Monte Carlo and the impact law."""
import math

import numpy as np
import pytest
from scipy import stats as sps
from scipy.integrate import quad

from bullet_salt import theory
from bullet_salt.params import Particle, Plate, Scene
from bullet_salt.physics import impact_law

RATIOS = [0.05, 0.3, 0.5, 0.7, 0.81, 0.95, 0.999, 1.0, 1.5, 2.9, 10.0]
TWO_PI = 2 * math.pi


def test_phase_conversion_round_trip_and_direction():
    theta = np.linspace(0, TWO_PI, 97, endpoint=False)
    assert np.allclose(theory.plate_phase(theory.paper_phase(theta)), theta, atol=1e-12)
    assert theory.paper_phase(0.0) == pytest.approx(math.pi)
    # Section 3.3: the plate moves up (v_sy = A_y ω cos θ > 0) exactly for π/2 < φ < 3π/2.
    phi = np.linspace(0.01, TWO_PI - 0.01, 500)
    up = np.cos(theory.plate_phase(phi)) > 0
    assert np.array_equal(up, (phi > math.pi / 2) & (phi < 1.5 * math.pi))


@pytest.mark.parametrize("r", [0.05, 0.3, 0.5, 0.7, 0.81, 0.95])
def test_limits_solve_eqs_15_16(r):
    phi0, phi1 = theory.phase_limits(r)
    assert 0 < phi0 < phi1 < TWO_PI
    assert math.cos(TWO_PI - phi1) == pytest.approx(r, abs=1e-12)               # Eq. (15)
    lhs = math.sin(phi0) + math.sin(TWO_PI - phi1)
    assert lhs == pytest.approx((phi0 + TWO_PI - phi1) * r, abs=1e-12)           # Eq. (16)
    # Plate velocity v_sy/(A_y ω) = cos θ = -cos φ. At φ1 the plate moves down exactly as fast as
    # the particle (grazing, zero approach speed, P = 0); at φ0 the particle approaches it.
    vs0, vs1 = -math.cos(phi0), -math.cos(phi1)
    assert vs1 == pytest.approx(-r, abs=1e-12)
    assert theory.phase_pdf(phi1, r) == pytest.approx(0.0, abs=1e-12)
    assert r + vs0 > 0 and theory.phase_pdf(phi0, r) == pytest.approx((r + vs0) / r / TWO_PI)
    # the plate is rising at φ0 iff r is below the critical ratio (φ0 = π/2 there)
    assert (vs0 > 0) == (r < theory.RISING_RECONTACT_RATIO)


@pytest.mark.parametrize("r", RATIOS)
def test_pdf_normalised_and_cdf_is_its_integral(r):
    phi0, phi1 = theory.phase_limits(r)
    pdf = lambda p: float(theory.phase_pdf(p, r))
    total = quad(pdf, 0, TWO_PI, points=[phi0, phi1], limit=200, epsabs=1e-13)[0]
    assert total == pytest.approx(1.0, abs=1e-10)
    for p in np.linspace(0, TWO_PI, 23):
        pts = [q for q in (phi0, phi1) if 0 < q < p]
        integral = quad(pdf, 0, p, points=pts or None, limit=200, epsabs=1e-13)[0]
        assert float(theory.phase_cdf(p, r)) == pytest.approx(integral, abs=1e-9)
    assert (theory.phase_pdf(np.linspace(0, TWO_PI, 2001), r) >= 0).all()


@pytest.mark.parametrize("r", RATIOS)
def test_cdf_continuous_monotone_with_right_limits(r):
    phi = np.linspace(0, TWO_PI, 200001)
    f = theory.phase_cdf(phi, r)
    assert f[0] == 0.0 and f[-1] == pytest.approx(1.0, abs=1e-12)
    assert (np.diff(f) >= -1e-15).all()
    # continuity: the largest step on a 3e-5 rad grid is bounded by max P × step (P <= (1+1/r)/2π)
    assert np.abs(np.diff(f)).max() <= (1 + 1 / r) / TWO_PI * (phi[1] - phi[0]) * 1.001
    phi0, phi1 = theory.phase_limits(r)
    assert float(theory.phase_cdf(phi0, r)) == pytest.approx(0.0, abs=1e-12)
    assert float(theory.phase_cdf(phi1, r)) == pytest.approx(1.0, abs=1e-12)


def test_large_ratio_limit_is_uniform():
    phi = np.linspace(0, TWO_PI, 101)
    assert np.allclose(theory.phase_cdf(phi, 1e9), phi / TWO_PI, atol=1e-9)
    assert np.allclose(theory.phase_pdf(phi, 1e9), 1 / TWO_PI, atol=1e-9)


def test_ratio_below_and_above_one_join_continuously():
    phi = np.linspace(0, TWO_PI, 1001)
    assert np.abs(theory.phase_cdf(phi, 1 - 1e-9) - theory.phase_cdf(phi, 1.0)).max() < 1e-3


@pytest.mark.parametrize("r", [0.3, 0.7])
def test_printed_eq18_is_not_normalised_but_corrected_form_is(r):
    """Eq. (18) as printed, [φ - φ0 - (1/r) sin φ - sin φ0]/2π, misses F(φ1) = 1."""
    phi0, phi1 = theory.phase_limits(r)
    printed = (phi1 - phi0 - math.sin(phi1) / r - math.sin(phi0)) / TWO_PI
    assert abs(printed - 1.0) > 0.05
    assert float(theory.phase_cdf(phi1, r)) == pytest.approx(1.0, abs=1e-12)


def test_down_fraction_matches_quadrature():
    for r in RATIOS:
        pdf = lambda p: float(theory.phase_pdf(p, r))
        phi0, phi1 = theory.phase_limits(r)
        pts = [q for q in (phi0, phi1) if 0 < q < TWO_PI]
        down = (quad(pdf, 0, math.pi / 2, points=[q for q in pts if q < math.pi / 2] or None)[0]
                + quad(pdf, 1.5 * math.pi, TWO_PI, points=[q for q in pts if q > 1.5 * math.pi] or None)[0])
        assert theory.down_fraction_theory(r) == pytest.approx(down, abs=1e-9)
    assert theory.down_fraction_theory(3.0) == pytest.approx(0.5 - 1 / (3 * math.pi), abs=1e-12)


# --- Monte Carlo: particles at constant speed meeting the sinusoidal plate -------------------

def constant_speed_contact_phases(r, n, rng, step=0.004):
    """Plate phase θ of first contact of particles falling at constant speed r·A_y ω.

    In units of A_y and plate phase: particle y = 1 + 1e-9 - r (θ - θ0) from a uniformly random
    start phase θ0 (a uniformly random time), plate y = sin θ. First sign change of the gap on
    a grid of ``step`` rad, then 60 bisections. Independent of bullet_salt.theory.
    """
    theta0 = rng.uniform(0, TWO_PI, n)
    span = (2.0 + 1e-9) / r + step            # below y = -1 the particle is surely under the plate
    s = np.arange(0.0, span + step, step)
    out = np.empty(n)
    for lo in range(0, n, 4000):
        t0 = theta0[lo:lo + 4000, None]
        th = t0 + s[None, :]
        gap = 1 + 1e-9 - r * (th - t0) - np.sin(th)
        k = np.argmax(gap <= 0, axis=1)
        assert (gap[np.arange(len(k)), k] <= 0).all()
        a, b = th[np.arange(len(k)), k - 1], th[np.arange(len(k)), k]
        t0 = t0[:, 0]
        for _ in range(60):
            m = 0.5 * (a + b)
            neg = 1 + 1e-9 - r * (m - t0) - np.sin(m) <= 0
            a, b = np.where(neg, a, m), np.where(neg, m, b)
        out[lo:lo + 4000] = np.mod(b, TWO_PI)
    return out


@pytest.mark.parametrize("r", [0.3, 0.6, 0.81, 1.0, 1.6, 2.9])
def test_monte_carlo_phases_follow_phase_cdf(r):
    n = 20000
    phi = theory.paper_phase(constant_speed_contact_phases(r, n, np.random.default_rng(12345)))
    # KS critical value at significance 0.001 is 1.949/sqrt(n) = 0.0138 for n = 20000.
    tol = 1.949 / math.sqrt(n)
    d = sps.kstest(phi, lambda p: theory.phase_cdf(p, r)).statistic
    assert d < tol
    # Power: the same sample rejects the CDF in the plate's own phase θ (the wrong origin).
    wrong = sps.kstest(theory.plate_phase(phi), lambda p: theory.phase_cdf(p, r)).statistic
    assert wrong > 5 * tol
    if r < 1:   # shadow: no first contact between the grazing phase φ1 and φ0 (+ 2π)
        phi0, phi1 = theory.phase_limits(r)
        assert ((phi < phi0 - 1e-6) | (phi > phi1 + 1e-6)).sum() == 0
        # the density jumps from 0 to P(φ0) > 0 at φ0: count the first 0.1 rad (Poisson, 4σ)
        expected = n * float(theory.phase_cdf(phi0 + 0.1, r))
        assert expected > 50
        assert abs((phi < phi0 + 0.1).sum() - expected) < 4 * math.sqrt(expected)


# --- impulse analysis (Fig. 7) ----------------------------------------------------------------

def test_rebound_vx_matches_impact_law():
    rng = np.random.default_rng(7)
    for _ in range(2000):
        vx1, vsx, vsy = rng.uniform(-0.1, 0.1, 3)
        vy1 = vsy - rng.uniform(1e-4, 0.5)
        e, mu = rng.uniform(0, 1), rng.uniform(0, 1)
        assert float(theory.rebound_vx(vx1, vsx, vsy, vy1, e, mu)) == impact_law(vx1, vy1, vsx, vsy, e, mu)[0]


@pytest.mark.parametrize("vsx", [-0.03, -0.001, 0.0, 0.02])
@pytest.mark.parametrize("vy1,e,mu", [(-0.18, 0.9, 0.1), (-0.10, 0.57, 0.1), (-0.05, 0.2, 0.125), (-0.3, 0.0, 0.6)])
def test_backward_threshold_matches_a_scan(vsx, vy1, e, mu):
    vsy = -0.03
    vx1 = np.linspace(-0.2, 0.2, 400001)
    vx2 = theory.rebound_vx(vx1, vsx, vsy, vy1, e, mu)
    back = vx2 < 0
    # backward exactly on one half-line vx1 < threshold
    k = np.argmin(back)
    assert back[:k].all() and not back[k:].any()
    th = theory.backward_threshold(vsx, vsy, vy1, e, mu)
    assert abs(vx1[k] - th) <= (vx1[1] - vx1[0]) * 1.0001
    assert theory.impulse_factor_from_threshold(th, vsx, vsy, vy1) == pytest.approx(mu * (1 + e))


def test_fig7_analysis_plain_data():
    out = theory.fig7_analysis({"A": (0.9, 0.1, -0.18)}, vx1=[0.0, 0.05])
    a = out["particles"]["A"]
    # for v_px1 = 0.05 > v_sx: v_px2 = 0.05 - 0.1·1.9·0.15 = 0.0215 (Eq. 11.1, above the cap)
    assert a["vx2"][1] == pytest.approx(0.05 - 0.1 * 1.9 * 0.15)
    assert a["vx2"][0] < 0 < a["threshold"]
    import json
    json.dumps(out)


# --- Table 2 ----------------------------------------------------------------------------------

def _scene(d=150e-6, rho=1000.0):
    return Scene(Plate(35e-6, 35e-6, 280.0), Particle(d, rho, 0.5, 0.1))


def test_table2_ratio_is_speed_over_g_tau_and_reynolds_scales():
    sc = _scene()
    row = theory.table2_row(sc, -0.05)
    # Stokes: F_d/F_g = 3πηDv / (ρ π D³ g / 6) = v / (g τ) with τ = ρD²/(18η)
    assert row["ratio"] == pytest.approx(0.05 / (sc.gravity * sc.tau), rel=1e-12)
    assert row["gravity_force"] == pytest.approx(sc.particle.mass * sc.gravity)
    big = theory.table2_row(_scene(d=300e-6), 0.1)
    assert big["reynolds"] == pytest.approx(4 * row["reynolds"], rel=1e-12)
    assert big["ratio"] == pytest.approx(row["ratio"] * 2 / 4, rel=1e-12)
    assert row["air_density"] == theory.AIR_DENSITY
    assert theory.incident_ratio(-0.0616, sc) == pytest.approx(0.0616 / (35e-6 * 2 * math.pi * 280))


def test_rising_recontact_ratio_solves_its_equation():
    """The import-time bisection (no scipy) against brentq on the same equation."""
    from scipy.optimize import brentq
    f = lambda r: 1.0 + math.sqrt(1.0 - r * r) - r * (math.pi / 2 + math.acos(r))  # noqa: E731
    assert theory.RISING_RECONTACT_RATIO == pytest.approx(brentq(f, 0.1, 0.99, xtol=1e-15), abs=4e-16)
    phi0, _ = theory.phase_limits(theory.RISING_RECONTACT_RATIO)
    assert phi0 == pytest.approx(math.pi / 2, abs=1e-7)
