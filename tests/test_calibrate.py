"""Calibration: synthetic recovery (a fit must recover its own truth), noise model, CLI contracts."""
import json
import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from bullet_salt.studies import calibrate as C
from bullet_salt import stats
from bullet_salt.cli import main
from bullet_salt.params import Particle, Plate, Scene, load_scene, read_scene_file
from bullet_salt.simulate import simulate

from conftest import PAPER

# Explicit A-like truth (500 µm glass, paper plate), independent of the fitted values in paper.toml.
A_LIKE = Scene(Plate(35e-6, 35e-6, 280.0), Particle(500e-6, 2500.0, 0.8, 0.12))
# Explicit chattering particle (the provisional C: 150 µm, e = 0.2): chatter, contact and releases.
C_LIKE = Scene(Plate(35e-6, 35e-6, 280.0), Particle(150e-6, 1000.0, 0.2, 0.125))


def test_paper_targets_cover_every_reported_number():
    """Every particle has the text's numbers: 2 height, 2 distance ends, ratios, Fig. 4-8, Fig. 1."""
    names = {t.name for t in C.PAPER_TARGETS}
    assert len(names) == len(C.PAPER_TARGETS)
    for p in "ABC":
        got = {t.name.split(".", 1)[1] for t in C.targets_for(p)}
        assert {"height.max", "distance.min", "distance.max", "backward_fraction", "down_fraction",
                "incident_vy.median", "rebound_vx.median", "mean_vx.median", "fig7_threshold",
                "phase.min", "phase.max", "height.max5"} <= got
    a = {t.name: t for t in C.targets_for("A")}
    assert a["A.incident_vy.median"].value == pytest.approx(0.18)
    assert a["A.fig7_threshold"].value == pytest.approx(0.029)
    # range ends carry the reading noise 0.1 x span on top of rounding; medians only rounding
    assert a["A.height.max"].floor_sigma == pytest.approx(math.hypot(1e-3 / math.sqrt(12), 0.1 * 8e-3))
    assert a["A.rebound_vx.median"].floor_sigma == pytest.approx(1e-3 / math.sqrt(12))
    assert not a["A.height.max5"].fit and not a["A.height.min"].fit


def test_first_resolved_keeps_exactly_n_resolved_bounces():
    sc = load_scene(PAPER, "B")
    df = simulate(sc, n_bounces=400, seed=3)
    res = stats.Resolution()
    for n in (1, 17, 60):
        cut = C.first_resolved(df, n, res)
        assert int(stats.resolved_mask(cut, res).sum()) == n
        assert stats.resolved_mask(df, res)[len(cut) - 1]  # ends at the start of the n-th bounce


def test_first_resolved_and_camera_table_landing_definition():
    """Landing definition: the cut holds exactly n bounces and ends at the landing closing the n-th;
    the camera table has one row per landing-to-landing bounce."""
    df = simulate(C_LIKE, n_bounces=300, seed=3)
    assert df["contact"].any() and (df["kind"] == "release").any()
    res = stats.Resolution()
    for n in (1, 9, 25):
        cut = C.first_resolved(df, n, res, "landing")
        assert stats.ratios(cut, res, True, "landing")["n_bounces"] == n
        assert stats.landing_bounces(df, res)["landing"][len(cut) - 1]   # ends at a visible landing
        assert (stats.quantity_values(cut, res, True, "landing")["distance"]
                == stats.quantity_values(df, res, True, "landing")["distance"][:n]).all()
    cam = C.camera_table(df, res, "landing")
    v = stats.landing_values(df, res)
    assert len(cam) == len(v["distance"]) and (cam["distance_m"].to_numpy() == v["distance"]).all()
    assert (cam["mean_vx_m_s"].to_numpy() == v["mean_vx"]).all()
    with pytest.raises(ValueError, match="definition"):
        C.FitSettings(definition="camera")
    with pytest.raises(ValueError, match="height_reference"):
        C.FitSettings(height_reference="top")


