"""Statistics on hand-made event tables with known answers."""
import json
import math

import numpy as np
import pandas as pd
import pytest

from bullet_salt import stats, theory
from bullet_salt.events import build_table, check_table

FIELDS = ("particle", "kind_code", "t", "phase", "x", "y", "vx_in", "vy_in", "vx_out", "vy_out",
          "vsx", "vsy", "contact", "height")


def table(rows, attrs=None):
    """Event table from dict rows (missing fields default to 0 / False); checked against the schema."""
    data = {k: np.array([r.get(k, 0) for r in rows]) for k in FIELDS}
    data["contact"] = data["contact"].astype(bool)
    df = build_table(data, attrs or {})
    check_table(df)
    return df


def ev(p, t, x, y=0.0, height=None, kind=0, contact=False, **kw):
    return {"particle": p, "kind_code": kind, "t": t, "x": x, "y": y, "contact": contact,
            "height": y if height is None else height, **kw}


def hand_table():
    """One particle: resolved flight, chatter flight, contact interval, release, backward flight.

    row 0 impact -> 10 ms flight, +1 mm, 1 mm high           (resolved, forward)
    row 1 impact -> 0.1 ms flight, 0 mm, 1 µm high           (chatter: unresolved)
    row 2 impact -> contact interval (inelastic collapse) until row 3
    row 3 release -> 8 ms flight, -0.5 mm, 0.5 mm high        (resolved, backward)
    row 4 impact, last row (NaN flight columns)
    """
    return table([
        ev(0, 0.000, 0.0, height=1e-3, vx_out=0.04, vy_in=-0.20, vsy=-0.01, phase=0.0),
        ev(0, 0.010, 1e-3, height=1e-6, vx_out=0.02, vy_in=-0.10, vsy=0.02, phase=1.0),
        ev(0, 0.0101, 1e-3, contact=True, vx_out=0.01, vy_in=-0.01, vsy=-0.03, phase=2.0),
        ev(0, 0.012, 1.2e-3, kind=1, height=0.5e-3, vx_out=-0.03, vy_in=0.05, vsy=0.05, phase=3.0),
        ev(0, 0.020, 0.7e-3, vy_in=-0.15, vsy=-0.02, phase=4.0),
    ])


def test_selection_and_known_values():
    df = hand_table()
    res = stats.Resolution()
    assert stats.flight_mask(df).tolist() == [True, True, False, True, False]
    assert stats.resolved_mask(df, res).tolist() == [True, False, False, True, False]
    # impacts ending a resolved flight: rows 1 (after row 0) and 4 (after row 3)
    assert stats.impact_mask(df, res, True).tolist() == [False, True, False, False, True]
    assert stats.impact_mask(df, res, False).tolist() == [True, True, True, False, True]
    v = stats.quantity_values(df, res, True)
    assert v["height"].tolist() == [1e-3, 0.5e-3]
    assert v["distance"] == pytest.approx([1e-3, -0.5e-3])
    assert v["mean_vx"] == pytest.approx([0.1, -0.0625])
    assert v["rebound_vx"].tolist() == [0.04, -0.03]
    assert v["incident_vy"].tolist() == [0.10, 0.15]
    assert v["phase"] == pytest.approx(np.mod(np.array([1.0, 4.0]) + math.pi, 2 * math.pi))
    a = stats.quantity_values(df, res, False)
    assert len(a["height"]) == 3 and a["incident_vy"].tolist() == [0.20, 0.10, 0.01, 0.15]


