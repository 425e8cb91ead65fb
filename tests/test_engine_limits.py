"""Engine limits (backends/engine_limits.py, docs/engine_limits.md): the pure checks, their
constants pinned against the installed engines, and the clamps they guard shown to exist."""
from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

from bullet_salt import Particle, Plate, Scene, simulate
from bullet_salt.backends import engine_limits as EL
from bullet_salt.errors import InputError, RefusedSetting
from bullet_salt.studies.cases import load_cases


def scene(mu=0.1, e=0.5, d=500e-6):
    return Scene(Plate(ax=35e-6, ay=35e-6, frequency=280.0), Particle(d, 2500.0, e, mu))


def test_bullet_friction_cap_refused_above_ten_only():
    assert EL.bullet_limits(scene(mu=10.0), 1e-5) == []
    hits = EL.bullet_limits(scene(mu=10.5), 1e-5)
    assert [h.name for h in hits] == ["Particle.friction"] and hits[0].value == 10.5
    assert "10" in hits[0].limit and "calculateCombinedFriction" in hits[0].limit
    assert "reference" in hits[0].way_out
    # the plate's own friction enters the product
    assert EL.bullet_limits(scene(mu=6.0), 1e-5, plate_friction=2.0)
    with pytest.raises(RefusedSetting, match="friction = 1000.*clamps the combined friction"):
        EL.refuse("bullet", EL.limits("bullet", scene(mu=1000.0), dt=1e-5))
    EL.refuse("bullet", [])                      # nothing to refuse: no error


def test_mujoco_limits():
    assert EL.mujoco_limits(scene(mu=0.0), 1e-5) == []                    # corrected rows: exact
    hits = EL.mujoco_limits(scene(mu=0.0), 1e-5, friction_correction=False)
    assert [h.name for h in hits] == ["Particle.friction"] and "mjMINMU" in hits[0].limit
    assert EL.mujoco_limits(scene(mu=1000.0), 1e-5) == []                 # no upper clamp
    assert EL.mujoco_limits(scene(), 1e-5, solimp=(0.9999, 0.9999, 0.001, 0.5, 2.0)) == []
    hits = EL.mujoco_limits(scene(), 1e-5, solimp=(1.0, 0.9999, -1.0, 0.5, 0.5), impratio=0.0)
    assert [h.name.split(" ")[0] for h in hits] == ["MujocoSettings.solimp[0]", "MujocoSettings.solimp[2]",
                                                    "MujocoSettings.solimp[4]", "MujocoSettings.impratio"]
    with pytest.raises(InputError):
        EL.mujoco_limits(scene(), 1e-5, solimp=(0.9, 0.9))
    with pytest.raises(InputError, match="no engine limits"):
        EL.limits("reference", scene())


def test_every_hard_case_the_engines_run_passes_the_checks():
    """The checks refuse nothing the suite already runs (wiring them in changes no table)."""
    for name, case in load_cases().items():
        for engine in EL.ENGINES:
            plan = case.plans.get(engine)
            if plan is None or not plan.enabled or plan.expect_refusal:
                continue
            dt = plan.options.get("dt", 1e-5)
            kw = ({"friction_correction": plan.options.get("friction_correction", True)}
                  if engine == "mujoco" else {})
            assert EL.limits(engine, case.scene, dt=dt, **kw) == [], name


