"""Beds of grains (issue 25; docs/beds.md): the scene's ``Bed``, its refusals, the packing, the
tables of PyBullet and MuJoCo beds, determinism per seed, conservation in grain-grain collisions
(also across the periodic seam, through the twins) and the overlap monitor."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from bullet_salt import Bed, Particle, Plate, Scene, bed_state, simulate
from bullet_salt.errors import InputError, RefusedSetting
from bullet_salt.params import HEX_COVERAGE, bed_coverage, bed_layers, load_scene

ROOT_PAPER = __import__("pathlib").Path(__file__).resolve().parent.parent / "models" / "paper.toml"
PLATE = Plate(35e-6, 35e-6, 280.0)
GRAIN = Particle(500e-6, 2500.0, 0.85, 0.1)
D = GRAIN.diameter
SMALL = Scene(PLATE, GRAIN, bed=Bed(grains=12, length=8 * D, width=4 * D))
RUN = dict(n_bounces=None, t_end=0.03, skip=0, seed=4)
ENGINES = ["bullet", "mujoco"]      # mujoco: skipped without the optional extra


def _engine(name):
    if name == "mujoco":
        pytest.importorskip("mujoco")
    return name


# --- the scene -----------------------------------------------------------------------------------

def test_bed_parameters_coverage_and_layers():
    bed = Bed.for_coverage(1.0, D, 20 * D, 10 * D)
    s = Scene(PLATE, GRAIN, bed=bed)
    assert bed.grains == round(200 / (math.pi / 4))
    assert bed_coverage(s) == pytest.approx(1.0, rel=0.01)
    assert bed_layers(s) == pytest.approx(1.0 / HEX_COVERAGE, rel=0.01)
    assert bed_coverage(Scene(PLATE, GRAIN)) == 0.0
    for bad in (dict(grains=0, length=1e-2, width=1e-2), dict(grains=3, length=-1.0, width=1e-2),
                dict(grains=3, length=1e-2, width=1e-2, wall_friction=-0.1),
                dict(grains=3, length=1e-2, width=1e-2, agitation=-1.0)):
        with pytest.raises(InputError, match="Bed"):
            Bed(**bad)
    with pytest.raises(InputError, match="at least 2 grain diameters"):
        Scene(PLATE, GRAIN, bed=Bed(grains=3, length=1.5 * D, width=4 * D))


def test_no_bed_keeps_the_scene_dict_and_a_bed_round_trips():
    plain = Scene(PLATE, GRAIN)
    assert "bed" not in plain.to_dict()
    assert Scene.from_dict(SMALL.to_dict()) == SMALL
    assert plain.replace(**{"bed.grains": 5, "bed.length": 4 * D, "bed.width": 2 * D}).bed == \
        Bed(grains=5, length=4 * D, width=2 * D)


def test_scene_file_bed_section(tmp_path):
    text = (tmp_path / "s.toml")
    text.write_text("[plate]\nax = 35e-6\nay = 35e-6\nfrequency = 280.0\n"
                    "[particles.A]\ndiameter = 5e-4\ndensity = 2500.0\nrestitution = 0.8\nfriction = 0.1\n"
                    "[bed]\ncoverage = 0.5\nlength = 0.01\nwidth = 0.005\n")
    s = load_scene(text, "A")
    assert bed_coverage(s) == pytest.approx(0.5, rel=0.02)
    text.write_text(text.read_text() + "grains = 10\n")
    with pytest.raises(InputError, match="exactly one of 'bed.grains' and 'bed.coverage'"):
        load_scene(text, "A")
    text.write_text(text.read_text().replace("grains = 10\n", "").replace("width = 0.005", "width = -1"))
    with pytest.raises(InputError, match="bed.width"):
        load_scene(text, "A")


def test_the_reference_refuses_a_bed_naming_the_engines():
    with pytest.raises(RefusedSetting, match="cannot run a bed.*bullet"):
        simulate(SMALL, backend="reference", **RUN)
    with pytest.raises(InputError, match="n_particles must be 1"):
        simulate(SMALL, backend="bullet", n_particles=2, **RUN)
    with pytest.raises(InputError, match="initial_state must be None"):
        simulate(SMALL, backend="bullet", initial_state={"t": 0, "x": 0, "y": 1e-3, "vx": 0, "vy": 0},
                 n_bounces=None, t_end=0.01)
    for opts, what in (({"stepping": "event"}, "stepping='fixed'"), ({"rotation": True}, "rotation")):
        with pytest.raises(RefusedSetting, match=what):
            simulate(SMALL, backend="bullet", **RUN, **opts)


def test_packing_is_seeded_inside_the_strip_and_overlap_free():
    from bullet_salt.backends.stepping import pack_grains
    s = SMALL.replace(bed=Bed(grains=150, length=8 * D, width=4 * D))
    a, b, c = (pack_grains(s, seed, 1e-6) for seed in (1, 1, 2))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    r = 0.5 * D / 1e-6
    d = np.sqrt(((a[:, None, :] - a[None, :, :]) ** 2).sum(-1)) + np.eye(len(a)) * 1e9
    assert d.min() >= 2 * r
    assert (np.abs(a[:, 0]) <= 4 * D / 1e-6).all() and (np.abs(a[:, 1]) <= 2 * D / 1e-6 - r + 1e-9).all()
    assert (a[:, 2] >= r).all()


# --- runs -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("engine", ENGINES)
def test_a_bed_run_gives_the_per_grain_table_and_the_bed_state(engine):
    df = simulate(SMALL, backend=_engine(engine), **RUN)
    assert {"grain", "loaded"} <= set(df.columns)
    assert (df["grain"] == df["particle"]).all() and df["particle"].max() < 12
    assert df.attrs["plausibility"] == {"rebound_above_restitution": 0, "non_finite": 0, "below_plate": 0,
                                        "grain_overlap": 0}
    st = bed_state(df)
    from bullet_salt.backends.stepping import STATE_COLUMNS
    assert tuple(st.columns) == STATE_COLUMNS and len(st) > 10
    bed = df.attrs["bed"]
    assert bed["grains"] == 12 and bed["coverage"] == pytest.approx(bed_coverage(SMALL))
    assert bed["settle"]["steps"] > 0 and bed["max_overlap_m"] <= bed["overlap_tolerance_m"]
    assert st["t"].iloc[0] == pytest.approx(bed["drive_start_s"])
    # settled before the drive: grains rest on the plate, centres about D/2 above it
    assert st["height_mean"].iloc[0] == pytest.approx(0.5 * D, rel=0.05)
    assert len(bed["collisions"]["per_grain"]) == 12


@pytest.mark.parametrize("engine", ENGINES)
def test_a_bed_is_deterministic_per_seed(engine):
    a = simulate(SMALL, backend=_engine(engine), **RUN)
    b = simulate(SMALL, backend=engine, **RUN)
    c = simulate(SMALL, backend=engine, **{**RUN, "seed": 5})
    pd.testing.assert_frame_equal(a, b)
    assert a.attrs["bed"]["state"] == b.attrs["bed"]["state"]
    assert a.attrs["bed"]["state"] != c.attrs["bed"]["state"]


def test_the_overlap_check_can_fail(monkeypatch):
    """With a zero tolerance every touching pair counts: the monitor's grain_overlap is live."""
    import bullet_salt.backends.bullet.bed as bb
    dense = SMALL.replace(bed=Bed(grains=60, length=8 * D, width=4 * D))
    monkeypatch.setattr(bb, "overlap_tolerance", lambda scene, dt: 0.0)
    df = simulate(dense, backend="bullet", **RUN)
    assert df.attrs["plausibility"]["grain_overlap"] > 0


