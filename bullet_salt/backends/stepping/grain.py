"""What both time-stepping engines share for grains that are not spheres (docs/grains.md): the
options (``motion``, ``tilt``), the map between the grain frame and the engines' body frames,
orientations from the planar angle, the planar angle and the lowest point of an orientation,
and the table's ``attrs["grain"]``.

Frames. The grain frame (:mod:`bullet_salt.grains`) has x_g along the plate, y_g its normal,
z_g the cross axis. Both engines put the paper's x on their x and the normal on their z, so
their y is -z_g: a grain-frame point p maps to the body-frame point (p_x, -p_z, p_y)
(:data:`GRAIN_TO_BODY`, a proper rotation), and the paper's clockwise planar angle θ is a
rotation by θ about the engines' +y (a grain point's world offset is then (p_x cos θ +
p_y sin θ, -p_x sin θ + p_y cos θ), as :func:`bullet_salt.grains.planar_offset`).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ... import errors
from ...grains import Grain, support_depth
from ..base import Option, check_choice
from .recorder import FixedStepRecorder
from .rows import rows_to_si

__all__ = ["GRAIN_OPTIONS", "GRAIN_TO_BODY", "MOTIONS", "body_point", "count_deep_contact", "grain_attrs",
           "run_grains", "grain_inertia_factor", "lowest_depth", "planar_angle", "quaternion", "rotation_matrix"]

#: "planar": x, y and the spin about the cross axis (the paper's 2-D model); "3d": free motion
MOTIONS = ("planar", "3d")

#: grain frame -> engine body frame (x_b = x_g, y_b = -z_g, z_b = y_g)
GRAIN_TO_BODY = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

#: the options of every backend that runs grains
GRAIN_OPTIONS = (
    Option("motion", "planar", check_choice("motion", MOTIONS),
           "grains: 'planar' (x, y and the spin about the cross axis, the paper's 2-D model) or '3d'"),
    Option("tilt", 0.0, lambda v: errors.number("tilt [rad]", v, -math.pi, math.pi),
           "grains, motion='3d': initial rotation about the grain's x axis [rad] (out of the plane)"),
)


def body_point(p: Any) -> np.ndarray:
    """Grain-frame point(s) p [..., 3] in the engines' body frame."""
    return np.asarray(p, dtype=float) @ GRAIN_TO_BODY.T


def quaternion(angle: float, tilt: float = 0.0) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the body orientation at planar ``angle`` [rad] (a rotation about the
    engines' +y), after a ``tilt`` [rad] about the grain's own x axis."""
    c, s = math.cos(0.5 * angle), math.sin(0.5 * angle)
    if tilt == 0.0:
        return (0.0, s, 0.0, c)
    ct, st = math.cos(0.5 * tilt), math.sin(0.5 * tilt)
    # q = q_y(angle) * q_x(tilt)
    return (c * st, s * ct, -s * st, c * ct)


def rotation_matrix(q: Any) -> np.ndarray:
    """The 3x3 rotation of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def planar_angle(q: Any) -> float:
    """The planar angle [rad] of orientation q (x, y, z, w): that of the body's x axis in the
    paper's plane, clockwise positive (exact for a planar orientation: 2 atan2(q_y, q_w))."""
    x, y, z, w = q
    if x == 0.0 and z == 0.0:
        return 2.0 * math.atan2(y, w)
    xx = 1 - 2 * (y * y + z * z)          # world x of the body x axis
    xz = 2 * (x * z - y * w)              # world z (the normal) of the body x axis
    return math.atan2(-xz, xx)


def lowest_depth(grain: Grain, q: Any, length: float) -> float:
    """Depth [L] of the grain's lowest point below its centre of mass at orientation q
    (x, y, z, w); ``length``: the engine's length unit [m]."""
    r = rotation_matrix(q)
    d_body = -r[2]                         # world -z (down) in the body frame: R^T (0, 0, -1)
    d_grain = GRAIN_TO_BODY.T @ d_body
    return float(support_depth(grain, d_grain)[0]) / length


def grain_inertia_factor(grain: Grain) -> float:
    """c = I_z / (m r²) with r = D_v/2: the inertia factor of the sphere of equal volume with the
    grain's planar moment (the rotational drag rate k_r = (4/3) k / c of the equal-volume
    sphere's Stokes torque -πηD_v³ω; docs/grains.md)."""
    return grain.planar_gyration / (0.5 * grain.d_v) ** 2


def count_deep_contact(monitor: dict[str, Any], i: int, t_si: float, detail: str) -> None:
    """Count one contact of grain i deeper than the plate's half thickness as ``below_plate``
    in the loop's ``monitor`` (both engines' contact queries); ``detail`` describes it."""
    monitor["counts"]["below_plate"] += 1
    monitor["first"].setdefault("below_plate", f"particle {i}, step at t = {t_si!r} s: {detail}")


def grain_attrs(particle: Any, motion: str, tilt: float, **extra: Any) -> dict[str, Any]:
    """``attrs["grain"]`` of a table of grains: the shape, its size and geometry (SI), the
    motion and the engine's own representation (``extra``)."""
    g = particle.grain
    return {"shape": particle.shape, "size": None if particle.size is None else list(particle.size),
            "volume_m3": g.volume, "d_v_m": g.d_v, "gyration_m2": list(g.gyration),
            "bounding_radius_m": g.bounding_radius, "parts": len(g.parts), "motion": motion,
            "tilt": tilt if motion == "3d" else None, **extra}


def run_grains(world: Any, scene: Any, starts: Any, n_bounces: float, t_end: float | None, skip: int,
               dt_si: float, max_steps: int | None, spins: Any) -> tuple[dict, list, dict, list]:
    """The recorder over a grain adapter ``world``; returns (data dict in SI, ended_by,
    counters, final states): per grain {t, x, y, vx, vy, angle, spin} [SI] after the last step
    (``attrs["final_state"]``: y the lowest point's, velocities those stored half a step
    earlier). The final states are not checked here: :mod:`bullet_salt.plausibility` checks
    ``attrs["final_state"]`` (below the plate, non-finite), so each is counted once;
    ``counters["monitor"]`` holds the engine's in-loop counts (contacts deeper than the plate's
    half thickness)."""
    rec = FixedStepRecorder(world, scene, n_bounces, skip)
    rows, ends, counters = rec.run(starts, t_end, dt_si, max_steps, spins)
    u = world.units
    finals = []
    for i in range(world.n):
        st = world.body_state(i)
        finals.append({"t": rec.t_final * u.time, "x": (st.x + rec.x_offset[i]) * u.length,
                       "y": st.y * u.length, "vx": st.vx * u.velocity, "vy": st.vy * u.velocity,
                       "angle": st.angle, "spin": st.spin / u.time})
    return rows_to_si(rows, scene, u, world.flight, True, True), ends, counters, finals
