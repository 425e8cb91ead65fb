"""``bullet-salt shapes --quick``: the effective mass point of grains (bullet_salt.studies.shapes):
outputs, the fitted rows, the input checks. One quick run (module fixture, a few seconds) serves
the tests; the method's control (the engine's mass point fits back the input e, μ) is a full-plan
measurement (docs/grains.md), too costly for the default suite."""
from __future__ import annotations

import contextlib
import io
import json
import math

import pytest

from bullet_salt.cli import main
from bullet_salt.io import default_scene
from bullet_salt.params import load_scene
from bullet_salt.studies.shapes import GRAINS, PLANS, grain_particle


def test_every_grain_has_the_spheres_volume():
    sphere = load_scene(default_scene(), "A").particle
    for name in GRAINS:
        q = grain_particle(sphere, name)
        assert abs(q.diameter - sphere.diameter) <= 1e-12 * sphere.diameter
        assert (q.restitution, q.friction, q.density) == (sphere.restitution, sphere.friction, sphere.density)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("shapes") / "s"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["shapes", "--out", str(out), "--quick"])
    return rc, out, buf.getvalue().splitlines()


def test_shapes_quick_writes_its_table_figure_and_json(quick_run):
    rc, out, lines = quick_run
    assert rc == 0
    for f in ("shapes.json", "shapes.md", "shapes.png"):
        assert (out / f).stat().st_size > 0
    assert (out / "shapes.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out / "shapes.md").read_text()
    assert "| setting | grain |" in md and "| paper plate | cube |" in md
    assert any("chi2/dof" in s for s in lines)


def test_shapes_quick_rows(quick_run):
    _, out, _ = quick_run
    res = json.loads((out / "shapes.json").read_text())
    rows = {(r["setting"], r["grain"]): r for r in res["rows"]}
    plan = PLANS.quick
    assert set(rows) == {(s, g) for s in plan.settings for g in plan.grains} and not res["refused"]
    for (setting, grain), r in rows.items():
        assert 0.0 < r["e"] < 1.0 and r["mu"] > 0.0 and math.isfinite(r["chi2_dof"]) and r["dof"] > 0
        assert r["sigma_e"] > 0.0 and r["n_bounces"] >= 10
        # the monitor ran on the grains' tables and found nothing (energy, penetration, NaN)
        assert r["plausibility"] == {"rebound_above_restitution": 0, "non_finite": 0, "below_plate": 0}
        assert math.isfinite(r["transport_ratio"]) and r["transport_ratio_se"] >= 0.0
        w = r["worst_targets"]
        assert len(w) == 3 and abs(w[0]["residual"]) >= abs(w[1]["residual"]) >= abs(w[2]["residual"])
        if grain == "sphere":
            assert r["transport_ratio"] == 1.0
        else:
            assert r["grain_attrs"]["shape"] == "box" and r["grain_attrs"]["d_v_m"] == pytest.approx(res["input"]["d"])


def test_shapes_refuses_an_unknown_particle(tmp_path):
    assert main(["shapes", "--out", str(tmp_path / "x"), "--particle", "Z", "--quick"]) == 2
    assert not (tmp_path / "x").exists()
