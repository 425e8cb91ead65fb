"""Scene parameters: frozen dataclasses in SI units, validated on construction.

Every bad value raises :class:`bullet_salt.errors.InputError` (a ``ValueError``) naming the
field, the value and the allowed range, so the command line can turn it into a one-line message.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from . import grains
from .errors import InputError, flag, integer, number

__all__ = ["MAX_INCLINATION", "Plate", "Particle", "HEX_COVERAGE", "Bed", "bed_coverage", "bed_layers",
           "DRAG_LAWS", "SCHILLER_NAUMANN_MAX_RE", "Fluid", "Scene", "OPTIONAL_DEFAULTS",
           "max_restitution", "read_toml", "read_scene_file", "load_scene", "scene_particles"]


#: Largest |inclination| accepted [rad] (89°: the normal gravity g cos α stays positive).
MAX_INCLINATION = math.radians(89.0)


@dataclass(frozen=True)
class Plate:
    """Obliquely oscillating plate: x_s = ax sin(ωt + phase + phase_x), y_s = ay sin(ωt + phase).

    ax, ay: tangential and normal amplitudes [m]; frequency f [Hz] (ω = 2πf);
    phase [rad] at t = 0. ``inclination`` α [rad]: the plate (a trough) tilted so that the
    conveying direction +x points uphill for α > 0; in plate coordinates gravity is
    (-g sin α, -g cos α). ``phase_x`` [rad]: the x oscillation's phase lead over y; 0 is the
    paper's straight oblique stroke, ±π/2 an elliptical drive (bowl feeders, screens). Both
    default to 0, the paper's plate (docs/assumptions.md).
    """
    ax: float
    ay: float
    frequency: float
    phase: float = 0.0
    inclination: float = 0.0
    phase_x: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "ax", number("Plate.ax", self.ax, 0.0, 1.0))
        object.__setattr__(self, "ay", number("Plate.ay", self.ay, 0.0, 1.0))
        object.__setattr__(self, "frequency",
                           number("Plate.frequency", self.frequency, 0.0, 1e6, lo_open=True))
        object.__setattr__(self, "phase", number("Plate.phase", self.phase, -1e3, 1e3))
        object.__setattr__(self, "inclination", number("Plate.inclination [rad]", self.inclination,
                                                       -MAX_INCLINATION, MAX_INCLINATION))
        object.__setattr__(self, "phase_x", number("Plate.phase_x [rad]", self.phase_x, -1e3, 1e3))

    @property
    def omega(self) -> float:
        """Angular frequency ω = 2πf [rad/s]."""
        return 2.0 * math.pi * self.frequency

    @property
    def period(self) -> float:
        return 1.0 / self.frequency

    @property
    def speed_amplitude(self) -> float:
        """Plate speed amplitude A ω [m/s], A = max(ax, ay): the error scale used throughout."""
        return max(self.ax, self.ay) * self.omega

    def gamma(self, gravity: float = 9.81) -> float:
        """Dimensionless normal acceleration Γ = ay ω² / g (g itself, not its normal component
        g cos α: the plate's drive, as the paper defines it)."""
        return self.ay * self.omega ** 2 / gravity

    @property
    def ideal(self) -> bool:
        """True for the paper's plate: no inclination and an in-phase stroke (phase_x = 0)."""
        return self.inclination == 0.0 and self.phase_x == 0.0


@dataclass(frozen=True)
class Particle:
    """A particle: by default a sphere treated as a mass point (no rotation).

    diameter D [m], density ρ [kg/m³], normal restitution e in [0, 1],
    Coulomb friction coefficient μ >= 0. ``restitution_spread`` s in [0, 1): relative standard
    deviation of e from impact to impact, e_i = clip(e (1 + s z_i), 0, 1) with z_i standard
    normal (:mod:`bullet_salt.scatter`, docs/recurrence.md); 0 (default) is the paper's
    constant e.

    Grains that are not spheres (docs/grains.md; the time-stepping engines only): ``shape``
    one of :data:`bullet_salt.grains.SHAPES` (default ``"sphere"``), ``size`` the shape's own
    full dimensions [m]: box (a, b, c) edges along x (plate), y (normal), z (cross) at angle 0
    (a cube: (a, a, a)); ellipsoid (a, b, c) full axes; capsule (L, d) tip-to-tip length along
    x and diameter (L >= d); a generated clump (d,) the primaries' diameter; a mesh optionally
    (a, b, c), the extents its vertices are scaled to. A clump is ``spheres`` ((x, y, z, r),
    ...) [m] or ``clump_count`` touching primaries generated from ``clump_seed``; a mesh is the
    convex hull of the vertices in the file ``mesh`` [m]. For a grain ``diameter`` is derived:
    the volume-equivalent diameter D_v = (6V/π)^(1/3) (leave it out, or give that value), so
    m = ρV and the drag is that of the sphere of equal volume.
    """
    diameter: float | None = None
    density: float | None = None
    restitution: float | None = None
    friction: float | None = None
    restitution_spread: float = 0.0
    shape: str = "sphere"
    size: tuple[float, ...] | None = None
    spheres: tuple[tuple[float, float, float, float], ...] | None = None
    clump_count: int = 0
    clump_seed: int = 0
    mesh: str | None = None

    def __post_init__(self) -> None:
        for name in ("density", "restitution", "friction"):
            if getattr(self, name) is None:
                raise InputError(f"Particle.{name} is required")
        _check_shape(self)
        if self.shape != "sphere":
            dv = self.grain.d_v
            if self.diameter is not None and not (isinstance(self.diameter, (int, float))
                                                  and abs(self.diameter - dv) <= 1e-9 * dv):
                raise InputError(f"Particle.diameter of a {self.shape} is its volume-equivalent "
                                 f"diameter {dv!r} m (leave it out), got {self.diameter!r}")
            object.__setattr__(self, "diameter", dv)
        elif self.diameter is None:
            raise InputError("Particle.diameter is required")
        object.__setattr__(self, "diameter",
                           number("Particle.diameter", self.diameter, 0.0, 1.0, lo_open=True))
        object.__setattr__(self, "density",
                           number("Particle.density", self.density, 0.0, 1e5, lo_open=True))
        object.__setattr__(self, "restitution",
                           number("Particle.restitution", self.restitution, 0.0, 1.0))
        object.__setattr__(self, "friction", number("Particle.friction", self.friction, 0.0, 1e3))
        object.__setattr__(self, "restitution_spread",
                           number("Particle.restitution_spread", self.restitution_spread, 0.0, 1.0,
                                  hi_open=True))

    @property
    def mass(self) -> float:
        """m = ρ π D³ / 6 [kg] (a grain: ρV, D its volume-equivalent diameter)."""
        return self.density * math.pi * self.diameter ** 3 / 6.0

    @property
    def is_sphere(self) -> bool:
        """True for the default shape (the paper's sphere)."""
        return self.shape == "sphere"

    @property
    def grain(self) -> "grains.Grain":
        """The grain's geometry (:class:`bullet_salt.grains.Grain`; cached); a sphere has none."""
        if self.shape == "sphere":
            raise InputError("Particle.grain: a sphere has no grain geometry (shape = 'sphere')")
        return grains.geometry(self.shape, self.size, self.spheres, self.clump_count,
                               self.clump_seed, self.mesh)


#: largest aspect ratio of a grain's dimensions (longest / shortest)
MAX_GRAIN_ASPECT = 100.0


def _floats(where: str, value: Any, n: int | tuple[int, ...], lo: float = 0.0, hi: float = 1.0) -> tuple[float, ...]:
    """A tuple of ``n`` numbers in (lo, hi] (InputError naming ``where``)."""
    counts = (n,) if isinstance(n, int) else n
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) not in counts:
        raise InputError(f"{where} must be {' or '.join(map(str, counts))} numbers, got {value!r}")
    return tuple(number(f"{where}[{i}]", v, lo, hi, lo_open=True) for i, v in enumerate(value))


