"""recurrence.recurrence: exact recurrences of the reference (periods.find_periods) and their kick test (docs/recurrence.md).

Verdicts on a robust periodic scene (paper C), fragile periodic scenes (the issue's sweep
points and paper A's long run) and a chaotic stretch (paper A before any release); periods
are checked against an independent count: the gaps between release rows of the table.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from bullet_salt.simulate import simulate
from bullet_salt.periods import find_periods
from bullet_salt.recurrence import Recurrence, recurrence
from bullet_salt.studies.sweep import recurrence_row


#: particle A of models/paper.toml when issue 11 was measured (the "flight" fit; issue 16 refitted
#: A under "landing"): the issue's scenes are defined with it, so it is pinned here
ISSUE_A = {"particle.density": 516.0168, "particle.restitution": 0.8761, "particle.friction": 0.1012}


def issue_a(paper_scenes):
    return paper_scenes["A"].replace(**ISSUE_A)


def release_gaps(df, scene):
    """(events, plate cycles) between consecutive releases: the independent count."""
    rel = df[df["kind"] == "release"]
    return np.diff(rel["bounce"].to_numpy()), np.diff(rel["t"].to_numpy()) * scene.plate.frequency


def test_paper_c_orbit_is_periodic_and_robust(paper_scenes):
    sc = paper_scenes["C"]
    df = simulate(sc, n_bounces=400, seed=0)
    r = recurrence(df)
    assert isinstance(r, Recurrence) and len(r.particles) == 1
    q = r.particles[0]
    ev, cyc = release_gaps(df, sc)
    assert (ev == 13).all() and np.allclose(cyc, 13, atol=1e-9)
    assert q.periodic and q.period_events == 13 and q.period_cycles == 13 and q.period_releases == 1
    assert q.robust is True and [k.kick for k in q.kicks] == [1e-12, 1e-9]
    assert all(k.same and k.return_deviation < 1e-9 for k in q.kicks)
    assert q.n_repeats >= 2 and q.max_mismatch < 1e-9 and q.anchor == "release"
    assert (r.periodic, r.period_events, r.period_cycles, r.robust) == (True, 13, 13, True)
    # the issue's claim: kicks up to 1e-6 return to it (within two periods)
    assert recurrence(df, kicks=(1e-6,)).robust is True


@pytest.mark.parametrize("name, changes, n_bounces, releases_per_period", [
    ("e=0.6, D=232 um", {"particle.restitution": 0.6, "particle.diameter": 232e-6}, 1200, 1),
    ("e=0.75, D=300 um", {"particle.restitution": 0.75, "particle.diameter": 300e-6}, 6500, 1),
    ("paper A, long run", {}, 20000, 1),
])
def test_fragile_recurrences(paper_scenes, name, changes, n_bounces, releases_per_period):
    """Exact repeats that a relative kick of 1e-12 of the post-release v_y already breaks."""
    sc = issue_a(paper_scenes).replace(**changes) if changes else issue_a(paper_scenes)
    df = simulate(sc, n_bounces=n_bounces, seed=0)
    q = recurrence(df).particles[0]
    assert q.periodic, name
    ev, cyc = release_gaps(df, sc)
    # independent count: the last releases_per_period gaps sum to the period
    k = releases_per_period
    assert q.period_events == ev[-k:].sum() == ev[-2 * k:-k].sum()
    assert q.period_cycles == round(cyc[-k:].sum()) and abs(cyc[-k:].sum() - q.period_cycles) < 1e-6
    assert q.period_releases == k
    assert q.robust is False and not any(r.same for r in q.kicks)
    if changes.get("particle.diameter") == 232e-6:          # the issue's numbers
        assert (q.period_events, q.period_cycles) == (307, 1462)
    if changes.get("particle.diameter") == 300e-6:
        # one release per period since the exact chatter collapse (before it, the lock rule's
        # friction error gave a 3840 + 8581-cycle orbit: docs/recurrence.md)
        assert (q.period_events, q.period_cycles) == (1324, 8581)


def test_chaotic_stretch_of_paper_a_is_not_periodic(paper_scenes):
    df = simulate(issue_a(paper_scenes), n_bounces=1500, n_particles=3, seed=0)
    r = recurrence(df)
    assert not r.periodic and r.robust is None and r.period_events is None and r.n_periodic == 0
    for q in r.particles[1:]:                       # particles 1, 2: no release in the table
        assert q.n_releases == 0 and not q.periodic and q.robust is None
        # independent: no impact phase recurs (a period would repeat phases exactly)
        ph = np.sort(df[(df.particle == q.particle) & (df.kind == "impact")]["phase"].to_numpy())
        assert np.diff(ph).min() > 1e-9 * 2 * math.pi


def test_several_particles_aggregate(paper_scenes):
    df = simulate(paper_scenes["C"], n_bounces=200, n_particles=3, seed=1)
    r = recurrence(df)
    assert r.n_particles == 3 and r.n_periodic == 3 and r.n_fragile == 0 and r.robust is True
    assert [q.particle for q in r.particles] == [0, 1, 2]
    assert r.n_release_states == 1              # every release is the same bit-identical state
    assert recurrence(df, kicks=()).robust is None
    # the detection alone (the analysis layer, no re-run) finds the same periods, untested
    bare, rec = find_periods(df), recurrence(df, kicks=())
    assert bare.robust is None and "detection only" in bare.particles[0].robust_note
    assert replace(bare, particles=(), robust_note="") == replace(rec, particles=(), robust_note="")
    assert [replace(q, robust_note="") for q in bare.particles] == [replace(q, robust_note="") for q in rec.particles]
    d = r.to_dict()
    assert d["periodic"] and len(d["particles"]) == 3 and d["particles"][0]["kicks"][0]["same"]
    row = recurrence_row(df, df.attrs)
    assert row["periodic"] and row["period_cycles"] == 13 and row["robust"] is True
    assert row["knife_edge"] == 0.0 and row["n_periodic"] == 3


def test_pybullet_table_periodic_but_not_kicked(paper_scenes):
    """Detection works on any backend's table; kicks need the reference, so robust is None."""
    sc = paper_scenes["C"]
    df = simulate(sc, backend="bullet", n_bounces=250, seed=0, dt=1e-5, stepping="event")
    q = recurrence(df).particles[0]
    ev, cyc = release_gaps(df, sc)
    assert q.periodic and q.period_events == ev[-1] and q.period_cycles == round(cyc[-1])
    assert q.robust is None and "bullet" in q.robust_note and q.kicks == ()