def test_bounce_statistics_both_subsets_and_ratios():
    st = stats.bounce_statistics(hand_table())
    r, a = st["resolved"], st["all"]
    assert r["height"]["median"] == pytest.approx(0.75e-3)
    assert r["height"]["min"] == 0.5e-3 and r["height"]["max"] == 1e-3
    assert a["height"]["median"] == pytest.approx(0.5e-3)
    assert r["flight_time"]["n"] == 2 and a["flight_time"]["n"] == 3
    # backward: 1 of 2 resolved bounces; 1 of 3 flights (the chatter flight has distance 0)
    assert r["backward_fraction"] == 0.5 and a["backward_fraction"] == pytest.approx(1 / 3)
    assert a["forward_fraction"] == pytest.approx(1 / 3)
    # down: resolved impacts rows 1 (vsy > 0), 4 (vsy < 0) -> 1/2; all impacts 0,1,2,4 -> 3/4
    assert r["down_fraction"] == 0.5 and a["down_fraction"] == 0.75
    assert st["resolution"] == {"min_flight_time": 2.5e-4, "min_rise": 5e-6}
    assert theory.table3(hand_table())["all"]["down_fraction"] == 0.75
    json.dumps(st)


def test_resolution_threshold_filters():
    df = hand_table()
    none = stats.Resolution(0.0, 0.0)
    assert (stats.resolved_mask(df, none) == stats.flight_mask(df)).all()
    # the chatter flight (0.1 ms, 1 µm) passes when both limits are below it, not when either is above
    assert stats.resolved_mask(df, stats.Resolution(5e-5, 5e-7))[1]
    assert not stats.resolved_mask(df, stats.Resolution(2e-4, 5e-7))[1]
    assert not stats.resolved_mask(df, stats.Resolution(5e-5, 2e-6))[1]
    # 9 ms limit drops the 8 ms flight too
    assert stats.resolved_mask(df, stats.Resolution(9e-3, 0.0)).tolist() == [True, False, False, False, False]
    with pytest.raises(ValueError, match="min_rise"):
        stats.Resolution(1e-4, -1.0)


def test_resolved_impacts_do_not_cross_particles():
    df = table([ev(0, 0.0, 0.0, height=1e-3), ev(0, 0.01, 1e-3, vy_in=-0.1),
                ev(1, 0.0, 0.0, vy_in=-0.3, height=1e-3), ev(1, 0.01, 1e-3, vy_in=-0.2)])
    assert stats.impact_mask(df, stats.Resolution(), True).tolist() == [False, True, False, True]
    assert stats.quantity_values(df)["incident_vy"].tolist() == [0.1, 0.2]


def test_ecdf_and_distributions():
    e = stats.ecdf([3.0, 1.0, np.nan, 2.0])
    assert e == {"x": [1.0, 2.0, 3.0], "F": [1 / 3, 2 / 3, 1.0]}
    d = stats.distributions(hand_table())
    assert d["resolved"]["height"]["x"] == [0.5e-3, 1e-3]
    assert len(d["all"]["phase"]["x"]) == 4
    json.dumps(d)


def chain(p, heights, dt=None, dx=1e-4):
    """Particle p with one resolved flight of each given height (flight time from ballistics)."""
    rows, t, x = [], 0.0, 0.0
    for h in heights:
        ft = 2 * math.sqrt(2 * h / 9.81) if dt is None else dt
        rows.append(ev(p, t, x, height=h, vy_in=-math.sqrt(2 * 9.81 * h)))
        t, x = t + ft, x + dx
    rows.append(ev(p, t, x, vy_in=-0.1))
    return rows


def test_sampling_spread_over_particles_and_truncation():
    hs = [1e-4, 2e-4, 4e-4, 8e-4]
    rows = []
    for p, h in enumerate(hs):
        rows += chain(p, [h] * 199 + [5e-3] * 100)      # 300 events; events >= 199 differ
    df = table(rows)
    sp = stats.sampling_spread(df, n_events=200)
    assert sp["n_samples"] == 4
    m = sp["stats"]["resolved.height.median"]
    assert m["mean"] == pytest.approx(np.mean(hs)) and m["std"] == pytest.approx(np.std(hs, ddof=1))
    assert m["q05"] == pytest.approx(np.quantile(hs, 0.05))
    # with every event the median height of each particle is still its own h (199 of 299 flights)
    assert stats.sampling_spread(df, n_events=None)["stats"]["resolved.height.max"]["mean"] == 5e-3
    # a list of tables (one per seed) is the same as one multi-particle table
    parts = [df[df.particle == p] for p in range(4)]
    sp2 = stats.sampling_spread(parts, n_events=200)
    assert sp2["stats"]["resolved.height.median"] == m
    # blocks: particle 0 cut into one full block of 200 (second block of 100 dropped)
    assert len(stats.split_samples(parts[0], 200, block=True)) == 1
    assert len(stats.split_samples(parts[0], 100, block=True)) == 3
    json.dumps(sp)


