"""The MuJoCo engine wrapper: :class:`MujocoWorld`, the only holder of MuJoCo handles (model,
data and numpy views of their memory): the model's physics parameters in internal units, sphere
placement and reading. Its stepping adapter methods are :class:`~.adapter.MujocoStepping`."""
from __future__ import annotations

import math

import mujoco
import numpy as np

from ...nonlinear_flight import FlightLaw
from ...params import Scene
from ...physics import rotation_rates
from ..stepping import Units
from .adapter import MujocoStepping
from .friction import correct_friction
from .model import model_xml
from .settings import SPIN_AXIS, MujocoSettings

__all__ = ["MujocoWorld"]


class MujocoWorld(MujocoStepping):
    """A MuJoCo model with ``n`` spheres, each on its own driven plate (internal units); the
    fixed-step recorder's adapter (:class:`bullet_salt.backends.stepping.Engine`) through
    :class:`~.adapter.MujocoStepping` (contacts come free with ``mj_step1``: no watch policy).

    qpos/qvel layout: plates first (x, z per plate, 2 n entries), then the spheres (x, y, z and,
    rotating, the hinge angle: ``ndof`` entries each). ``friction_correction``: the stepper
    corrects the friction rows between ``mj_step1`` and ``mj_step2`` (:meth:`correct_friction`).
    """

    def __init__(self, scene: Scene, n: int, dt: float, settings: MujocoSettings, units: Units,
                 drag_coupling: str = "exact", inertia_factor: float = math.inf,
                 friction_correction: bool = False):
        self.settings = s = settings
        self.units = u = units
        self.n = n
        q = scene.particle
        self.dt = dt / u.time                                   # step [T]
        self.radius = 0.5 * q.diameter / u.length               # [L]
        self.mass = q.mass / u.mass                             # [M]
        self.g = scene.gravity / u.acceleration                 # physical gravity [L/T²]
        self.k = scene.kdrag * u.time                           # drag rate [1/T]
        self.restitution = q.restitution
        self.friction = q.friction
        self.drag_coupling = drag_coupling
        self.friction_correction = bool(friction_correction)
        self.flight = FlightLaw(0.0, self.g, self.k)   # the paper's flight (closed-form Stokes, level plate)
        # the recorder's view (stepping.Engine): no watch, parking, recentring, plate lag
        self.watch = None
        self.park_clearance = 10.0
        self.recenter_distance = s.recenter_distance
        self.plate_velocity_lag = s.plate_velocity_lag
        self.corrections = 0                           # contacts whose friction rows were corrected
        self._lifted: dict[int, float] = {}            # sphere -> lift [L] before this step's solve
        self._pre_lift: dict[int, float] = {}          # sphere -> its z [L] before this step's lift after it
        self.rotating = math.isfinite(inertia_factor)
        self.kr = rotation_rates(scene, inertia_factor)[1] * u.time    # [1/T]
        h, m, r = self.dt, self.mass, self.radius
        if self.rotating:
            self.inertia = inertia_factor * m * r * r
        else:
            self.inertia = m * (2.0 * r) ** 2 / 6.0   # inertia box of side D: viscosity = -3πηD v
        kdt = self.k * h
        if drag_coupling == "exact" and kdt > 0.0:
            em = -math.expm1(-kdt)                              # 1 - e^{-k dt}
            self.damping = m * em / h
            self.g_model = self.g * em / kdt
        else:
            self.damping = 0.0
            self.g_model = self.g
        self.angular_damping = (self.inertia * -math.expm1(-self.kr * h) / h
                                if self.rotating and drag_coupling == "exact" else 0.0)
        viscosity = (scene.fluid.viscosity * u.length * u.time / u.mass
                     if drag_coupling == "viscosity" and scene.drag else 0.0)
        self.ndof = 4 if self.rotating else 3
        self.plate_mass = s.plate_mass_ratio * m
        self.xml = self.model_text(viscosity)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        # views (numpy arrays sharing MuJoCo's memory); one plate per sphere, or a bed's one plate
        d, npl = self.data, self.plate_count(n)
        self.plate_qpos = d.qpos[:2 * npl].reshape(npl, 2)
        self.plate_qvel = d.qvel[:2 * npl].reshape(npl, 2)
        end = 2 * npl + n * self.ndof            # (a bed's twins follow the spheres)
        self.sphere_qpos = d.qpos[2 * npl:end].reshape(n, self.ndof)
        self.sphere_qvel = d.qvel[2 * npl:end].reshape(n, self.ndof)
        self.sphere_qacc = d.qacc[2 * npl:end].reshape(n, self.ndof)
        gid = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, f"s{i}") for i in range(n)]
        self.sphere_of_geom = np.full(self.model.ngeom, -1, dtype=np.int64)
        self.sphere_of_geom[gid] = np.arange(n)
        # effective inverse masses of a sphere-plate contact (normal, tangential along x/y)
        inv = 1.0 / m + 1.0 / self.plate_mass
        self.inv_mass_normal = inv
        self.inv_mass_tangent_x = inv + (r * r / self.inertia if self.rotating else 0.0)
        self.inv_mass_tangent_y = inv

    def plate_count(self, n: int) -> int:
        """Driven plates of the model: one per sphere (each sphere its own island)."""
        return n

    def model_text(self, viscosity: float) -> str:
        """The model's MJCF (:func:`~.model.model_xml`)."""
        return model_xml(self, viscosity)

    # per-sphere access (at events and at start only)
    def set_sphere(self, i: int, x: float, y_bottom: float, vx: float, vz: float,
                   spin: float = 0.0) -> None:
        """Place sphere i (bottom at ``y_bottom``); ``spin`` [1/T] is the paper's clockwise ω."""
        qp, qv = self.sphere_qpos[i], self.sphere_qvel[i]
        qp[0], qp[1], qp[2] = x, 0.0, y_bottom + self.radius
        qv[0], qv[1], qv[2] = vx, 0.0, vz
        if self.rotating:
            qp[3] = 0.0
            qv[3] = SPIN_AXIS * spin

    def sphere_state(self, i: int) -> tuple[float, float, float, float]:
        """(x, bottom height, vx, vz) of sphere i now (internal units)."""
        qp, qv = self.sphere_qpos[i], self.sphere_qvel[i]
        return float(qp[0]), float(qp[2]) - self.radius, float(qv[0]), float(qv[2])

    def sphere_spin(self, i: int) -> float:
        """Spin of sphere i now [1/T], clockwise positive in the paper's x-y plane."""
        return SPIN_AXIS * float(self.sphere_qvel[i, 3])

    def correct_friction(self, ja0: np.ndarray) -> int:
        """The friction-row correction (:func:`~.friction.correct_friction`), between
        ``mj_step1`` and ``mj_step2``; returns the number of contacts corrected."""
        return correct_friction(self, ja0)