# --- conservation in grain-grain collisions -------------------------------------------------------

def _world(engine, scene, dt=1e-5):
    if engine == "bullet":
        from bullet_salt.backends.bullet import BulletBed, BulletSettings, choose_units
        st = BulletSettings()
        return BulletBed(scene, dt, st, choose_units(scene, dt, st))
    from bullet_salt.backends.mujoco import MujocoBed, MujocoSettings, choose_units
    st = MujocoSettings()
    return MujocoBed(scene, dt, st, choose_units(scene, dt, st), friction_correction=True)


def _collide(engine, e, mu, v1, v2, p1, p2, steps=400, twins=()):
    """Two grains in flight (no drag, far above the plate) set on a collision course; returns
    their velocities [n, 3] before and after (internal units) and the world."""
    scene = Scene(PLATE, Particle(D, 2500.0, e, mu), drag=False,
                  bed=Bed(grains=2, length=20 * D, width=20 * D))
    w = _world(_engine(engine), scene)
    pos = np.array([p1, p2], dtype=float) * (D / w.units.length)
    pos[:, 2] += 400.0 * D / w.units.length
    vel = np.array([v1, v2], dtype=float) / w.units.velocity
    w.place_grains(pos, vel)
    w.assign_twins(np.asarray(twins, dtype=np.int64))
    advance = w.stepper(set())
    before = w.grain_arrays()[1]
    for _ in range(steps):
        advance(0.0, 0.0, 0.0, 0.0)
    after = w.grain_arrays()[1]
    if hasattr(w, "close"):
        w.close()
    return before, after, w, steps * w.dt


