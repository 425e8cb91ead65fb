"""The grains' physics checks against closed forms (docs/grains.md, "Physics checks").

Three cases, each run through :func:`bullet_salt.simulate` on a time-stepping backend, drag
off and a still plate unless stated:

- :func:`face_drop`: a box face down onto the plate at speed v0, sliding or not: rebound
  e v0, no spin, the mass point's Coulomb impulse (the face carries the friction moment);
- :func:`corner_impact`: a box (square or rectangle in the plane) at an angle, falling and
  spinning onto a corner: the table's outgoing (v_x, v_y, ω) against
  :func:`bullet_salt.grains.planar_impact` evaluated on the table's own incoming state and the
  corner at the table's angle (Newton restitution at the corner, Coulomb friction that sticks
  or slides); ``branch`` says which branch the closed form takes;
- :func:`tilted_rest`: a box resting face down on a still plate tilted by α: it slides iff
  tan α > μ, downhill (-x) with the acceleration g (sin α - μ cos α); measured by its final
  state after ``duration``.

Errors are in units of the impact's normal approach speed |u_n| (velocities, and κ ω for the
spin, κ² = I_z/m).
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..grains import lowest_point, planar_impact, planar_offset
from ..params import Fluid, Particle, Plate, Scene
from ..simulate import simulate

__all__ = ["box_scene", "corner_impact", "face_drop", "tilted_rest"]

#: the checks' still plate (the drive frequency sets only the phase bookkeeping) [Hz]
STILL_FREQUENCY = 50.0


def box_scene(size: tuple[float, float, float] = (1e-3, 1e-3, 1e-3), e: float = 0.5, mu: float = 0.3,
              inclination: float = 0.0, density: float = 2500.0) -> Scene:
    """A box grain of ``size`` [m] on a still plate (tilted by ``inclination`` [rad]), no drag."""
    return Scene(Plate(0.0, 0.0, STILL_FREQUENCY, inclination=inclination),
                 Particle(shape="box", size=size, density=density, restitution=e, friction=mu),
                 Fluid(), drag=False)


def _one_impact(scene: Scene, backend: str, state: dict[str, float], options: dict[str, Any]) -> Any:
    df = simulate(scene, backend, n_bounces=1, initial_state={k: [v] for k, v in state.items()},
                  **options)
    return df.iloc[0]


def face_drop(backend: str, v0: float = 0.1, e: float = 0.5, mu: float = 0.3,
              size: tuple[float, float, float] = (1e-3, 1e-3, 1e-3), dt: float = 1e-5, vx: float = 0.0,
              **options: Any) -> dict[str, float]:
    """A box face down (angle 0) falling at ``v0`` [m/s], sliding at ``vx``, from just above
    the plate: a face carries the friction moment (while μ h < a), so the closed form is the
    mass point's: vy_out = e v0, vx_out = vx - sign(vx) min(μ (1 + e) v0, |vx|) (Eqs. 10-12),
    no spin. Errors / v0."""
    sc = box_scene(size, e, mu)
    row = _one_impact(sc, backend, {"t": 0.0, "x": 0.0, "y": 2e-6, "vx": vx, "vy": -v0, "angle": 0.0,
                                    "spin": 0.0}, {"dt": dt, **options})
    kappa = math.sqrt(sc.particle.grain.planar_gyration)
    vin, vxi = -float(row.vy_in), float(row.vx_in)
    vx_pred = vxi - math.copysign(min(mu * (1.0 + e) * vin, abs(vxi)), vxi)
    return {"vy_in": -vin, "rebound_ratio": float(row.vy_out) / vin,
            "err_vy": abs(float(row.vy_out) - e * vin) / vin, "err_vx": abs(float(row.vx_out) - vx_pred) / vin,
            "err_spin": abs(kappa * float(row.spin_out)) / vin}


def corner_impact(backend: str, angle: float, vx: float, vy: float, spin: float, e: float = 0.5,
                  mu: float = 0.3, size: tuple[float, float, float] = (1e-3, 1e-3, 1e-3),
                  dt: float = 1e-5, particle: Particle | None = None, **options: Any) -> dict[str, Any]:
    """A box (or any ``particle`` given: its e and μ are used) at ``angle`` [rad] with centre
    velocity (vx, vy) [m/s] and ``spin`` [rad/s], its lowest point just above the plate: the
    table's outgoing state against :func:`planar_impact` on its incoming state, the contact at
    the grain's lowest point at the table's angle (module docstring)."""
    sc = box_scene(size, e, mu)
    if particle is not None:
        sc = sc.replace(particle=particle)
        e, mu = particle.restitution, particle.friction
    g = sc.particle.grain
    row = _one_impact(sc, backend, {"t": 0.0, "x": 0.0, "y": 2e-6, "vx": vx, "vy": vy, "angle": angle,
                                    "spin": spin}, {"dt": dt, **options})
    depth, px, py = lowest_point(g, float(row.angle))
    rx, ry = planar_offset(px, py, float(row.angle))
    pred = planar_impact(float(row.vx_in), float(row.vy_in), float(row.spin_in), rx, ry,
                         g.planar_gyration, e, mu)
    kappa = math.sqrt(g.planar_gyration)
    un = abs(float(row.vy_in) - float(row.spin_in) * rx)
    errs = {"err_vx": abs(float(row.vx_out) - pred.vx) / un, "err_vy": abs(float(row.vy_out) - pred.vy) / un,
            "err_spin": kappa * abs(float(row.spin_out) - pred.spin) / un}
    return {"branch": pred.branch, "u_n": un, "predicted": (pred.vx, pred.vy, pred.spin),
            "measured": (float(row.vx_out), float(row.vy_out), float(row.spin_out)),
            "max_err": max(errs.values()), **errs}


def tilted_rest(backend: str, alpha: float, mu: float, duration: float = 0.05,
                size: tuple[float, float, float] = (1e-3, 1e-3, 1e-3), dt: float = 1e-5,
                **options: Any) -> dict[str, float]:
    """A box resting face down on a still plate tilted by ``alpha`` [rad] (friction ``mu``),
    released at rest: its displacement after ``duration`` [s] against the closed form
    -½ g (sin α - μ cos α) t² (sliding, tan α > μ) or 0 (sticking)."""
    sc = box_scene(size, 0.0, mu, inclination=alpha)
    df = simulate(sc, backend, n_bounces=None, t_end=duration,
                  initial_state={"t": [0.0], "x": [0.0], "y": [0.0], "vx": [0.0], "vy": [0.0],
                                 "angle": [0.0], "spin": [0.0]}, dt=dt, **options)
    fin = df.attrs["final_state"][0]
    t = fin["t"]
    slides = math.tan(alpha) > mu
    a = sc.gravity * (math.sin(alpha) - mu * math.cos(alpha)) if slides else 0.0
    expected = -0.5 * a * t * t
    return {"slides": slides, "t": t, "x": fin["x"], "expected": expected, "angle": fin["angle"],
            "err": abs(fin["x"] - expected), "scale": 0.5 * sc.gravity * math.sin(alpha) * t * t,
            "y": fin["y"]}


def corner_cases() -> list[dict[str, float]]:
    """The corner impacts of the checks: a cube and a 2:1 rectangle at several angles, slow and
    fast spins, sticking (large μ) and sliding (small μ) branches."""
    out = []
    for size in ((1e-3, 1e-3, 1e-3), (2e-3, 1e-3, 1e-3)):
        for angle, vx, spin, mu in ((0.3, 0.05, 0.0, 2.0), (0.6, -0.08, 40.0, 2.0), (0.3, 0.05, 0.0, 0.1),
                                    (-0.5, 0.1, -30.0, 0.2), (0.8, 0.0, 0.0, 0.5)):
            out.append({"size": size, "angle": angle, "vx": vx, "vy": -0.2, "spin": spin, "mu": mu})
    return out