def _check_shape(p: "Particle") -> None:
    """Validate the grain fields of ``p`` and put them in canonical form (tuples)."""
    put = lambda name, v: object.__setattr__(p, name, v)   # noqa: E731 (frozen dataclass)
    if p.shape not in grains.SHAPES:
        raise InputError(f"Particle.shape must be one of {', '.join(repr(s) for s in grains.SHAPES)}, "
                         f"got {p.shape!r}")
    put("clump_count", integer("Particle.clump_count", p.clump_count, 0))
    put("clump_seed", integer("Particle.clump_seed", p.clump_seed, 0))
    extra = {"size": p.size, "spheres": p.spheres, "mesh": p.mesh}
    allowed = {"sphere": (), "box": ("size",), "ellipsoid": ("size",), "capsule": ("size",),
               "clump": ("size", "spheres"), "mesh": ("size", "mesh")}[p.shape]
    for name, v in extra.items():
        if v is not None and name not in allowed:
            raise InputError(f"Particle.{name} does not apply to shape {p.shape!r}")
    if (p.clump_count or p.clump_seed) and p.shape != "clump":
        raise InputError(f"Particle.clump_count and clump_seed apply to shape 'clump' only")
    if p.shape in ("box", "ellipsoid", "capsule"):
        size = _floats("Particle.size [m]", p.size, 3 if p.shape != "capsule" else 2)
        if p.shape == "capsule" and size[0] < size[1]:
            raise InputError(f"Particle.size of a capsule is (length, diameter) with length >= "
                             f"diameter, got {size!r}")
        if max(size) > MAX_GRAIN_ASPECT * min(size):
            raise InputError(f"Particle.size: aspect ratio {max(size) / min(size):.3g} beyond "
                             f"{MAX_GRAIN_ASPECT:g} (longest / shortest)")
        put("size", size)
    elif p.shape == "clump":
        if (p.spheres is None) == (p.clump_count == 0):
            raise InputError("Particle: a clump needs either spheres ((x, y, z, r), ...) [m] or "
                             "clump_count >= 2 primaries with size = (d,) (and clump_seed)")
        if p.spheres is not None:
            if p.size is not None:
                raise InputError("Particle.size does not apply to a clump given by its spheres")
            if isinstance(p.spheres, (str, bytes)) or not hasattr(p.spheres, "__len__") or not p.spheres:
                raise InputError(f"Particle.spheres must be a list of (x, y, z, r) [m], got {p.spheres!r}")
            rows = []
            for i, s in enumerate(p.spheres):
                if isinstance(s, (str, bytes)) or not hasattr(s, "__len__") or len(s) != 4:
                    raise InputError(f"Particle.spheres[{i}] must be (x, y, z, r) [m], got {s!r}")
                xyz = tuple(number(f"Particle.spheres[{i}] centre [m]", v, -1.0, 1.0) for v in s[:3])
                rows.append(xyz + (number(f"Particle.spheres[{i}] radius [m]", s[3], 0.0, 1.0,
                                          lo_open=True),))
            put("spheres", tuple(rows))
        else:
            if not 2 <= p.clump_count <= grains.GENERATED_CLUMP_MAX:
                raise InputError(f"Particle.clump_count must be in [2, {grains.GENERATED_CLUMP_MAX}], "
                                 f"got {p.clump_count}")
            put("size", _floats("Particle.size (primary diameter) [m]", p.size, 1))
    elif p.shape == "mesh":
        if not isinstance(p.mesh, (str, Path)) or not str(p.mesh):
            raise InputError(f"Particle.mesh must be the path of a vertex file (OBJ or x y z rows), got {p.mesh!r}")
        put("mesh", str(p.mesh))
        if p.size is not None:
            put("size", _floats("Particle.size [m]", p.size, 3))


