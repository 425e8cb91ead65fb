"""The plausibility monitor (bullet_salt.plausibility) and the PyBullet stiff-drag refusal (issue 11).

Monitor: every table carries all check names with zeros on clean runs; a deliberately broken
coupling and a corrupted reading trip it; non-finite values are counted, not crashed on;
strict=True raises naming the event; the CLI prints one warning line (and with --strict exits 3
with one line). Refusal: fixed stepping beyond ``max_accurate_dt`` is a RefusedSetting (an
InputError) naming dt, τ, dt/τ, the largest accurate dt and stepping="event"; the CLI exits 2
with that line and a sweep records the task as failed."""
from __future__ import annotations

import math
import types
from pathlib import Path

import numpy as np
import pytest

from bullet_salt import load_scene, simulate
from bullet_salt import plausibility as P
from bullet_salt.backends import bullet as B
from bullet_salt.cli import EXIT_IMPLAUSIBLE, main
from bullet_salt.errors import ImplausibleResult, InputError, RefusedSetting
from bullet_salt.events import build_table
from bullet_salt.io import default_scene
from bullet_salt.params import Fluid, Particle, Plate, Scene
from bullet_salt.studies.cases import REFUSAL_PARTS

PAPER = default_scene()

START = {"t": [0.0], "x": [0.0], "y": [30e-6], "vx": [0.0], "vy": [0.0]}   # 30 µm above the centre


def stiff(diameter: float, e: float = 0.5) -> Scene:
    return Scene(Plate(ax=35e-6, ay=35e-6, frequency=280.0),
                 Particle(diameter=diameter, density=2500.0, restitution=e, friction=0.1), Fluid())


@pytest.fixture(scope="module")
def scene_a():
    return load_scene(PAPER, "A")


# ---------------------------------------------------------------- the monitor

@pytest.mark.parametrize("backend,opts", [("reference", {}), ("bullet", {}), ("bullet", {"stepping": "event"})])
def test_clean_runs_have_every_name_with_zeros(scene_a, backend, opts):
    df = simulate(scene_a, backend=backend, n_bounces=30, n_particles=2, seed=3, skip=0, **opts)
    assert df.attrs["plausibility"] == {name: 0 for name in P.CHECKS}


def test_reference_never_trips_on_stiff_drag_or_chatter():
    for sc in (stiff(1e-6), stiff(0.5e-6, e=0.9), load_scene(PAPER, "C")):
        df = simulate(sc, n_bounces=500, initial_state=START, t_end=0.3)
        assert not any(df.attrs["plausibility"].values()), df.attrs["plausibility"]


@pytest.mark.parametrize("plate,particle,fluid,gravity,drag,seed", [
    # ω t ≈ 1.1e10 rad at the impacts: y_s must come from the row's phase, not from ω t
    ((1.1592874168259236e-07, 0.8485850949231278, 26147.243689355255, 135.27672130730207),
     (5.195926207734116e-07, 6776.7881797995005, 0.4699023575869654, 0.0), 4.65775805071107e-07, 14.339303520023533,
     False, 1233081388),
    # ended by n_bounces in contact: the final state's t is not the time of its y (not checked)
    ((0.00041723711014396913, 0.2151369696509561, 1.9476177889289148, -97.77222200631911),
     (1.2544272526566834e-06, 4209.478185571877, 0.29986760746385965, 0.0), 0.008423513570187871, 44.94099452267729,
     True, 4048075625)])
def test_reference_is_clean_on_found_edge_scenes(plate, particle, fluid, gravity, drag, seed):
    sc = Scene(Plate(*plate), Particle(*particle), Fluid(fluid), gravity=gravity, drag=drag)
    df = simulate(sc, n_bounces=15, seed=seed, skip=0)
    assert not any(df.attrs["plausibility"].values()), df.attrs["plausibility"]


def test_force_drag_beyond_two_tau_trips_the_monitor():
    """Explicit drag at dt/τ = 3.2 (D = 2 µm, dt = 1e-4 s) diverges: Bullet pushes the sphere
    through the plate; the same scene with the exact coupling is refused instead."""
    sc = stiff(2e-6)
    df = simulate(sc, backend="bullet", n_bounces=10, initial_state=START, dt=1e-4,
                  drag_coupling="force", t_end=0.01)
    counts = df.attrs["plausibility"]
    assert counts["below_plate"] > 0, counts
    with pytest.raises(ImplausibleResult, match="below_plate: particle 0"):
        simulate(sc, backend="bullet", n_bounces=10, initial_state=START, dt=1e-4,
                 drag_coupling="force", t_end=0.01, strict=True)
    with pytest.raises(ValueError, match="stepping=\"event\""):
        simulate(sc, backend="bullet", n_bounces=10, initial_state=START, dt=1e-4)


