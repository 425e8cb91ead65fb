"""MuJoCo's engine settings and units: every MuJoCo parameter that matters, set explicitly
(:class:`MujocoSettings`, internal units), and the internal unit system (:func:`choose_units`).
Defaults and their reasons: docs/mujoco.md."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

from ... import errors
from ...errors import InputError
from ...params import Scene
from ..stepping import Units

__all__ = ["DEFAULT_DT", "DRAG_COUPLINGS", "SPIN_AXIS", "SUPPORTED_DEPARTURES", "MujocoSettings",
           "choose_units"]

#: Default physical time step [s]: the single-impact targets (median |Δv| <= 0.005 Aω, max <=
#: 0.02 Aω) are met at 1e-5 s for the paper's particles (docs/mujoco.md).
DEFAULT_DT = 1e-5

DRAG_COUPLINGS = ("exact", "viscosity")

#: optional departures from the paper's model this backend runs (Scene.departures names): none,
#: refused before the run (the reference and PyBullet backends run them)
SUPPORTED_DEPARTURES: tuple[str, ...] = ()

#: MuJoCo axes: x = paper x, z = paper y (normal), so y = z × x = -z of the paper's right-handed
#: frame; the paper's clockwise-positive spin (about -z) is a rotation about +y:
#: ω_paper = SPIN_AXIS · ω_hinge. Check: the bottom point (offset -r ẑ) moves at
#: v_x + (ω ŷ × (-r ẑ))_x = v_x - ω r, the reference's slip u.
SPIN_AXIS = 1.0


@dataclass(frozen=True)
class MujocoSettings:
    """Every MuJoCo engine parameter that matters here, set explicitly (internal units).

    Lengths are in units of L, times in units of T (default dt: MuJoCo's step is 1), masses in
    the particle mass. Defaults and their reasons: docs/mujoco.md (one line each below).
    """
    integrator: str = "Euler"          # semi-implicit Euler: the staggered reading, exact flight with "exact" drag
    solver: str = "Newton"             # exact minimum of the convex problem (1-2 iterations measured here)
    cone: str = "elliptic"             # the pyramidal cone doubles the sliding error and reverses small slips
    iterations: int = 50               # cap only
    tolerance: float = 0.0             # no scale-dependent early exit (Newton stops when the line search stalls)
    ls_iterations: int = 50            # line-search cap
    ls_tolerance: float = 0.01         # MuJoCo default
    impratio: float = 1.0              # friction/normal impedance ratio; the sliding flaw does not depend on it
    noslip_iterations: int = 0         # no post-hoc slip removal (it would not be MuJoCo's Coulomb solve)
    warmstart: bool = False            # each step's solve depends only on the current state
    eulerdamp: bool = False            # explicit joint damping: the exact-drag coefficient assumes it
    solimp: tuple[float, float, float, float, float] = (0.9999, 0.9999, 0.001, 0.5, 2.0)  # flat, max impedance: rigid
    friction_timescale: float = 1.0    # solreffriction = (0, -1/(this dt)): stop the slip within one step
    margin: float = 0.0                # contacts only when touching (no speculative restitution)
    penetration_recovery: bool = True  # lift a penetrating sphere to the surface (velocities kept)
    recovery_residual: float = 1e-12   # ... leaving this penetration [L] (round-off of z is ~1e-16 L), so the contact stays active
    plate_mass_ratio: float = 1e9      # plate mass / particle mass (recoil 1e-9 of the impulse)
    plate_half_extent: float = 2e4     # plate half width in x [L]
    plate_half_thickness: float = 1.0  # plate half thickness [L]
    recenter_distance: float = 1e4     # spheres farther out in x are shifted back by 2^13 L multiples
    plate_velocity_lag: float = 0.5    # plate velocity given to the solver is v_s(t_n - lag dt) ...
    gravity_offset: float = 1.0        # ... minus this × g dt/(1 + e) in the normal (zero-mean rebound error)
    max_kdt: float = 2e-3              # refuse k dt (k_r dt rotating) above this: impacts err by ~k dt
    length_unit: float | None = None   # L [m]; None: the sphere diameter D
    time_unit: float | None = None     # T [s]; None: dt
    mass_unit: float | None = None     # M [kg]; None: particle mass

    def __post_init__(self) -> None:
        choices = {"integrator": ("Euler",), "solver": ("Newton", "CG", "PGS"),
                   "cone": ("elliptic", "pyramidal")}
        for f in fields(self):
            where, v = f"MujocoSettings.{f.name}", getattr(self, f.name)
            if f.name in choices:
                errors.choice(where, v, choices[f.name])
            elif f.name in ("length_unit", "time_unit", "mass_unit"):
                if v is not None:
                    errors.number(where, v, 0.0, lo_open=True)
            elif f.name == "solimp":
                if (not isinstance(v, tuple) or len(v) != 5
                        or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in v)):
                    raise InputError(f"{where} must be a tuple of 5 numbers, got {v!r}")
            elif f.type == "bool":
                errors.flag(where, v)
            elif f.type == "int":
                errors.integer(where, v, 0)
            else:
                errors.number(where, v)
        if self.iterations < 1:
            raise InputError(f"MujocoSettings.iterations must be >= 1, got {self.iterations}")
        if self.plate_mass_ratio < 1e3:
            raise InputError("MujocoSettings.plate_mass_ratio must be >= 1e3 (the plate must not recoil)")
        if self.friction_timescale <= 0 or self.max_kdt <= 0 or self.plate_half_extent <= 0 \
                or self.plate_half_thickness <= 0 or self.recenter_distance <= 0:
            raise InputError("MujocoSettings: friction_timescale, max_kdt, plate sizes and "
                             "recenter_distance must be > 0")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (recorded in ``df.attrs["solver"]["settings"]``)."""
        d = asdict(self)
        d["solimp"] = list(self.solimp)
        return d


def choose_units(scene: Scene, dt: float, settings: MujocoSettings) -> Units:
    """The backend's internal units: L = D, T = dt, M = particle mass unless overridden.

    The sphere-box contact is analytic in MuJoCo (no size-dependent GJK error), so the sphere's
    own size is a natural length: inertia m D²/6 = 1/6 and every solver quantity is O(1)."""
    q = scene.particle
    return Units(length=float(settings.length_unit or q.diameter),
                 time=float(settings.time_unit or dt),
                 mass=float(settings.mass_unit or q.mass))
