"""The backend registry: built-ins registered lazily, a backend registered from user code works
wherever a built-in does (simulate, the CLI's --backend, sweeps, hard cases, figures), options
are declared and checked, and a backend whose optional extra is missing is one line of bad
input naming the extra."""
from __future__ import annotations

import importlib.util
import subprocess
import sys
import types

import numpy as np
import pandas as pd
import pytest

from bullet_salt import backends, load_scene, simulate
from bullet_salt.backends import Backend, Capabilities, LazyBackend, Option
from bullet_salt.cli import main
from bullet_salt.errors import InputError

from conftest import PAPER


def _positive(v):
    if not v > 0:
        raise InputError(f"scale must be > 0, got {v!r}")
    return float(v)


class Mirrored(Backend):
    """A user backend: the reference run, then x mirrored (x -> -x) and scaled. Option: ``scale``."""
    capabilities = Capabilities(rotation=False, time_step=False)
    options = (Option("scale", 1.0, _positive, "factor on x"),)

    def run(self, scene, starts, n_bounces, t_end, skip, *, scale):
        df = backends.get("reference").run(scene, starts, n_bounces, t_end, skip,
                                           **backends.get("reference").check_options({}))
        for c in ("x", "distance", "mean_vx", "vx_in", "vx_out", "vsx"):
            df[c] = -scale * df[c] if c in ("x", "distance") else -df[c]
        df["backward"] = df["distance"].fillna(0.0) < -1e-11
        df.attrs["solver"] = {"name": "mirrored", "scale": scale}
        return df


@pytest.fixture
def registry(monkeypatch):
    """The registry, restored after the test."""
    monkeypatch.setattr(backends, "_REGISTRY", dict(backends._REGISTRY))
    return backends


def test_builtins_are_registered_without_importing_engines():
    code = ("import sys, bullet_salt, bullet_salt.backends as b; "
            "print(b.names(), 'pybullet' in sys.modules, 'numba' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split(")")[0] + ")" == "('reference', 'bullet', 'mujoco')"
    assert out.strip().endswith("False False")


def test_get_resolves_builtins_with_declared_options_and_capabilities():
    ref, bul = backends.get("reference"), backends.get("bullet")
    assert isinstance(ref, Backend) and ref.name == "reference" and backends.get("reference") is ref
    assert ref.option_names() == ("lock_velocity", "rotation", "inertia_factor", "initial_spin",
                                  "threads", "progress")
    assert "dt" in bul.option_names() and bul.capabilities.time_step and not ref.capabilities.time_step
    assert ref.capabilities.rotation and bul.capabilities.rotation
    assert ref.capabilities.streams and not bul.capabilities.streams
    assert bul.check_options({})["dt"] == 1e-5              # defaults filled in
    with pytest.raises(InputError, match="no option 'dtt'.*options: dt, settings"):
        bul.check_options({"dtt": 1e-5})
    with pytest.raises(InputError, match="backend must be one of"):
        backends.get("ode45")


def test_unknown_option_is_input_error_not_type_error(capsys):
    sc = load_scene(PAPER, "A")
    with pytest.raises(InputError, match="backend 'reference' has no option 'dt'"):
        simulate(sc, n_bounces=3, dt=1e-5)