@pytest.mark.skipif(importlib.util.find_spec("mujoco") is None, reason="needs the mujoco extra")
def test_mujoco_constants_and_the_friction_floor():
    import mujoco
    assert EL.MUJOCO_MIN_FRICTION == mujoco.mjMINMU
    assert (EL.MUJOCO_MIN_IMPEDANCE, EL.MUJOCO_MAX_IMPEDANCE) == (mujoco.mjMINIMP, mujoco.mjMAXIMP)
    assert EL.MUJOCO_MAX_VALUE == mujoco.mjMAXVAL
    xml = """<mujoco><worldbody><geom name="floor" type="plane" size="1 1 1"/>
      <body pos="0 0 0.099"><freejoint/><geom name="b" type="sphere" size="0.1" mass="1"/></body>
      </worldbody><contact><pair geom1="b" geom2="floor" condim="3" friction="0 0 0 0 0"
      solimp="1.0 1.0 0.001 0.5 2"/></contact></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert d.ncon == 1
    assert d.contact.friction[0][0] == pytest.approx(mujoco.mjMINMU)       # μ = 0 runs as 1e-5
    assert d.efc_KBIP[0, 2] == pytest.approx(mujoco.mjMAXIMP)              # solimp 1.0 runs as 0.9999
    assert not m.opt.enableflags & mujoco.mjtEnableBit.mjENBL_SLEEP      # no sleeping by default


def test_bullet_runs_friction_1000_as_10():
    """The clamp the refusal guards: PyBullet's engine, run past the pre-run check (the backend's
    internal run), gives at μ = 1000 the table of μ = 10 (and not the one at μ = 9), on an e = 0
    trough at Γ = 1.2 where μ still matters (docs/conveyor_theory.md); ``simulate`` refuses it."""
    from bullet_salt.backends.bullet import backend as B
    from bullet_salt.backends.bullet.settings import BulletSettings
    from bullet_salt.errors import RefusedSetting
    from bullet_salt.simulate import random_starts
    beta, f, g = math.radians(45), 280.0, 1.2
    a = g * 9.81 / ((2 * math.pi * f) ** 2 * math.sin(beta))

    def scene(mu):
        return Scene(Plate(ax=a * math.cos(beta), ay=a * math.sin(beta), frequency=f),
                     Particle(500e-6, 2500.0, 0.0, mu), drag=False)

    def engine(mu):              # the engine itself, without the backend's refusal
        sc = scene(mu)
        return B._run(sc, random_starts(sc, 1, 1), 40, None, 10, 1e-5, BulletSettings(), "exact",
                      None, "fixed", False, math.inf, np.zeros(1), 1)
    t10, t1000, t9 = engine(10.0), engine(1000.0), engine(9.0)
    cols = ["t", "x", "vx_out", "vy_out"]
    np.testing.assert_array_equal(t10[cols].to_numpy(), t1000[cols].to_numpy())
    assert not np.array_equal(t10["x"].to_numpy(), t9["x"].to_numpy())
    assert EL.bullet_limits(scene(1000.0), 1e-5)          # ... which the backend refuses
    with pytest.raises(RefusedSetting, match="Bullet clamps the combined friction"):
        simulate(scene(1000.0), "bullet", n_bounces=40, seed=1, skip=10, dt=1e-5)


def test_transport_step_rule():
    beta, a = math.radians(30.0), 0.5e-3
    sugar = Scene(Plate(ax=a * math.cos(beta), ay=a * math.sin(beta), frequency=50.0),
                  Particle(500e-6, 1590.0, 0.5, 0.4))
    assert EL.transport_class(sugar) == EL.CONTACT
    assert EL.transport_class(sugar, releases_per_period=0.0) == EL.BOUNCING
    assert EL.transport_class(sugar.replace(**{"particle.restitution": 0.0})) == EL.INELASTIC
    assert EL.transport_class(sugar.replace(**{"particle.restitution": 0.85})) == EL.BOUNCING
    # inside e = 0.5's period-1 window (π/3 < Γ < 1.82) the sugar crystal bounces
    lo, hi = EL.period_one_window(0.5)
    assert lo == pytest.approx(math.pi / 3) and 1.5 < hi < 1.9
    assert EL.period_one_window(0.0)[1] == pytest.approx(math.sqrt(4 + math.pi ** 2))
    low = sugar.replace(**{"plate.ay": sugar.plate.ay * 1.5 / sugar.plate.gamma()})
    assert EL.transport_class(low) == EL.BOUNCING
    # the rule is linear in dt and its step meets the target exactly
    e1 = EL.transport_error(sugar, 1e-5)
    assert EL.transport_error(sugar, 2e-6) == pytest.approx(e1 / 5)
    dt = EL.transport_step(sugar)
    assert EL.transport_error(sugar, dt) == pytest.approx(EL.TRANSPORT_TARGET)
    assert EL.transport_step(sugar, 0.01) == pytest.approx(2 * dt)
    # issue 23's measurement: -3.1 % at dt = 1e-5, -0.42 % at 2e-6 (both engines) lie inside the rule,
    # an estimate only for contact-dominated transport (orbits switch); a bound for the others
    assert e1 >= 0.031 and EL.transport_error(sugar, 2e-6) >= 0.0042
    assert not EL.transport_rule_bounds(sugar) and EL.transport_rule_bounds(sugar, releases_per_period=0.0)
    # e = 0: larger near Γ = 1 (the slow take-off), nothing to convey at Γ <= 1
    e0 = sugar.replace(**{"particle.restitution": 0.0})
    k = [EL.transport_sensitivity(e0.replace(**{"plate.ay": e0.plate.ay * g / e0.plate.gamma()})) for g in (1.05, 1.2, 2, 3)]
    assert k == sorted(k, reverse=True) and k[1] == pytest.approx(EL.K_INELASTIC_12)
    assert EL.transport_step(e0.replace(**{"plate.ay": 0.5 * 9.81 / e0.plate.omega ** 2})) == math.inf
    with pytest.raises(InputError):
        EL.transport_step(sugar, 0.0)


def test_releases_per_period_counts_the_reference_table():
    beta, a = math.radians(30.0), 0.5e-3
    sc = Scene(Plate(ax=a * math.cos(beta), ay=a * math.sin(beta), frequency=50.0),
               Particle(500e-6, 1590.0, 0.0, 1e3), drag=False)
    df = simulate(sc, "reference", n_bounces=200, seed=1, skip=10)
    assert EL.releases_per_period(df, 50.0) == pytest.approx(1.0, rel=0.02)     # e = 0: one ride per period


def test_engines_record_the_step_rule_and_the_cli_warns(paper_scenes, tmp_path, capsys):
    """Every fixed-step engine run records the step rule's expected transport error; the
    simulate command prints one warning line when it is above 0.5 % (paper C: contact class)."""
    from bullet_salt.cli import main
    sc = paper_scenes["C"]
    for backend in ("bullet", "mujoco"):
        rec = simulate(sc, backend, n_bounces=5, seed=0, dt=1e-5).attrs["transport_error"]
        assert rec == EL.transport_record(sc, 1e-5)
        assert rec["class"] == EL.CONTACT and rec["expected"] > rec["target"] and rec["bounded"] is False
    assert simulate(sc, "bullet", n_bounces=5, seed=0, dt=1e-5, stepping="event").attrs["transport_error"] is None
    assert EL.transport_warning(None) is None
    ok = dict(EL.transport_record(sc, 1e-5), expected=0.001, bounded=True)
    assert EL.transport_warning(ok) is None
    out = tmp_path / "c.csv"
    assert main(["simulate", "--particle", "C", "--backend", "bullet", "--bounces", "5", "--quiet",
                 "--out", str(out)]) == 0
    lines = [l for l in capsys.readouterr().out.splitlines() if "expected transport-velocity error" in l]
    assert len(lines) == 1 and "compare with the reference backend" in lines[0]