#: relative tolerance of energy conservation in an elastic collision: PyBullet's sequential
#: impulse solves a binary contact exactly (round-off); MuJoCo's impedance 0.9999 keeps 1 - 1e-4 of
#: the restitution impulse (measured 2e-4 relative loss of the relative speed)
ELASTIC_RTOL = {"bullet": 1e-9, "mujoco": 5e-4}


@pytest.mark.parametrize("engine", ENGINES)
def test_elastic_frictionless_collision_in_flight_conserves_momentum_and_energy(engine):
    v1, v2 = [0.05, 0.01, -0.02], [-0.04, 0.0, 0.03]
    b, a, w, t = _collide(engine, 1.0, 0.0, v1, v2, [-1.0, 0.0, 0.0], [0.3, 0.2, 0.1])
    g = w.g * t                           # both grains fall alike: the total momentum gains 2 m g t
    p_b, p_a = b.sum(axis=0), a.sum(axis=0) + [0.0, 0.0, 2 * g]
    scale = np.abs(b).max()
    assert np.abs(p_a - p_b).max() <= 1e-9 * scale
    rel_b, rel_a = np.linalg.norm(b[0] - b[1]), np.linalg.norm(a[0] - a[1])
    assert not np.allclose(a[0] - a[1], b[0] - b[1])       # they did collide
    assert rel_a == pytest.approx(rel_b, rel=ELASTIC_RTOL[engine])


@pytest.mark.parametrize("engine", ENGINES)
def test_frictional_collision_conserves_momentum_and_loses_energy(engine):
    v1, v2 = [0.05, 0.02, -0.02], [-0.04, -0.01, 0.03]
    b, a, w, t = _collide(engine, 0.7, 0.5, v1, v2, [-1.0, 0.0, 0.0], [0.3, 0.4, 0.1])
    p_a = a.sum(axis=0) + [0.0, 0.0, 2 * w.g * t]
    assert np.abs(p_a - b.sum(axis=0)).max() <= 1e-9 * np.abs(b).max()
    assert np.linalg.norm(a[0] - a[1]) < 0.95 * np.linalg.norm(b[0] - b[1])


@pytest.mark.parametrize("engine", ENGINES)
def test_a_collision_across_the_periodic_seam_through_a_twin(engine):
    """Grain 0 near +L/2 moving +x, grain 1 at rest just past -L/2: they meet across the seam
    (through grain 0's twin at x - L); head-on elastic: the velocities are exchanged."""
    lx = 20.0
    b, a, w, t = _collide(engine, 1.0, 0.0, [0.05, 0.0, 0.0], [0.0, 0.0, 0.0],
                          [0.5 * lx - 0.6, 0.0, 0.0], [-0.5 * lx + 0.6, 0.0, 0.0], twins=[0])
    v = 0.05 / w.units.velocity
    assert a[0, 0] == pytest.approx(0.0, abs=ELASTIC_RTOL[engine] * v * 4)
    assert a[1, 0] == pytest.approx(v, rel=ELASTIC_RTOL[engine] * 4)


# --- streamed statistics, the dilute limit ---------------------------------------------------------

