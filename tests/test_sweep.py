"""Sweep: file validation, grid expansion, fixed-Γ derivation, task identity, executors agree,
resume after SIGKILL, SIGTERM like Ctrl-C, failing tasks recorded, what a task stores
(docs/sweep.md)."""
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bullet_salt import cli
from bullet_salt.io import read_table
from bullet_salt.studies.sweep import (apply_point, derived_values, error_file, make_tasks, read_sweep,
                               run_sweep, task_file, task_id)

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "models" / "paper.toml"
SMOKE = ROOT / "models" / "sweep_smoke.toml"
#: Columns that are timings, not results.
TIMING = ["backend_wall_time_s"]


def sweep_file(tmp_path: Path, body: str, name: str = "s.toml") -> Path:
    """A sweep file in tmp_path whose base is the bundled paper scene."""
    path = tmp_path / name
    path.write_text(f'base = "{PAPER.as_posix()}"\nparticle = "A"\n' + body)
    return path


def results(summary: pd.DataFrame) -> pd.DataFrame:
    return summary.drop(columns=TIMING).sort_values("id").reset_index(drop=True)


# --- expansion -----------------------------------------------------------------------------------

def test_product_and_zip_expansion(tmp_path):
    s = read_sweep(sweep_file(tmp_path, """
[grids.p]
mode = "product"
[grids.p.vary]
"particle.restitution" = [0.2, 0.5, 0.9]
"particle.diameter" = {start = 1e-4, stop = 1e-3, num = 3, log = true}
[grids.z]
mode = "zip"
[grids.z.vary]
"plate.frequency" = {start = 100.0, stop = 300.0, num = 3}
"particle.friction" = [0.1, 0.2, 0.3]
"""))
    p = s.grids["p"]
    assert len(p) == 9
    assert {(q["particle.restitution"], q["particle.diameter"]) for q in p} == {
        (e, d) for e in (0.2, 0.5, 0.9) for d in (1e-4, math.sqrt(1e-7), 1e-3)}
    assert [(q["plate.frequency"], q["particle.friction"]) for q in s.grids["z"]] == [
        (100.0, 0.1), (200.0, 0.2), (300.0, 0.3)]
    # 9 + 3 points x 1 backend x 1 seed, all different scenes
    assert len(make_tasks(s)) == 12


def test_fixed_gamma_and_amplitude_ratio(tmp_path):
    s = read_sweep(sweep_file(tmp_path, """
set = {"plate.gamma" = 11.0}
[vary]
"plate.frequency" = [100.0, 280.0, 400.0]
"plate.ax_over_ay" = [0.0, 2.0]
"""))
    g = 9.81
    for point in s.grids["main"]:
        scene = apply_point(s.base, point)
        w = 2 * math.pi * point["plate.frequency"]
        assert scene.plate.ay == pytest.approx(11.0 * g / w ** 2, rel=1e-14)
        assert derived_values(scene)["plate.gamma"] == pytest.approx(11.0, rel=1e-13)
        assert scene.plate.ax == pytest.approx(point["plate.ax_over_ay"] * scene.plate.ay, rel=1e-14)
        assert scene.particle == s.base.particle  # untouched