def test_old_rebound_reading_trips_the_monitor(monkeypatch):
    """The pre-issue-11 reading (the whole post-solve velocity carried back with the drag law
    over t_n + dt/2 - t_c while the plate is undamped) at dt/τ = 1.3 gave rebounds of 2.7 Aω."""
    sc = stiff(1e-6)
    orig = B.BulletWorld.__init__
    monkeypatch.setattr(B.BulletWorld, "__init__",
                        lambda self, *a, damp_plate=False, **k: orig(self, *a, damp_plate=False, **k))
    df = simulate(sc, backend="bullet", n_bounces=30, initial_state=START, dt=1e-5,
                  refuse_inaccurate=False)
    assert df.attrs["plausibility"]["rebound_above_restitution"] > 0
    with pytest.raises(ImplausibleResult) as exc:
        simulate(sc, backend="bullet", n_bounces=30, initial_state=START, dt=1e-5,
                 refuse_inaccurate=False, strict=True)
    msg = str(exc.value)
    for part in ("rebound_above_restitution", "particle 0", "bounce ", "t = ", "vy_in", "vy_out", "vsy"):
        assert part in msg, msg


def _corrupt_reference(monkeypatch, column: str, row: int, value):
    """Make the registered reference backend corrupt one cell of every table it returns."""
    from bullet_salt import backends
    engine = backends.get("reference")
    orig = engine.run

    def run(*a, **k):
        df = orig(*a, **k)
        df.loc[row, column] = value if not callable(value) else value(df.loc[row, column])
        return df
    monkeypatch.setattr(engine, "run", run)


def test_a_corrupted_rebound_is_counted_once_and_named(scene_a, monkeypatch):
    ref = simulate(scene_a, n_bounces=20, seed=1)
    i = int(np.flatnonzero((ref.kind == "impact").to_numpy())[3])
    r = ref.iloc[i]
    # 1e-6 Aω above what e allows: far above round-off (1e-9), so it must count
    bad = r.vsy + scene_a.particle.restitution * abs(r.vy_in - r.vsy) + 1e-6 * scene_a.plate.speed_amplitude
    _corrupt_reference(monkeypatch, "vy_out", i, bad)
    df = simulate(scene_a, n_bounces=20, seed=1)
    assert df.attrs["plausibility"] == {"rebound_above_restitution": 1, "non_finite": 0, "below_plate": 0}
    with pytest.raises(ImplausibleResult, match=f"particle 0, bounce {i} \\(impact\\), t = {float(r.t)!r}"):
        simulate(scene_a, n_bounces=20, seed=1, strict=True)


@pytest.mark.parametrize("column,value,name", [("vy_out", math.nan, "non_finite"), ("x", math.inf, "non_finite"),
                                               ("y", -1e-3, "below_plate")])
def test_non_finite_and_below_plate_are_counted_not_crashed_on(scene_a, monkeypatch, column, value, name):
    _corrupt_reference(monkeypatch, column, 5, value)
    df = simulate(scene_a, n_bounces=20, seed=1)
    assert df.attrs["plausibility"][name] == 1 and sum(df.attrs["plausibility"].values()) == 1


def test_table_with_nan_builds_and_is_counted(scene_a):
    n = 4
    data = {k: np.zeros(n) for k in ("t", "phase", "x", "y", "vx_in", "vy_in", "vx_out", "vy_out",
                                     "vsx", "vsy", "height")}
    data["t"] = np.arange(n) * 1e-3
    data["vy_in"][:] = -0.1
    data["vy_out"][:] = 0.05
    data["vy_out"][2] = np.nan
    data["x"][3] = np.inf
    data.update(particle=np.zeros(n, dtype=np.int64), kind_code=np.zeros(n, dtype=np.int64),
                contact=np.zeros(n, dtype=bool))
    scene = scene_a.replace(**{"plate.ax": 0.0, "plate.ay": 0.0})
    counts, first = P.evaluate(build_table(data, {}), scene)
    assert counts == {"rebound_above_restitution": 0, "non_finite": 2, "below_plate": 0}
    assert first.startswith("non_finite: particle 0, bounce 2")


def test_max_restitution_takes_the_scatter_into_account(scene_a):
    assert P.max_restitution(scene_a) == scene_a.particle.restitution
    spread = types.SimpleNamespace(particle=types.SimpleNamespace(restitution=0.5, restitution_spread=1e-3))
    assert P.max_restitution(spread) == 1.0


def test_cli_prints_one_warning_line(tmp_path, capsys, monkeypatch):
    _corrupt_reference(monkeypatch, "vy_out", 4, math.nan)
    rc = main(["simulate", "--scene", str(PAPER), "--bounces", "20", "--out", str(tmp_path / "e.csv")])
    out = capsys.readouterr().out
    warn = [ln for ln in out.splitlines() if ln.startswith("warning: implausible results")]
    assert rc == 0 and warn == ["warning: implausible results: non_finite = 1 (df.attrs['plausibility']; "
                                "docs/plausibility.md)"]


