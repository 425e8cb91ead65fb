"""PyBullet's engine settings and units: every Bullet parameter that matters, set explicitly
(:class:`BulletSettings`, internal units), the internal unit system (:func:`choose_units`) and the
plate box's depth (:func:`plate_half_thickness`). Defaults and their reasons: docs/bullet.md."""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from ... import errors
from ...errors import InputError
from ...params import Scene
from ..stepping import Units

__all__ = ["CP_BODY_B", "CP_DISTANCE", "CP_FRICTION_1", "CP_FRICTION_2", "CP_FRICTION_DIR_1",
           "CP_FRICTION_DIR_2", "CP_NORMAL_FORCE", "CP_NORMAL_ON_B", "CP_POSITION_ON_B",
           "DEFAULT_DT", "DRAG_COUPLINGS", "QUAT", "SPIN_AXIS", "STEPPINGS", "ZERO3",
           "BulletSettings", "choose_units", "plate_half_thickness"]

#: Default physical time step [s]: the rebound-error targets (median |Δvy| <= 0.005 Aω,
#: max <= 0.02 Aω) are met at 1e-5 s for the paper's plate (see docs/bullet.md).
DEFAULT_DT = 1e-5

DRAG_COUPLINGS = ("exact", "force")

#: "fixed": every step on the grid t_n = n dt; "event": exact flights and one Bullet step at
#: each exact contact instant, fixed steps only during contact intervals (see ``_run_event``)
STEPPINGS = ("fixed", "event")

#: Bullet axes: x_b = paper x, z_b = paper y (normal), so y_b = z_b × x_b = -z of the paper's
#: right-handed (x, y, z) frame. The paper's clockwise-positive spin (rotation about -z) is a
#: rotation about +y_b: ω_paper = SPIN_AXIS · ω_y(Bullet). Check: the bottom point of a sphere
#: (offset -r z_b) moves at v_x + (ω_y ŷ × (-r ẑ))_x = v_x - ω_y r, the reference's slip u.
SPIN_AXIS = 1.0

#: identity orientation and zero vector (pose and velocity resets)
QUAT, ZERO3 = (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0)

#: fields of a ``getContactPoints`` row (pybullet's layout; queried as (plate, sphere), so B is
#: the sphere): body B, position on B, normal on B (from B towards A: sphere -> plate), contact
#: distance (< 0: penetration), normal force (impulse / dt), the two friction forces and directions
(CP_BODY_B, CP_POSITION_ON_B, CP_NORMAL_ON_B, CP_DISTANCE, CP_NORMAL_FORCE, CP_FRICTION_1,
 CP_FRICTION_DIR_1, CP_FRICTION_2, CP_FRICTION_DIR_2) = (2, 6, 7, 8, 9, 10, 11, 12, 13)


