"""``bullet-salt validate`` / ``reproduce``: the report builds from a small run and contains every
section, figures are written and non-empty, summary.json is valid JSON with finite numbers, and
bad input ends with exit code 2 before anything is written. Plus the pure helpers (KS noise
floor, sample sizing, ECDF sampling, trajectory reconstruction) on hand-made data.

One ``validate --quick`` run (module fixture, its sections at smaller plans) serves the report tests."""
from __future__ import annotations

import json
import math
import re
import sys
import types
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bullet_salt import report, stats
from bullet_salt.report import figures, providers, sections
from bullet_salt.cli import main
from bullet_salt.physics import flight
from bullet_salt.stats import Resolution

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "models" / "paper.toml"
#: one worker builds the module's validate run (quick_run) for all of its tests
pytestmark = pytest.mark.xdist_group("test_report")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _fake_provider(name: str, fail: bool) -> types.ModuleType:
    """A section provider that writes a PNG into out_dir and references it, or raises."""
    mod = types.ModuleType(name)

    def report_section(scene_path, quick, out_dir):
        if fail:
            raise RuntimeError("provider broke on purpose")
        (Path(out_dir) / f"{name}.png").write_bytes(PNG_MAGIC + b"fake")
        return f"Fake section {name}", f"<p>fake body</p><img src='{name}.png'>", {"quick": quick, "x": 1.5}

    mod.report_section = report_section
    return mod


FAKE_OK, FAKE_BAD = "fake_section_ok", "fake_section_bad"


def _small_section_plans(mp: pytest.MonkeyPatch) -> None:
    """The real sections at plans smaller than --quick (as tests/test_rotation.py's study test):
    these tests check that each section is built and shown, not its numbers, which the sections'
    own tests check (test_rotation, test_reference_options, test_conveyor_study, test_beds)."""
    from dataclasses import replace

    from bullet_salt.report import assumptions_section, rotation_section
    from bullet_salt.studies import beds, conveyor
    rot = replace(rotation_section.PLANS.quick, n_particles=4, n_events=300, map_particles=2, map_events=200,
                  e=(0.3, 0.9), mu=(0.1, 0.8), bullet_particles=2, bullet_t_sim=0.4, bullet_block=10)
    mp.setattr(rotation_section, "PLANS", replace(rotation_section.PLANS, quick=rot))
    asm = replace(assumptions_section.PLANS.quick, n_particles=4, n_events=300, bullet_particles=2,
                  bullet_t_sim=0.4, bullet_block=10, inclination_deg=(0.0, 2.0), phase_x=(0.0, math.pi / 2),
                  map_particles=2, map_events=200)
    mp.setattr(assumptions_section, "PLANS", replace(assumptions_section.PLANS, quick=asm))
    mp.setattr(conveyor, "PLANS", replace(conveyor.PLANS, quick=replace(
        conveyor.PLANS.quick, periods=200, engine_periods=60)))
    mp.setattr(beds, "PLANS", replace(beds.PLANS, quick=replace(
        beds.PLANS.quick, coverages=(0.0, 1.0), t_sim=2.0, t_skip=0.5, ref_events=100)))


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """One in-process ``validate --quick`` with the real providers (at smaller plans) plus a
    working and a failing fake."""
    out = tmp_path_factory.mktemp("validate") / "out"
    with pytest.MonkeyPatch.context() as mp:
        _small_section_plans(mp)
        mp.setitem(sys.modules, FAKE_OK, _fake_provider(FAKE_OK, False))
        mp.setitem(sys.modules, FAKE_BAD, _fake_provider(FAKE_BAD, True))
        mp.setattr(providers, "SECTION_PROVIDERS", providers.SECTION_PROVIDERS + (FAKE_OK, FAKE_BAD))
        rc = main(["validate", "--quick", "--scene", str(PAPER), "--out", str(out), "--workers", "1"])
    assert rc == 0
    return out