def test_cli_strict_exits_3_with_one_line_and_writes_nothing(tmp_path, capsys, monkeypatch):
    """--strict: a result the physics cannot produce is neither a bug (exit 1, traceback) nor
    bad input (exit 2): one line naming the first violation, exit 3, no table."""
    _corrupt_reference(monkeypatch, "vy_out", 4, math.nan)
    out = tmp_path / "e.csv"
    rc = main(["simulate", "--scene", str(PAPER), "--bounces", "20", "--strict", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == EXIT_IMPLAUSIBLE == 3 and len(err) == 1, err
    assert "implausible result" in err[0] and "non_finite: particle 0, bounce 4" in err[0]
    assert "Traceback" not in err[0] and not out.exists()


def test_cli_prints_no_warning_on_a_clean_run(tmp_path, capsys):
    assert main(["simulate", "--scene", str(PAPER), "--bounces", "20", "--out", str(tmp_path / "e.csv")]) == 0
    assert "warning:" not in capsys.readouterr().out
    # --strict on a clean run writes the table as usual
    assert main(["simulate", "--scene", str(PAPER), "--bounces", "20", "--strict",
                 "--out", str(tmp_path / "s.csv")]) == 0 and (tmp_path / "s.csv").exists()


# ---------------------------------------------------------------- the refusal rule

def test_refusal_names_the_limit_and_the_way_out():
    sc = stiff(1e-6)
    with pytest.raises(RefusedSetting) as exc:      # an InputError: bad input, CLI exit 2
        simulate(sc, backend="bullet", n_bounces=3, initial_state=START, dt=1e-5)
    assert isinstance(exc.value, InputError) and isinstance(exc.value, ValueError)
    msg = str(exc.value)
    assert all(p in msg for p in REFUSAL_PARTS), msg
    assert "tau = 7.72e-06 s" in msg and "dt/tau = 1.3" in msg
    dt_max = B.max_accurate_dt(sc)
    assert f"{dt_max:.3g} s" in msg
    # just below the limit it runs; event stepping has no limit
    simulate(sc, backend="bullet", n_bounces=1, initial_state=START, dt=0.999 * dt_max, t_end=2e-4)
    df = simulate(sc, backend="bullet", n_bounces=5, initial_state=START, dt=1e-5, stepping="event")
    assert len(df) == 5 and not any(df.attrs["plausibility"].values())


def test_rule_bound_and_defaults():
    for name in "ABC":     # the paper particles: no limit below 1/20 of the period
        sc = load_scene(PAPER, name)
        assert B.max_accurate_dt(sc) == pytest.approx(0.05 * sc.plate.period)
    sc = stiff(1e-6)
    dt_max = B.max_accurate_dt(sc)
    assert 0.01 < dt_max / sc.tau < 0.05          # stiff drag: dt <= ~0.02 τ (docs/bullet_stiff_drag.md)
    assert B.impact_error_bound(sc, dt_max) == pytest.approx(B.accuracy_target(sc, dt_max), rel=1e-6)
    # drag-free bound: (1 + e)(ay ω |1 - e^{iωdt/2}| + g dt/2), the docs/bullet.md model
    free = load_scene(PAPER, "A").replace(drag=False)
    p, dt = free.plate, 1e-5
    want = (1 + 0.876) * (p.ay * p.omega * 2 * math.sin(p.omega * dt / 4) + 9.81 * dt / 2)
    assert B.impact_error_bound(free.replace(**{"particle.restitution": 0.876}), dt) == pytest.approx(want, rel=1e-12)
    # the bound grows with dt and with the drag rate
    dts = np.geomspace(1e-7, 1e-4, 7)
    b = [B.impact_error_bound(sc, d) for d in dts]
    assert all(x < y for x, y in zip(b, b[1:]))
    assert B.impact_error_bound(stiff(1e-6), 1e-6) > B.impact_error_bound(stiff(3e-6), 1e-6)


def test_cli_refusal_exits_2_with_one_line(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text("[plate]\nax = 35e-6\nay = 35e-6\nfrequency = 280.0\n\n[particles.P]\n"
                     "diameter = 1e-6\ndensity = 2500.0\nrestitution = 0.5\nfriction = 0.1\n")
    rc = main(["simulate", "--scene", str(scene), "--particle", "P", "--backend", "bullet", "--dt", "1e-5",
               "--bounces", "3", "--out", str(tmp_path / "e.csv")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "largest accurate dt" in err[0] and 'stepping="event"' in err[0]
    assert not (tmp_path / "e.csv").exists()


def test_sweep_records_a_refused_task_as_failed_with_the_message():
    from bullet_salt.studies.sweep import Task, run_task
    sc = stiff(1e-6)
    task = Task("t0", {"scene": sc.to_dict(), "backend": "bullet", "n_bounces": 3, "t_end": None,
                       "n_particles": 1, "seed": 0, "skip": 0, "options": {"dt": 1e-5}})
    res = run_task(task)
    assert res.ok is False and res.error.startswith("RefusedSetting: dt = 1e-05 s is too large")
    assert all(p in res.error for p in REFUSAL_PARTS)