@dataclass(frozen=True)
class BulletSettings:
    """Every Bullet engine parameter that matters here, set explicitly (internal units).

    Lengths are in units of the backend's length unit L, velocities in L/T, where T is the time
    unit; with the default T = dt, Bullet's step is 1. Defaults and their reasons: docs/bullet.md.
    """
    solver_iterations: int = 10            # sequential-impulse iterations (isolated contacts converge in 1-2)
    solver_residual_threshold: float = 0.0  # never stop early on an absolute (scale-dependent) residual
    restitution_velocity_threshold: float = 0.0  # Bullet default 0.2 zeroes e for slow impacts
    use_split_impulse: bool = True           # penetration recovery moves positions, not velocities
    split_impulse_penetration_threshold: float = 1e30  # always split (Bullet: penetration > threshold -> Baumgarte)
    contact_slop: float = 0.0                # Bullet default 1e-5 shifts the contact
    contact_erp: float = 1.0                 # split-impulse position correction: remove penetration in one step
    erp: float = 0.2                         # non-contact constraints (none in this scene); pinned anyway
    friction_erp: float = 0.2                # pinned; irrelevant with split impulse
    global_cfm: float = 0.0                  # rigid contacts
    warm_starting_factor: float = 0.0        # impulses are not carried between steps
    enable_cone_friction: bool = False       # pyramid (box) friction: in 2-D the x direction is exact
    deterministic_overlapping_pairs: bool = True  # contact order independent of insertion history
    contact_breaking_threshold: float = 0.02  # manifold keeps points closer than 0.02 r; also pads AABBs (0.02 L)
    contact_processing_threshold: float = 0.0  # only touching contacts are solved (no speculative contacts)
    allowed_ccd_penetration: float = 0.0     # pinned; CCD is off (ccd swept radius 0)
    num_sub_steps: int = 0                   # one solver step per stepSimulation call
    plate_margin: float = 0.0                # box collision margin (box-sphere contact is exact)
    plate_mass_ratio: float = 1e12           # plate mass / particle mass (impulses move it by 1e-12)
    plate_half_extent: float = 2e4           # plate half width in x and y [L] (Bullet misses box contacts beyond ~1e5)
    plate_half_thickness: float | None = None  # [L]; None: max(1, 10 Aω dt / L) (plate_half_thickness())
    recenter_distance: float = 1e4           # spheres farther out in x are shifted back by 2^13 L multiples
    plate_velocity_lag: float = 0.5          # plate velocity set before a step: v_s(t_n - lag dt) (+ plate_velocity_offset)
    watch_margin: float = 0.1                # contact checks start when a flight nears y = ay + 0.1 L ...
    watch_lead_steps: int = 3                # ... minus 3 steps
    sphere_spacing: float = 3.0              # centre spacing in Bullet y, in diameters (AABBs never overlap)
    length_unit: float | None = None         # L [m]; None: min(max(ax, ay), D), or D for a still plate
    time_unit: float | None = None           # T [s]; None: dt
    mass_unit: float | None = None           # M [kg]; None: particle mass

    def __post_init__(self) -> None:
        for f in fields(self):
            where, v = f"BulletSettings.{f.name}", getattr(self, f.name)
            if f.name in ("length_unit", "time_unit", "mass_unit", "plate_half_thickness"):
                if v is not None:
                    errors.number(where, v, 0.0, lo_open=True)
            elif f.type == "bool":
                errors.flag(where, v)
            elif f.type == "int":
                errors.integer(where, v, 0)
            else:
                errors.number(where, v, finite=False)
        if self.solver_iterations < 1:
            raise InputError(f"BulletSettings.solver_iterations must be >= 1, got {self.solver_iterations}")
        if self.plate_mass_ratio < 1e3:
            raise InputError("BulletSettings.plate_mass_ratio must be >= 1e3 (the plate must not recoil)")
        if self.sphere_spacing < 1.5:
            raise InputError("BulletSettings.sphere_spacing must be >= 1.5 diameters")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (recorded in ``df.attrs["solver"]``)."""
        return asdict(self)


# ---------------------------------------------------------------------------------------------
# units

def choose_units(scene: Scene, dt: float, settings: BulletSettings) -> Units:
    """The backend's internal units for ``scene`` (see :class:`BulletSettings`).

    Default length unit L = min(max(ax, ay), D) (D for a still plate). The plate box and its
    margins are sized in L, and Bullet's sphere-box contact is its generic GJK/EPA one (the
    analytic sphere-box algorithm is compiled out: USE_BUGGY_SPHERE_BOX_ALGORITHM), whose error
    grows with the box size relative to the sphere. With L = max(ax, ay) alone, a 0.5 mm sphere
    on a 27 mm, 10 Hz plate (r = 0.009 L) got contact distances off by 0.16 r and reversed
    normals (hard case freq_10hz). Capping L at D keeps r >= L/2, the range the paper's
    particles (r = 0.7-7 L) are validated in.
    """
    p = scene.plate
    amp = max(p.ax, p.ay)
    d = scene.particle.diameter
    length = settings.length_unit or (min(amp, d) if amp > 0 else d)
    return Units(length=float(length), time=float(settings.time_unit or dt),
                 mass=float(settings.mass_unit or scene.particle.mass))


def plate_half_thickness(scene: Scene, dt: float, settings: BulletSettings, units: Units) -> float:
    """Half thickness of the plate box [L]: ``settings.plate_half_thickness``, or by default
    max(1, 10 Aω dt / L).

    Bullet's box-sphere contact (GJK/EPA) takes the box face nearest to the sphere centre: once
    the centre is deeper than the half thickness h, the normal points down and the solver pushes
    the sphere through the plate. A sphere reaches depth p = (relative speed) dt within one
    step, so the box must satisfy r + h > p. With h = 1 L a 1 µm sphere (L = D) on the paper
    plate at dt = 1e-4 s (the plate alone moves Aω dt = 6.2 µm per step) was pushed below
    the plate (docs/bullet_stiff_drag.md). 10 Aω dt covers relative speeds up to 10 Aω; the
    default keeps h = 1 L wherever that already suffices, so those scenes are unchanged (the
    sphere-box contact depends on the box size at round-off level). Deeper contacts are
    counted by the plausibility monitor (``below_plate``).
    """
    if settings.plate_half_thickness is not None:
        return float(settings.plate_half_thickness)
    return max(1.0, 10.0 * scene.plate.speed_amplitude * dt / units.length)