@pytest.mark.parametrize("body, message", [
    ('[vary]\n"particle.colour" = [1.0]\n', "vary.particle.colour' is not a sweep parameter"),
    ('[vary]\n"particle.restitution" = []\n', "vary.particle.restitution' is an empty list"),
    ('[vary]\n"particle.restitution" = [1.5]\n', "Particle.restitution = 1.5 is outside"),
    ('mode = "cross"\n[vary]\n"particle.restitution" = [0.5]\n', "key 'mode' must be \"product\" or \"zip\""),
    ('mode = "zip"\n[vary]\n"particle.restitution" = [0.5, 0.6]\n"particle.friction" = [0.1]\n',
     "zip needs lists of equal length"),
    ('[vary]\n"particle.diameter" = {start = 0.0, stop = 1e-3, num = 3, log = true}\n', "log range needs start > 0"),
    ('[vary]\n"particle.diameter" = {start = 1e-4, stop = 1e-3}\n', "range needs start, stop, num"),
    ('set = {"plate.gamma" = 11.0}\n[vary]\n"plate.ay" = [1e-5]\n', "sets both plate.gamma and plate.ay"),
    ('backends = ["ode"]\n[vary]\n"particle.restitution" = [0.5]\n', "key 'backends' must be a non-empty list"),
    ('seeds = [0, 0]\n[vary]\n"particle.restitution" = [0.5]\n', "key 'seeds' lists a seed twice"),
    ('n_bounces = 0\n[vary]\n"particle.restitution" = [0.5]\n', "key 'n_bounces' = 0 (no event cap) needs t_end"),
    ('n_bounces = -1\n[vary]\n"particle.restitution" = [0.5]\n', "key 'n_bounces' must be an integer >= 0"),
    ('store = "tables"\n[vary]\n"particle.restitution" = [0.5]\n', "key 'store' must be one of 'events', 'statistics', 'resolved'"),
    ('colour = 1\n[vary]\n"particle.restitution" = [0.5]\n', "key 'colour' is unknown"),
    ('[options.bullet]\nstep = 1e-5\n[vary]\n"particle.restitution" = [0.5]\n',
     "key 'options.bullet.step' is not a bullet option"),
    ('n_bounces = 5\n', "key 'vary' must be a non-empty table"),
])
def test_validation_errors_name_file_and_key(tmp_path, body, message):
    path = sweep_file(tmp_path, body)
    with pytest.raises(ValueError) as exc:
        read_sweep(path)
    assert str(path) in str(exc.value) and message in str(exc.value)
    # the command line turns it into one line and exit code 2
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2


def test_task_ids_are_content_hashes(tmp_path):
    body = 'n_bounces = {n}\n[grids.a]\nset = {{"particle.friction" = 0.1}}\n' \
           '[grids.a.vary]\n"particle.restitution" = [0.5, 0.9]\n' \
           '[grids.b.vary]\n"particle.restitution" = [0.9]\n"particle.friction" = [0.1]\n'
    t1 = make_tasks(read_sweep(sweep_file(tmp_path, body.format(n=50))))
    t2 = make_tasks(read_sweep(sweep_file(tmp_path, body.format(n=50), "copy.toml")))
    t3 = make_tasks(read_sweep(sweep_file(tmp_path, body.format(n=51), "other.toml")))
    assert [t.id for t in t1] == [t.id for t in t2]
    # grid b's point equals grid a's e = 0.9 point: one task in both grids
    assert len(t1) == 2 and sorted(map(len, (t.points for t in t1))) == [1, 2]
    assert not {t.id for t in t1} & {t.id for t in t3}
    assert task_id(t1[0].payload) == t1[0].id
    # another bullet-salt version computes another id (its backends may compute differently)
    import bullet_salt
    old = bullet_salt.__version__
    try:
        bullet_salt.__version__ = old + ".post1"
        assert task_id(t1[0].payload) != t1[0].id
    finally:
        bullet_salt.__version__ = old


def test_package_version_is_the_distribution_version():
    """Task ids hash bullet_salt.__version__: it must be the one pyproject.toml installs."""
    import tomllib
    import bullet_salt
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert bullet_salt.__version__ == meta["project"]["version"]


# --- running ---------------------------------------------------------------------------------------

@pytest.fixture
def no_plots(monkeypatch):
    """The PNG maps (matplotlib: ~1.3 s of CPU per run of the smoke file, the bulk of a small
    run) are drawn and checked by test_serial_run_writes_tables_summary_manifest_plots and
    test_mujoco_sweep_runs_and_refuses_what_it_cannot_run; tests of executors, resuming and
    stores record which maps would be drawn instead (every other result file is written)."""
    from bullet_salt.studies.sweep import maps
    drawn: list[str] = []
    monkeypatch.setattr(maps, "plot_map", lambda m, grid, axes, path: drawn.append(grid))
    return drawn


@pytest.fixture(scope="module")
def serial_smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    res = run_sweep(SMOKE, out, workers=0, progress=False)
    return out, res, pd.read_parquet(out / "summary.parquet")


