"""The reference kernel's segments (bullet_salt.backends.reference.segments) one by one: each
transition of the event state machine against analytic cases."""
import math

import numpy as np
import pytest

from bullet_salt import Plate, Scene, Particle
from bullet_salt.backends.reference import AY, ULOCK, W, params_vector
from bullet_salt.backends.reference.chatter import ORDER, SUMMED, collapse, summable
from bullet_salt.backends.reference.contact import FOUND, NONE_BEFORE
from bullet_salt.backends.reference.records import END_REST, END_TIME, GO_ON
from bullet_salt.backends.reference.segments import (FLY, FLY_FREE, RIDE,
                                                     after_impact, flight, release_time, slide,
                                                     slide_sphere, stick, stick_margins)

from conftest import still_scene

G = 9.81
INF = math.inf


def _work():
    return np.empty(ORDER + 1), np.empty(ORDER + 1), np.empty(ORDER + 1)


def _after(P, th, vy1, vy2, nval, e=0.5):
    """after_impact of a mass point at rest tangentially on the plate (vx2 = vsx = 0), and the
    chatter sum the kernel runs when a sequence starts: (after, u0, keff, summable, collapse's
    (status, duration) or None)."""
    ay, w = P[AY], P[W]
    vsy = ay * w * math.cos(th)
    after, u0, keff = after_impact(P, False, 0.0, vsy + vy1, vsy + vy2, vsy, e, nval)
    if u0 <= 0.0:
        return after, u0, keff, False, None
    ok = summable(P, keff, th, u0, nval)
    res = collapse(P, keff, th, u0, 0.0, 0.0, np.uint64(1), INF, *_work()) if ok else None
    return after, u0, keff, ok, None if res is None else res[:2]


def test_after_impact_classifies_every_rebound(paper_scenes):
    sc = paper_scenes["A"].replace(**{"particle.restitution": 0.5})
    P = params_vector(sc)
    p = sc.plate
    w, ay, k = p.omega, p.ay, sc.kdrag
    lock = P[ULOCK]

    def normal(th):
        return sc.gravity - ay * w * w * math.sin(th) + k * ay * w * math.cos(th)

    push = 1.5 * math.pi                            # plate at its bottom: N = g + ay ω² > 0
    assert normal(push) > 0.0
    # above the lock speed: a flight, no sequence
    after, u0 = _after(P, push, -0.2, 0.1, normal(push))[:2]
    assert (after, u0) == (FLY, 0.0)
    # below it while the plate pushes: a sequence of rebound speed e |v_in| starts, at the
    # Stokes rate, and is summed to its accumulation point
    u = 0.01 * lock
    after, u0, keff, ok, (status, s_c) = _after(P, push, -u / 0.5, u, normal(push))
    assert (after, ok, status) == (RIDE, True, SUMMED)
    assert u0 == pytest.approx(u, rel=1e-12) and keff == k
    t0 = 2.0 * u / ((1.0 - 0.5) * normal(push))     # the geometric sum's leading order
    assert s_c == pytest.approx(t0, rel=1e-3)
    # a zero rebound: contact at the impact itself, no sequence
    assert _after(P, push, 0.0, 0.0, normal(push))[:2] == (RIDE, 0.0)
    # below the lock speed while N <= 0 (the plate's top, decelerating): a free start
    top = 0.5 * math.pi
    assert normal(top) < 0.0
    assert _after(P, top, -u / 0.5, u, normal(top))[:2] == (FLY_FREE, 0.0)
    # just before the release N is small: the "sequence" would outlast N's 1 % change, it is a
    # real hop, not summable (the kernel flies it on explicitly)
    th_rel = push + w * release_time(P, push)
    th = th_rel - 1e-6
    assert 0.0 < normal(th) < 1e-3 * sc.gravity
    after, u0, _keff, ok, res = _after(P, th, -0.1 * lock / 0.5, 0.1 * lock, normal(th))
    assert (after, ok, res) == (RIDE, False, None) and u0 > 0.0


def test_release_time_is_the_zero_of_the_normal_force():
    sc = Scene(Plate(35e-6, 35e-6, 280.0), Particle(500e-6, 2500.0, 0.5, 0.1), drag=False)
    P = params_vector(sc)
    w, ay = sc.plate.omega, sc.plate.ay
    th_rel = math.asin(G / (ay * w * w))           # g = ay ω² sin θ, falling: cos θ > 0
    assert release_time(P, 0.0) == pytest.approx(th_rel / w, rel=1e-12)
    assert release_time(P, th_rel + 1e-3) == 0.0     # N < 0 already: released at once
    weak = params_vector(sc.replace(**{"plate.ay": 0.5 * G / w ** 2}))
    assert release_time(weak, 0.3) == INF           # Γ = 0.5: the plate always pushes