def test_height_reference_rise_reads_rise():
    sc = C_LIKE
    df = simulate(sc, n_bounces=300, n_particles=2, seed=4)
    t = [C.Target("C", "C.height.max", "-", "height", "max", "range", 1e-3)]
    h = C.sample_values(df, t, sc, stats.Resolution(), "landing", "height")[:, 0]
    r = C.sample_values(df, t, sc, stats.Resolution(), "landing", "rise")[:, 0]
    want = [stats.quantity_values(C.first_resolved(g.reset_index(drop=True), 200, stats.Resolution(), "landing"),
                                  definition="landing")["rise"].max() for _, g in df.groupby("particle")]
    assert r.tolist() == want and not np.array_equal(h, r)


def test_unconstrained_tau_keeps_material_density(tmp_path, monkeypatch):
    """σ(log10 τ) above TAU_SIGMA_LIMIT: e, μ are refitted at the material density and that row is
    the one written into the scene, with the bound; provenance holds no machine path or date."""
    calls = []

    def fake_fit(scene, targets, names, settings, log=lambda s: None):
        calls.append((list(names), scene.particle.density, settings.definition))
        sig = {"e": 0.03, "mu": 0.01, "log10_tau": 0.32}
        return {"names": list(names), "params": {n: 0.5 for n in names},
                "sigma_curvature": {n: sig[n] for n in names}, "sigma_seeds": {n: math.nan for n in names},
                "chi2": 6.0, "dof": 13, "n_fitted_targets": 16, "scene": scene.to_dict(),
                "residuals": [{"target": "x", "off_3sigma": False}]}

    monkeypatch.setattr(C.pipeline, "fit", fake_fit)  # calibrate() looks fit up there
    scene = tmp_path / "s.toml"
    scene.write_text(PAPER.read_text())
    out = tmp_path / "o"
    assert main(["calibrate", "--quiet", "--particle", "A", "--out", str(out), "--scene", str(scene),
                 "--definition", "landing", "--write-scene"]) == 0
    assert calls[0][0] == ["e", "mu", "log10_tau"] and calls[1] == (["e", "mu"], 2500.0, "landing")
    t1 = pd.read_csv(out / "table1.csv")
    assert t1["variant"].tolist() == ["free", "material density"] and t1["adopted"].tolist() == [False, True]
    raw = read_scene_file(scene)["particles"]["A"]
    assert raw["density"] == 2500.0 and "tau unconstrained" in raw["calibration"]
    text = scene.read_text().split("[particles.A]")[1].split("[particles.B]")[0]
    assert str(tmp_path) not in text and "/tmp" not in text and "/work" not in text
    assert "--scene s.toml" in text and "--out o " in text and "definition 'landing'" in text
    assert json.loads((out / "table1.json").read_text())["meta"]["date"] not in text


def test_ratio_sigma_floor_and_whitening_of_duplicates():
    """A ratio observed 0 is not infinitely precise; two copies of one statistic count once in χ²."""
    t = C.Target("X", "X.backward_fraction", "-", "distance", "backward_fraction", "ratio", 0.0)
    ev = {"mean": np.array([0.0]), "std": np.array([0.0]), "values": np.zeros((10, 1))}
    assert C.sigmas([t], ev, 10)[0] == pytest.approx(math.sqrt((1 / 200) * (1 - 1 / 200) / 200 * 1.1))
    rng = np.random.default_rng(0)
    v = rng.normal(1.0, 0.1, 400)
    twin = [C.Target("X", f"X.m{i}", "-", "height", "median", "median", 0.7) for i in range(2)]
    ev2 = {"mean": np.array([v.mean()] * 2), "std": np.array([v.std(ddof=1)] * 2), "values": np.c_[v, v]}
    one = C.chi2_of(twin[:1], {k: (x[..., :1] if k == "values" else x[:1]) for k, x in ev2.items()},
                    C.noise_model(twin[:1], {k: (x[..., :1] if k == "values" else x[:1]) for k, x in ev2.items()}, 400))
    two = C.chi2_of(twin, ev2, C.noise_model(twin, ev2, 400))
    # shrinkage λ = 2/402 leaves the pair almost fully correlated: χ² grows by < 1 %, not x2
    assert two == pytest.approx(one, rel=0.01)