def test_serial_run_writes_tables_summary_manifest_plots(serial_smoke):
    out, res, summary = serial_smoke
    sweep = read_sweep(SMOKE)
    tasks = make_tasks(sweep)
    assert res["n_ran"] == res["n_ok"] == len(tasks) == 12 and res["n_failed"] == 0
    assert len(summary) == 12 and summary["id"].is_unique
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["n_done"] == 12 and manifest["n_pending"] == manifest["n_failed"] == 0
    t = tasks[0]
    df = read_table(task_file(out, t.id))
    assert df.attrs["sweep_task"]["id"] == t.id and df.attrs["seed"] == t.payload["seed"]
    assert len(df) == sweep.n_bounces * sweep.n_particles
    # transport velocity in the summary is recomputed from the stored table
    g = df.groupby("particle")
    v = (g["x"].last() - g["x"].first()).sum() / (g["t"].max() - g["t"].min()).sum()
    row = summary.set_index("id").loc[t.id]
    assert row["transport_velocity"] == pytest.approx(v, rel=1e-12)
    assert row["plate.gamma"] == pytest.approx(11.0, rel=0.01)
    # recurrence flags per task (recurrence.recurrence) and the knife-edge share per map point
    for col in ("periodic", "period_events", "period_cycles", "robust", "n_periodic", "n_fragile", "knife_edge",
                "lock_robust", "n_lock_fragile", "tolerance_fragile"):
        assert col in summary.columns, col
    assert set(summary["knife_edge"]) <= {0.0, 1.0}
    assert ((summary["knife_edge"] == 1.0) == (summary["n_fragile"] > 0)).all()
    assert (summary.loc[~summary["periodic"].astype(bool), "knife_edge"] == 0.0).all()
    maps = pd.read_csv(out / "maps.csv")
    assert "knife_edge.mean" in maps.columns and "tolerance_fragile.mean" in maps.columns
    assert ((summary["tolerance_fragile"] == 1.0) == (summary["n_lock_fragile"] > 0)).all()
    fg = maps[maps["grid"] == "f_fixed_gamma"]
    assert sorted(fg["plate.frequency"]) == [200.0, 280.0] and (fg["transport_velocity.count"] == 2).all()
    for grid in sweep.grids:
        assert (out / "plots" / f"{grid}.png").stat().st_size > 10_000


def test_run_timings_account_for_the_call(serial_smoke):
    """The times scripts/bench_sweep.py builds its overhead figures from are consistent."""
    _, res, _ = serial_smoke
    assert res["total_s"] >= res["wall_s"] + res["results_s"] > 0
    for r in res["results"]:
        assert 0 < r["sim_cpu_s"] <= r["sim_s"] * 1.05 + 1e-3     # CPU of this process only
        assert r["sim_s"] <= r["task_s"]


def test_pool_equals_serial(serial_smoke, tmp_path, no_plots):
    _, _, serial = serial_smoke
    res = run_sweep(SMOKE, tmp_path, workers=2, progress=False)
    pids = {r["pid"] for r in res["results"]}
    # ran in worker processes, at most 2 (under load one worker may take every tiny task)
    assert res["n_ok"] == 12 and 1 <= len(pids) <= 2 and os.getpid() not in pids
    pd.testing.assert_frame_equal(results(pd.read_parquet(tmp_path / "summary.parquet")), results(serial))
    assert sorted(no_plots) == sorted(read_sweep(SMOKE).grids)          # one map per grid
    # rerun: nothing to do
    again = run_sweep(SMOKE, tmp_path, workers=2, progress=False)
    assert again["n_ran"] == 0 and again["n_skipped"] == 12


def test_dask_local_cluster_equals_serial(serial_smoke, tmp_path, no_plots):
    distributed = pytest.importorskip("distributed")
    _, _, serial = serial_smoke
    # one worker process: the tasks still leave this process and come back through Dask (a
    # second worker would only add its ~3 s of imports; spreading is the pool tests' subject)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        res = run_sweep(SMOKE, tmp_path, scheduler=cluster.scheduler_address, progress=False)
    assert res["n_ok"] == 12 and res["executor"].startswith("dask:")
    pd.testing.assert_frame_equal(results(pd.read_parquet(tmp_path / "summary.parquet")), results(serial))