def test_arguments_are_checked(paper_scenes):
    df = simulate(paper_scenes["C"], n_bounces=30, seed=0)
    for kw in ({"tol": -1.0}, {"kicks": (0.0,)}, {"min_repeats": 1}, {"kick_tol": 0.0}):
        with pytest.raises(ValueError):
            recurrence(df, **kw)


@pytest.mark.parametrize("scene, changes, n_bounces, n_particles, periodic", [
    ("C", {}, 400, 2, True),                 # robust period of 13 events
    ("A", ISSUE_A, 20000, 1, True),          # fragile period (paper A's long run)
    ("A", ISSUE_A, 1500, 3, False),          # chaotic stretch
])
def test_recurrence_of_raw_rows_equals_the_tables(paper_scenes, scene, changes, n_bounces, n_particles,
                                                  periodic):
    """A streamed task's flags come from its raw tail rows (recurrence_of_rows): the same
    records as recurrence() of the tail table, particle by particle, on periodic and chaotic
    runs; a second call reuses the kick verdicts and gives the same record."""
    from bullet_salt.recurrence import _KICK_CACHE, recurrence_of_rows
    from bullet_salt.stream import partial_statistics
    sc = paper_scenes[scene].replace(**changes)
    part = partial_statistics(sc, n_bounces=n_bounces, n_particles=n_particles, seed=0, keep_tail=True)
    attrs = part.result()["run"]["attrs"]
    _KICK_CACHE.clear()
    table = recurrence(part.tail_table())
    _KICK_CACHE.clear()                       # the rows' own kicks, not the table's cached ones
    fast = recurrence_of_rows(part.tails, attrs)
    assert fast == table and fast.periodic is periodic
    n_cached = len(_KICK_CACHE)
    assert recurrence_of_rows(part.tails, attrs) == fast and len(_KICK_CACHE) == n_cached
    assert recurrence_row(part.tails, attrs) == recurrence_row(part.tail_table(), attrs)
    if periodic:
        assert all(q.kicks for q in fast.particles if q.periodic)


