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


#: test files that compile no numba function (measured: each file alone with an empty
#: ``NUMBA_CACHE_DIR`` writes no cache index; about 35 s of tests on a quiet day)
COMPILE_FREE = ("test_api.py", "test_layout.py", "test_params.py", "test_progress.py",
                "test_study_frame.py", "test_wheel.py", "test_grains.py", "test_theory.py")


def pytest_collection_modifyitems(config, items):
    """Order for a parallel run: tests of an ``xdist_group`` first, the longest group
    (test_report.py's validate run) leading, so that a run starts its longest serial chain at
    once instead of ending on it; right after it the :data:`COMPILE_FREE` files. On a cold
    numba cache the worker that takes the validate run compiles the kernels (about 38 CPU-s)
    while the other runs these, and then loads the kernels from the cache instead of compiling
    them a second time. The order within a file, and of every other test, is kept; only speed
    depends on it."""
    def rank(item):
        names = [m.args[0] for m in item.iter_markers("xdist_group") if m.args]
        if "test_report" in names:
            return 0
        if item.path.name in COMPILE_FREE:
            return 1
        return 2 if names else 3
    items[:] = sorted(items, key=rank)          # stable: the order within each rank is kept