def test_attractor_detection_two_clusters_and_locked():
    rng = np.random.default_rng(3)
    rows = []
    for p in range(14):   # 10 high-bounce samples (~1 mm), 4 low-bounce (~10 µm), lognormal ±0.05 dec
        h0 = 1e-3 if p < 10 else 1e-5
        rows += chain(p, list(h0 * 10 ** rng.normal(0, 0.05, 40)))
    rows += [ev(14, 0.0, 0.0, contact=True), ev(14, 0.01, 1e-4)]   # locked: only contact
    df = table(rows)
    rep = stats.attractors(df, feature="rise", n_events=None)
    cl = {c["label"]: c for c in rep["clusters"]}
    assert sorted(cl) == [-1, 0, 1]
    assert cl[0]["n"] == 4 and cl[1]["n"] == 10 and cl[-1]["n"] == 1
    assert cl[1]["share"] == pytest.approx(10 / 15)
    assert cl[0]["feature_max"] < 3e-5 < 3e-4 < cl[1]["feature_min"]
    assert cl[1]["spread"]["all.rise.median"]["mean"] == pytest.approx(1e-3, rel=0.1)
    json.dumps(rep)
    # one state with the same scatter: a single cluster
    one = table([r for r in rows if r["particle"] < 10])
    assert [c["label"] for c in stats.attractors(one, feature="rise", n_events=None)["clusters"]] == [0]


def test_gap_clusters():
    lab = stats.gap_clusters([1.0, 1.2, 10.0, 0.9, 11.0, 0.0, np.nan, 200.0], min_gap=0.5)
    assert lab.tolist() == [0, 0, 1, 0, 1, -1, -1, 2]


def test_table2_from_events_uses_median_incident_speed():
    from bullet_salt.params import Particle, Plate, Scene
    sc = Scene(Plate(35e-6, 35e-6, 280.0), Particle(150e-6, 1000.0, 0.2, 0.1))
    t2 = theory.table2_from_events(sc, hand_table())
    assert t2["resolved"]["speed"] == pytest.approx(0.125)          # rows 1 and 4: 0.10, 0.15 m/s
    assert t2["all"]["speed"] == pytest.approx(0.125)               # 0.20, 0.10, 0.01, 0.15
    assert t2["resolved"] == theory.table2_row(sc, 0.125)


def test_rising_particle_caught_by_plate_has_negative_incident_speed():
    df = table([ev(0, 0.0, 0.0, height=1e-3), ev(0, 0.01, 1e-3, vy_in=0.02, vsy=0.05), ev(0, 0.02, 2e-3)])
    assert stats.quantity_values(df)["incident_vy"].tolist() == [-0.02]


def test_summarize_quantiles_are_numpys_bit_for_bit():
    """summarize() sorts once instead of calling np.quantile: same numbers, any length/scale/ties."""
    rng = np.random.default_rng(7)
    for n in list(range(1, 40)) + [199, 200, 2001]:
        for _ in range(10):
            v = rng.standard_normal(n) * 10.0 ** rng.uniform(-9, 3)
            if rng.random() < 0.4:
                v = np.round(v, 1)                       # ties
            v[rng.random(n) < 0.1] = np.nan              # dropped as non-finite
            s = stats.summarize(v)
            f = v[np.isfinite(v)]
            if not len(f):
                assert s["n"] == 0 and math.isnan(s["median"])
                continue
            q = np.quantile(f, [0.05, 0.5, 0.95])
            assert (s["q05"], s["median"], s["q95"]) == tuple(float(x) for x in q)
            assert (s["min"], s["max"], s["mean"], s["n"]) == (f.min(), f.max(), f.mean(), len(f))