def test_report_has_every_section_and_embedded_figures(quick_run):
    page = (quick_run / "report.html").read_text(encoding="utf-8")
    for sid, title in report.SECTIONS:
        assert f"<section id='{sid}'>" in page, sid
    # every paper figure is embedded as a base64 PNG that decodes to a PNG
    imgs = re.findall(r"src='data:image/png;base64,([A-Za-z0-9+/=]+)'", page)
    assert len(imgs) >= 8
    import base64
    assert all(base64.b64decode(i)[:8] == PNG_MAGIC for i in imgs[:8])
    # self-contained: no reference to a local file or a remote resource
    assert not re.search(r"src=['\"](?!data:)", page)
    assert "http://" not in page and "https://" not in page
    for particle in "ABC":
        assert f"<td>{particle}</td>" in page


def test_plausibility_counts_per_particle_and_backend(quick_run):
    page = (quick_run / "report.html").read_text(encoding="utf-8")
    assert "<h3>Plausibility monitor</h3>" in page and "all zero" in page
    assert all(f"<th>{name}</th>" in page for name in ("rebound_above_restitution", "non_finite", "below_plate"))
    counts = {"rebound_above_restitution": 0, "non_finite": 2, "below_plate": 0}
    fake = types.SimpleNamespace(
        backends=("reference", "bullet"),
        particles={"A": {"reference": types.SimpleNamespace(attrs={"plausibility": counts}),
                         "bullet": types.SimpleNamespace(attrs={})}})
    html = sections.plausibility_table(fake)
    assert "non-zero counts" in html and "<td>2</td>" in html and "n/a" in html


def test_optional_sections_are_included_when_a_provider_exists(quick_run):
    """Every existing provider gets a section; a working one is inlined with its image and its
    summary lands in summary.json; a failing one shows its error and does not stop the report;
    a missing module is skipped."""
    page = (quick_run / "report.html").read_text(encoding="utf-8")
    summ = json.loads((quick_run / "summary.json").read_text())
    mods = [s["module"] for s in summ["sections"]]
    assert mods == report.section_providers() + [FAKE_OK, FAKE_BAD]
    assert report.section_providers(["no_such_provider_module"]) == []
    for i in range(len(mods)):
        assert f"<section id='extra{i}'>" in page
    ok, bad = summ["sections"][-2], summ["sections"][-1]
    assert ok["summary"] == {"quick": True, "x": 1.5} and "error" not in ok
    assert f"Fake section {FAKE_OK}" in page and f"{FAKE_OK}.png'" not in page
    assert "provider broke on purpose" in bad["error"] and "Section failed" in page


def test_figures_written_and_nonempty(quick_run):
    for stem, _ in report.FIGURES:
        png = quick_run / "figures" / f"{stem}.png"
        svg = quick_run / "figures" / f"{stem}.svg"
        assert png.read_bytes()[:8] == PNG_MAGIC and png.stat().st_size > 10_000, stem
        text = svg.read_text(encoding="utf-8")
        assert "<svg" in text and text.count("<path") > 20, stem
    assert not list(quick_run.rglob("*.tmp*")), "temporary files left behind"


def _numbers(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v)
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        yield obj


