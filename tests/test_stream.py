"""Long runs in bounded memory (docs/streaming.md): exact sums and fine histograms, streamed
statistics equal to the table's, chunk-size independence, merged partials, time-limited runs on
both backends, parallel == serial, the memory refusal and the command line."""
import math
import pickle

import numpy as np
import pandas as pd
import pytest

from bullet_salt import lattice, plausibility, run_statistics, simulate, stats
from bullet_salt.errors import InputError
from bullet_salt.events import table_rows
from bullet_salt.stream import PartialStatistics, StatisticsSink, partial_statistics

from conftest import PAPER
from test_cli import one_error_line, run_exe

SUMMARY_EXACT = ("n", "min", "max", "mean")
QUANTILES = ("q05", "median", "q95")


def assert_same_statistics(table_stats: dict, streamed: dict) -> None:
    """Counts, fractions, min, max and means identical; quantiles within one histogram bucket
    of the exact ones (relative 2^-8, or 2^-63 absolute near zero)."""
    for sub in stats.SUBSETS:
        for k, v in table_stats[sub].items():
            w = streamed[sub][k]
            if isinstance(v, dict):
                for f in SUMMARY_EXACT:
                    assert v[f] == w[f] or (math.isnan(v[f]) and math.isnan(w[f])), (sub, k, f, v[f], w[f])
                for f in QUANTILES:
                    if v["n"]:
                        err = abs(v[f] - w[f])
                        assert err <= lattice.RELATIVE_ERROR * abs(v[f]) + 2 * lattice.ABSOLUTE_ERROR_NEAR_ZERO, \
                            (sub, k, f, v[f], w[f])
            else:
                assert v == w or (math.isnan(v) and math.isnan(w)), (sub, k, v, w)


# --- lattice: exact sums, fine histograms ---------------------------------------------------------