def test_subset_statistics_is_bounce_statistics_part():
    df = hand_table()
    full = stats.bounce_statistics(df)
    for key in stats.SUBSETS:
        assert stats.subset_statistics(df, stats.Resolution(), key == "resolved") == full[key]


def test_sub_nanometre_distances_are_ties():
    """|distance| <= events.DISTANCE_TIE (10 pm) is neither backward nor forward."""
    df = table([ev(0, 0.0, 0.0, height=1e-3), ev(0, 0.01, -0.5e-11, height=1e-3),
                ev(0, 0.02, 0.0, height=1e-3), ev(0, 0.03, -2e-11)])
    assert df.backward.tolist() == [False, False, True, False]
    r = stats.ratios(df, stats.Resolution(), resolved=False)
    assert (r["n_bounces"], r["n_backward"]) == (3, 1) and r["forward_fraction"] == pytest.approx(0.0)


def test_statistic_keys_are_checked_and_match_the_tables():
    """stats.key builds the flat keys every tool uses; STAT_KEYS is exactly the set of columns
    sample_table produces, and a misspelled key fails at once (not a NaN after a long run)."""
    from bullet_salt import Particle, Plate, Scene, simulate
    from bullet_salt.report.paper import Reported
    df = simulate(Scene(Plate(35e-6, 35e-6, 280.0), Particle(5e-4, 2500.0, 0.9, 0.1)), n_bounces=300, seed=1)
    assert set(stats.sample_table(stats.split_samples(df, 100)).columns) == stats.STAT_KEYS
    assert stats.key("resolved", "incident_vy", "median") == "resolved.incident_vy.median"
    assert stats.key("all", "backward_fraction") == "all.backward_fraction"
    for bad in (("resolved", "incident_vy", "medain"), ("resolvd", "height", "median"),
                ("resolved", "hieght", "max"), ("resolved", "height")):
        with pytest.raises(ValueError):
            stats.key(*bad)
    spread = stats.sampling_spread(df, n_events=100, block=True)
    assert stats.spread_of(spread, "resolved.height.median")["n"] == 3
    with pytest.raises(ValueError, match="not a statistic key"):
        stats.spread_of(spread, "resolved.height.meadian")
    with pytest.raises(ValueError):
        Reported("Fig. 2", "height", "resolved.heigth.max", ("height", "hi"), "mm", 1e3)


# --- the landing definition (docs/conventions.md §6) ---------------------------------------------