#: areal fraction of a hexagonally close-packed monolayer of equal spheres, π/(2√3): a bed's
#: layer count is its coverage over this (:func:`bed_layers`)
HEX_COVERAGE = math.pi / (2.0 * math.sqrt(3.0))


@dataclass(frozen=True)
class Bed:
    """A bed of ``grains`` equal spheres (the scene's particle) on a strip of the plate (issue 25;
    docs/beds.md).

    ``length`` L [m] along x: periodic (a grain crossing x = ±L/2 re-enters at the other end);
    ``width`` W [m] across, between two side walls moving with the plate, of friction
    ``wall_friction`` (default 0: smooth walls, which only reverse a grain's cross velocity and
    leave its motion in the paper's x-y plane as it was). Grain-grain contacts use the particle's
    restitution and friction. The control is the coverage N π D²/4 / (L W) (:func:`bed_coverage`;
    :meth:`for_coverage`), or the layer count, coverage / :data:`HEX_COVERAGE`. The packing is
    drawn from the run's seed and settled under gravity on the still plate for ``settle_time``
    [s] (None: from the fall height, :func:`bullet_salt.backends.stepping.settle_steps`) before the
    drive starts; then every grain gets a random velocity, uniform in ±``agitation`` A ω per
    component (seeded; default 0.05: identical grains that start alike and never touch would move
    in lockstep forever, docs/beds.md; 0: the bed starts at rest). The bed's state is sampled
    every ``sample_interval`` [s] (None: 1/16 of the plate period).
    """
    grains: int
    length: float
    width: float
    wall_friction: float = 0.0
    settle_time: float | None = None
    sample_interval: float | None = None
    agitation: float = 0.05

    def __post_init__(self) -> None:
        object.__setattr__(self, "grains", integer("Bed.grains", self.grains, 1))
        object.__setattr__(self, "length", number("Bed.length [m]", self.length, 0.0, 10.0, lo_open=True))
        object.__setattr__(self, "width", number("Bed.width [m]", self.width, 0.0, 10.0, lo_open=True))
        object.__setattr__(self, "wall_friction", number("Bed.wall_friction", self.wall_friction, 0.0, 1e3))
        object.__setattr__(self, "agitation", number("Bed.agitation", self.agitation, 0.0, 10.0))
        for name in ("settle_time", "sample_interval"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, number(f"Bed.{name} [s]", v, 0.0, 1e3,
                                                      lo_open=name == "sample_interval"))

    @classmethod
    def for_coverage(cls, coverage: float, diameter: float, length: float, width: float,
                     **kwargs: Any) -> "Bed":
        """The bed whose grain count gives ``coverage`` (projected grain area over strip area)
        closest on a strip ``length`` × ``width`` [m] for grains of ``diameter`` [m] (at least 1)."""
        c = number("coverage", coverage, 0.0, 1e3, lo_open=True)
        n = max(1, int(round(c * length * width / (0.25 * math.pi * diameter ** 2))))
        return cls(grains=n, length=length, width=width, **kwargs)