#: events per task of the interrupted runs: ~0.05 s of simulation per task (0.25 s at 4e4
#: events) against the 10 ms polls that time the kill, so it lands after 3 of 16 tasks and
#: well before the last
RESUME_BOUNCES = 5000
RESUME = f"""backends = ["reference"]
seeds = [0, 1, 2, 3]
n_bounces = {RESUME_BOUNCES}
n_particles = 1
skip = 0
[vary]
"particle.restitution" = [0.6, 0.7, 0.8, 0.9]
"""


def test_resume_after_sigkill(tmp_path, no_plots):
    """Kill a pool run (whole process group) after some tasks; rerun does only the rest, same result."""
    path = sweep_file(tmp_path, RESUME)
    n = len(make_tasks(read_sweep(path)))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "bullet_salt", "sweep", str(path), "--out", str(out),
                             "--workers", "1", "--quiet"], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            # finished tables only (pathlib's glob also matches the hidden temporaries)
            if len([f for f in (out / "tasks").glob("*.parquet") if not f.name.startswith(".")]) >= 3:
                break
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    files = sorted((out / "tasks").iterdir())
    done = [f for f in files if not f.name.startswith(".")]
    assert 3 <= len(done) < n, "the kill must land mid-run"
    for f in files:  # finished tables read; anything else carries a temporary name
        if f.name.startswith("."):
            assert ".tmp" in f.name
        else:
            assert f.suffix == ".parquet" and len(read_table(f)) == RESUME_BOUNCES
    json.loads((out / "manifest.json").read_text())  # never half-written
    mtimes = {f.name: f.stat().st_mtime_ns for f in done}
    res = run_sweep(path, out, workers=0, progress=False)
    assert res["n_skipped"] == len(done) and res["n_ran"] == n - len(done) and res["n_failed"] == 0
    assert {f.name: f.stat().st_mtime_ns for f in done} == mtimes  # not rewritten
    assert not [f for f in (out / "tasks").iterdir() if f.name.startswith(".")]
    fresh = run_sweep(path, tmp_path / "fresh", workers=0, progress=False)
    assert fresh["n_ran"] == n
    pd.testing.assert_frame_equal(results(pd.read_parquet(out / "summary.parquet")),
                                  results(pd.read_parquet(tmp_path / "fresh" / "summary.parquet")))


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (from /proc: Linux)."""
    kids: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        kids.setdefault(ppid, []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        c = kids.get(todo.pop(), [])
        out += c
        todo += c
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
def test_sigterm_keeps_finished_tasks_ends_the_workers_and_exits_143(tmp_path, no_plots):
    """SIGTERM (kill, timeout, cluster schedulers) to the parent only is handled like Ctrl-C:
    exit 143, no worker (or other child) left, finished tables kept, and a resume reuses them."""
    path = sweep_file(tmp_path, RESUME.replace("seeds = [0, 1, 2, 3]", "seeds = [0, 1]"))
    n = len(make_tasks(read_sweep(path)))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "bullet_salt", "sweep", str(path), "--out", str(out),
                             "--workers", "2", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    deadline = time.monotonic() + 60
    children: set[int] = set()
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            children |= set(_descendants(proc.pid))
            if [f for f in (out / "tasks").glob("*.parquet") if not f.name.startswith(".")]:
                break
            time.sleep(0.01)
        children |= set(_descendants(proc.pid))
        proc.send_signal(signal.SIGTERM)              # the parent only, not its process group
        rc = proc.wait(30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert rc == 143, proc.stderr.read()
    assert "terminated" in proc.stderr.read()
    assert len(children) >= 2                          # the two pool workers (and mp's tracker)
    t = time.monotonic()
    while any(_alive(c) for c in children) and time.monotonic() - t < 10:
        time.sleep(0.05)
    assert not [c for c in children if _alive(c)], "a child process outlived the sweep"
    done = [f for f in (out / "tasks").glob("*.parquet") if not f.name.startswith(".")]
    assert 1 <= len(done) < n, "SIGTERM must land mid-run"
    res = run_sweep(path, out, workers=0, progress=False)
    assert res["n_skipped"] == len(done) and res["n_ran"] == n - len(done) and res["n_failed"] == 0


FAILING = """backends = ["reference", "bullet"]
seeds = [0]
n_bounces = 3
skip = 0
[options.bullet]
dt = 5e-5
[vary]
"plate.frequency" = [280.0, 2000.0]
"""


def test_failing_task_is_recorded_and_others_finish(tmp_path, no_plots):
    """dt = 50 µs exceeds 1/20 of the 2 kHz period: that Bullet task fails, the other three run."""
    path = sweep_file(tmp_path, FAILING)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out), "--workers", "0", "--quiet"]) == 1
    manifest = json.loads((out / "manifest.json").read_text())
    failed = [t for t in manifest["tasks"] if t["status"] == "failed"]
    assert manifest["n_done"] == 3 and len(failed) == 1
    bad = failed[0]
    assert bad["backend"] == "bullet" and bad["points"]["main"]["plate.frequency"] == 2000.0
    assert "too large" in bad["error"]
    assert "too large" in json.loads(error_file(out, bad["id"]).read_text())["error"]
    assert not task_file(out, bad["id"]).exists()
    assert len(pd.read_csv(out / "summary.csv")) == 3
    # a rerun retries only the failed task
    res = run_sweep(path, out, workers=0, progress=False)
    assert res["n_skipped"] == 3 and res["n_ran"] == 1 and res["n_failed"] == 1


# --- pool chunks ---------------------------------------------------------------------------------

TINY = """backends = ["reference"]
n_seeds = 40
n_bounces = 5
n_particles = 1
skip = 0
[vary]
"particle.restitution" = [0.9]
"""


def test_chunk_size_rule():
    from bullet_salt.studies.sweep import CHUNK_MAX, CHUNK_TARGET_S, chunk_size
    assert chunk_size([], 1000, 2) == 1                              # nothing measured yet
    assert chunk_size([CHUNK_TARGET_S / 10] * 5, 1000, 2) == 10     # about CHUNK_TARGET_S of work
    assert chunk_size([1e-9] * 5, 10_000, 2) == CHUNK_MAX
    assert chunk_size([10.0], 1000, 2) == 1                         # long tasks: one per call
    assert chunk_size([1e-3, 1e-3, 1e-3, 5.0] * 8, 1000, 2) == 1    # mixed fast/slow tasks: no chunks
    assert chunk_size([1e-3] * 31 + [5.0], 1000, 2) == CHUNK_MAX    # one slow outlier does not matter
    assert chunk_size([1e-9] * 5, 12, 2) == 3                       # the end still spreads over workers
    assert chunk_size([1e-9] * 5, 1, 2) == 1


def test_pool_chunks_tiny_tasks_and_equals_serial(tmp_path, no_plots, monkeypatch):
    """40 tasks of ~1 ms: the pool sends them in chunks (fewer calls than tasks) and the workers
    write the files; the summary equals the serial run's. (The chunk target is raised to 100 s
    of work so that the chunking does not depend on how fast a loaded machine runs a task; the
    rule itself is test_chunk_size_rule's.)"""
    from bullet_salt.studies.sweep import executors
    monkeypatch.setattr(executors, "CHUNK_TARGET_S", 100.0)
    path = sweep_file(tmp_path, TINY)
    serial = run_sweep(path, tmp_path / "serial", workers=0, progress=False)
    pool = run_sweep(path, tmp_path / "pool", workers=2, progress=False)
    assert serial["n_ok"] == pool["n_ok"] == 40
    chunks = [r["chunk"] for r in pool["results"]]
    assert chunks[0] == 1 and max(chunks) > 1                  # first call alone, then chunks
    assert os.getpid() not in {r["pid"] for r in pool["results"]}
    for r in pool["results"]:
        assert task_file(tmp_path / "pool", r["id"]).is_file()
    pd.testing.assert_frame_equal(results(pd.read_parquet(tmp_path / "pool" / "summary.parquet")),
                                  results(pd.read_parquet(tmp_path / "serial" / "summary.parquet")))


