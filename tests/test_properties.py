"""Property-based tests (hypothesis) over scene parameters: every valid scene runs on both
backends in bounded time and gives a finite table that passes ``check_table``; every invalid
value raises ``ValueError`` naming the field. Derandomized, so CI sees the same examples."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bullet_salt import Fluid, Particle, Plate, Scene, check_table, simulate
from bullet_salt.backends.bullet import max_accurate_dt
from bullet_salt.errors import RefusedSetting

PROFILE = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


def log_uniform(lo_exp: float, hi_exp: float):
    return st.floats(lo_exp, hi_exp).map(lambda e: 10.0 ** e)


def maybe_zero(s):
    return st.one_of(st.just(0.0), s)


def scenes(amp=(-9, 0), freq=(-1, 6), diam=(-7, 0), dens=(-1, 5), visc=(-7, 3), grav=(-2, 4), mu=(-3, 3)):
    """Scenes drawn (log-uniformly) from the validated ranges of params.py, or a sub-range."""
    return st.builds(
        Scene,
        plate=st.builds(Plate, ax=maybe_zero(log_uniform(*amp)), ay=maybe_zero(log_uniform(*amp)),
                        frequency=log_uniform(*freq), phase=st.floats(-1e3, 1e3)),
        particle=st.builds(Particle, diameter=log_uniform(*diam), density=log_uniform(*dens),
                           restitution=st.floats(0.0, 1.0), friction=maybe_zero(log_uniform(*mu))),
        fluid=st.builds(Fluid, viscosity=log_uniform(*visc)),
        gravity=log_uniform(*grav), drag=st.booleans())


def assert_finite_table(df, n_bounces):
    check_table(df)
    assert df.groupby("particle").size().max() <= n_bounces if len(df) else True
    assert set(df.attrs["ended_by"]) <= {"n_bounces", "t_end", "at_rest"}
    # flight columns are finite except on each particle's last row
    inner = df[df.bounce < df.groupby("particle").bounce.transform("max")]
    assert np.isfinite(inner[["flight_time", "height", "rise", "distance"]].to_numpy()).all()


@settings(max_examples=100, **PROFILE)   # 100 derandomized scenes over every field's full range
@given(scene=scenes(), seed=st.integers(0, 2 ** 32 - 1),
       t_end=st.one_of(st.none(), log_uniform(-4, 1)))
def test_reference_never_crashes_on_valid_scenes(scene, seed, t_end):
    df = simulate(scene, n_bounces=15, seed=seed, skip=0, t_end=t_end)
    assert_finite_table(df, 15)
    assert not any(df.attrs["plausibility"].values()), df.attrs["plausibility"]   # the exact model never trips
    if t_end is not None:
        assert (df.t <= t_end * (1 + 1e-12)).all()


@settings(max_examples=10, **PROFILE)
@given(scene=scenes(amp=(-6, -3.5), freq=(1, 3.3), diam=(-5.5, -3.3), dens=(2.5, 4), visc=(-5.5, -4),
                    grav=(0.9, 1.1), mu=(-2, 0.5)),
       seed=st.integers(0, 2 ** 32 - 1))
def test_bullet_never_crashes_on_valid_scenes(scene, seed):
    """Bullet is ~0.3 s wall per simulated second: 10 short runs (0.03 s simulated, dt = the
    default 1e-5 s or 1/20 of the period if that is smaller) in a physical sub-range."""
    dt = min(1e-5, 0.05 * scene.plate.period)
    opts = {}
    if dt > max_accurate_dt(scene):      # stiff drag: fixed stepping refuses; event stepping runs
        with pytest.raises(RefusedSetting, match="largest accurate dt"):
            simulate(scene, backend="bullet", n_bounces=5, seed=seed, skip=0, t_end=0.03, dt=dt)
        opts = {"stepping": "event"}
    df = simulate(scene, backend="bullet", n_bounces=5, seed=seed, skip=0, t_end=0.03, dt=dt, **opts)
    assert_finite_table(df, 5)
    assert not any(df.attrs["plausibility"].values()), df.attrs["plausibility"]
    assert df.attrs["ended_by"][0] in ("n_bounces", "t_end")


# ---------------------------------------------------------------- invalid values

VALID = {
    Plate: dict(ax=35e-6, ay=35e-6, frequency=280.0, phase=0.0),
    Particle: dict(diameter=5e-4, density=2500.0, restitution=0.5, friction=0.1),
    Fluid: dict(viscosity=1.8e-5),
}
#: field -> values outside its validated range
OUT_OF_RANGE = {
    (Plate, "ax"): [-1e-9, 1.0001, 1e300], (Plate, "ay"): [-1e-12, 2.0],
    (Plate, "frequency"): [0.0, -280.0, 1.000001e6], (Plate, "phase"): [-1e3 - 1e-9, 1e4],
    (Particle, "diameter"): [0.0, -1e-6, 1.5], (Particle, "density"): [0.0, -1.0, 1.1e5],
    (Particle, "restitution"): [-1e-16, 1.0000001, 2.0], (Particle, "friction"): [-1e-9, 1e3 + 1],
    (Fluid, "viscosity"): [0.0, -1e-5, 1e4],
}
NON_NUMBERS = [math.nan, math.inf, -math.inf, "0.5", None, True, [1.0], complex(1, 0)]

bad_field = st.sampled_from(sorted(OUT_OF_RANGE, key=lambda k: (k[0].__name__, k[1])))


@settings(max_examples=200, **PROFILE)
@given(data=st.data(), key=bad_field)
def test_invalid_values_raise_value_error_naming_the_field(data, key):
    cls, name = key
    value = data.draw(st.one_of(st.sampled_from(OUT_OF_RANGE[key]), st.sampled_from(NON_NUMBERS)))
    with pytest.raises(ValueError) as exc:
        cls(**{**VALID[cls], name: value})
    msg = str(exc.value)
    assert f"{cls.__name__}.{name}" in msg and "\n" not in msg


@settings(max_examples=60, **PROFILE)
@given(gravity=st.one_of(st.sampled_from([0.0, -9.81, 1e5, math.nan, math.inf, "g", None])),
       drag=st.sampled_from([1, 0, "yes", None]))
def test_invalid_scene_fields_raise(gravity, drag):
    plate, particle = Plate(**VALID[Plate]), Particle(**VALID[Particle])
    with pytest.raises(ValueError, match="Scene.gravity"):
        Scene(plate, particle, gravity=gravity)
    with pytest.raises(ValueError, match="Scene.drag"):
        Scene(plate, particle, drag=drag)
    with pytest.raises(ValueError, match="Scene.plate"):
        Scene(VALID[Plate], particle)


SCENE = Scene(Plate(**VALID[Plate]), Particle(**VALID[Particle]))


BAD_RUN_ARGS = {
    "n_bounces": [0, -1, 1.5, math.nan, True, "3", None],
    "t_end": [0, -1.0, math.nan, math.inf, True, "3"],
    "n_particles": [0, -2, 2.5, True, "3", None],
    "seed": [-1, 1.5, math.nan, True, "3", None],
    "skip": [-1, 1.5, True, "3"],
    "backend": ["euler", "", None, 3],
}


@settings(max_examples=80, **PROFILE)
@given(data=st.data(), arg=st.sampled_from(sorted(BAD_RUN_ARGS)))
def test_invalid_run_arguments_raise(data, arg):
    value = data.draw(st.sampled_from(BAD_RUN_ARGS[arg]))
    kw = {"n_bounces": 5, arg: value}
    with pytest.raises(ValueError, match=arg):
        simulate(SCENE, **kw)


@settings(max_examples=40, **PROFILE)
@given(col=st.sampled_from(["t", "x", "y", "vx", "vy"]), value=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_invalid_initial_state_raises(col, value):
    state = {"t": [0.0], "x": [0.0], "y": [1e-3], "vx": [0.0], "vy": [0.0]}
    state[col] = [value]
    with pytest.raises(ValueError, match="initial_state"):
        simulate(SCENE, n_bounces=3, initial_state=state)
    with pytest.raises(ValueError, match="below the plate"):
        simulate(SCENE, n_bounces=3, initial_state={**state, col: [0.0], "y": [-1e-3]})


def test_reference_contact_hang():
    """Found by the valid-range property (μ = 1, Γ = 1.18, ax = ay = 1 m, e = 0.066, tiny
    particle, g = 194): the slip onset was degenerate (friction margin and slip slope both 0),
    the kernel looped on zero-length slides. A paper-scale version: ax = ay = 35 µm, Γ = 1.5,
    μ = 1, e = 0, no drag; it must finish (the test suite's timeout is the bound)."""
    ay = 35e-6
    f = math.sqrt(1.5 * 9.81 / ay) / (2 * math.pi)
    sc = Scene(Plate(ay, ay, f), Particle(500e-6, 2500.0, 0.0, 1.0), drag=False)
    df = simulate(sc, n_bounces=50, seed=1, skip=0, t_end=200 / f)
    assert_finite_table(df, 50)