def bed_coverage(scene: Any) -> float:
    """Coverage of the scene's bed: N π D²/4 / (L W) (0 without a bed)."""
    b = getattr(scene, "bed", None)
    if b is None:
        return 0.0
    return b.grains * 0.25 * math.pi * scene.particle.diameter ** 2 / (b.length * b.width)


def bed_layers(scene: Any) -> float:
    """Layer count of the scene's bed: coverage / :data:`HEX_COVERAGE` (0 without a bed)."""
    return bed_coverage(scene) / HEX_COVERAGE


#: Drag laws of :class:`Fluid` (``drag_law``).
DRAG_LAWS = ("stokes", "schiller-naumann")
#: Particle Reynolds number up to which the Schiller-Naumann correlation is valid.
SCHILLER_NAUMANN_MAX_RE = 800.0


@dataclass(frozen=True)
class Fluid:
    """Still fluid around the particle: viscosity η [Pa s], density ρ_f [kg/m³] (air: 1.2).

    ``drag_law``: ``"stokes"`` (default, the paper's Eq. 5), F = -3πηD v; or
    ``"schiller-naumann"``, F = -3πηD v (1 + 0.15 Re^0.687) with the particle Reynolds number
    Re = ρ_f |v| D / η, valid to Re ≈ 800 (:data:`SCHILLER_NAUMANN_MAX_RE`). ρ_f enters the
    drag only through Re; every event table records the largest Re it met, whatever the law.
    """
    viscosity: float = 1.8e-5
    density: float = 1.2
    drag_law: str = "stokes"

    def __post_init__(self) -> None:
        object.__setattr__(self, "viscosity",
                           number("Fluid.viscosity", self.viscosity, 0.0, 1e3, lo_open=True))
        object.__setattr__(self, "density",
                           number("Fluid.density [kg/m³]", self.density, 0.0, 1e5))
        if self.drag_law not in DRAG_LAWS:
            raise InputError(f"Fluid.drag_law must be one of {', '.join(repr(d) for d in DRAG_LAWS)}, "
                             f"got {self.drag_law!r}")

    @property
    def nonlinear(self) -> bool:
        """True for a drag law that is not linear in the velocity (Schiller-Naumann)."""
        return self.drag_law != "stokes"

    def reynolds_per_speed(self, diameter: float) -> float:
        """c = ρ_f D / η [s/m]: the particle Reynolds number is Re = c |v|."""
        return self.density * diameter / self.viscosity