def test_streamed_flags_find_a_period_longer_than_the_tail(paper_scenes):
    """Paper A at e = 0.9 (1e5 events from rest) ends on a fragile orbit of 12 218 events, longer
    than half the streamed tail (TAIL_ROWS = 20 000): the release rows kept by the sink find it,
    with the event table's flags, and their event numbers are the table's."""
    from bullet_salt.recurrence import _KICK_CACHE
    from bullet_salt.stream import TAIL_ROWS, partial_statistics
    sc = paper_scenes["A"].replace(**{"particle.restitution": 0.9})
    df = simulate(sc, n_bounces=100000, seed=0, skip=0)
    attrs = df.attrs
    table_row = recurrence_row(df, attrs)
    assert (table_row["periodic"], table_row["period_events"], table_row["robust"]) == (True, 12218, False)
    assert table_row["period_events"] > TAIL_ROWS // 2
    part = partial_statistics(sc, n_bounces=100000, seed=0, skip=0, keep_tail=True)
    pattrs = part.result()["run"]["attrs"]
    assert recurrence_row(part.tails, pattrs)["periodic"] is False          # the tail alone misses it
    _KICK_CACHE.clear()
    assert recurrence_row(part.tails, pattrs, part.releases) == table_row
    rel = part.releases[0]
    assert rel[:, 13].astype(int).tolist() == df.loc[df["kind"] == "release", "bounce"].tolist()[-len(rel):]


def test_release_path_kicks_a_robust_orbit(paper_scenes):
    """A period found from repeating release states is kicked against an unkicked re-run: paper
    C's 13-event orbit (tails cut to 20 rows, too short for the row search) is robust there
    too, with the table's period, cycles and verdicts; without kicks it is not tested."""
    from bullet_salt.recurrence import _KICK_CACHE, recurrence_of_rows
    from bullet_salt.stream import partial_statistics
    part = partial_statistics(paper_scenes["C"], n_bounces=400, seed=0, keep_tail=True)
    attrs = part.result()["run"]["attrs"]
    short = {k: v[-20:] for k, v in part.tails.items()}
    assert not recurrence_of_rows(short, attrs).periodic
    _KICK_CACHE.clear()
    q = recurrence_of_rows(short, attrs, releases=part.releases).particles[0]
    full = recurrence(part.tail_table()).particles[0]
    assert (q.periodic, q.period_events, q.period_cycles, q.robust) == (True, 13, 13, True)
    assert (full.period_events, full.period_cycles, full.robust) == (13, 13, True)
    assert [k.same for k in q.kicks] == [True, True] and all(k.return_deviation < 1e-9 for k in q.kicks)
    assert q.max_mismatch == 0.0 and q.anchor == "release" and q.period_releases == 1
    assert recurrence_of_rows(short, attrs, kicks=(), releases=part.releases).robust is None


def test_lock_velocity_check_in_the_verdicts(paper_scenes):
    """The tolerance check re-runs the period with lock_velocity × 0.1 and × 10: paper C's orbit
    survives it (releases and impacts above the chatter within 1e-9 of their scales, the
    chatter rows below the larger tolerance excluded since one run records them and the other
    sums them); e 0.6 / D 232 µm is fragile to kicks of 1e-12 yet survives the tolerance
    change; lock_factors=() does not test it."""
    df = simulate(paper_scenes["C"], n_bounces=400, seed=0)
    r = recurrence(df)
    q = r.particles[0]
    assert q.lock_robust is True and r.lock_robust is True and r.n_lock_fragile == 0
    assert [c.lock_factor for c in q.lock_checks] == [0.1, 10.0]
    lock = df.attrs["solver"]["lock_velocity"]
    assert [c.lock_velocity for c in q.lock_checks] == [0.1 * lock, 10.0 * lock]
    # (the largest difference is the round-off of the table's absolute x in a release's distance)
    assert all(c.same and c.max_deviation < 1e-9 and c.n_events > 0 for c in q.lock_checks)
    assert q.to_dict()["lock_checks"][0]["lock_factor"] == 0.1
    assert recurrence(df, lock_factors=()).lock_robust is None
    sc = issue_a(paper_scenes).replace(**{"particle.restitution": 0.6, "particle.diameter": 232e-6})
    q = recurrence(simulate(sc, n_bounces=1200, seed=0)).particles[0]
    assert q.robust is False and q.lock_robust is True
    with pytest.raises(ValueError):
        recurrence(df, lock_factors=(0.0,))
