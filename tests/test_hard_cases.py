"""The hard-case suite (models/hard_cases.toml) on every backend (reference, PyBullet, MuJoCo), and the checks' own teeth:
each check must fail on a table that breaks the physics it guards."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from bullet_salt.plausibility import CHECKS as PLAUSIBILITY_CHECKS
from bullet_salt.studies.cases import (CASES_FILE, CHECKS, CaseRun, check_refusal, coulomb_slide, evaluate,
                                       load_cases, normal_force_zero_phase, run_case)

CASES = load_cases()
RUNS = [(n, b) for n, c in CASES.items() for b, p in c.plans.items() if p.enabled]

#: topics the issue requires, by case name
REQUIRED = {"inelastic_lock", "elastic_moving_plate", "still_plate_elastic", "weak_plate", "no_tangential",
            "still_plate_sliding", "tangential_only", "mu_zero", "mu_ten", "micron_particle", "freq_10hz",
            "freq_2khz", "amp_1um", "amp_1mm", "grazing", "long_run",
            # issue 11: stiff drag on a moving plate, started near the plate, dt = 1e-6 ... 1e-4
            *(f"stiff_drag_{d}um{v}" for d in ("0p5", "1", "3", "10")
              for v in ("", "_event", "_fixed_dt1e-6", "_fixed_dt1e-5", "_fixed_dt1e-4")),
            # issue 23: e = 0 sticking just above Γ = 1, μ above each engine's cap, a clamp per
            # engine, contact-dominated transport on an industrial trough
            "sticking_gamma_1p05", "mu_above_cap", "spin_clamp", "friction_floor_uncorrected",
            "industrial_trough", "industrial_trough_transport"}


@pytest.fixture(scope="module")
def runs():
    cache: dict[tuple[str, str], CaseRun] = {}

    def get(name: str, backend: str) -> CaseRun:
        if (name, backend) not in cache:
            cache[(name, backend)] = run_case(CASES[name], backend)
        return cache[(name, backend)]
    return get


def test_file_covers_the_issue():
    assert REQUIRED <= set(CASES)
    for c in CASES.values():
        assert c.description and c.physics
        for p in c.plans.values():
            assert p.enabled or len(p.reason) > 20
    # every Bullet dt respects the backend's limit (<= period / 20)
    for c in CASES.values():
        dt = c.plans["bullet"].options.get("dt")
        if dt is not None and c.scene.plate.frequency:
            assert dt <= 0.05 * c.scene.plate.period


def _has(module: str) -> bool:
    import importlib.util
    return importlib.util.find_spec(module) is not None


@pytest.mark.parametrize("name,backend", RUNS)
def test_hard_case(runs, name, backend):
    if backend == "mujoco" and not _has("mujoco"):
        pytest.skip("the MuJoCo backend needs the extra: pip install 'bullet-salt[mujoco]'")
    run = runs(name, backend)
    if run.plan.expect_refusal:
        # an expected refusal is a checked outcome: refused before the run, with the message
        if run.refusal is None and run.plan.pending_wiring:
            pytest.xfail(f"refusal not wired yet: {run.plan.pending_wiring}")
        assert not check_refusal(run), check_refusal(run)
        return
    counts = run.df.attrs["plausibility"]
    assert set(counts) == set(PLAUSIBILITY_CHECKS) and not any(counts.values()), counts
    known = run.plan.known_failures
    results = evaluate(run)
    bad = [r for r in results if not r.ok and r.check not in known]
    assert not bad, "; ".join(f"{r.check}: {r.measured:.3g} > {r.limit:.3g} {r.unit} ({r.detail})" for r in bad)
    fixed = [r.check for r in results if r.ok and r.check in known]
    assert not fixed, f"known failures now pass, remove them from {CASES_FILE.name}: {fixed}"
    if known:
        pytest.xfail("; ".join(f"{k}: {v}" for k, v in known.items()))


# ---------------------------------------------------------------- the checks can fail

def _run(runs, name, backend="reference"):
    r = runs(name, backend)
    return CaseRun(r.case, r.backend, r.df.copy(), r.wall_s)


def _measure(run, check):
    tol = run.plan.tol.get(check)
    return CHECKS[check].fn(run, tol)


def _fails(run, check):
    try:
        measured, limit, _ = _measure(run, check)
    except AssertionError:
        return True
    return not measured <= limit


def test_checks_fail_on_broken_tables(runs):
    aw = 35e-6 * 2 * math.pi * 280
    r = _run(runs, "inelastic_lock")
    imp = r.df.index[r.df.kind == "impact"][3]
    r.df.loc[imp, "vy_out"] += 1e-9 * aw
    assert _fails(r, "locks")
    r = _run(runs, "inelastic_lock")
    rel = r.df.index[r.df.kind == "release"][0]
    r.df.loc[rel, "phase"] += 1e-8
    assert _fails(r, "release_at_zero_normal_force")
    r = _run(runs, "inelastic_lock")
    c = r.df.index[r.df.contact][0]
    r.df.loc[c, "flight_time"] = 1.01 / 280.0
    assert _fails(r, "thrown_each_cycle")
    r = _run(runs, "weak_plate")
    r.df.loc[r.df.index[-1], "kind"] = "release"
    assert _fails(r, "never_leaves")
    r = _run(runs, "mu_zero")
    r.df.loc[r.df.index[5], "vx_out"] += 1e-14 * aw
    assert _fails(r, "mu_zero_keeps_vx")
    r = _run(runs, "mu_ten")
    r.df.loc[r.df.index[5], "vx_out"] += 1e-14 * aw
    assert _fails(r, "slip_stopped")
    r = _run(runs, "elastic_moving_plate")
    r.df.loc[r.df.index[7], "vy_out"] *= 1 + 1e-10
    assert _fails(r, "impact_law_normal")
    r = _run(runs, "no_tangential")
    r.df.loc[r.df.index[7], "vx_in"] += 1e-10 * aw
    assert _fails(r, "vx_constant_in_flight")
    r = _run(runs, "micron_particle")
    i = r.df.index[(r.df.flight_time > 40 * r.scene.tau)][0]
    r.df.loc[i + 1, "vy_in"] *= 1.001
    assert _fails(r, "terminal_velocity_at_impact")
    r = _run(runs, "grazing")
    r.df.loc[0, "t"] += 1e-9
    assert _fails(r, "grazing_hit")
    r = _run(runs, "long_run")
    r.df.loc[500, "phase"] = (r.df.loc[500, "phase"] + 1e-7) % (2 * math.pi)
    assert _fails(r, "phase_consistent")
    r = _run(runs, "long_run")
    r.df.loc[501, "y"] += 1e-11
    assert _fails(r, "flights_land_on_plate") and _fails(r, "impacts_on_plate")
    r = _run(runs, "freq_2khz")
    r.df.loc[3, "vy_in"] = r.df.loc[3, "vsy"] + 1e-6
    assert _fails(r, "impacts_approach")
    r = _run(runs, "still_plate_elastic")
    r.df.loc[10, "vy_out"] *= 1 + 1e-9
    assert _fails(r, "energy_conserved")
    r = _run(runs, "inelastic_lock")
    r.df.loc[0, "x"] = np.nan
    assert _fails(r, "finite")


def test_coulomb_reference_is_exact_and_sliding_check_can_fail(runs, monkeypatch):
    sc = CASES["still_plate_sliding"].scene
    mu, g = sc.particle.friction, sc.gravity
    x, v = coulomb_slide(sc, 0.05, np.array([0.0, 0.01, 0.05 / (mu * g), 1.0]))
    np.testing.assert_allclose(v, [0.05, 0.05 - mu * g * 0.01, 0.0, 0.0], atol=1e-15)
    assert x[-1] == pytest.approx(0.05 ** 2 / (2 * mu * g), rel=1e-12)
    # a backend whose slip decays 0.1 % too slowly fails the check (patched where the check
    # looks it up)
    import bullet_salt.studies.cases.checks as C
    orig = C.slide_trace
    monkeypatch.setattr(C, "slide_trace", lambda run, t: (lambda xv: (xv[0], xv[1] * 1.001))(orig(run, t)))
    assert _fails(_run(runs, "still_plate_sliding"), "coulomb_sliding")


def test_normal_force_phase_matches_drag_free_formula():
    sc = CASES["inelastic_lock"].scene
    p = sc.plate
    assert normal_force_zero_phase(sc) == pytest.approx(math.asin(9.81 / (p.ay * p.omega ** 2)), abs=1e-15)
    th = normal_force_zero_phase(CASES["long_run"].scene)
    sd = CASES["long_run"].scene
    n = sd.gravity - p.ay * p.omega ** 2 * math.sin(th) + sd.kdrag * p.ay * p.omega * math.cos(th)
    assert abs(n) < 1e-12 * sd.gravity and math.cos(th) > 0


# ---------------------------------------------------------------- the loader

GOOD = """
[cases.x]
plate = { ax = 35e-6, ay = 35e-6, frequency = 280.0 }
particle = { diameter = 5e-4, density = 2500.0, restitution = 0.5, friction = 0.1 }
start = { seed = 1 }
checks = ["finite", "impact_law_normal"]
[cases.x.reference]
tol = { impact_law_normal = 1e-12 }
[cases.x.bullet]
enabled = false
reason = "not needed here"
"""


@pytest.mark.parametrize("edit,match", [
    (("checks = [\"finite\", \"impact_law_normal\"]", "checks = [\"finite\", \"magic\"]"), "unknown check 'magic'"),
    (("tol = { impact_law_normal = 1e-12 }", ""), "needs a tolerance tol.impact_law_normal"),
    (("reason = \"not needed here\"", ""), "disabled backend needs a 'reason'"),
    (("start = { seed = 1 }", "start = { seed = 1.5 }"), "start.seed must be an integer"),
    (("start = { seed = 1 }", "start = { seed = 1 }\nspeed = 3"), "unknown keys \\['speed'\\]"),
    (("restitution = 0.5", "restitution = 1.5"), "Particle.restitution = 1.5"),
    (("restitution = 0.5", "restitution = nan"), "Particle.restitution = nan"),
    (("restitution = 0.5,", ""), "restitution"),
    (("tol = { impact_law_normal = 1e-12 }", "tol = { impact_law_normal = inf }"), "= inf is outside"),
])
def test_loader_rejects_bad_files(tmp_path, edit, match):
    f = tmp_path / "cases.toml"
    f.write_text(GOOD)
    assert list(load_cases(f)) == ["x"]
    f.write_text(GOOD.replace(*edit))
    with pytest.raises(ValueError, match=match) as exc:
        load_cases(f)
    assert "cases.x" in str(exc.value) or "cases.toml" in str(exc.value)


def test_issue23_checks_fail_on_broken_tables(runs):
    r = _run(runs, "sticking_gamma_1p05")
    imp = r.df.index[r.df.kind == "impact"]
    r.df.loc[imp[-200:], "x"] += 2e-3 * (r.df.x[imp[-1]] - r.df.x[imp[0]])   # 0.2 % more transport
    assert _fails(r, "transport_theory")
    r = _run(runs, "spin_clamp")
    r.df.loc[r.df.index[2], "spin_in"] *= 1 + 1e-9
    assert _fails(r, "spin_kept")
    r = _run(runs, "spin_clamp")
    r.df.loc[r.df.index[0], "spin_in"] = 0.5 * math.pi / 1e-5      # Bullet's clamp, were it applied
    assert _fails(r, "spin_kept")


def test_pending_wiring_needs_an_expected_refusal(tmp_path):
    f = tmp_path / "cases.toml"
    f.write_text(GOOD.replace('enabled = false\nreason = "not needed here"', 'pending_wiring = "later"'))
    with pytest.raises(ValueError, match="pending_wiring must be a reason string, with expect_refusal"):
        load_cases(f)
    f.write_text(GOOD.replace('enabled = false\nreason = "not needed here"',
                              'options = { rotation = true }\ntol = { impact_law_normal = 0.02 }'))
    assert load_cases(f)["x"].plans["bullet"].options == {"rotation": True}
    f.write_text(GOOD.replace('enabled = false\nreason = "not needed here"', 'options = { dt = 1e-5 }'))
    with pytest.raises(ValueError, match="options.dt"):
        load_cases(f)