@dataclass(frozen=True)
class Scene:
    """Plate + particle + fluid + gravity g [m/s²]; ``drag=False`` switches the drag off
    (whatever the fluid's ``drag_law``). ``bed``: a :class:`Bed` of grains of the particle
    (None, the default: the paper's single particle, or a batch of independent ones)."""
    plate: Plate
    particle: Particle
    fluid: Fluid = field(default_factory=Fluid)
    gravity: float = 9.81
    drag: bool = True
    bed: Bed | None = None

    def __post_init__(self) -> None:
        for name, cls in (("plate", Plate), ("particle", Particle), ("fluid", Fluid)):
            if not isinstance(getattr(self, name), cls):
                raise InputError(f"Scene.{name} must be a {cls.__name__}, got {getattr(self, name)!r}")
        object.__setattr__(self, "gravity",
                           number("Scene.gravity", self.gravity, 0.0, 1e4, lo_open=True))
        object.__setattr__(self, "drag", flag("Scene.drag", self.drag))
        if self.bed is not None:
            if not isinstance(self.bed, Bed):
                raise InputError(f"Scene.bed must be a Bed or None, got {self.bed!r}")
            if not self.particle.is_sphere:
                raise InputError(f"Scene.bed is a bed of equal spheres (docs/beds.md); a bed of "
                                 f"{self.particle.shape!r} grains is not modelled: use Particle.shape = "
                                 f"'sphere', or the grain without a bed (docs/grains.md)")
            d = self.particle.diameter
            if self.bed.width < d or self.bed.length < 2.0 * d:
                raise InputError(f"Scene.bed: the strip ({self.bed.length!r} m × {self.bed.width!r} m) must "
                                 f"be at least 2 grain diameters long and 1 wide (D = {d!r} m)")

    @property
    def tau(self) -> float:
        """Stokes relaxation time τ = m / (3πηD) = ρD²/(18η) [s]; inf when drag is off (with
        Schiller-Naumann drag the rate is k f(Re), k = 1/τ)."""
        if not self.drag:
            return math.inf
        p = self.particle
        return p.density * p.diameter ** 2 / (18.0 * self.fluid.viscosity)

    @property
    def kdrag(self) -> float:
        """Drag rate 1/τ [1/s] (0 when drag is off)."""
        return 0.0 if not self.drag else 1.0 / self.tau

    def replace(self, **changes: Any) -> "Scene":
        """A copy with fields changed; dotted names reach into parts: ``particle.restitution=0.5``."""
        parts = {f.name: getattr(self, f.name) for f in fields(self)}
        sub: dict[str, dict[str, Any]] = {}
        for key, value in changes.items():
            if "." in key:
                part, attr = key.split(".", 1)
                if part not in ("plate", "particle", "fluid", "bed"):
                    raise InputError(f"unknown scene parameter {key!r}")
                sub.setdefault(part, {})[attr] = value
            elif key in parts:
                parts[key] = value
            else:
                raise InputError(f"unknown scene parameter {key!r}")
        for part, attrs in sub.items():
            obj = parts[part]
            if obj is None:                 # bed.X on a scene without a bed: a new bed
                parts[part] = Bed(**attrs)
                continue
            known = {f.name for f in fields(obj)}
            for attr in attrs:
                if attr not in known:
                    raise InputError(f"unknown scene parameter {part}.{attr!r}")
            merged = {**asdict(obj), **attrs}
            if part == "particle" and merged.get("shape", "sphere") != "sphere" and "diameter" not in attrs:
                merged["diameter"] = None        # a grain's diameter follows its (new) geometry
            parts[part] = type(obj)(**merged)
        return Scene(**parts)

    @property
    def ideal(self) -> bool:
        """True when the scene makes none of the optional departures from the paper's model
        (inclination, phase_x, a nonlinear drag law): :meth:`departures` is empty."""
        return not self.departures()

    def departures(self) -> tuple[str, ...]:
        """The optional departures from the paper's model this scene makes, as the dotted
        parameter names ``plate.inclination``, ``plate.phase_x``, ``fluid.drag_law`` (a
        nonlinear law with drag on)."""
        out = []
        if self.plate.inclination != 0.0:
            out.append("plate.inclination")
        if self.plate.phase_x != 0.0:
            out.append("plate.phase_x")
        if self.drag and self.fluid.nonlinear:
            out.append("fluid.drag_law")
        return tuple(out)

    def reynolds(self, speed: float) -> float:
        """Particle Reynolds number Re = ρ_f |v| D / η at speed |v| [m/s]."""
        return self.fluid.reynolds_per_speed(self.particle.diameter) * abs(float(speed))

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable nested dict (recorded in every event table's attrs).

        Optional parameters at their defaults (``plate.inclination``, ``plate.phase_x``,
        ``particle.restitution_spread``, ``fluid.density``, ``fluid.drag_law``:
        :data:`OPTIONAL_DEFAULTS`; ``bed`` when None) are left out, so scenes without them keep the dict, attrs
        and sweep task ids they had before the options existed (``dataclasses.asdict`` gives
        the full dict).
        """
        d = asdict(self)
        if d["bed"] is None:                # scenes without a bed keep their dict and task ids
            del d["bed"]
        for part, key in OPTIONAL_DEFAULTS:
            if d[part][key] == OPTIONAL_DEFAULTS[part, key]:
                del d[part][key]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Scene":
        return cls(plate=Plate(**d["plate"]), particle=Particle(**d["particle"]),
                   fluid=Fluid(**d.get("fluid", {})), gravity=d.get("gravity", 9.81),
                   drag=d.get("drag", True),
                   bed=Bed(**d["bed"]) if d.get("bed") is not None else None)


#: (part, field) -> default of the optional parameters that :meth:`Scene.to_dict` leaves out
#: at their defaults.
OPTIONAL_DEFAULTS = {("plate", "inclination"): 0.0, ("plate", "phase_x"): 0.0,
                     ("particle", "restitution_spread"): 0.0,
                     ("particle", "shape"): "sphere", ("particle", "size"): None,
                     ("particle", "spheres"): None, ("particle", "clump_count"): 0,
                     ("particle", "clump_seed"): 0, ("particle", "mesh"): None,
                     ("fluid", "density"): 1.2, ("fluid", "drag_law"): "stokes"}


def max_restitution(scene: Any) -> float:
    """Largest restitution any impact of ``scene`` may have: e, or 1 when the particle has a
    per-impact scatter of e (``restitution_spread`` > 0: each e_i is clipped to [0, 1]). Used
    by the plausibility monitor and by the backends' error bounds."""
    spread = getattr(scene.particle, "restitution_spread", 0.0) or 0.0
    return 1.0 if spread > 0.0 else float(scene.particle.restitution)


# --- TOML scene files -------------------------------------------------------------------------

_PLATE_KEYS = {"ax": True, "ay": True, "frequency": True, "phase": False, "inclination": False,
               "phase_x": False}
_PARTICLE_KEYS = {"diameter": False, "density": True, "restitution": True, "friction": True,
                  "restitution_spread": False, "shape": False, "size": False, "spheres": False,
                  "clump_count": False, "clump_seed": False, "mesh": False}
_FLUID_KEYS = {"viscosity": False, "density": False, "drag_law": False}
#: keys whose value is a string (all others are numbers, scene.drag a bool)
_STRING_KEYS = {("fluid", "drag_law")}
#: particle keys whose value is an array (a grain's size, a clump's spheres) or a string
_GRAIN_ARRAY_KEYS, _GRAIN_STRING_KEYS = {"size", "spheres"}, {"shape", "mesh"}
_SCENE_KEYS = {"gravity": False, "drag": False}
#: ``[bed]``: ``grains`` or ``coverage`` (one of them), the strip, the walls, settling, sampling
_BED_KEYS = {"grains": False, "coverage": False, "length": True, "width": True, "wall_friction": False,
             "settle_time": False, "sample_interval": False, "agitation": False}
# Free-text keys allowed anywhere for provenance; they never change the physics.
_NOTE_KEYS = {"source", "note", "notes", "provenance", "description", "name", "calibration"}


def _section(path: Path, where: str, table: Any, spec: dict[str, bool]) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise InputError(f"{path}: [{where}] must be a table")
    out = {}
    for key, value in table.items():
        if key in _NOTE_KEYS:
            continue
        if key not in spec:
            raise InputError(f"{path}: unknown key '{where}.{key}' (allowed: {', '.join(sorted(spec))})")
        grain_key = where.startswith("particles.")
        if grain_key and key in _GRAIN_ARRAY_KEYS:
            if not isinstance(value, list):
                raise InputError(f"{path}: key '{where}.{key}' must be an array, got {value!r}")
        elif (where, key) in _STRING_KEYS or (grain_key and key in _GRAIN_STRING_KEYS):
            if not isinstance(value, str):
                raise InputError(f"{path}: key '{where}.{key}' must be a string, got {value!r}")
        elif where != "scene" or key != "drag":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise InputError(f"{path}: key '{where}.{key}' must be a number, got {value!r}")
        out[key] = value
    for key, required in spec.items():
        if required and key not in out:
            raise InputError(f"{path}: missing key '{where}.{key}'")
    return out


def read_toml(path: str | Path, what: str = "file") -> dict[str, Any]:
    """A TOML file's tables; an unreadable file or bad TOML is an InputError naming the path
    (``what``: "scene file", "sweep file", ... in the message)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None


def read_scene_file(path: str | Path) -> dict[str, Any]:
    """Parse and check a scene TOML file; return its raw tables (for tools that need them)."""
    path = Path(path)
    data = read_toml(path, "scene file")
    allowed = {"plate", "fluid", "scene", "particles", "bed"} | _NOTE_KEYS
    for key in data:
        if key not in allowed:
            raise InputError(f"{path}: unknown top-level key '{key}' (allowed: plate, fluid, scene, "
                             f"particles, bed)")
    if "plate" not in data:
        raise InputError(f"{path}: missing table [plate]")
    if "particles" not in data or not isinstance(data["particles"], dict) or not data["particles"]:
        raise InputError(f"{path}: missing table [particles.NAME] (at least one particle)")
    return data


def load_scene(path: str | Path, particle: str = "A") -> Scene:
    """Read one particle's scene from a scene TOML file.

    Parameters
    ----------
    path : str or pathlib.Path
        The scene file: ``[plate]``, optional ``[fluid]`` and ``[scene]``, one
        ``[particles.NAME]`` table per particle, optional ``[bed]`` (``grains`` or
        ``coverage``, ``length``, ``width`` [m], ``wall_friction``, ``settle_time``,
        ``sample_interval`` [s], ``agitation``; :class:`Bed`). The bundled ones are in
        ``bullet_salt/models/`` (``bullet_salt.io.default_scene()``: the paper's).
    particle : str, optional
        The ``NAME`` of the particle (:func:`scene_particles` lists them).

    Returns
    -------
    Scene
        The validated scene (SI).

    Raises
    ------
    bullet_salt.errors.InputError
        An unreadable file, a missing particle, missing or unknown keys, wrong types or
        out-of-range values; the message names the file, the key and the problem.
    """
    path = Path(path)
    data = read_scene_file(path)
    particles = data["particles"]
    if particle not in particles:
        raise InputError(f"{path}: no particle '{particle}' (file has: {', '.join(particles)})")
    tables = {
        "plate": _section(path, "plate", data["plate"], _PLATE_KEYS),
        "particle": _section(path, f"particles.{particle}", particles[particle], _PARTICLE_KEYS),
        "fluid": _section(path, "fluid", data.get("fluid", {}), _FLUID_KEYS),
        "scene": _section(path, "scene", data.get("scene", {}), _SCENE_KEYS),
    }
    mesh = tables["particle"].get("mesh")
    if mesh is not None and not Path(mesh).is_absolute():
        tables["particle"]["mesh"] = str(path.parent / mesh)     # relative to the scene file
    try:
        part = Particle(**tables["particle"])
        bed = _bed_section(path, data["bed"], part) if "bed" in data else None
        return Scene(plate=Plate(**tables["plate"]), particle=part,
                     fluid=Fluid(**tables["fluid"]), **tables["scene"], bed=bed)
    except InputError as exc:
        msg = str(exc)
        for cls, where in (("Plate.", "plate."), ("Particle.", f"particles.{particle}."),
                           ("Fluid.", "fluid."), ("Scene.bed", "bed"), ("Bed.", "bed."),
                           ("Scene.", "scene.")):
            if msg.startswith(cls):
                msg = "key '" + where + msg[len(cls):].replace(" ", "' ", 1)
                break
        raise InputError(f"{path}: {msg}") from None


def _bed_section(path: Path, table: Any, particle: Particle) -> Bed:
    """The ``[bed]`` table as a :class:`Bed` of ``particle``'s grains: ``grains`` or ``coverage``."""
    b = _section(path, "bed", table, _BED_KEYS)
    if ("grains" in b) == ("coverage" in b):
        raise InputError(f"{path}: [bed] needs exactly one of 'bed.grains' and 'bed.coverage'")
    for key in ("grains",):
        if key in b and not isinstance(b[key], int):
            raise InputError(f"{path}: key 'bed.grains' must be an integer, got {b[key]!r}")
    if "coverage" in b:
        cov = b.pop("coverage")
        return Bed.for_coverage(cov, particle.diameter, **b)
    return Bed(**b)


def scene_particles(path: str | Path) -> list[str]:
    """Names of the particles defined in a scene file."""
    return list(read_scene_file(path)["particles"])
