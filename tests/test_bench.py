"""bullet-salt bench: Pareto marking and default rule on hand-made data; the --quick run."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from bullet_salt.studies import bench
from bullet_salt.studies.bench import Setting, choose_default, ks_distances, pareto_front
from bullet_salt.cli import main


def test_pareto_front_hand_made():
    #            0    1    2    3    4     5 (tie with 1)  6 (NaN)
    cost = [1.0, 2.0, 3.0, 2.5, 0.5, 2.0, math.nan]
    err = [0.5, 0.1, 0.05, 0.2, 0.9, 0.1, 0.01]
    f = pareto_front(cost, err)
    # 3 is dominated by 1 (cheaper and better); 1 and 5 are equal, neither dominates the other
    assert f.tolist() == [True, True, True, False, True, True, False]
    assert pareto_front([], []).tolist() == []
    # a point better in both removes everything else
    assert pareto_front([1, 2, 3], [1e-9, 1, 2]).tolist() == [True, False, False]


def _row(p, label, backend, cost, err, ks):
    return {"particle": p, "label": label, "backend": backend, "cost_1_s": cost,
            "err_max": err, "ks_max": ks}


def test_choose_default_rule_hand_made():
    t = pd.DataFrame([
        _row("A", "reference", "reference", 1e-3, 0.0, 0.02),
        _row("B", "reference", "reference", 1e-3, 0.0, 0.03),
        _row("A", "cheap", "bullet", 0.01, 0.02, 0.02),      # error too large on A
        _row("B", "cheap", "bullet", 0.01, 0.005, 0.03),
        _row("A", "mid", "bullet", 0.05, 0.005, 0.03),
        _row("B", "mid", "bullet", 0.20, 0.005, 0.05),       # worst cost 0.20
        _row("A", "fine", "bullet", 0.10, 0.001, 0.02),
        _row("B", "fine", "bullet", 0.10, 0.001, 0.02),      # worst cost 0.10: wins
        _row("A", "biased", "bullet", 0.001, 0.001, 0.05),   # KS > 2 x 0.02 on A
        _row("B", "biased", "bullet", 0.001, 0.001, 0.03),
    ])
    d = choose_default(t)
    assert d["label"] == "fine" and d["cost"] == 0.10
    assert choose_default(t, max_error=1e-4)["label"] is None
    assert choose_default(t, ks_factor=3.0)["label"] == "biased"


def test_ks_distances_of_identical_and_shifted_tables():
    from bullet_salt import load_scene, simulate
    from bullet_salt.io import default_scene
    sc = load_scene(default_scene(), "C")
    df = simulate(sc, backend="reference", n_particles=4, t_end=1.0, n_bounces=2000, seed=2)
    same = ks_distances(df, df)
    assert same["ks_max"] == 0.0 and same["n_resolved"] > 100
    shifted = df.copy()
    shifted["height"] = shifted["height"] + 1.0   # every height larger: KS distance 1
    assert ks_distances(shifted, df)["ks_height"] == 1.0


def test_setting_labels_and_options():
    s = Setting(stepping="event", dt=1e-5, solver_iterations=3)
    assert s.label == "event dt=1e-05 it=3"
    o = s.options()
    assert o["stepping"] == "event" and o["dt"] == 1e-5 and o["settings"].solver_iterations == 3
    assert Setting(backend="reference").options() == {}
    m = Setting(backend="mujoco", dt=1e-5, friction_correction=False)
    assert m.label == "mujoco dt=1e-05 uncorrected"
    assert m.options() == {"dt": 1e-5, "drag_coupling": "exact", "friction_correction": False}


def test_refused_setting_is_a_row_that_names_the_limit():
    """MuJoCo refuses particle B at dt = 1e-4 (k dt = 3e-3 > max_kdt = 2e-3): the bench records
    the refusal instead of failing or plotting a number the engine cannot produce."""
    pytest.importorskip("mujoco", reason="the MuJoCo backend needs the extra: pip install 'bullet-salt[mujoco]'")
    t, meta = bench.run_bench(["B"], quick=True, grid=[Setting(backend="mujoco", dt=1e-4),
                                                       Setting(backend="reference")])
    row = t[t.backend == "mujoco"].iloc[0]
    assert "max_kdt" in row.refused or "drag time" in row.refused
    assert "use dt <=" in row.refused and math.isnan(row.cost_1_s) and not row.front_1
    assert "refused" in bench.markdown_table(t)


def test_bench_quick_writes_csv_plot_json(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["bench", "--out", str(out), "--quick"]) == 0
    err = capsys.readouterr().err
    assert "bench A" in err                      # progress on stderr
    t = pd.read_csv(out / "bench.csv")
    mj = "mujoco" in bench.available_engines()
    assert set(t.label) == {"fixed dt=0.0001 it=10", "fixed dt=3e-05 it=10",
                            "event dt=0.0001 it=10", "reference"} | ({"mujoco dt=0.0001"} if mj else set())
    num = ["cost_1_s", "cost_batch_s", "err_median", "err_max", "ks_max", "n_resolved"]
    assert np.isfinite(t[num].to_numpy(dtype=float)).all()
    assert (t[["cost_1_s", "cost_batch_s"]] > 0).all().all()
    # the reference is exact and its error is round-off; fixed stepping has the one-step floor
    ref = t[t.backend == "reference"].iloc[0]
    assert ref.err_max < 1e-12
    fixed = t[t.stepping == "fixed"]
    assert (fixed.err_max > 1e-3).all()
    # front flags consistent with the pure function, one front over both engines
    b = t[t.backend != "reference"]
    assert b.front_1.tolist() == pareto_front(b.cost_1_s, b.err_max).tolist()
    if mj:   # MuJoCo at dt = 1e-4 sits at PyBullet's fixed-step floor at the same dt (same error model)
        m = t[t.label == "mujoco dt=0.0001"].iloc[0]
        p = t[t.label == "fixed dt=0.0001 it=10"].iloc[0]
        assert pd.isna(m.refused) and 0.5 < m.err_max / p.err_max < 2.0, (m.err_max, p.err_max)
    doc = json.loads((out / "bench.json").read_text())
    assert len(doc["loadavg_start"]) == 3 and len(doc["rows"]) == len(t)
    assert doc["default"]["rule"].startswith("cheapest setting")
    for ext in ("png", "svg"):
        assert (out / f"pareto.{ext}").stat().st_size > 1000
    assert (out / "pareto.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("argv", [["--particles", "A,A"], ["--particles", "Z"], ["--seed", "-1"]])
def test_bench_bad_input_exit_2(tmp_path, capsys, argv):
    assert main(["bench", "--out", str(tmp_path / "x"), "--quick", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bullet-salt: error:")