def test_paper_mode_recovers_synthetic_truth():
    """Targets = the paper's statistics computed by the reference at known (e, μ), other seeds.

    A-like (500 µm) at e = 0.8: chaotic, so statistics vary smoothly on average. τ is not fitted:
    for A drag changes the statistics by ~1 % (Table 2), so τ is not identifiable. Low-e or
    B/C-like particles can settle on periodic orbits whose statistics jump between mode-locked
    plateaus as e changes (docs/table1.md), where no local fit or curvature σ applies.
    """
    truth = A_LIKE
    defs = [t for t in C.targets_for("A") if t.fit]
    settings = C.FitSettings(n_samples=16, grid_e=(0.6, 0.9), grid_mu=(0.06, 0.2), max_evals=50,
                             n_replicates=0)
    ev = C.evaluate(truth, defs, C.FitSettings(n_samples=40, seed=77))
    targets = [C.Target(**{**t.__dict__, "value": float(m)}) for t, m in zip(defs, ev["mean"])]
    start = truth.replace(**{"particle.restitution": 0.6, "particle.friction": 0.3})
    res = C.fit(start, targets, ["e", "mu"], settings)
    want = C.scene_params(truth)
    for n in ("e", "mu"):
        err = abs(res["params"][n] - want[n])
        # within 3 reported σ (curvature); the targets are 40-sample means, so their own noise is
        # ~1/6 of one sample's and the σ (one sample's) is conservative
        assert err < 3 * res["sigma_curvature"][n], (n, res["params"][n], want[n], res["sigma_curvature"][n])
    assert res["chi2"] < res["dof"] + 3 * math.sqrt(2 * res["dof"])


def test_camera_mode_recovers_e_and_mu(tmp_path):
    """A camera CSV generated by the reference at known e, μ gives them back within 3 reported σ.

    Since the exact chatter collapse this table led Nelder-Mead alone into a local minimum with a
    curvature σ of 0.002 (xfail until the response surface and the sandwich σ, issue 26)."""
    truth = A_LIKE.replace(**{"particle.restitution": 0.7, "particle.friction": 0.2})
    df = simulate(truth, n_bounces=700, seed=7)
    cam = C.camera_table(df).iloc[:300]
    assert len(cam) == 300
    csv = tmp_path / "cam.csv"
    cam.to_csv(csv, index=False)
    targets = C.measured_targets(C.read_measured(csv), "A")
    settings = C.FitSettings(n_samples=16, grid_e=(0.5, 0.85), grid_mu=(0.1, 0.3), max_evals=50, n_replicates=0)
    start = truth.replace(**{"particle.restitution": 0.9, "particle.friction": 0.05})
    res = C.fit(start, targets, ["e", "mu"], settings)
    for n, want in (("e", 0.7), ("mu", 0.2)):   # within 3 reported σ (sandwich; no seed refits here)
        assert abs(res["params"][n] - want) < 3 * res["sigma_sandwich"][n], (n, res["params"], res["sigma_sandwich"])


def test_cli_quick_writes_outputs(tmp_path):
    out = tmp_path / "cal"
    assert main(["calibrate", "--quick", "--quiet", "--particle", "C", "--out", str(out), "--scene", str(PAPER),
                 "--definition", "landing", "--definition-check"]) == 0
    t1 = pd.read_csv(out / "table1.csv")
    assert list(t1["particle"]) == ["C"]
    for col in ("restitution", "friction", "tau_s", "density_kg_m3", "diameter_m", "e_sigma", "chi2"):
        assert np.isfinite(t1[col]).all(), col
    assert t1["diameter_m"].iloc[0] == pytest.approx(150e-6)
    assert t1["density_kg_m3"].iloc[0] == pytest.approx(18 * 1.8e-5 * t1["tau_s"].iloc[0] / 150e-6 ** 2)
    r = pd.read_csv(out / "residuals.csv")
    assert len(r) == len(C.targets_for("C"))
    assert np.allclose(r["residual"], (r["simulated"] - r["paper"]) / r["sigma"])
    data = json.loads((out / "table1.json").read_text())
    meta = data["meta"]
    assert meta["quick"] and "--quick" in meta["command"]
    assert meta["definition"] == "landing" and "--definition landing" in meta["command"]
    checks = data["definition_check"]["C"]
    assert [(c["definition"], c["height_reference"]) for c in checks] == [
        ("flight", "height"), ("flight", "rise"), ("landing", "height"), ("landing", "rise")]
    # the landing/height check rescores the adopted fit itself: the same χ² as the fit
    assert checks[2]["chi2"] == pytest.approx(t1["chi2"].iloc[0], rel=1e-12)
    assert (out / "calibration.md").read_text().startswith("# Calibration")