def test_streamed_statistics_of_a_bed_equal_the_tables():
    from bullet_salt import run_statistics
    from bullet_salt.stats import bounce_statistics
    st = run_statistics(SMALL, "bullet", t_end=RUN["t_end"], skip=0, seed=4)
    tb = bounce_statistics(simulate(SMALL, backend="bullet", **RUN))
    assert st["run"]["n_particles"] == 12 and "bed" in st["run"]["attrs"]
    assert st["all"]["n_bounces"] == tb["all"]["n_bounces"] > 0
    assert st["all"]["rise"]["mean"] == tb["all"]["rise"]["mean"]
    assert st["plausibility"]["grain_overlap"] == 0


def test_the_dilute_limit_reproduces_the_single_grain_statistics():
    """8 grains at coverage 0.008 on the industrial trough (Γ = 2.5) against 8 independent
    particles in the same engine and step: mean transport velocity within 3 combined standard
    errors (measured 1.5), the resolved bounces' median rise within 1 %, backward fractions
    within 3 binomial standard errors; no grain met another."""
    from bullet_salt.stats import bounce_statistics
    from bullet_salt.studies.beds import case_scenes
    from bullet_salt.studies.rotation import mean_sem, transport_velocities
    sc = case_scenes(ROOT_PAPER)["sugar"]
    d = sc.particle.diameter
    run = dict(n_bounces=None, t_end=2.0, skip=20, dt=5e-5)
    bed = simulate(sc.replace(bed=Bed(grains=8, length=40 * d, width=20 * d)), "bullet", **run)
    one = simulate(sc, "bullet", n_particles=8, seed=1, **run)
    a, b = mean_sem(transport_velocities(bed)), mean_sem(transport_velocities(one))
    assert abs(a["mean"] - b["mean"]) <= 3.0 * math.hypot(a["sem"], b["sem"])
    sa, sb = bounce_statistics(bed)["resolved"], bounce_statistics(one)["resolved"]
    assert sa["rise"]["median"] == pytest.approx(sb["rise"]["median"], rel=0.01)
    p, n = sb["backward_fraction"], sa["n_bounces"]
    assert abs(sa["backward_fraction"] - p) <= 3.0 * math.sqrt(p * (1 - p) / n) + 1.0 / n
    assert bed.attrs["bed"]["collisions"]["grain_grain"] <= 2


# --- the study ------------------------------------------------------------------------------------

def test_crossovers_find_where_each_model_holds():
    from bullet_salt.studies.beds import crossovers
    pts = pd.DataFrame({"engine": "bullet", "coverage": [0.01, 0.1, 1.0, 3.0], "grains": [1, 10, 100, 300],
                        "velocity": [0.100, 0.101, 0.080, 0.050], "velocity_sem": [0.002] * 4})
    x = crossovers(pts, {"mean": 0.1, "sem": 0.001}, 0.052)
    assert x["single_holds"] == [0.01, 0.1] and x["departs_single"] == 1.0
    assert x["reaches_classical"] == 3.0 and x["classical_holds"] == [3.0]
    assert x["departs_engine_single"] == 1.0
    assert crossovers(pts, {"mean": 0.1, "sem": 0.001}, None)["reaches_classical"] is None


def test_bed_study_quick_from_the_command_line(tmp_path, monkeypatch):
    """The command end to end in this process at a plan shorter than --quick (the same settings
    and points, 2 plate periods of which 0.5 transient instead of 6 and 2: the test checks the
    outputs, not their numbers)."""
    import json
    from dataclasses import replace

    from bullet_salt.cli import main
    from bullet_salt.studies import beds
    monkeypatch.setattr(beds, "PLANS", replace(beds.PLANS, quick=replace(beds.PLANS.quick, t_sim=2.0, t_skip=0.5)))
    out = tmp_path / "bed"
    assert main(["bed", "--out", str(out), "--quick", "--workers", "0"]) == 0
    res = json.loads((out / "bed.json").read_text())
    assert set(res["cases"]) == {"A", "sugar"}
    pts = pd.DataFrame(res["points"])
    assert len(pts) == 6 and (pts["implausible"] == 0).all() and (pts["grains"].iloc[:3] >= 1).all()
    assert (out / "bed_chart.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| bullet |" in (out / "bed.md").read_text()
    for c in res["cases"].values():
        assert c["reference"]["n"] == 4 and math.isfinite(c["reference"]["mean"])
