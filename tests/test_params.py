"""Parameter validation and scene files: every bad value is a ValueError naming field and range."""
import math

import pytest

from bullet_salt import Fluid, Particle, Plate, Scene, load_scene

from conftest import PAPER


@pytest.mark.parametrize("kwargs, field", [
    (dict(ax=-1e-6, ay=35e-6, frequency=280), "Plate.ax"),
    (dict(ax=35e-6, ay=math.nan, frequency=280), "Plate.ay"),
    (dict(ax=35e-6, ay=35e-6, frequency=0.0), "Plate.frequency"),
    (dict(ax=35e-6, ay=35e-6, frequency=math.inf), "Plate.frequency"),
    (dict(ax=35e-6, ay=35e-6, frequency="280"), "Plate.frequency"),
])
def test_plate_rejects(kwargs, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        Plate(**kwargs)


@pytest.mark.parametrize("kwargs, field", [
    (dict(diameter=0.0, density=2500, restitution=0.5, friction=0.1), "diameter"),
    (dict(diameter=1e-4, density=-1, restitution=0.5, friction=0.1), "density"),
    (dict(diameter=1e-4, density=2500, restitution=1.2, friction=0.1), "restitution"),
    (dict(diameter=1e-4, density=2500, restitution=-0.1, friction=0.1), "restitution"),
    (dict(diameter=1e-4, density=2500, restitution=0.5, friction=-0.1), "friction"),
    (dict(diameter=1e-4, density=2500, restitution=0.5, friction=math.inf), "friction"),
    (dict(diameter=1e-4, density=2500, restitution=True, friction=0.1), "restitution"),
])
def test_particle_rejects(kwargs, field):
    with pytest.raises(ValueError, match=f"Particle.{field}"):
        Particle(**kwargs)


def test_error_message_names_range():
    with pytest.raises(ValueError, match=r"\[0.0, 1.0\]"):
        Particle(1e-4, 2500, 1.5, 0.1)


def test_fluid_and_scene_reject():
    with pytest.raises(ValueError, match="Fluid.viscosity"):
        Fluid(0.0)
    with pytest.raises(ValueError, match="Scene.gravity"):
        Scene(Plate(1e-5, 1e-5, 100), Particle(1e-4, 2500, 0.5, 0.1), gravity=-9.81)
    with pytest.raises(ValueError, match="Scene.drag"):
        Scene(Plate(1e-5, 1e-5, 100), Particle(1e-4, 2500, 0.5, 0.1), drag="yes")


def test_frozen_and_derived(paper_scenes):
    s = paper_scenes["A"]
    with pytest.raises(Exception):
        s.particle.restitution = 0.1
    assert s.plate.omega == pytest.approx(2 * math.pi * 280)
    assert s.plate.speed_amplitude == pytest.approx(35e-6 * 2 * math.pi * 280)  # 61.6 mm/s
    assert s.plate.gamma() == pytest.approx(35e-6 * (2 * math.pi * 280) ** 2 / 9.81)  # ~11
    assert s.tau == pytest.approx(s.particle.density * s.particle.diameter ** 2 / (18 * 1.8e-5))
    assert s.particle.mass == pytest.approx(s.particle.density * math.pi * s.particle.diameter ** 3 / 6)
    assert s.replace(drag=False).kdrag == 0.0
    assert s.replace(**{"particle.restitution": 0.3}).particle.restitution == 0.3
    with pytest.raises(ValueError, match="unknown scene parameter"):
        s.replace(**{"particle.colour": 1})


def test_paper_scene_file(paper_scenes):
    a = paper_scenes["A"]
    assert a.plate.ax == a.plate.ay == 35e-6 and a.plate.frequency == 280.0
    assert a.fluid.viscosity == 1.8e-5
    assert {paper_scenes[k].particle.diameter for k in "ABC"} == {500e-6, 50e-6, 150e-6}


BAD_FILES = [
    ("[plate]\nax = 1e-5\nay = 1e-5\n[particles.A]\ndiameter=1e-4\ndensity=1\nrestitution=0.5\nfriction=0.1\n",
     "missing key 'plate.frequency'"),
    ("[plate]\nax = 1e-5\nay = 1e-5\nfrequency=100\ncolour=1\n[particles.A]\ndiameter=1e-4\ndensity=1\nrestitution=0.5\nfriction=0.1\n",
     "unknown key 'plate.colour'"),
    ("[plate]\nax = 1e-5\nay = 1e-5\nfrequency='fast'\n[particles.A]\ndiameter=1e-4\ndensity=1\nrestitution=0.5\nfriction=0.1\n",
     "'plate.frequency' must be a number"),
    ("[plate]\nax = 1e-5\nay = 1e-5\nfrequency=100\n[particles.A]\ndiameter=1e-4\ndensity=1\nrestitution=1.5\nfriction=0.1\n",
     "particles.A.restitution"),
    ("[plate]\nax = 1e-5\nay = nan\nfrequency=100\n[particles.A]\ndiameter=1e-4\ndensity=1\nrestitution=0.5\nfriction=0.1\n",
     "plate.ay"),
    ("[plate\nax = 1e-5\n", "not valid TOML"),
    ("[plate]\nax = 1e-5\nay = 1e-5\nfrequency=100\n", "missing table"),
]


@pytest.mark.parametrize("text, message", BAD_FILES)
def test_bad_scene_files(tmp_path, text, message):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ValueError) as info:
        load_scene(f, "A")
    assert str(f) in str(info.value)
    assert message in str(info.value)


def test_missing_file_and_particle(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        load_scene(tmp_path / "none.toml")
    with pytest.raises(ValueError, match="no particle 'Q'"):
        load_scene(PAPER, "Q")