def test_scene_rewrite_keeps_plate_and_loads(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(PAPER.read_text())
    new = {"A": {"comment": "fitted\nsecond line", "diameter": 5e-4, "density": 1234.5, "restitution": 0.81,
                 "friction": 0.11, "provenance": 'test "quoted"', "calibration": "x"}}
    C.write_scene(path, new)
    sc = load_scene(path, "A")
    assert (sc.particle.density, sc.particle.restitution, sc.particle.friction) == (1234.5, 0.81, 0.11)
    assert sc.plate == load_scene(PAPER, "A").plate
    assert read_scene_file(path)["particles"]["A"]["provenance"] == 'test "quoted"'
    assert list(read_scene_file(path)["particles"]) == ["A"]


@pytest.mark.parametrize("content, msg", [
    ("foo,bar\n1,2\n", "no known column"),
    ("height_m\n" + "0.001\n" * 5, "need >= 20"),
    ("height_m\n" + "0.001\n" * 25 + "abc\n", "not a number"),
])
def test_cli_bad_csv_exit_2(tmp_path, capsys, content, msg):
    csv = tmp_path / "bad.csv"
    csv.write_text(content)
    code = main(["calibrate", "--measured", str(csv), "--particle", "A", "--out", str(tmp_path / "o"),
                 "--scene", str(PAPER), "--quick"])
    err = capsys.readouterr().err
    assert code == 2 and msg in err and len(err.strip().splitlines()) == 1


def test_cli_bad_scene_and_options_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[plate]\nax = 1\n")
    assert main(["calibrate", "--quick", "--out", str(tmp_path / "o"), "--scene", str(bad)]) == 2
    assert main(["calibrate", "--quick", "--out", str(tmp_path / "o"), "--scene", str(tmp_path / "none.toml")]) == 2
    assert main(["calibrate", "--quick", "--write-scene", "--out", str(tmp_path / "o"), "--scene", str(PAPER)]) == 2
    assert main(["calibrate", "--quick", "--particle", "Z", "--out", str(tmp_path / "o"), "--scene", str(PAPER)]) == 2
    assert main(["calibrate", "--quick", "--fit", "e,rho", "--out", str(tmp_path / "o"), "--scene", str(PAPER)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 5 and all(line.startswith("bullet-salt: error:") for line in err)


def test_recorded_command_has_paths_relative_to_the_scene_file(tmp_path):
    """What calibrate writes into a scene file holds on any machine: no absolute paths, no date."""
    import argparse
    import argparse
    from bullet_salt.cli.calibrate import add_parser, command_line
    ap = argparse.ArgumentParser()
    add_parser(ap.add_subparsers())
    assert "--bootstrap 3" in command_line(ap.parse_args(["calibrate", "--bootstrap", "3", "--out", "o"]))
    scene = tmp_path / "models" / "paper.toml"
    args = argparse.Namespace(scene=str(scene), out=str(tmp_path / "runs" / "t1"), apply=None, particle="A",
                              measured=str(tmp_path / "models" / "cam.csv"), fit=None, samples=None, seed=None,
                              min_flight_time=stats.Resolution().min_flight_time,
                              min_rise=stats.Resolution().min_rise, quick=False, resolution_check=True,
                              write_scene=True)
    cmd = command_line(args)
    assert cmd == ("bullet-salt calibrate --out ../runs/t1 --scene paper.toml --particle A --measured cam.csv "
                   "--resolution-check --write-scene")
    fitted = C.fitted_particles(PAPER, [{"particle": "A", "diameter_m": 5e-4, "density_kg_m3": 500.0,
                                         "tau_s": 0.4, "restitution": 0.9, "friction": 0.1, "chi2": 1.0, "dof": 3}],
                                {"command": cmd, "mode": "paper targets", "date": "2000-01-01",
                                 "resolution": {"min_flight_time": 2.5e-4, "min_rise": 5e-6}})
    text = fitted["A"]["comment"] + fitted["A"]["calibration"]
    assert cmd in text and "2000-01-01" not in text and str(tmp_path) not in text


# --- issue 26: honest uncertainties, the spread of e, the phase gap -----------------------------

#: issue 26's camera particle (400 µm, 2300 kg/m³, paper plate) at its first truth
CAMERA_TRUTH = Scene(Plate(35e-6, 35e-6, 280.0), Particle(400e-6, 2300.0, 0.72, 0.18))


def _camera_targets(scene, seed, n=300):
    df = simulate(scene, n_bounces=4 * n, seed=seed)
    cam = C.camera_table(df, definition="landing").iloc[:n]
    assert len(cam) == n
    return C.measured_targets(cam, "X")


def test_sandwich_sigma_matches_the_spread_of_the_fit_over_independent_camera_tables():
    """The fit's linear response G (target − sim) to independent camera tables (200 one-particle
    samples the noise model never saw) scatters as the sandwich σ says, within the sampling error
    of two std estimates (40 and 120 samples: ~13 %, bounds ~2.5 of it). The in-sample estimate
    (W and C from the same 40 samples) is the optimistic one this replaces (docs/calibrate_uncertainty.md)."""
    truth, names = CAMERA_TRUTH, ["e", "mu"]
    targets = _camera_targets(truth, 1)
    s = C.FitSettings(definition="landing", n_samples=40)
    ev0 = C.evaluate(truth, targets, s)
    noise = C.noise_model(targets, ev0, s.n_samples)
    x = np.array([C.scene_params(truth)[n] for n in names])
    lin = C.linear_response(lambda v: C.evaluate(C.with_params(truth, dict(zip(names, v))), targets, s),
                            x, names, targets, s, noise, (np.zeros(2), np.ones(2)))
    ev_val = C.evaluate(truth, targets, s, seed=s.seed + C.VALIDATION_SEED_OFFSET)
    sw = np.sqrt(np.diag(C.sandwich_covariance(lin["gain"], targets, ev_val, s.n_samples)))
    ind = C.evaluate(truth, targets, replace(s, n_samples=120), seed=31337)
    fitm = noise["fit"]
    v = np.where(np.isfinite(ind["values"]), ind["values"], np.nanmean(ind["values"], axis=0))[:, fitm]
    shifts = (v - ev0["mean"][fitm]) @ lin["gain"].T            # fit − truth for each table
    want = np.sqrt(np.mean(shifts ** 2, axis=0) * (1 + 1 / s.n_samples))  # rms about the truth
    ratio = sw / want
    assert np.all((ratio > 0.7) & (ratio < 1.45)), (sw, want)


def test_gap_fraction_target_counts_impacts_outside_the_window():
    t = [C.Target("C", "C.phase.gap_fraction", "-", "phase", "gap_fraction", "ratio", 0.0,
                  window=C.PAPER_PHASE_WINDOW_C)]
    df = simulate(C_LIKE, n_bounces=600, n_particles=2, seed=5)
    got = C.sample_values(df, t, C_LIKE, stats.Resolution(), "landing")[:, 0]
    want = []
    for _, g in df.groupby("particle"):
        phi = stats.quantity_values(C.first_resolved(g.reset_index(drop=True), 200, stats.Resolution(), "landing"),
                                    definition="landing")["phase"]
        want.append(np.mean((phi < 0.75 * math.pi) | (phi > 1.75 * math.pi)))
    assert got.tolist() == want and 0 < max(want) < 1
    gap = {x.name: x for x in C.targets_for("C")}["C.phase.gap_fraction"]
    assert gap.fit and gap.value == 0.0 and gap.kind == "ratio"
    assert not any(x.statistic == "gap_fraction" for x in C.targets_for("A") + C.targets_for("B"))
    with pytest.raises(ValueError, match="window"):
        C.Target("C", "x", "-", "phase", "gap_fraction", "ratio", 0.0)
    with pytest.raises(ValueError, match="window"):
        C.Target("C", "x", "-", "phase", "median", "median", 0.0, window=(1.0, 2.0))


def test_spread_is_a_fit_parameter_and_round_trips_through_the_scene(tmp_path):
    sc = C.with_params(A_LIKE, {"spread": 0.15})
    assert sc.particle.restitution_spread == 0.15 and C.scene_params(sc)["spread"] == 0.15
    # a constant-e scene passes through with_params unchanged (the default fits stay bit-identical)
    assert C.with_params(A_LIKE, C.scene_params(A_LIKE)) == A_LIKE
    assert C.param_bounds(A_LIKE)["spread"] == C.SPREAD_BOUNDS
    from bullet_salt.cli.calibrate import parse_fit
    assert parse_fit("e,mu,tau,spread") == ["e", "mu", "log10_tau", "spread"]
    with pytest.raises(ValueError, match="jacobian_step"):
        C.FitSettings(jacobian_step=(0.03, 0.02, 0.1))
    path = tmp_path / "s.toml"
    path.write_text(PAPER.read_text())
    table = [{"particle": "C", "diameter_m": 150e-6, "density_kg_m3": 700.0, "tau_s": 0.05, "restitution": 0.3,
              "friction": 0.2, "restitution_spread": 0.2512345, "e_sigma": 0.01, "mu_sigma": 0.01,
              "spread_sigma": 0.03, "log10_tau_sigma": 0.05, "chi2": 10.0, "dof": 13}]
    meta = {"command": "bullet-salt calibrate", "mode": "paper targets",
            "resolution": {"min_flight_time": 2.5e-4, "min_rise": 5e-6}}
    C.write_scene(path, C.fitted_particles(path, table, meta))
    c = load_scene(path, "C")
    assert c.particle.restitution_spread == 0.2512 and "spread=0.030" in read_scene_file(path)["particles"]["C"]["calibration"]
    assert load_scene(path, "A") == load_scene(PAPER, "A")      # the other particles verbatim


def test_fit_with_spread_on_a_scattering_truth():
    """A camera table made with a spread of e: fitting e, μ, spread under the landing definition
    returns a finite spread with a σ, and the truth within 3σ of e, μ (small samples)."""
    truth = CAMERA_TRUTH.replace(**{"particle.restitution_spread": 0.2})
    targets = _camera_targets(truth, 3, 200)
    s = C.FitSettings(definition="landing", n_samples=12, grid_e=(0.6, 0.8), grid_mu=(0.12, 0.25),
                      grid_spread=(0.05, 0.3), max_evals=40, n_replicates=0)
    res = C.fit(truth.replace(**{"particle.restitution_spread": 0.0}), targets, ["e", "mu", "spread"], s)
    assert set(res["sigma_sandwich"]) == {"e", "mu", "spread"}
    assert 0.0 <= res["params"]["spread"] <= C.SPREAD_BOUNDS[1] and res["sigma_sandwich"]["spread"] > 0
    for n, want in (("e", 0.72), ("mu", 0.18)):
        assert abs(res["params"][n] - want) < 3 * res["sigma_sandwich"][n], (n, res["params"], res["sigma_sandwich"])
    row = C.table1_row("X", truth, res)
    assert row["restitution_spread"] == pytest.approx(res["params"]["spread"]) and row["spread_sigma"] > 0


def test_coverage_of_camera_fits_reduced():
    """scripts/calibrate_coverage.py in small: three camera tables (150 landing bounces) with
    known truths in the chaotic range of the 400 µm particle, fitted with small samples. The
    sandwich σ covers the truth: |z| <= 2 for at least 5 of the 6 parameters and none beyond 3
    (the full run, 24 tables, is in docs/calibrate_uncertainty.md)."""
    s = C.FitSettings(definition="landing", n_samples=12, grid_e=(0.72, 0.9), grid_mu=(0.08, 0.3), max_evals=25,
                      n_replicates=0, n_validation=24)
    z = []
    for e, mu, seed in ((0.78, 0.12, 21), (0.86, 0.22, 22), (0.76, 0.2, 23)):
        truth = CAMERA_TRUTH.replace(**{"particle.restitution": e, "particle.friction": mu})
        res = C.fit(truth.replace(**{"particle.restitution": 0.5}), _camera_targets(truth, seed, 150), ["e", "mu"], s)
        z += [(res["params"][n] - v) / res["sigma_sandwich"][n] for n, v in (("e", e), ("mu", mu))]
    z = np.abs(z)
    assert (z <= 2).sum() >= 5 and z.max() < 3, z


def test_response_surface_recovers_a_known_quadratic_minimum():
    """surface.py on synthetic means: a quadratic response with known minimum plus MC noise and
    one far outlier (a 'periodic window'); the outlier is dropped, the minimum found, the
    leverage is that of least squares, and the residual scatter is the noise put in."""
    from bullet_salt.studies.calibrate import surface as S
    rng = np.random.default_rng(3)
    u = S.design(2, 5)
    assert u.shape == (25, 2) and u.min() == -1 and u.max() == 1
    x = S.quadratic_features(u)
    assert x.shape == (25, 6)
    u0 = np.array([0.3, -0.2])
    # three targets, each linear in u with a little curvature; the targets are the means at u0
    c = np.array([[1.0, 0.2], [-0.3, 1.0], [0.7, 0.7]])
    q = [np.diag([0.1, 0.2]), np.array([[0.2, 0.05], [0.05, 0.1]]), np.diag([0.05, 0.05])]

    def m(ui):
        return np.array([cj @ ui + ui @ qj @ ui for cj, qj in zip(c, q)])

    clean = np.array([m(ui) for ui in u])
    means = clean + rng.normal(0, 0.01, clean.shape)
    means[7] += 5.0
    surf = S.fit_surface(u, means, np.full(3, 0.01))
    assert surf["n_dropped"] == 1 and not surf["kept"][7]
    target = m(u0)
    got = S.minimise_surface(surf, target, np.eye(3), np.ones(3, bool), [np.zeros(2)], (-np.ones(2), np.ones(2)))
    assert np.allclose(got, u0, atol=0.02)
    xk = x[surf["kept"]]
    assert S.leverage(surf, u0) == pytest.approx(S.quadratic_features(u0)[0] @ np.linalg.inv(xk.T @ xk)
                                                 @ S.quadratic_features(u0)[0], rel=1e-9)
    want_jac = np.array([cj + 2 * qj @ u0 for cj, qj in zip(c, q)])
    assert np.allclose(S.surface_jacobian(surf, u0), want_jac, atol=0.03)
    assert np.std(surf["residuals"]) == pytest.approx(0.01, rel=0.35)


@pytest.mark.parametrize("definition", ["flight", "landing"])
def test_sample_values_equal_the_statistics_of_each_particles_dataframe(definition):
    """sample_values reads column views (samples._Rows) for speed: every quantile, median and
    ratio equals, bit for bit, the statistics of that particle's own DataFrame (groupby,
    first_resolved, stats.quantity_values / stats.ratios, np.quantile / np.median), also for
    rows not sorted by particle. Targets: particle A's and a camera table's (many quantiles)."""
    from bullet_salt.studies.calibrate.samples import first_resolved, sample_values
    scene = CAMERA_TRUTH
    targets = list(C.targets_for("A")) + list(_camera_targets(scene, 5, 100))
    res = stats.Resolution()
    df = simulate(scene, n_bounces=500, n_particles=4, seed=4)
    shuffled = df.sort_values("t", kind="stable").reset_index(drop=True)
    want = []
    for _, g in df.groupby("particle", sort=True):
        g = g.reset_index(drop=True)
        row = []
        for t in targets:
            s = first_resolved(g, t.n_bounces, res, definition)
            v = stats.quantity_values(s, res, True, definition).get(t.quantity)
            if t.statistic in ("backward_fraction", "down_fraction"):
                row.append(float(stats.ratios(s, res, True, definition)[t.statistic]))
            elif t.statistic in ("quantile", "median") and len(v):
                row.append(float(np.quantile(v, t.q) if t.statistic == "quantile" else np.median(v)))
            else:
                row.append(None)                      # other statistics share the same arrays
        want.append(row)
    assert sum(w is not None for w in want[0]) >= 20
    for table in (df, shuffled):
        got = sample_values(table, targets, scene, res, definition)
        assert got.shape == (4, len(targets))
        for i, row in enumerate(want):
            for j, w in enumerate(row):
                if w is not None:
                    assert (math.isnan(w) and math.isnan(got[i, j])) or got[i, j] == w, (i, targets[j])


def test_bootstrap_sigma_is_recorded_and_off_changes_nothing():
    """FitSettings.n_bootstrap = K: K synthetic one-particle tables of the fitted model, each
    refitted; its σ is positive, recorded (sigma_bootstrap, {name}_sigma_boot) and the adopted
    {name}_sigma is max(sandwich ⊕ seeds, bootstrap). The fit itself is the same with it on or
    off, and off adds no key, no column and no evaluation (small samples: a contract test)."""
    truth = CAMERA_TRUTH.replace(**{"particle.restitution": 0.78, "particle.friction": 0.12})
    targets = _camera_targets(truth, 21, 100)
    s = C.FitSettings(definition="landing", n_samples=6, grid_e=(0.75,), grid_mu=(0.1,), max_evals=8,
                      n_replicates=0, surface_levels=3)
    start = truth.replace(**{"particle.restitution": 0.7})
    off = C.fit(start, targets, ["e", "mu"], s)
    on = C.fit(start, targets, ["e", "mu"], replace(s, n_bootstrap=3))
    for k in ("params", "sigma_sandwich", "sigma_curvature", "chi2", "residuals"):
        assert on[k] == off[k], k
    assert "sigma_bootstrap" not in off and "bootstrap" not in off and "n_bootstrap" not in off["settings"]
    assert on["settings"]["n_bootstrap"] == 3 and len(on["bootstrap"]["refits"]) == 3
    assert on["n_evals"] == off["n_evals"] + on["bootstrap"]["n_evals"]
    refits = np.array(on["bootstrap"]["refits"])
    assert np.all(np.isfinite(refits)) and len({tuple(r) for r in refits.tolist()}) == 3   # fresh tables
    assert on["sigma_bootstrap"]["e"] == pytest.approx(np.std(refits[:, 0], ddof=1))
    row_off, row_on = C.table1_row("X", truth, off), C.table1_row("X", truth, on)
    assert not any(k.endswith("_sigma_boot") for k in row_off)
    for n in ("e", "mu"):
        sb = row_on[f"{n}_sigma_boot"]
        assert sb > 0 and row_on[f"{n}_sigma"] == max(row_off[f"{n}_sigma"], sb)
        assert row_off[f"{n}_sigma"] == math.hypot(off["sigma_sandwich"][n], 0.0)
    # the synthetic tables are the fitted model's one-particle statistics, cut as the targets are
    fitted = Scene.from_dict(on["scene"])
    sets = C.bootstrap_targets(fitted, targets, s, 2, 77, np.zeros(len(targets)))
    ev = C.evaluate(fitted, targets, replace(s, n_samples=2), 77)
    assert [t.value for t in sets[1]] == [float(v) for v in ev["values"][1]]
    with pytest.raises(ValueError, match="n_bootstrap"):
        C.FitSettings(n_bootstrap=1)


def test_cli_bootstrap_option(tmp_path, capsys):
    """calibrate --bootstrap K sets FitSettings.n_bootstrap, is recorded in the command line, and
    K = 1 (no std) is an input error: one line, exit 2, before any fit."""
    import argparse
    from bullet_salt.cli.calibrate import add_parser, command_line
    ap = argparse.ArgumentParser()
    add_parser(ap.add_subparsers())
    assert "--bootstrap 3" in command_line(ap.parse_args(["calibrate", "--bootstrap", "3", "--out", "o"]))
    assert main(["calibrate", "--quick", "--bootstrap", "1", "--out", str(tmp_path / "o"), "--scene", str(PAPER)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "n_bootstrap" in err[0] and not (tmp_path / "o").exists()