def test_summary_json_keys_and_finite_numbers(quick_run):
    text = (quick_run / "summary.json").read_text()
    summ = json.loads(text)   # strict JSON: NaN would have been written as null
    assert "NaN" not in text and "Infinity" not in text
    for key in ("scene_file", "scene_tables", "seeds", "plan", "resolution", "reported", "ks", "particles",
                "fig7_thresholds", "versions", "wall_times_s"):
        assert key in summ, key
    assert all(math.isfinite(v) for v in _numbers(summ))
    # one row per reported number and particle, each with paper / reference / bullet
    assert len(summ["reported"]) == 3 * len(report.REPORTED)
    for r in summ["reported"]:
        assert r["reference"]["n"] >= 2 and r["bullet"]["n"] >= 2
        if r["key"] in ("resolved.backward_fraction", "resolved.incident_vy.median", "fig7_threshold"):
            assert r["reference"]["mean"] is not None and r["bullet"]["mean"] is not None
    engines, notes = report.default_engines()      # PyBullet, and MuJoCo with its extra
    assert summ["backends"] == ["reference", *engines] and summ["notes"] == list(notes)
    assert len(summ["ks"]) == 3 * len(report.QUANTITIES) * len(engines)
    for r in summ["ks"]:
        b = r["backend"]
        assert 0 <= r[f"ks_{b}_reference"] <= 1 and 0 <= r["noise_q95"] <= 1
    for e in engines:
        for r in summ["reported"]:
            assert r[e]["n"] >= 2 and f"z_{e}_reference" in r      # z is null where both spreads are 0
        for p in "ABC":
            part = summ["particles"][p][e]
            f = part["fidelity"]["summary"]
            # docs/bullet.md, docs/mujoco.md: max 0.016 Aω at dt = 1e-5 in both engines
            assert f["n_cases"] == 4 and f["max_dvy"] < 0.05
            assert part["attrs"]["solver"]["settings"] and part["attrs"]["solver"]["dt"] == 1e-5
            assert set(part["attrs"]["plausibility"]) == {"rebound_above_restitution", "non_finite", "below_plate"}
            assert part["attractors"]["n_samples"] >= 2
    page = (quick_run / "report.html").read_text(encoding="utf-8")
    if "mujoco" in engines:   # three columns: paper vs reference vs PyBullet vs MuJoCo
        assert summ["versions"]["mujoco"]
        assert "<th>reference</th><th>PyBullet</th><th>MuJoCo</th><th>z PyBullet</th><th>z MuJoCo</th>" in page
        for p in "ABC":   # the engines' single impacts agree with each other (same error model)
            fb = summ["particles"][p]["bullet"]["fidelity"]["summary"]
            fm = summ["particles"][p]["mujoco"]["fidelity"]["summary"]
            assert abs(fb["max_dvy"] - fm["max_dvy"]) < 2e-3, (p, fb, fm)
    assert summ["versions"]["pybullet_api"] and summ["wall_times_s"]["total_s"] > 0
    # recurrence section: paper C's samples all sit on its robust 13-cycle orbit
    rc = summ["particles"]["C"]["recurrence"]
    n_c = summ["particles"]["C"]["reference"]["attrs"]["n_particles"]
    assert rc["reference"]["periods"][0] == [13, 13, n_c] and rc["reference"]["n_robust"] == n_c
    assert rc["long_reference_run"]["n_robust"] == 1 and rc["bullet"]["n_fragile"] == 0
    assert all(e in rc for e in engines)
    assert summ["scene_tables"]["particles"]["A"]["provenance"]
    # the bounce definition is recorded, and the paper's numbers are shown under both definitions
    assert summ["definition"] == stats.PAPER_DEFINITION
    assert summ["particles"]["C"]["reference"]["statistics"]["definition"] == stats.PAPER_DEFINITION
    by = [r for r in summ["reported_by_definition"] if r["particle"] == "C"]
    assert len(by) == len(report.REPORTED) and all(r["flight"]["n"] >= 2 and r["landing"]["n"] >= 2 for r in by)
    main_c = {r["key"]: r["reference"]["mean"] for r in summ["reported"] if r["particle"] == "C"}
    for r in by:   # the report's own definition column is the main table's reference column
        assert r[stats.PAPER_DEFINITION]["mean"] == main_c[r["key"]]
    page = (quick_run / "report.html").read_text(encoding="utf-8")
    assert f"Bounce definition: {stats.PAPER_DEFINITION}" in page
    assert "under both bounce definitions" in page