def landing_table():
    """Particle 0 with chatter, sliding contact and releases between its visible landings; particle 1
    a plain visible bounce (checks that bounces never cross particles).

    row 0 impact -> 10 ms flight to x = 1 mm, 1 mm high         visible (first row: opens a bounce)
    row 1 impact (landing L1) -> 0.1 ms chatter flight, 2 µm    invisible
    row 2 impact -> contact: slides +0.2 mm in 2 ms (plate top 20 µm)
    row 3 release (y = 20 µm) -> 8 ms flight, -0.5 mm, 0.5 mm high   visible
    row 4 impact (L2, y = -10 µm) -> 5 ms flight, +0.3 mm, 0.3 mm high  visible
    row 5 impact (L3, y = 5 µm) -> contact, 1 ms, +0.05 mm (plate top 35 µm)
    row 6 release -> 0.2 ms flight, 3 µm                       invisible (both limits)
    row 7 impact -> 4 ms flight, +0.1 mm, 0.1 mm high           visible
    row 8 impact (L4), last row of particle 0
    """
    return table([
        ev(0, 0.0000, 0.0, y=0.0, height=1e-3, vx_out=0.04, vy_in=-0.20, vsy=-0.01, phase=0.1),
        ev(0, 0.0100, 1.0e-3, y=0.0, height=2e-6, vx_out=0.021, vy_in=-0.10, vsy=0.02, phase=1.0),
        ev(0, 0.0101, 1.01e-3, y=1e-6, contact=True, height=20e-6, vx_out=0.01, vy_in=-0.01, vsy=-0.03, phase=1.1),
        ev(0, 0.0121, 1.21e-3, y=20e-6, kind=1, height=0.5e-3, vx_out=-0.03, vy_in=0.05, vsy=0.05, phase=1.5),
        ev(0, 0.0201, 0.71e-3, y=-10e-6, height=0.3e-3, vx_out=0.015, vy_in=-0.15, vsy=-0.02, phase=4.0),
        ev(0, 0.0251, 1.01e-3, y=5e-6, contact=True, height=35e-6, vx_out=0.03, vy_in=-0.12, vsy=0.03, phase=5.0),
        ev(0, 0.0261, 1.06e-3, y=30e-6, kind=1, height=33e-6, vx_out=0.05, vy_in=0.01, vsy=0.01, phase=5.5),
        ev(0, 0.0263, 1.07e-3, y=30e-6, height=0.1e-3, vx_out=0.06, vy_in=-0.005, vsy=0.02, phase=5.6),
        ev(0, 0.0303, 1.17e-3, y=0.0, vy_in=-0.09, vsy=-0.01, phase=6.0),
        ev(1, 0.0, 0.0, height=1e-3, vx_out=0.01, vy_in=-0.3, vsy=0.01),
        ev(1, 0.01, 2e-3, height=1e-3, vx_out=-0.02, vy_in=-0.2, vsy=-0.01),
        ev(1, 0.02, 1e-3, vy_in=-0.25, vsy=0.01),
    ])


def test_landing_definition_hand_computed():
    df = landing_table()
    res = stats.Resolution()
    b = stats.landing_bounces(df, res)
    assert b["start"].tolist() == [0, 1, 4, 5, 9, 10]
    assert b["end"].tolist() == [1, 4, 5, 8, 10, 11]
    # visible landings = the flight definition's resolved impacts
    assert b["landing"].tolist() == stats.impact_mask(df, res, True).tolist()
    assert np.flatnonzero(b["landing"]).tolist() == [1, 4, 5, 8, 10, 11]
    v = stats.quantity_values(df, res, True, "landing")
    # distances and durations cover chatter + contact + the visible flight
    assert v["distance"] == pytest.approx([1e-3, -0.29e-3, 0.3e-3, 0.16e-3, 2e-3, -1e-3], abs=1e-15)
    assert v["flight_time"] == pytest.approx([0.010, 0.0101, 0.005, 0.0052, 0.01, 0.01])
    assert v["mean_vx"] == pytest.approx(v["distance"] / v["flight_time"])
    assert v["mean_vx"][1] == pytest.approx(-0.29e-3 / 0.0101)
    # highest point in between (chatter 2 µm, contact 20 µm, flight 0.5 mm; contact 35 µm, hop 33 µm, 0.1 mm)
    assert v["height"].tolist() == [1e-3, 0.5e-3, 0.3e-3, 0.1e-3, 1e-3, 1e-3]
    assert v["rise"] == pytest.approx([1e-3, 0.5e-3, 0.31e-3, 0.095e-3, 1e-3, 1e-3])   # above the landing point
    # rebound velocity of the visible landing that opens the bounce (not of the later take-off)
    assert v["rebound_vx"].tolist() == [0.04, 0.021, 0.015, 0.03, 0.01, -0.02]
    assert v["incident_vy"].tolist() == [0.10, 0.15, 0.12, 0.09, 0.2, 0.25]
    r = stats.ratios(df, res, True, "landing")
    assert (r["n_bounces"], r["n_backward"], r["n_impacts"], r["n_down"]) == (6, 2, 6, 3)
    # the flight definition on the same table: the merged intervals are simply dropped
    f = stats.quantity_values(df, res, True, "flight")
    assert f["distance"] == pytest.approx([1e-3, -0.5e-3, 0.3e-3, 0.1e-3, 2e-3, -1e-3])
    assert f["rebound_vx"].tolist() == [0.04, -0.03, 0.015, 0.06, 0.01, -0.02]
    assert f["incident_vy"].tolist() == v["incident_vy"].tolist()
    # "all": every impact is a landing; releases and contact stay inside the bounces
    a = stats.landing_bounces(df, res, resolved=False)
    assert a["start"].tolist() == [0, 1, 2, 4, 5, 7, 9, 10]
    assert a["end"].tolist() == [1, 2, 4, 5, 7, 8, 10, 11]
    st = stats.bounce_statistics(df, res, "landing")
    assert st["definition"] == "landing" and st["resolved"]["n_bounces"] == 6 and st["all"]["n_bounces"] == 8
    json.dumps(st)