def test_flight_drop_onto_a_still_plate():
    P = params_vector(still_scene(drag=False))
    h = 1e-3
    status, s, x, y, vx, vy, cmax = flight(P, 0.0, 0.0, h, 0.0, 0.0, 0.0, INF, -INF)
    assert status == FOUND
    assert s == pytest.approx(math.sqrt(2 * h / G), rel=1e-12)
    assert vy == pytest.approx(-math.sqrt(2 * G * h), rel=1e-12)
    assert abs(y) < 1e-15 and x == 0.0 and vx == 0.0
    status, s, *_ = flight(P, 0.0, 0.0, h, 0.0, 0.0, 0.0, 1e-3, -INF)
    assert (status, s) == (NONE_BEFORE, 1e-3)
    # a rising flight: its apex is the highest y
    status, s, x, y, vx, vy, cmax = flight(P, 0.0, 0.0, 0.0, 0.0, 0.5, 1e-9, INF, -INF)
    assert cmax == pytest.approx(0.5 ** 2 / (2 * G), rel=1e-12)
    assert s == pytest.approx(1.0 / G, rel=1e-12)


def test_stick_on_a_weak_plate_rests_or_runs_to_t_end():
    # Γ = 0.5, and μ N >= μ (g - ay ω²) = 4.9 m/s² > ax ω² = 3.1 m/s²: it never slips
    sc = Scene(Plate(1e-6, 0.5 * G / (2 * math.pi * 280.0) ** 2, 280.0),
               Particle(500e-6, 2500.0, 0.5, 1.0), drag=False)
    P = params_vector(sc)
    c_p, c_m = stick_margins(P)
    w, ax = sc.plate.omega, sc.plate.ax
    s_rel = release_time(P, 0.2)
    assert s_rel == INF
    res = stick(P, c_p, c_m, 7, 0.2, 0.0, ax * w * math.cos(0.2), 0.0, -INF, 1.0, 0, s_rel, INF)
    assert res[0] == END_REST
    s_max = 2.5 / 280.0                              # two and a half periods
    end, cyc, th, x, vx = stick(P, c_p, c_m, 7, 0.2, 0.0, 0.0, 0.0, -INF, 1.0, 0, s_rel, s_max)[:5]
    assert end == END_TIME and cyc == 9
    assert th == pytest.approx(0.2 + math.pi, rel=1e-12)
    assert x == pytest.approx(ax * (math.sin(th) - math.sin(0.2)), abs=1e-18)
    assert vx == pytest.approx(ax * w * math.cos(th), rel=1e-12)


def test_slide_on_a_still_plate_stops_under_coulomb_friction():
    mu, v0 = 0.3, 0.02
    P = params_vector(still_scene(mu=mu, drag=False))
    (end, cyc, th, x, vx, wr, cmax, stuck, sigma, released, nzero, capped,
     forced) = slide(P, 0, 0.0, 0.0, v0, 0.0, -INF, 1.0, 0, INF, INF)
    s = v0 / (mu * G)
    assert end == GO_ON and stuck and not released and (capped, forced) == (0, 0)
    assert th == pytest.approx(2 * math.pi * 280.0 * s % (2 * math.pi), rel=1e-9)
    assert x == pytest.approx(v0 ** 2 / (2 * mu * G), rel=1e-9)
    assert vx == 0.0                                  # the plate's v_sx: stuck


def test_sliding_sphere_on_a_still_plate_rolls_at_five_sevenths():
    """The classic: a solid sphere launched without spin slides until v = 5/7 v0, then rolls."""
    mu, v0 = 0.3, 0.02
    P = params_vector(still_scene(mu=mu, drag=False), None, 0.4)
    (end, cyc, th, x, vx, wr, cmax, rolling, sigma, released, nzero, capped,
     forced) = slide_sphere(P, 0, 0.0, 0.0, v0, 0.0, -INF, 1.0, 0, INF, INF)
    assert end == GO_ON and rolling and not released
    assert vx == pytest.approx(5.0 / 7.0 * v0, rel=1e-9)
    assert wr == pytest.approx(vx, rel=1e-12)         # ω r = v_x: the contact point at rest
    s = 2.0 * v0 / (7.0 * mu * G)                     # u = v - ω r falls at μ g (1 + 5/2)
    assert th == pytest.approx(2 * math.pi * 280.0 * s % (2 * math.pi), rel=1e-9)
