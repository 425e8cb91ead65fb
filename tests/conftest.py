import math
from pathlib import Path

import pytest

from bullet_salt import Fluid, Particle, Plate, Scene, load_scene

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "models" / "paper.toml"


@pytest.fixture(scope="session")
def paper_scenes():
    return {name: load_scene(PAPER, name) for name in "ABC"}


def still_scene(e=1.0, mu=0.1, drag=False, diameter=500e-6):
    """A plate that does not move (zero amplitudes) for conservation checks."""
    return Scene(Plate(0.0, 0.0, 280.0), Particle(diameter, 2500.0, e, mu), drag=drag)