def crash_on_seed_5(chunk, out):
    """Pool call for the test below: runs the chunk, but the task of seed 5 kills its worker."""
    from bullet_salt.studies.sweep import run_task
    done = []
    for t in chunk:
        if t.payload["seed"] == 5:
            os._exit(3)
        done.append(run_task(t, out))
    return done


def test_dead_worker_fails_its_tasks_keeps_written_ones(tmp_path):
    from bullet_salt.studies.sweep import is_done, run_pool
    path = sweep_file(tmp_path, TINY)
    tasks = make_tasks(read_sweep(path))
    out = tmp_path / "out"
    (out / "tasks").mkdir(parents=True)
    got = list(run_pool(tasks, 2, False, out, call=crash_on_seed_5))
    assert sorted(r.id for r in got) == sorted(t.id for t in tasks)   # each task once
    seed = {t.id: t.payload["seed"] for t in tasks}
    by_id = {r.id: r for r in got}
    bad = next(i for i, s in seed.items() if s == 5)
    assert not by_id[bad].ok and "worker lost" in by_id[bad].error
    for r in got:                            # ok <=> its table is on disk and reads
        assert r.ok == is_done(out, r.id)
    assert any(r.ok for r in got)         # tasks finished before the crash are kept


def test_definition_key_sets_summary_and_reuses_tables(tmp_path, no_plots):
    """The sweep-file key ``definition`` changes the summary statistics, not the task ids: a rerun
    under the other definition recomputes the summaries from the stored tables."""
    from bullet_salt.studies.sweep import summary_row
    body = """backends = ["reference"]
seeds = [0]
n_bounces = 300
n_particles = 1
skip = 20
[set]
"particle.restitution" = 0.2
"particle.diameter" = 150e-6
[vary]
"particle.friction" = [0.1, 0.3]
"""
    flight = sweep_file(tmp_path, body, "flight.toml")
    landing = sweep_file(tmp_path, 'definition = "landing"\n' + body, "landing.toml")
    assert read_sweep(landing).definition == "landing" and read_sweep(flight).definition == "flight"
    assert [t.id for t in make_tasks(read_sweep(landing))] == [t.id for t in make_tasks(read_sweep(flight))]
    out = tmp_path / "out"
    run_sweep(landing, out, workers=0, progress=False)
    s_land = pd.read_parquet(out / "summary.parquet").set_index("id")
    res = run_sweep(flight, out, workers=0, progress=False)
    assert res["n_ran"] == 0                                    # the tables are reused
    s_fl = pd.read_parquet(out / "summary.parquet").set_index("id")
    for tid in s_land.index:
        df = read_table(task_file(out, tid))
        for s, d in ((s_land, "landing"), (s_fl, "flight")):
            want = summary_row(df, definition=d)
            assert s.loc[tid, "definition"] == d
            assert s.loc[tid, "resolved.distance.median"] == want["resolved.distance.median"]
    assert (s_land["resolved.mean_vx.median"] != s_fl["resolved.mean_vx.median"]).any()
    bad = sweep_file(tmp_path, 'definition = "camera"\n' + body, "bad.toml")
    with pytest.raises(ValueError, match="definition"):
        read_sweep(bad)


