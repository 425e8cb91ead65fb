"""The reference's exact collapse of a chatter sequence (bullet_salt.backends.reference.chatter).

Against an independent 120-digit explicit simulation of the same sequence (tests/chatter_mp.py):
the explicit state approaches the limit as its stopping threshold falls, and the collapse equals
that limit to round-off. Then whole runs: the long-run orbit no longer depends on
``lock_velocity``.
"""
import math

import numpy as np
import pytest

from bullet_salt import simulate
from bullet_salt.backends.reference.chatter import NOT_SUMMABLE, ORDER, SUMMED, collapse, summable
from bullet_salt.backends.reference import params_vector

from chatter_mp import explicit_chatter
from conftest import ROOT

EPS = 2.0 ** -52


def _scene(paper_scenes, name, **changes):
    return paper_scenes[name].replace(**changes) if changes else paper_scenes[name]


def _normal(sc, th, k):
    p = sc.plate
    gn = sc.gravity * math.cos(p.inclination)
    return gn - p.ay * p.omega ** 2 * math.sin(th) + k * p.ay * p.omega * math.cos(th)


def _tangential(sc, th, k):
    p = sc.plate
    gx = -sc.gravity * math.sin(p.inclination)
    tx = th + p.phase_x
    return -p.ax * p.omega ** 2 * math.sin(tx) + k * p.ax * p.omega * math.cos(tx) - gx


CASES = {
    # name: (particle, scene changes, inertia factor)
    "C": ("C", {}, math.inf),
    "e0.5": ("A", {"particle.restitution": 0.5, "particle.friction": 0.12,
                   "particle.diameter": 200e-6}, math.inf),
    "A_e0.9": ("A", {"particle.restitution": 0.9}, math.inf),
    "B_nodrag": ("B", {"drag": False}, math.inf),
    "inclined": ("A", {"plate.inclination": math.radians(5.0), "particle.restitution": 0.4}, math.inf),
    "phase_x": ("C", {"plate.phase_x": 0.7}, math.inf),
    "rolling": ("C", {}, 0.4),
}


#: (plate phase θ0, slip after the first impact): a slip that friction cannot stop, one it
#: stops early, a tiny and a zero slip (then the plate's forcing decides), one stopped late
STARTS = [(3.5, 0.01), (4.7, -0.003), (5.5, 1e-9), (6.2, 0.0), (3.3, 2e-7)]
PLAN = [(c, st) for c in ("C", "e0.5") for st in STARTS] + [
    (c, STARTS[i]) for c in ("A_e0.9", "B_nodrag", "inclined", "phase_x", "rolling") for i in (0, 2, 4)]


@pytest.mark.parametrize("case, start", PLAN, ids=[f"{c}-{t}-{w}" for c, (t, w) in PLAN])
def test_collapse_is_the_limit_of_explicit_chatter(paper_scenes, case, start):
    th0, slip = start
    name, changes, c = CASES[case]
    sc = _scene(paper_scenes, name, **changes)
    P = params_vector(sc, None, c)
    p, part = sc.plate, sc.particle
    k, aw = sc.kdrag, p.speed_amplitude
    q = 0.0 if math.isinf(c) else 1.0 / c
    kr = 4.0 / 3.0 * q * k
    u0 = 1e-6 * aw
    n0 = _normal(sc, th0, k)
    wr0 = 0.3 * slip
    assert summable(P, k, th0, u0, n0)
    work = [np.empty(ORDER + 1) for _ in range(3)]
    status, s, xr, w, wr, hops = collapse(P, k, th0, u0, slip, wr0, np.uint64(0), math.inf, *work)
    assert status == SUMMED
    stops = (1e-4, 1e-8, 1e-12, 1e-16)
    ex = explicit_chatter(g=sc.gravity * math.cos(p.inclination), k=k, ax=p.ax, ay=p.ay,
                          omega=p.omega, e=part.restitution, mu=part.friction, th0=th0, u0=u0,
                          w0=slip, phx=p.phase_x, gx=-sc.gravity * math.sin(p.inclination),
                          q=q, kr=kr, wr0=wr0, stops=stops)
    e = part.restitution
    t0 = 2 * u0 / ((1 - e) * n0)
    # the scale of the slip's changes over the sequence: friction of every impact, forcing
    w_scale = abs(slip) + part.friction * (1 + e) * u0 / (1 - e) + abs(_tangential(sc, th0, k)) * t0
    # x moves by xr + Δx_s over the sequence, in one addition: its scale is the displacement
    x_scale = (w_scale + p.ax * p.omega) * t0
    errs = []
    for stop, se, xe, we, wre, _n in ex:
        errs.append((abs(float(se) - s) / s, abs(float(we) - w) / w_scale,
                     abs(float(xe) - xr) / x_scale, abs(float(wre) - wr) / w_scale))
    # the explicit state approaches the collapse as its threshold falls (until round-off) ...
    for a, b in zip(errs, errs[1:]):
        for ea, eb in zip(a, b):
            assert eb <= max(ea, 8 * EPS), errs
    assert errs[0][0] > 1e-8           # (the threshold 1e-4 u0 is still visibly short of it)
    # ... and the collapse equals the 120-digit limit to round-off
    for err in errs[-1]:
        assert err <= 8 * EPS, errs[-1]


