"""bullet-salt: particle saltation on an obliquely oscillating plate, exact mass-point
reference and PyBullet cross-validation (Kobayakawa et al.).

The public API (docs/python_api.md): the scene (:class:`Scene` and its parts, :func:`load_scene`),
the run (:func:`simulate`, :func:`run_statistics`), the event table contract
(:data:`EVENT_SCHEMA`, :func:`check_table`), the paper's statistics of a table
(:func:`bounce_statistics` with a camera :class:`Resolution`) and the errors to catch:
:class:`InputError` (bad input, a ``ValueError``), its subclass :class:`RefusedSetting` (a
backend refuses a setting it cannot run accurately) and :class:`ImplausibleResult`
(``simulate(..., strict=True)``: a result the physics cannot produce). Everything else is in
the submodules (``bullet_salt.stats``, ``.theory``, ``.recurrence``, ``.backends``,
``.studies``, ``.report``).
"""
from .errors import ImplausibleResult, InputError, RefusedSetting
from .events import EVENT_COLUMNS, EVENT_SCHEMA, bed_state, check_table
from .params import Bed, Fluid, Particle, Plate, Scene, load_scene
from .simulate import simulate
from .stats import Resolution, bounce_statistics
from .stream import run_statistics

__all__ = ["Plate", "Particle", "Fluid", "Scene", "Bed", "load_scene", "simulate", "run_statistics",
           "bounce_statistics", "Resolution", "EVENT_COLUMNS", "EVENT_SCHEMA", "bed_state", "check_table",
           "InputError", "RefusedSetting", "ImplausibleResult"]
__version__ = "0.2.0"
