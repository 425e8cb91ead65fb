"""The classical throw-conveyor theory (theory.inelastic_conveyor, docs/conveyor_theory.md)
against its closed forms, an independent solve_ivp integration of the same idealised model
(e = 0, no slip, no drag) and the exact reference at e = 0 with growing μ (rate 1/μ)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bullet_salt import Particle, Plate, Scene, simulate
from bullet_salt import theory as T
from bullet_salt.errors import InputError

TWO_PI = 2.0 * math.pi
F = 280.0
W = TWO_PI * F
G = 9.81


def trough(gamma: float, beta: float, alpha: float = 0.0, mu: float = 1e3) -> Scene:
    """The scene of the theory: x_s = A cos β sin ωt, y_s = A sin β sin ωt, Γ = Aω² sin β/(g cos α)."""
    a = gamma * G * math.cos(alpha) / (W * W * math.sin(beta))
    return Scene(Plate(ax=a * math.cos(beta), ay=a * math.sin(beta), frequency=F, inclination=alpha),
                 Particle(diameter=5e-4, density=2500.0, restitution=0.0, friction=mu), drag=False)


def cycle_velocity(df) -> float:
    """Mean x velocity over whole cycles: from the first impact to the last impact at the same
    plate phase (the orbits compared here are periodic), or to the last impact."""
    imp = df[df.kind == "impact"]
    ph = imp.phase.to_numpy()
    same = np.flatnonzero(np.abs(np.angle(np.exp(1j * (ph - ph[0])))) < 1e-7)
    j = same[-1] if len(same) > 1 else len(imp) - 1
    return float((imp.x.iloc[j] - imp.x.iloc[0]) / (imp.t.iloc[j] - imp.t.iloc[0]))


# ------------------------------------------------------------------ closed forms and regimes

def test_regime_limits_are_the_closed_forms():
    assert T.SINGLE_FLIGHT_LIMIT == pytest.approx(math.sqrt(1 + math.pi ** 2), rel=1e-15)
    r = T.inelastic_conveyor(T.SINGLE_FLIGHT_LIMIT * (1 - 1e-9))
    assert r.regime == T.SINGLE_FLIGHT and r.flight_fraction == pytest.approx(1.0, abs=1e-4)
    assert r.velocity_ratio == pytest.approx(math.pi / T.SINGLE_FLIGHT_LIMIT, rel=1e-4)
    for g in (0.5, 1.0):
        r = T.inelastic_conveyor(g)
        assert r.regime == T.REST and r.velocity_ratio == 0.0 and r.flight_fraction == 0.0
    # the period-1 bouncing orbit: thrown at cos ψ* = π/Γ, n = 1, v/(Aω cos β) = π/Γ
    for g in (3.4, 3.6, 3.7):
        r = T.inelastic_conveyor(g)
        assert r.regime == T.BOUNCING and r.cycle_periods == 1 and r.flights_per_cycle == 1
        assert r.takeoff_phase == pytest.approx(math.acos(math.pi / g), abs=1e-9)
        assert r.velocity_ratio == pytest.approx(math.pi / g, rel=1e-12)
    # period doubling beyond sqrt(4 + π²)
    assert T.inelastic_conveyor(T.PERIOD_ONE_LIMIT + 0.05).cycle_periods == 2


@pytest.mark.parametrize("gamma", [1.01, 1.05, 1.2, 1.5, 2.0, 2.5, 3.0, 3.25])
def test_single_flight_solves_the_flight_equation(gamma):
    r = T.inelastic_conveyor(gamma)
    th0, tau = math.asin(1 / gamma), TWO_PI * r.flight_fraction
    assert r.regime == T.SINGLE_FLIGHT and r.takeoff_phase == pytest.approx(th0, abs=1e-15)
    # Γ [sin θ0 + τ cos θ0 - sin(θ0 + τ)] = τ²/2, the first positive root
    assert gamma * (math.sin(th0) + tau * math.cos(th0) - math.sin(th0 + tau)) == pytest.approx(tau ** 2 / 2, rel=1e-12)
    s = np.linspace(0.01 * tau, 0.99 * tau, 20001)          # (h ~ s³ cos θ0 / 6 near 0: round-off)
    assert (np.sin(th0) + s * np.cos(th0) - s ** 2 / (2 * gamma) - np.sin(th0 + s) > 0).all()
    assert r.velocity_ratio == pytest.approx(math.pi * r.flight_fraction ** 2 / gamma, rel=1e-14)
    assert r.contact_fraction == pytest.approx(1 - r.flight_fraction, rel=1e-12)
    assert math.sin(r.landing_phase) <= 1 / gamma     # lands where the trough pushes (N >= 0)


def test_inclined_trough_factor_and_input_errors():
    h = T.inelastic_conveyor(2.0, math.radians(30))
    up = T.inelastic_conveyor(2.0, math.radians(30), math.radians(5))
    assert up.flight_fraction == h.flight_fraction
    assert up.velocity_ratio == pytest.approx(h.velocity_ratio * (1 - math.tan(math.radians(5)) * math.tan(math.radians(30))),
                                              rel=1e-14)
    for bad in ({"throw_number": float("nan")}, {"throw_number": 2.0, "vibration_angle": 0.0},
                {"throw_number": 2.0, "inclination": math.pi / 2}):
        with pytest.raises(InputError):
            T.inelastic_conveyor(**bad)
    with pytest.raises(InputError, match="N <= 0"):
        T.conveyor_flight(0.1, 2.0)


# ------------------------------------------------------------------ an independent integration

def ivp_conveyor(gamma: float, beta: float, alpha: float, n_periods: int, skip_periods: int = 0) -> float:
    """v/(Aω cos β) of the same idealised model integrated with solve_ivp in units A = ω = 1:
    free flight under (−g sin α, −g cos α) until the gap to the trough closes (event), landing
    with e = 0 and no slip, riding the trough until N = g cos α − sin β sin θ crosses zero
    (event); the mean over the launches after ``skip_periods`` (the transient). Nothing shared
    with theory.py but the model."""
    gn = math.sin(beta) / gamma                    # g cos α in units of Aω²
    gt = gn * math.tan(alpha)                      # g sin α
    cb, sb = math.cos(beta), math.sin(beta)
    t, x_rel, t_end = math.asin(gn / sb), 0.0, math.asin(gn / sb) + TWO_PI * n_periods
    t_start, x_start = None, 0.0

    def flight(s, y, t0, y0, vx0, vy0):
        return [vx0 - gt * (s - t0), vy0 - gn * (s - t0)]

    while t < t_end:
        if t_start is None and t >= math.asin(gn / sb) + TWO_PI * skip_periods:
            t_start, x_start = t, x_rel
        # take-off with the trough's velocity at phase t
        y0 = [cb * math.sin(t), sb * math.sin(t)]
        v0 = [cb * math.cos(t), sb * math.cos(t)]

        def rhs(s, z):
            return [z[2], z[3], -gt, -gn]

        def gap(s, z):
            return z[1] - sb * math.sin(s)
        gap.terminal, gap.direction = True, -1
        # the gap grows from zero as s³: start the event watch after a tiny lead
        lead = 1e-3
        z0 = [y0[0] + v0[0] * lead - gt * lead ** 2 / 2, y0[1] + v0[1] * lead - gn * lead ** 2 / 2,
              v0[0] - gt * lead, v0[1] - gn * lead]
        sol = solve_ivp(rhs, (t + lead, t + 50.0), z0, events=gap, rtol=1e-12, atol=1e-13, max_step=0.05)
        t1 = sol.t_events[0][0]
        z1 = sol.y_events[0][0]
        x_rel += z1[0] - cb * math.sin(t1) - (y0[0] - cb * math.sin(t))
        # landing: N/m = g cos α − sin β sin θ >= 0 rides until it crosses zero, else thrown again
        if gn - sb * math.sin(t1) >= 0.0:
            k = math.ceil((t1 - math.asin(gn / sb)) / TWO_PI)
            t = math.asin(gn / sb) + TWO_PI * k
        else:
            t = t1
    return (x_rel - x_start) / (t - t_start) / cb


@pytest.mark.parametrize("gamma,beta,alpha", [(1.2, 45, 0), (2.0, 30, 0), (3.0, 60, 0), (2.0, 45, 8),
                                              (2.5, 30, -10), (3.5, 45, 0), (4.6, 45, 0), (7.0, 45, 0)])
def test_theory_matches_an_independent_integration(gamma, beta, alpha):
    b, a = math.radians(beta), math.radians(alpha)
    th = T.inelastic_conveyor(gamma, b, a)
    # a bouncing orbit is reached from the first take-off after a transient (its launch phase
    # converges geometrically, multiplier 1 - sqrt(Γ² - π²) = -0.30 at Γ = 3.5): skipped
    skip = 30 if th.regime == T.BOUNCING else 0
    v = ivp_conveyor(gamma, b, a, skip + 12, skip)
    # measured agreement 1e-14 (1e-11 on the bouncing orbit; the flights are polynomials: RK45 is exact on them up
    # to round-off; the events are found to ~1e-15 rad)
    assert v == pytest.approx(th.velocity_ratio, rel=1e-10)


# ------------------------------------------------------------------ the exact reference

@pytest.mark.parametrize("gamma,beta_deg,alpha_deg", [(1.05, 45, 0), (1.2, 45, 0), (2.0, 30, 0), (2.0, 45, 6),
                                                      (3.25, 45, 0), (3.5, 45, 0), (4.6, 45, 0), (11.05, 45, 0),
                                                      (2.5, 60, -10)])
def test_reference_converges_to_the_theory_as_mu_grows(gamma, beta_deg, alpha_deg):
    b, a = math.radians(beta_deg), math.radians(alpha_deg)
    th = T.inelastic_conveyor(gamma, b, a)
    amp = math.hypot(*(lambda s: (s.plate.ax, s.plate.ay))(trough(gamma, b, a)))
    errs = {}
    for mu in (1e2, 1e3):
        df = simulate(trough(gamma, b, a, mu), backend="reference", n_bounces=600, seed=1)
        errs[mu] = cycle_velocity(df) / (amp * W * math.cos(b)) / th.velocity_ratio - 1.0
    # measured: |error| = C(Γ)/μ with C = 2.3 (Γ = 1.05), 0.6 (1.2), 0.12 (2), 0.006 (7): the
    # slip just before take-off, where μN falls below the trough's tangential pull
    assert abs(errs[1e3]) <= 3.0 / 1e3
    if abs(errs[1e2]) > 1e-6:   # the bouncing orbit never slips (no ride): exact at any μ here
        assert 7.0 < errs[1e2] / errs[1e3] < 14.0
    else:
        assert abs(errs[1e3]) < 1e-9