def test_streamed_stores_keep_the_event_stores_statistics(tmp_path, no_plots):
    """``store = "statistics"`` keeps one summary row per task and ``"resolved"`` the resolved
    bounces (float32), both streamed: counts and means equal the event store's summary,
    quantiles within the stream's bucket (docs/streaming.md), under both definitions; the
    definition is part of a streamed task's id."""
    from bullet_salt import lattice
    body = """backends = ["reference"]
seeds = [0]
n_bounces = 0
t_end = 20.0
n_particles = 2
skip = 20
[vary]
"particle.friction" = [0.1, 0.3]
"""
    summaries, ids = {}, {}
    for d in ("flight", "landing"):
        for store in ("events", "statistics", "resolved"):
            if d == "flight" and store == "resolved":
                continue
            path = sweep_file(tmp_path, f'store = "{store}"\ndefinition = "{d}"\n' + body, f"{d}-{store}.toml")
            out = tmp_path / f"{d}-{store}"
            run_sweep(path, out, workers=0, progress=False)
            s = pd.read_parquet(out / "summary.parquet").sort_values("particle.friction").reset_index(drop=True)
            summaries[d, store], ids[d, store] = s, list(s["id"])
            first = task_file(out, s["id"][0])
            if store == "statistics":
                t = read_table(first)
                assert len(t) == 1 and t["resolved.n_bounces"][0] == s["resolved.n_bounces"][0]
            elif store == "resolved":
                t = read_table(first)
                assert len(t) == s["resolved.n_bounces"][0] > 50
                assert t["height"].dtype == np.float32 and t["t"].dtype == np.float64
    assert ids["flight", "events"] == ids["landing", "events"]
    assert ids["flight", "statistics"] != ids["landing", "statistics"]
    for (d, store), s in summaries.items():
        ev = summaries[d, "events"]
        assert (s["definition"] == d).all()
        for c in ev.columns:
            if c.startswith("resolved.") or c in ("n_events", "simulated_time", "transport_velocity"):
                a, b = ev[c].to_numpy(dtype=float), s[c].to_numpy(dtype=float)
                if c.rsplit(".", 1)[-1] in ("q05", "median", "q95"):
                    tol = lattice.RELATIVE_ERROR * np.abs(a) + 2 * lattice.ABSOLUTE_ERROR_NEAR_ZERO
                    assert (np.abs(a - b) <= tol).all(), (d, store, c)
                else:
                    np.testing.assert_array_equal(a, b, err_msg=f"{d} {store} {c}")
    assert (summaries["flight", "statistics"]["resolved.mean_vx.mean"]
            != summaries["landing", "statistics"]["resolved.mean_vx.mean"]).any()


