"""bullet-salt: particle saltation on an obliquely oscillating plate, exact mass-point
reference and PyBullet cross-validation (Kobayakawa et al.)."""
from .events import EVENT_COLUMNS, EVENT_SCHEMA, bed_state, check_table
from .params import Bed, Fluid, Particle, Plate, Scene, load_scene
from .simulate import simulate
from .stream import run_statistics

__all__ = ["Plate", "Particle", "Fluid", "Scene", "Bed", "load_scene", "simulate", "run_statistics",
           "EVENT_COLUMNS", "EVENT_SCHEMA", "bed_state", "check_table"]
__version__ = "0.2.0"
