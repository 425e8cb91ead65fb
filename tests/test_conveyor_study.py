"""``bullet-salt conveyor --quick`` end to end, and the study's bookkeeping (what holds where,
what carries the difference) on tables whose answers are known."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from bullet_salt import theory
from bullet_salt.cli import main
from bullet_salt.studies import conveyor as C


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("conveyor")
    assert main(["conveyor", "--out", str(out), "--quick"]) == 0
    return out


def test_quick_run_writes_the_chart_and_its_numbers(quick):
    for name in ("conveyor.csv", "conveyor.json", "conveyor.md", "conveyor_chart.png", "conveyor_attribution.png"):
        assert (quick / name).stat().st_size > 500, name
    df = pd.read_csv(quick / "conveyor.csv", keep_default_na=False, na_values=[""])
    plan = C.PLANS.quick
    # the theory's own scene in the reference: within the 1/μ slip (C(Γ) <= 0.7 here) and the
    # window of whole cycles (a run of 400 periods: <= 1/400 of a cycle's plate motion)
    ideal = df[(df.series == "ideal") & (df.backend == "reference")]
    assert sorted(ideal.gamma) == sorted(plan.gammas)
    assert (abs(ideal.vs_theory) < 3e-3).all(), ideal.vs_theory.tolist()
    for g in plan.gammas:
        assert ideal[ideal.gamma == g].theory_ratio.iloc[0] == pytest.approx(theory.inelastic_conveyor(g).velocity_ratio)
    # PyBullet at μ = 1e3 is refused by its engine limit, never run clamped; at its cap it runs
    bullet = df[(df.series == "ideal") & (df.backend == "bullet")]
    refused = bullet[bullet.label.isna()]
    assert len(refused) == 1 and "calculateCombinedFriction" in refused.refused.iloc[0]
    assert not np.isfinite(refused.ratio.iloc[0])
    capped = bullet[bullet.label.notna()]
    assert capped.refused.isna().all() and np.isfinite(capped.ratio).all()
    # the e = 0 engine runs sit within 2 % of the reference at dt = 1e-5 (PyBullet: +1 % is μ = 10's slip)
    assert (abs(df[(df.series == "ideal") & (df.backend != "reference")].vs_reference.dropna()) < 0.02).all()
    # every variant of the particle ran
    a = df[(df.series == "particle") & (df.particle == "A")]
    assert set(a.variant) == set(C.VARIANTS) and np.isfinite(a.ratio).all()
    s = json.loads((quick / "conveyor.json").read_text())
    assert set(s["holds"]) == {"A", "sugar"} and s["n_tasks"] > 0


def _table(rows):
    base = {"series": "particle", "backend": "reference", "beta_deg": 45.0, "frequency": 280.0}
    return pd.DataFrame([{**base, **r} for r in rows])


def test_holds_range_and_attribution_on_a_known_table():
    rows = []
    for g, real, th in ((1.5, 0.50, 0.52), (2.0, 0.40, 0.80), (3.0, 1.10, 0.94)):
        for v, ratio in (("real", real), ("e=0", real + 0.2), ("no slip", real + 0.05), ("no drag", real - 0.01),
                         ("ideal", th)):
            rows.append({"particle": "A", "variant": v, "gamma": g, "ratio": ratio, "theory_ratio": th,
                         "vs_theory": ratio / th - 1})
    df = _table(rows)
    h = C.holds_range(df, "A")
    assert h["holds_at"] == [1.5]                              # 0.50/0.52 − 1 = −3.8 % only
    assert h["over"] == pytest.approx(0.80 / 0.40 - 1) and h["over_gamma"] == 2.0
    assert h["under"] == pytest.approx(0.94 / 1.10 - 1) and h["under_gamma"] == 3.0
    att = {r["gamma"]: r for r in C.attribution(df, "A")}
    r = att[2.0]
    assert (r["delta e=0"], r["delta no slip"], r["delta no drag"]) == pytest.approx((0.2, 0.05, -0.01))
    assert r["real"] + r["delta e=0"] + r["delta no slip"] + r["delta no drag"] + r["interaction"] == pytest.approx(r["theory"])


def test_trough_has_the_throw_number_and_stroke_angle():
    sc = C.trough(2.5, 30.0, 50.0, C.SUGAR)
    c = theory.conveyor_parameters(sc)
    assert c["throw_number"] == pytest.approx(2.5, rel=1e-12)
    assert math.degrees(c["vibration_angle"]) == pytest.approx(30.0, rel=1e-12)
    # the trough: 0.5 mm at 30°, 50 Hz is Γ = 2.515
    assert C.trough(2.515189704660896, 30.0, 50.0, C.SUGAR).plate.ax == pytest.approx(0.5e-3 * math.cos(math.radians(30)))


def test_outputs_redraw_from_the_json(quick, tmp_path):
    r = C.result_from_json(quick / "conveyor.json")
    paths = C.write_outputs(r, tmp_path)
    a = pd.read_csv(quick / "conveyor.csv")
    b = pd.read_csv(paths["csv"])
    assert list(a.columns) == list(b.columns) and len(a) == len(b)
    np.testing.assert_allclose(a.ratio.to_numpy(), b.ratio.to_numpy(), equal_nan=True)
    # the engines' rows carry the step rule's bound in the Markdown table
    assert "step rule" in paths["md"].read_text()