def test_missing_extra_is_one_line_naming_it(tmp_path, monkeypatch, capsys, registry):
    (tmp_path / "needs_missing_dep.py").write_text("import no_such_engine_package_xyz\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    registry.register("fake_engine", LazyBackend("needs_missing_dep", extra="fake"))
    with pytest.raises(InputError, match=r"pip install 'bullet-salt\[fake\]'"):
        backends.get("fake_engine")
    rc = main(["simulate", "--scene", str(PAPER), "--backend", "fake_engine", "--bounces", "3",
               "--out", str(tmp_path / "e.parquet")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "pip install 'bullet-salt[fake]'" in err[0]
    # a module that turns the missing engine into its own ImportError (naming the extra)
    (tmp_path / "says_missing.py").write_text(
        "try:\n    import no_such_engine_package_xyz\nexcept ImportError as exc:\n"
        "    raise ImportError(\"backend 'other' needs the optional extra: pip install 'bullet-salt[other]'\") from exc\n")
    registry.register("other_engine", LazyBackend("says_missing", extra="other"))
    with pytest.raises(InputError) as exc:
        backends.get("other_engine")
    assert str(exc.value).count("pip install 'bullet-salt[other]'") == 1


@pytest.mark.skipif(importlib.util.find_spec("mujoco") is not None
                    and importlib.util.find_spec("bullet_salt.backends.mujoco") is not None,
                    reason="the mujoco extra and backend are installed")
def test_mujoco_without_its_extra_names_the_extra(capsys, tmp_path):
    with pytest.raises(InputError, match=r"pip install 'bullet-salt\[mujoco\]'"):
        simulate(load_scene(PAPER, "A"), backend="mujoco", n_bounces=2)
    rc = main(["simulate", "--scene", str(PAPER), "--backend", "mujoco", "--out", str(tmp_path / "e.csv")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "bullet-salt[mujoco]" in err[0]


def test_user_backend_works_like_a_builtin(tmp_path, capsys, registry):
    """simulate(backend=name), the CLI's --backend choices (built from names() at parser time),
    option checks and a serial sweep."""
    registry.register("mirrored", Mirrored())
    assert "mirrored" in backends.names() and backends.get("mirrored").name == "mirrored"
    sc = load_scene(PAPER, "B")
    a = simulate(sc, backend="mirrored", n_bounces=50, seed=4, scale=1.0)
    b = simulate(sc, backend="reference", n_bounces=50, seed=4)
    assert a.attrs["backend"] == "mirrored" and a.attrs["solver"]["name"] == "mirrored"
    assert np.array_equal(a.x.to_numpy(), -b.x.to_numpy()) and np.array_equal(a.t, b.t)
    with pytest.raises(InputError, match="scale must be > 0"):
        simulate(sc, backend="mirrored", n_bounces=5, scale=-1.0)
    out = tmp_path / "m.csv"
    assert main(["simulate", "--scene", str(PAPER), "--backend", "mirrored", "--bounces", "20",
                 "--out", str(out)]) == 0
    assert len(pd.read_csv(out)) == 20 and "backend mirrored" in capsys.readouterr().out
    rc = main(["simulate", "--scene", str(PAPER), "--backend", "mirrored", "--dt", "1e-5",
               "--out", str(out)])
    assert rc == 2 and "--dt applies to backends with a time step (bullet" in capsys.readouterr().err
    # a sweep over it (in this process: spawned workers do not see registrations made here)
    from bullet_salt.studies.sweep import read_sweep, run_sweep
    sweep = tmp_path / "s.toml"
    sweep.write_text(f'base = "{PAPER}"\nparticle = "B"\nbackends = ["reference", "mirrored"]\n'
                     'n_bounces = 30\n[options.mirrored]\nscale = 2.0\n'
                     '[vary]\n"particle.restitution" = [0.5, 0.7]\n')
    assert read_sweep(sweep).options["mirrored"] == {"scale": 2.0}
    res = run_sweep(sweep, tmp_path / "out", workers=0, progress=False)
    assert res["n_ok"] == 4 and res["n_failed"] == 0
    summary = pd.read_csv(tmp_path / "out" / "summary.csv")
    ref = summary[summary.backend == "reference"].sort_values("particle.restitution")
    mir = summary[summary.backend == "mirrored"].sort_values("particle.restitution")
    assert np.allclose(mir["transport_velocity"].to_numpy(), -2.0 * ref["transport_velocity"].to_numpy())
    sweep.write_text(sweep.read_text().replace("scale = 2.0", "scale = 0.0"))
    with pytest.raises(InputError, match="options.mirrored' is invalid: scale must be > 0"):
        read_sweep(sweep)


def test_module_with_only_run_is_a_backend(registry):
    """A module defining run(scene, starts, n_bounces, t_end, skip, **options) (how a new
    engine module such as backends/mujoco.py can be written): options and capabilities from
    its signature."""
    mod = types.ModuleType("fake_engine_module")

    def run(scene, starts, n_bounces, t_end, skip, dt=2e-5, rotation=False, max_steps=None):
        df = backends.get("reference").run(scene, starts, n_bounces, t_end, skip,
                                           **backends.get("reference").check_options({}))
        df.attrs["solver"] = {"name": "fake", "dt": dt}
        return df

    mod.run = run
    registry.register("fake_module", mod)
    be = backends.get("fake_module")
    assert be.option_names() == ("dt", "rotation", "max_steps")
    assert be.capabilities.time_step and be.capabilities.rotation
    df = simulate(load_scene(PAPER, "A"), backend="fake_module", n_bounces=4, dt=3e-5)
    assert df.attrs["solver"]["dt"] == 3e-5 and df.attrs["backend"] == "fake_module"
    with pytest.raises(InputError, match="no option 'stepping'"):
        simulate(load_scene(PAPER, "A"), backend="fake_module", n_bounces=4, stepping="event")


def test_register_refuses_what_is_not_a_backend(registry):
    with pytest.raises(TypeError):
        registry.register("bad", object())
    with pytest.raises(InputError):
        registry.register("not a name", Mirrored())


def test_figure_styles_fall_back_for_unknown_backends():
    from bullet_salt.stats import Resolution
    from bullet_salt.report.figures import backend_style, ecdf_figure
    assert backend_style("bullet")["label"] == "PyBullet"
    a, b = backend_style("engine_one"), backend_style("engine_two")
    assert a["label"] == "engine_one" and a["color"] != b["color"]
    rng = np.random.default_rng(0)
    fig = ecdf_figure({"A": {"reference": rng.random(50), "engine_one": rng.random(50)}}, "height", {},
                      Resolution(), "test")
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any(lab.startswith("engine_one") for lab in labels)


def test_user_backend_goes_through_the_validation_report(tmp_path, capsys, registry):
    """validate --quick with a registered engine instead of PyBullet (in this process: spawned
    workers would not see the registration): every section, table and figure iterates over the
    study's backends, none is hard-coded."""
    import json
    registry.register("mirrored", Mirrored())
    out = tmp_path / "v"
    rc = main(["validate", "--quick", "--scene", str(PAPER), "--out", str(out), "--workers", "1",
               "--no-sections", "--backends", "mirrored"])
    assert rc == 0, capsys.readouterr().err[-2000:]
    summ = json.loads((out / "summary.json").read_text())
    assert summ["backends"] == ["reference", "mirrored"] and summ["plan"]["engines"] == ["mirrored"]
    assert {r["backend"] for r in summ["ks"]} == {"mirrored"} and "ks_mirrored_reference" in summ["ks"][0]
    row = next(r for r in summ["reported"] if r["key"] == "resolved.backward_fraction")
    assert "mirrored" in row and "z_mirrored_reference" in row and "bullet" not in row
    # mirrored x: a backward bounce of the reference is a forward one here
    assert row["mirrored"]["mean"] == pytest.approx(1.0 - row["reference"]["mean"], abs=0.15)
    page = (out / "report.html").read_text(encoding="utf-8")
    assert "mirrored" in page and "PyBullet" not in page
    assert len(list((out / "figures").glob("*.png"))) == 8
    rc = main(["validate", "--quick", "--scene", str(PAPER), "--out", str(tmp_path / "w"),
               "--backends", "reference"])
    assert rc == 2 and not (tmp_path / "w").exists()