def test_not_summable_where_the_normal_force_vanishes(paper_scenes):
    """Near a release (N -> 0) the sequence's duration 2u/((1-e)N/m) grows without bound: it is
    a real hop, simulated explicitly."""
    sc = paper_scenes["C"]
    P = params_vector(sc)
    k = sc.kdrag
    u0 = 1e-6 * sc.plate.speed_amplitude
    from bullet_salt.physics import release_phases
    fall, _rise = release_phases(sc.gravity, k, sc.plate.ay, sc.plate.omega)
    for dth, want in ((-0.3, True), (-1e-3, False), (-1e-6, False)):
        th = fall + dth
        assert summable(P, k, th, u0, _normal(sc, th, k)) is want
    # and the collapse itself refuses a sequence that runs into N = 0
    th = fall - 2e-3
    work = [np.empty(ORDER + 1) for _ in range(3)]
    assert collapse(P, k, th, 3e-3 * u0 * 1e3, 0.0, 0.0, np.uint64(0), math.inf, *work)[0] == NOT_SUMMABLE


LOCKS = (1e-5, 1e-6, 1e-7, 1e-8)


@pytest.mark.parametrize("case", ["e0.5", "C"])
def test_periodic_orbit_does_not_depend_on_the_lock_velocity(paper_scenes, case):
    """The issue's scene (e 0.5, μ 0.12, D 200 µm) and paper C from one start: the release rows
    of the periodic orbit agree to 1e-12 m/s over three decades of lock_velocity (before the
    exact collapse they moved by ~0.2 × the lock velocity: 1.3e-7 m/s between 1e-5 and 1e-6 Aω)."""
    name, changes, _c = CASES[case]
    sc = _scene(paper_scenes, name, **changes)
    aw = sc.plate.speed_amplitude
    start = {"t": [0.0], "x": [0.0], "y": [sc.plate.ay + 1e-4], "vx": [0.0], "vy": [0.0]}
    tails = []
    for f in LOCKS:
        df = simulate(sc, n_bounces=None, t_end=8.0, initial_state=start, lock_velocity=f * aw)
        assert df.attrs["chatter"]["summed"] > 0
        rel = df[(df.kind == "release") & (df.t > 4.0)]
        tails.append(rel[["phase", "vx_out"]].to_numpy())
    for other in tails[1:]:
        assert len(other) == len(tails[0])
        assert np.abs(other[:, 1] - tails[0][:, 1]).max() < 1e-12
        assert np.abs(other[:, 0] - tails[0][:, 0]).max() < 1e-9


def test_tables_change_only_after_the_first_summed_sequence(paper_scenes):
    """tests/data/reference_precollapse_skip0.npz was written by the reference before the exact
    collapse (commit 6ceb2d0; the baseline cases of tests/test_rotation.py from their first
    event, and C with e = 0). Rows up to and including each particle's first lock impact are
    bit-identical; a particle that never locks, or locks with e = 0 (no sequence to sum), is
    bit-identical throughout."""
    base = np.load(ROOT / "tests" / "data" / "reference_precollapse_skip0.npz")
    provisional = {"A": (500e-6, 2500.0, 0.9, 0.1), "B": (50e-6, 2500.0, 0.57, 0.1),
                   "C": (150e-6, 1000.0, 0.2, 0.125)}
    cases = {p: paper_scenes[p].replace(**dict(zip(
        ("particle.diameter", "particle.density", "particle.restitution", "particle.friction"), v)))
        for p, v in provisional.items()}
    cases["C_slide"] = cases["C"].replace(**{"particle.friction": 0.03, "plate.ax": 60e-6})
    cases["B_nodrag"] = cases["B"].replace(drag=False)
    cases["C_e0"] = cases["C"].replace(**{"particle.restitution": 0.0})
    cols = ("t", "phase", "x", "y", "vx_in", "vy_in", "vx_out", "vy_out", "vsx", "vsy", "height")
    whole = 0
    for name, sc in cases.items():
        df = simulate(sc, n_bounces=150, n_particles=2, seed=3, skip=0)
        summed = df.attrs["chatter"]["summed"]
        for p in (0, 1):
            m = df.particle.to_numpy() == p
            mb = base[f"{name}.particle"] == p
            locks = np.flatnonzero(df.contact.to_numpy()[m])
            n = len(df[m]) if (len(locks) == 0 or summed == 0) else locks[0] + 1
            whole += n == len(df[m])
            for c in cols:
                got, want = df[c].to_numpy()[m][:n], base[f"{name}.{c}"][mb][:n]
                if c == "height" and n < len(df[m]):
                    got, want = got[:-1], want[:-1]   # the lock row's height ends after the sequence
                assert np.array_equal(got, want, equal_nan=True), (name, p, c)
        if name in ("A", "C_e0"):
            assert summed == 0
    assert whole >= 4       # A and C_e0: both particles bit-identical to the end