# --- MuJoCo --------------------------------------------------------------------------------------

MUJOCO = """backends = ["reference", "bullet", "mujoco"]
seeds = [0]
n_bounces = 8
n_particles = 2
skip = 0
[options.bullet]
dt = 1e-5
[options.mujoco]
dt = 1e-5
[vary]
"particle.diameter" = [500e-6, 10e-6]
"""


def test_mujoco_sweep_runs_and_refuses_what_it_cannot_run(tmp_path):
    """backend = "mujoco" in a sweep: its tasks run like PyBullet's (same summary columns, the
    table's solver is MuJoCo's, the first impact equals PyBullet's within the fixed-step bound),
    and the 10 µm particle at dt = 1e-5 (k dt = 0.013 > max_kdt = 2e-3) is a failed task whose
    error names the limit, while the other tasks finish."""
    pytest.importorskip("mujoco", reason="the MuJoCo backend needs the extra: pip install 'bullet-salt[mujoco]'")
    out = tmp_path / "out"
    res = run_sweep(sweep_file(tmp_path, MUJOCO), out, workers=0, progress=False)
    manifest = json.loads((out / "manifest.json").read_text())
    by = {(t["backend"], t["points"]["main"]["particle.diameter"]): t for t in manifest["tasks"]}
    assert res["n_ran"] == 6
    big = by[("mujoco", 500e-6)]
    assert big["status"] == "done", big
    small = by[("mujoco", 10e-6)]
    assert small["status"] == "failed" and "RefusedSetting" in small["error"] and "use dt <=" in small["error"]
    assert by[("bullet", 10e-6)]["status"] == "done"     # PyBullet's own rule runs 10 µm at 1e-5
    df = read_table(task_file(out, big["id"]))
    assert df.attrs["solver"]["name"] == "mujoco" and len(df) == 8 * 2
    bul = read_table(task_file(out, by[("bullet", 500e-6)]["id"]))
    a, b = df[df.particle == 0].iloc[0], bul[bul.particle == 0].iloc[0]   # same seed: same drop
    aw = 35e-6 * 2 * math.pi * 280
    assert abs(a.t - b.t) < 2e-5 and abs(a.vy_out - b.vy_out) < 0.02 * aw
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary["backend"]) == {"reference", "bullet", "mujoco"}
    maps = pd.read_csv(out / "maps.csv")
    assert "mujoco" in set(maps["backend"])