def test_phase_gap_shown_for_every_particle(quick_run):
    """C's phase gap (Fig. 5 text: no impacts outside [3π/4, 7π/4]) as a share of resolved impacts,
    for every particle and backend; A collides at all phases (a share well above 0)."""
    summ = json.loads((quick_run / "summary.json").read_text())
    rows = {(r["particle"], r["backend"]): r for r in summ["phase_gap"]}
    assert set(rows) == {(p, b) for p in "ABC" for b in summ["backends"]}
    for (p, b), r in rows.items():
        assert 0.0 <= r["gap_fraction"] <= 1.0 and r["n_impacts"] > 0
        assert r["paper"] == (0.0 if p == "C" else None)
    assert rows[("A", "reference")]["gap_fraction"] > 0.1
    assert "Impacts in C's phase gap" in (quick_run / "report.html").read_text(encoding="utf-8")


@pytest.mark.parametrize("cmd", ["validate", "reproduce"])
def test_bad_scene_exits_2_and_writes_nothing(tmp_path, capsys, cmd):
    bad = tmp_path / "bad.toml"
    bad.write_text("[plate]\nax = 35e-6\n")
    out = tmp_path / "out"
    rc = main([cmd, "--quick", "--scene", str(bad), "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("bullet-salt: error: ") and "bad.toml" in err[0]
    assert not out.exists()


def test_unwritable_out_exits_2(tmp_path, capsys):
    (tmp_path / "file.txt").write_text("x")
    rc = main(["reproduce", "--quick", "--scene", str(PAPER), "--out", str(tmp_path / "file.txt" / "out")])
    assert rc == 2 and "cannot write" in capsys.readouterr().err


# ------------------------------------------------------------------------------ pure helpers

def test_ks_noise_floor_flags_a_shift_and_not_noise():
    """Same distribution: the PyBullet stand-in stays under the 95 % noise quantile; a sample
    shifted by 0.5 standard deviations (KS ≈ 0.2 at n = 400, noise ≈ 0.05-0.1) exceeds it."""
    rng = np.random.default_rng(3)
    groups = [{"height": rng.normal(size=400)} for _ in range(40)]
    same = report.ks_distances({"height": rng.normal(size=400)}, groups, "height")
    shifted = report.ks_distances({"height": rng.normal(0.5, 1.0, size=400)}, groups, "height")
    assert same["n_noise_pairs"] == 20 and same["exceeds_noise"] is False
    assert shifted["exceeds_noise"] is True and shifted["ks_bullet_reference"] > 2 * shifted["noise_q95"]
    # the iid KS 95 % critical value for n = m = 400 is 1.36 sqrt(2/400) = 0.096
    assert 0.06 < same["noise_q95"] < 0.13


def test_events_per_sample_from_resolved_share():
    """Half of the rows are long flights, half short chatter: 2 events per resolved bounce."""
    n = 100
    long = np.arange(n) % 2 == 0
    df = pd.DataFrame({"particle": 0, "kind": "impact", "t": np.arange(n) * 0.01, "contact": False,
                       "flight_time": np.where(long, 1e-2, 1e-5), "rise": np.where(long, 1e-3, 1e-7)})
    df.loc[n - 1, "flight_time"] = np.nan
    n_ev, share, per_event = report.events_per_sample(df, Resolution(), 200)
    assert share == pytest.approx(0.5) and n_ev == 400 and per_event == pytest.approx(0.01)


def test_ecdf_curve_is_exact_when_small_and_quantiles_when_large():
    x, F = figures.ecdf_curve([3.0, 1.0, np.nan, 2.0])
    assert x.tolist() == [1.0, 2.0, 3.0] and F.tolist() == pytest.approx([1 / 3, 2 / 3, 1.0])
    v = np.random.default_rng(0).random(10_000)
    x, F = figures.ecdf_curve(v, max_points=100)
    assert len(x) == 100 and F[-1] == 1.0 and x[-1] == v.max()
    # each point is an exact ECDF point: F = (#values <= x)/n
    assert np.allclose([(v <= xi).mean() for xi in x], F, atol=1e-12)


def test_trajectory_segments_follow_the_flight_and_end_at_the_next_event():
    g, k = 9.81, 20.0
    x1, y1, _, _ = flight(0.02, 0.0, 0.0, 0.03, 0.2, g, k)
    rows = [{"x": 0.0, "y": 0.0, "vx_out": 0.03, "vy_out": 0.2, "flight_time": 0.02, "contact": False},
            {"x": x1, "y": y1, "vx_out": -0.01, "vy_out": 0.0, "flight_time": np.nan, "contact": True},
            {"x": x1 - 1e-4, "y": y1, "vx_out": 0.0, "vy_out": 0.0, "flight_time": np.nan, "contact": False}]
    segs = figures.trajectory_segments(rows, g, k, n_points=50)
    assert len(segs) == 2
    assert segs[0]["x"][-1] == pytest.approx(x1, abs=1e-15) and segs[0]["y"][-1] == pytest.approx(y1, abs=1e-15)
    assert segs[0]["y"].max() > 1e-3 and not segs[0]["backward"]
    assert segs[1]["contact"] and segs[1]["backward"] and len(segs[1]["x"]) == 2


def test_inline_images_makes_provider_html_self_contained(tmp_path):
    (tmp_path / "a.png").write_bytes(PNG_MAGIC + b"rest")
    out = report.inline_images("<img src='a.png'> <img src=\"missing.png\">", tmp_path)
    assert "data:image/png;base64," in out and "missing.png" in out and "'a.png'" not in out


def test_json_clean_drops_nan_and_numpy_types():
    from bullet_salt.io import dumps, json_clean
    out = json_clean({"a": np.float64("nan"), "b": (np.int64(2), np.bool_(True)), "c": np.arange(2)})
    assert out == {"a": None, "b": [2, True], "c": [0, 1]}
    json.dumps(out, allow_nan=False)
    assert json.loads(dumps({"x": float("inf"), "y": [1.5, float("nan")]})) == {"x": None, "y": [1.5, None]}


def test_truncate_to_bounces_keeps_exactly_n_resolved_bounces_per_particle():
    """Particle 0 alternates resolved flights and chatter; particle 1 has only 2 resolved bounces."""
    from bullet_salt.stats import resolved_mask
    rows = []
    for p, n in ((0, 20), (1, 6)):
        for i in range(n):
            big = (i % 2 == 0) if p == 0 else i in (1, 4)
            rows.append({"particle": p, "kind": "impact", "t": i * 0.01, "contact": False,
                         "flight_time": 1e-2 if big else 1e-5, "rise": 1e-3 if big else 1e-7})
    df = pd.DataFrame(rows)
    cut = report.truncate_to_bounces(df, Resolution(), 3)
    kept = cut.groupby("particle").size().to_dict()
    assert kept == {0: 5, 1: 6}          # rows 0-4 hold resolved bounces at rows 0, 2, 4
    per = pd.Series(resolved_mask(cut, Resolution())).groupby(cut["particle"]).sum().to_dict()
    assert per == {0: 3, 1: 2}


# ------------------------------------------------------------------------------ plan sizes and the verdict

#: the documented study (docs/report.md), as it was before the default plan existed: --full runs exactly this
DOCUMENTED_FULL = report.RunPlan(target_bounces=200, engine_particles=48, ref_groups=40, spread_samples=1024,
                                 skip=100, event_margin=1.1, ref_event_margin=2.0, pilot_particles=64,
                                 pilot_events=2000, t_end_factor=3.0,
                                 fidelity=report.FidelityGrid(12, (0.3, 1.0, 3.0), ("forward", "backward", "cap")))


def test_full_plan_is_the_documented_study_and_the_default_is_smaller():
    from bullet_salt.report import assumptions_section, rotation_section
    from bullet_salt.studies import assumptions, rotation
    assert report.PLANS.size("full") == DOCUMENTED_FULL == report.PLANS.pick(False)
    assert report.PLANS.size("quick") == report.PLANS.pick(True)
    d = report.PLANS.size("default")
    assert d.engine_particles * 2 == DOCUMENTED_FULL.engine_particles and d.target_bounces == 200
    assert d.ref_groups >= 20 and d.fidelity == DOCUMENTED_FULL.fidelity   # 10+ noise pairs, the same grid
    # the sections: --full and --quick are the commands' own plans, the default smaller
    for sec, study in ((rotation_section, rotation), (assumptions_section, assumptions)):
        assert sec.PLANS.size("full") == study.PLANS.full and sec.PLANS.size("quick") == study.PLANS.quick
        assert sec.PLANS.size("default").bullet_particles < study.PLANS.full.bullet_particles
    with pytest.raises(ValueError, match="plan size"):
        report.PLANS.size("huge")


@pytest.mark.parametrize("flags, size", [([], "default"), (["--full"], "full"), (["--quick"], "quick")])
@pytest.mark.parametrize("cmd", ["validate", "reproduce"])
def test_size_flags_choose_the_plan_passed_to_the_study(tmp_path, monkeypatch, capsys, cmd, flags, size):
    """What the command hands to run_study: --full is the documented plan (same seeds, same
    code path), the default the reduced one, and the sections run at the same size."""
    from bullet_salt.cli import report as cli_report
    seen = {}

    def fake_run_study(scene, **kw):
        seen.update(kw)
        raise SystemExit(99)          # stop before anything runs (main turns exceptions into exit 1)

    monkeypatch.setattr(cli_report.R, "run_study", fake_run_study)
    with pytest.raises(SystemExit, match="99"):
        main([cmd, *flags, "--scene", str(PAPER), "--out", str(tmp_path / "o"), "--backends", "bullet", "--quiet"])
    from dataclasses import replace
    assert seen["size"] == size and seen["plan"] == replace(report.PLANS.size(size), engines=("bullet",))
    assert seen["seed"] == 0


def test_full_and_quick_exclude_each_other(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["validate", "--full", "--quick", "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and "not allowed with" in capsys.readouterr().err


def test_report_opens_with_the_verdict_before_any_table(quick_run):
    page = (quick_run / "report.html").read_text(encoding="utf-8")
    verdict = page.index("<h2>Verdict</h2>")
    assert verdict < page.index("<table")
    head = page[verdict:page.index("<nav>")]
    for p in "ABC":
        assert f"<b>Particle {p}</b>" in head and "resolves KS above" in head
    assert "within the noise floor" in head or "above the noise floor" in head
    summ = json.loads((quick_run / "summary.json").read_text())
    engines, _ = report.default_engines()
    assert {(v["particle"], v["engine"]) for v in summ["verdicts"]} == {(p, e) for p in "ABC" for e in engines}
    for v in summ["verdicts"]:
        assert (v["reason"] is None) == (not v["above"])
    assert set(summ["noise_floors"]) == set("ABC") and summ["size"] == "quick"


def test_periodic_orbit_has_no_z_score(quick_run):
    """Paper C's reference samples all sit on one orbit: its ranges have no sampling spread, so
    both the reported-numbers table and the two-definition table say so instead of a z."""
    from bullet_salt.report.verdict import NO_SPREAD_ORBIT
    page = (quick_run / "report.html").read_text(encoding="utf-8")
    reported = page[page.index("<section id='reported'>"):page.index("<section id='distributions'>")]
    both = reported[reported.index("under both bounce definitions"):]
    assert NO_SPREAD_ORBIT in reported[:reported.index("under both bounce definitions")]
    assert NO_SPREAD_ORBIT in both
    assert not re.search(r"<td>\de\+1\d</td>", reported)          # no z of 1e+10 and beyond


def test_verdict_helpers():
    from bullet_salt.report.verdict import chance_probability, no_spread
    assert chance_probability(0, 8) == pytest.approx(1.0)
    assert chance_probability(1, 8) == pytest.approx(1 - 0.95 ** 8)
    assert chance_probability(8, 8) == pytest.approx(0.05 ** 8)
    assert no_spread({"n": 40, "mean": 2.5e-4, "std": 1e-20})
    assert not no_spread({"n": 40, "mean": 2.5e-4, "std": 1e-6})
    assert no_spread({"n": 40, "mean": 0.0, "std": 0.0}) and not no_spread({"n": 1, "mean": 1.0, "std": 0.0})