def test_exact_sum_is_correctly_rounded_and_order_free():
    rng = np.random.default_rng(3)
    for n in (1, 7, 1999, 2001, 30000):
        v = rng.standard_normal(n) * 10.0 ** rng.uniform(-300, 300, n)
        v[: min(n, 4)] = [5e-324, -0.0, 1e308, -1e308][: min(n, 4)]
        s = lattice.exact_sum(v)
        assert s == math.fsum(v.tolist())                      # correctly rounded
        assert lattice.exact_sum(rng.permutation(v)) == s
        halves = lattice.exact_accumulator(v[: n // 2]) + lattice.exact_accumulator(v[n // 2:])
        assert lattice.exact_total(halves) == s                # accumulators merge exactly
    # a sum a float64 loop gets wrong: 1 + 1e100 - 1e100
    assert lattice.exact_sum(np.array([1.0, 1e100, -1e100] * 1000)) == 1000.0


def test_fine_histogram_quantiles_are_within_one_bucket():
    rng = np.random.default_rng(4)
    for v in (rng.standard_normal(50000) * 1e-3, rng.lognormal(-9, 2, 50000),
              np.round(rng.random(50000), 2),                   # atoms
              np.r_[np.zeros(1000), rng.random(2000) * 1e-5]):
        b = lattice.bucket_of(v)
        order = np.argsort(v, kind="stable")
        assert (np.diff(b[order]) >= 0).all()                  # buckets are numbered in value order
        qs, rank_err = lattice.quantile_from_histogram(lattice.histogram(v), len(v), v.min(), v.max(),
                                                       (0.05, 0.5, 0.95))
        exact = np.quantile(v, (0.05, 0.5, 0.95))
        for q, e, p in zip(qs, exact, (0.05, 0.5, 0.95)):
            assert abs(q - e) <= lattice.RELATIVE_ERROR * abs(e) + 2 * lattice.ABSOLUTE_ERROR_NEAR_ZERO
            below, at_or_below = (v < q).mean(), (v <= q).mean()
            assert below - rank_err - 1e-12 <= p <= at_or_below + rank_err + 1e-12   # the stated rank error


def test_scalar_bucket_equals_the_vectorised_one():
    """lattice.bucket_of_value (the read-out's scalar path) numbers every kind of value as
    bucket_of does: both signs, zeros, subnormals, the window's edges and beyond."""
    rng = np.random.default_rng(5)
    edge = [2.0 ** lattice.EXP_MIN, 2.0 ** lattice.EXP_MAX, np.nextafter(2.0 ** lattice.EXP_MIN, 0),
            np.nextafter(2.0 ** lattice.EXP_MAX, 0), 5e-324, 1e300, 0.0]
    v = np.r_[rng.standard_normal(2000) * 10.0 ** rng.integers(-25, 12, 2000), edge, [-x for x in edge]]
    assert [lattice.bucket_of_value(float(x)) for x in v] == lattice.bucket_of(v).tolist()


def test_compiled_readout_equals_the_lattice_readout():
    """backends.tally.quantiles (what PartialStatistics.result uses) returns the doubles of
    lattice.quantile_from_histogram, for merged classes, signed and atom-heavy values and
    tiny counts."""
    from bullet_salt.backends.tally import quantiles
    rng = np.random.default_rng(6)
    qs = (0.05, 0.5, 0.95)
    sets = [rng.standard_normal(5000) * 1e-3, rng.lognormal(-9, 2, 3000), np.round(rng.random(4000), 2),
            np.r_[np.zeros(100), rng.random(50) * 1e-5], np.array([2.5]), np.array([-1.0, 3.0]),
            np.array([0.0, 0.0, 7e-20]), rng.standard_normal(7) * 1e30, np.array([])]
    nq = len(sets)
    hist = np.zeros((2, nq, lattice.N_BUCKETS), dtype=np.int64)
    n, lo, hi = np.zeros(nq, dtype=np.int64), np.full(nq, np.inf), np.full(nq, -np.inf)
    for q, v in enumerate(sets):
        half = len(v) // 3
        hist[0, q], hist[1, q] = lattice.histogram(v[:half]), lattice.histogram(v[half:])
        if len(v):
            n[q], lo[q], hi[q] = len(v), v.min(), v.max()
    out = np.full((nq, 3), np.nan)
    err = quantiles(hist, n, lo, hi, np.array(qs), out)
    for q, v in enumerate(sets):
        if not len(v):
            assert np.isnan(out[q]).all() and err[q] == 0.0
            continue
        want, want_err = lattice.quantile_from_histogram(hist[:, q].sum(axis=0), len(v), v.min(), v.max(), qs)
        assert out[q].tolist() == want and err[q] == want_err
    v = sets[0][: len(sets[0]) // 3]                    # one class only (the resolved subset)
    one = np.full((nq, 3), np.nan)
    quantiles(hist[:1, :1], n[:1] * 0 + len(v), np.array([v.min()]), np.array([v.max()]), np.array(qs), one)
    assert one[0].tolist() == lattice.quantile_from_histogram(hist[0, 0], len(v), v.min(), v.max(), qs)[0]


# --- streamed statistics ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def run_1e5(paper_scenes):
    """Paper particle A, 4 particles until t_end: about 1e5 impacts (the table and its stats)."""
    sc = paper_scenes["A"]
    df = simulate(sc, n_bounces=None, t_end=900.0, n_particles=4, seed=2)
    return sc, df


@pytest.mark.parametrize("definition", stats.DEFINITIONS)
def test_streamed_statistics_equal_the_tables(run_1e5, definition):
    sc, df = run_1e5
    full = stats.bounce_statistics(df, definition=definition)
    assert (df["kind"] == "impact").sum() >= 1e5
    st = run_statistics(sc, t_end=900.0, n_particles=4, seed=2, definition=definition)
    assert st["definition"] == definition
    assert_same_statistics(full, st)
    assert st["resolution"] == full["resolution"]
    assert st["plausibility"] == df.attrs["plausibility"]
    run = st["run"]
    assert run["n_events"] == len(df) and run["attrs"]["ended_by"] == df.attrs["ended_by"]
    assert run["attrs"]["final_state"] == df.attrs["final_state"]
    span = df.groupby("particle")["t"].agg(["first", "last"])
    assert run["simulated_time"] == pytest.approx(float((span["last"] - span["first"]).sum()), rel=1e-15)
    # the stated rank error holds against the exact ranks
    for sub in stats.SUBSETS:
        vals = stats.quantity_values(df, resolved=sub == "resolved", definition=definition)
        for q, v in vals.items():
            v = np.sort(v[np.isfinite(v)])
            for f, p in zip(QUANTILES, (0.05, 0.5, 0.95)):
                x = st[sub][q][f]
                lo, hi = np.searchsorted(v, x, "left") / len(v), np.searchsorted(v, x, "right") / len(v)
                assert lo - st["quantiles"]["rank_error"] - 1e-12 <= p <= hi + st["quantiles"]["rank_error"] + 1e-12


def test_chunk_size_does_not_change_anything(paper_scenes, monkeypatch):
    sc = paper_scenes["B"]
    kw = dict(t_end=60.0, n_particles=2, seed=5)
    small, big = (partial_statistics(sc, chunk_rows=c, **kw) for c in (1000, 100000))
    # a landing bounce spans chunks: its open state is carried (chunks of 3 rows: 2 new each)
    tiny, one_chunk = (partial_statistics(sc, chunk_rows=c, definition="landing", **kw).result()
                       for c in (3, 100000))
    for k in ("resolved", "all", "quantiles", "plausibility"):
        assert _nan_equal(tiny[k], one_chunk[k]), k
    # store = "resolved" under the landing definition keeps the table's landing bounces
    kept = partial_statistics(sc, chunk_rows=3, definition="landing", keep_resolved=True, **kw).resolved_table()
    table = simulate(sc, n_bounces=None, **kw)
    want = stats.landing_values(table, resolved=True)
    assert len(kept) == len(want["height"]) > 100
    for q in stats.QUANTITIES:
        np.testing.assert_array_equal(kept[q].to_numpy(), want[q].astype(np.float32), err_msg=q)
    a, b = small.result(), big.result()
    for k in ("resolved", "all", "quantiles", "plausibility", "resolution"):
        assert _nan_equal(a[k], b[k]), k
    for k in ("n_events", "simulated_time", "transport_velocity"):
        assert a["run"][k] == b["run"][k]
    for k in ("counts", "n", "vmin", "vmax", "acc", "hist"):
        assert np.array_equal(small.arrays[k], big.arrays[k])
    # and the table: the kernel in chunks of 7 rows gives the one-chunk table bit for bit
    from bullet_salt.backends import reference
    one = simulate(sc, n_bounces=None, **kw)
    monkeypatch.setattr(reference.driver, "CHUNK_ROWS", 7)
    pd.testing.assert_frame_equal(simulate(sc, n_bounces=None, **kw), one, check_exact=True)


@pytest.mark.parametrize("case", ["scatter", "rotation", "at_rest", "cap"])
def test_the_resumed_kernel_gives_the_one_call_table(paper_scenes, monkeypatch, case):
    """Chunks of 3 rows (state saved and resumed after every 2 new rows): the same table, ends and
    final states, with the per-impact scatter (its impact counter), a rotating sphere (ω r), a
    run that ends at rest, and an event cap."""
    from bullet_salt.backends import reference
    sc, kw = paper_scenes["A"], dict(n_bounces=None, t_end=8.0, n_particles=2, seed=4)
    if case == "scatter":
        sc = sc.replace(**{"particle.restitution_spread": 0.05})
    elif case == "rotation":
        kw["rotation"] = True
    elif case == "at_rest":      # Γ = 0.5: the plate always pushes once the chatter has collapsed
        sc = sc.replace(**{"plate.ay": 0.5 * sc.gravity / sc.plate.omega ** 2})
        kw.update(t_end=None, n_bounces=5000, skip=0)
    else:
        kw.update(t_end=None, n_bounces=333)
    one = simulate(sc, **kw)
    monkeypatch.setattr(reference.driver, "CHUNK_ROWS", 3)
    chunked = simulate(sc, **kw)
    pd.testing.assert_frame_equal(chunked, one, check_exact=True)
    for k in ("ended_by", "final_state", "forced_roots", "forced_transition_steps"):
        assert chunked.attrs[k] == one.attrs[k], k
    if case == "at_rest":
        assert "at_rest" in one.attrs["ended_by"]


def _nan_equal(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_nan_equal(a[k], b[k]) for k in a)
    return a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


@pytest.mark.parametrize("definition", stats.DEFINITIONS)
def test_partials_of_particle_sets_merge_into_the_full_run(paper_scenes, definition):
    sc = paper_scenes["C"]
    kw = dict(t_end=40.0, n_particles=5, seed=1, definition=definition)
    whole = partial_statistics(sc, **kw)
    parts = [partial_statistics(sc, particles=ids, **kw) for ids in ([3, 0], [4], [1, 2])]
    parts = [pickle.loads(pickle.dumps(p)) for p in parts]          # as a pool or Dask sends them
    merged = PartialStatistics.combine(reversed(parts))
    a, b = whole.result(), merged.result()
    for k in ("resolved", "all", "quantiles", "plausibility"):
        assert _nan_equal(a[k], b[k]), k
    assert a["run"]["n_events"] == b["run"]["n_events"]
    assert a["run"]["attrs"]["ended_by"] == b["run"]["attrs"]["ended_by"]
    assert a["run"]["transport_velocity"] == b["run"]["transport_velocity"]
    with pytest.raises(InputError, match="share particles"):
        merged.merge(parts[1])
    other = "flight" if definition == "landing" else "landing"
    with pytest.raises(InputError, match="bounce definition"):
        merged.merge(partial_statistics(sc, t_end=1.0, n_particles=7, seed=1, particles=[6], definition=other))


def test_the_monitors_compiled_row_checks_count_like_the_table_monitor(paper_scenes):
    sc = paper_scenes["A"]
    df = simulate(sc, n_bounces=400, n_particles=2, seed=0)
    df.attrs = {}
    p = sc.plate
    # plant violations: a rebound above restitution, a NaN, a row deep below the plate
    i = int(np.flatnonzero(df["kind"].to_numpy() == "impact")[5])
    df.loc[i, "vy_out"] = df.loc[i, "vsy"] + 3.0 * abs(df.loc[i, "vy_in"] - df.loc[i, "vsy"])
    df.loc[17, "vx_in"] = math.nan
    df.loc[40, "y"] = -p.ay - sc.particle.diameter
    df.loc[41, "y"] = p.ay * math.sin(df.loc[41, "phase"]) - 0.4 * sc.particle.diameter   # allowed
    counts, _ = plausibility.evaluate(df, sc)
    assert counts == {"rebound_above_restitution": 1, "non_finite": 1, "below_plate": 1}
    sink = StatisticsSink(stats.Resolution(), [0, 1], monitor_scene=sc)
    for k, rows in enumerate(table_rows(df, 2)):
        sink(k, rows, True)
    assert sink.partial({}).plausibility == counts



@pytest.mark.parametrize("landing", [False, True])
def test_the_tally_phase_and_blockwise_monitor_match_the_plain_formulas(paper_scenes, landing):
    """Rows over three tally blocks with planted phases (every branch of the shortcut for
    (p + pi) % 2 pi, also the modulo itself) and planted violations at block edges: the phase
    histogram and exact sum, and the monitor counts, equal the plain per-row formulas."""
    from bullet_salt.backends import tally as T
    from bullet_salt.stream import _zeros
    sc = paper_scenes["A"]
    n = 2 * T.BLOCK + 300
    df = simulate(sc, n_bounces=n, skip=0, seed=1)
    df.attrs = {}
    rows = np.ascontiguousarray(table_rows(df, 1)[0][:n])
    imp = np.flatnonzero(rows[:, 0] == 0.0)
    planted = [-10.0, -math.pi, -3.0, 3 * math.pi, 3 * math.pi - 1e-15, 3 * math.pi + 1e-15, 1e20,
               -1e-300, 5e-324, math.pi, 7.0, 2.0 ** 40, math.inf, math.nan]
    rows[imp[:len(planted)] + T.BLOCK - 5, 2] = planted            # around the first block edge
    for i in (0, T.BLOCK - 1, T.BLOCK, 2 * T.BLOCK, n - 1):
        rows[i, 5] = math.nan
    rows[T.BLOCK + 100, 4] = -sc.plate.ay - sc.particle.diameter    # below the plate
    mon = np.full(6, math.nan)
    mon[T.MON_ROUNDOFF], mon[T.MON_AW] = plausibility.ROUNDOFF, sc.plate.speed_amplitude
    mon[T.MON_EMAX], mon[T.MON_TOL] = plausibility.max_restitution(sc), 0.0
    mon[T.MON_DEPTH], mon[T.MON_AY] = 0.5 * sc.particle.diameter, sc.plate.ay
    a, mc, res = _zeros(), np.zeros(3, dtype=np.int64), np.empty((n, 9))
    args = (1e-4, 1e-6, 1e-12, a["counts"], a["n"], a["vmin"], a["vmax"], a["acc"], a["hist"],
            res, T.scratch(), mon, mc)
    if landing:
        T.tally_landing(rows, True, False, T.landing_state(), *args)
        phase_sum = a["hist"][1, T.PHASE], a["acc"][1, T.PHASE]        # subset "all"
    else:
        T.tally(rows, True, False, *args)
        phase_sum = a["hist"][:, T.PHASE].sum(0), a["acc"][:, T.PHASE].sum(0)
    want = np.array([(float(p) + math.pi) % (2 * math.pi) for p in rows[imp, 2]])
    want = want[np.isfinite(want)]
    np.testing.assert_array_equal(phase_sum[0], lattice.histogram(want))
    np.testing.assert_array_equal(phase_sum[1], lattice.exact_accumulator(want))
    cols = {c: rows[:, T.COLUMNS.index(c)] for c in plausibility.FINITE_COLUMNS}
    masks = plausibility.row_violations(cols, lambda idx: rows[idx, 0] == 0.0, sc, {})
    assert list(mc) == [int(masks[c].sum()) for c in plausibility.CHECKS]
    assert mc[T.NON_FINITE] == 5 + 2 and mc[T.BELOW] >= 1             # the NaN rows, inf and NaN phase

@pytest.mark.parametrize("backend", ["reference", "bullet", "mujoco"])
def test_time_limited_runs_on_every_backend(paper_scenes, backend):
    """n_bounces=None runs each particle until t_end; the streamed statistics (both bounce
    definitions) equal the table's, also for the engines, which hand their table over."""
    if backend == "mujoco":
        pytest.importorskip("mujoco")
    # 1 s of A (1.5 s before): each engine here is three runs (the table, then each definition
    # streamed); the equalities are exact and hold for any length, > 20 rows are asserted
    sc, t_end = paper_scenes["A"], 1.0
    kw = dict(backend=backend, t_end=t_end, n_particles=2, seed=0, skip=5)
    df = simulate(sc, n_bounces=None, **kw)
    assert df.attrs["ended_by"] == ["t_end", "t_end"] and df.attrs["n_bounces"] is None
    assert len(df) > 20 and t_end - 0.05 < df["t"].max() <= t_end
    for definition in stats.DEFINITIONS:
        st = run_statistics(sc, definition=definition, **kw)
        assert_same_statistics(stats.bounce_statistics(df, definition=definition), st)
        assert st["plausibility"] == df.attrs["plausibility"]
        assert st["run"]["n_events"] == len(df) and st["run"]["attrs"]["ended_by"] == ["t_end", "t_end"]
    if backend == "reference":
        # a huge cap with t_end allocates nothing up front and gives the same table
        pd.testing.assert_frame_equal(simulate(sc, n_bounces=10**12, **kw), df, check_exact=True)
    with pytest.raises(InputError, match="needs t_end"):
        simulate(sc, backend=backend, n_bounces=None)


def test_a_table_that_cannot_fit_is_refused_before_the_run(paper_scenes):
    with pytest.raises(InputError, match=r"event table of 1e\+12 rows needs about .* GB.*run_statistics"):
        simulate(paper_scenes["A"], n_bounces=10**12)


def test_parallel_particles_equal_the_serial_run(paper_scenes):
    sc = paper_scenes["B"]
    kw = dict(n_bounces=3000, n_particles=5, seed=7)
    one, two = (simulate(sc, threads=t, **kw) for t in (1, 2))
    pd.testing.assert_frame_equal(one, two, check_exact=True)
    a, b = (run_statistics(sc, t_end=30.0, n_particles=5, seed=7, threads=t, definition="landing") for t in (1, 3))
    for k in ("resolved", "all", "quantiles", "plausibility"):
        assert _nan_equal(a[k], b[k]), k


def test_cli_runs_until_t_end_with_a_huge_cap_and_refuses_what_cannot_fit(tmp_path, capsys):
    import json
    from bullet_salt import cli
    from bullet_salt.io import read_table
    # the installed command, one process per exit code (0 and 2: ~3 s of imports each)
    p = run_exe(["simulate", "--bounces", "1000000000", "--t-end", "0.3", "--skip", "0", "--out", "ev.parquet"],
                tmp_path)
    assert p.returncode == 0, p.stderr
    assert read_table(tmp_path / "ev.parquet").attrs["ended_by"] == ["t_end"]
    p = run_exe(["simulate", "--bounces", "0", "--out", "ev.parquet"], tmp_path)
    assert p.returncode == 2 and "needs --t-end" in one_error_line(p.stderr)
    # the same main in-process: the memory refusal and the statistics output
    assert cli.main(["simulate", "--bounces", "1000000000000", "--out", str(tmp_path / "ev.parquet")]) == 2
    assert "run_statistics" in one_error_line(capsys.readouterr().err)
    assert cli.main(["simulate", "--bounces", "0", "--t-end", "5", "--statistics", "--quiet",
                     "--out", str(tmp_path / "st.json")]) == 0
    st = json.loads((tmp_path / "st.json").read_text())
    assert st["run"]["attrs"]["ended_by"] == ["t_end"] and st["all"]["n_impacts"] > 0
    out = tmp_path / "st_bullet.json"
    assert cli.main(["simulate", "--backend", "bullet", "--bounces", "0", "--t-end", "0.5", "--statistics",
                     "--definition", "landing", "--quiet", "--out", str(out)]) == 0
    st = json.loads(out.read_text())
    assert st["definition"] == "landing" and st["run"]["attrs"]["ended_by"] == ["t_end"]
    assert cli.main(["simulate", "--bounces", "0", "--t-end", "5", "--definition", "landing"]) == 2
    assert "--definition applies to --statistics" in capsys.readouterr().err
