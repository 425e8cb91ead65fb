import math
from pathlib import Path

import pytest

from bullet_salt import Fluid, Particle, Plate, Scene, load_scene

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "models" / "paper.toml"


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config):
    """In parallel runs (``-n``, pytest-xdist) keep the tests of one ``xdist_group`` on one
    worker, so that an expensive module fixture (tests/test_report.py's validate run) is built
    once, not once per worker: xdist's default ``load`` becomes ``loadgroup``, which is the same
    for every test without the mark."""
    config.addinivalue_line("markers", "xdist_group(name): run these tests on one pytest-xdist worker")
    if getattr(config.option, "dist", None) == "load":       # the controller
        config.option.dist = "loadgroup"
    if hasattr(config, "workerinput"):                        # a worker: name tests by their group
        config.option.loadgroup = True


@pytest.fixture(scope="session")
def paper_scenes():
    return {name: load_scene(PAPER, name) for name in "ABC"}


def still_scene(e=1.0, mu=0.1, drag=False, diameter=500e-6):
    """A plate that does not move (zero amplitudes) for conservation checks."""
    return Scene(Plate(0.0, 0.0, 280.0), Particle(diameter, 2500.0, e, mu), drag=drag)