def test_landing_keep_mask_cuts_to_n_bounces():
    df = landing_table()
    for n, last0 in ((1, 1), (2, 4), (3, 5), (4, 8), (9, 8)):
        keep = stats.landing_keep_mask(df, n)
        cut = df[keep]
        assert int(np.flatnonzero(keep[:9])[-1]) == last0
        got = stats.quantity_values(cut, definition="landing")["distance"]
        full = stats.quantity_values(df[df.particle == 0], definition="landing")["distance"]
        n0 = min(n, 4)
        assert got[:n0] == pytest.approx(full[:n0])
        assert stats.ratios(cut, definition="landing")["n_bounces"] == n0 + min(n, 2)


def test_definitions_agree_exactly_without_chatter():
    """Every flight visible and no contact: one flight = one landing-to-landing interval, so
    every statistic of the two definitions is identical (synthetic table and a reference run)."""
    from bullet_salt.params import Particle, Plate, Scene
    from bullet_salt.simulate import simulate
    synth = table(chain(0, [1e-4, 3e-4, 2e-4, 5e-4]) + chain(1, [2e-4, 1e-4, 4e-4])
                  + [ev(2, 0.0, 0.0, kind=1, height=1e-3), ev(2, 0.01, 1e-3, vy_in=-0.1)])
    run = simulate(Scene(Plate(35e-6, 35e-6, 280.0), Particle(500e-6, 2500.0, 0.9, 0.1)),
                   n_bounces=300, n_particles=3, seed=5)
    assert not run["contact"].any()            # precondition: no contact interval in this run
    for df, res in ((synth, stats.Resolution()), (run, stats.Resolution(0.0, 0.0))):
        fl = stats.bounce_statistics(df, res, "flight")
        la = stats.bounce_statistics(df, res, "landing")
        assert fl.pop("definition") == "flight" and la.pop("definition") == "landing"
        assert fl == la
        for resolved in (True, False):
            a = stats.quantity_values(df, res, resolved, "flight")
            b = stats.quantity_values(df, res, resolved, "landing")
            for q in stats.QUANTITIES:
                assert np.array_equal(a[q], b[q]), q
    # default resolution: the run's few sub-resolution hops are merged into the landing bounces,
    # which then tile each trajectory from its first bounce to its last visible landing
    b = stats.landing_bounces(run)
    x = run["x"].to_numpy()
    pid = run["particle"].to_numpy()[b["start"]]
    span = sum(x[b["end"][pid == p][-1]] - x[b["start"][pid == p][0]] for p in np.unique(pid))
    dl = stats.quantity_values(run, definition="landing")["distance"]
    df_ = stats.quantity_values(run, definition="flight")["distance"]
    assert dl.sum() == pytest.approx(span, rel=1e-12)
    assert len(dl) == len(df_) and not np.array_equal(dl, df_)


def test_definition_is_checked():
    with pytest.raises(ValueError, match="definition must be one of flight, landing"):
        stats.bounce_statistics(hand_table(), definition="camera")
    with pytest.raises(ValueError, match="definition"):
        stats.quantity_values(hand_table(), definition="Landing")
