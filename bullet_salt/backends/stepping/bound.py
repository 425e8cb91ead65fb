"""The first-order rebound error of a contact solved once per step at the step's start, with
drag: the stated tolerance both fixed-step engines give the plausibility monitor, and the base
of PyBullet's refusal rule (docs/bullet_stiff_drag.md)."""
from __future__ import annotations

import math

from ...params import Scene, max_restitution

__all__ = ["impact_error_bound"]


def impact_error_bound(scene: Scene, dt: float) -> float:
    """Upper bound [m/s] of the single-impact rebound error of fixed stepping at step ``dt`` [s]
    for a contact solved once per step on the staggered state (docs/bullet_stiff_drag.md,
    checked against scripts/dt_tau_map.py for PyBullet with the exact drag coupling).

    The contact is solved one step late with the plate velocity of t_n - dt/2 and, with drag,
    with both velocities damped over the step; carried back to the impact time t_c = t_n -
    dt/2 - u dt (u in [-1/2, 1/2]) the normal rebound error is exactly (1 + e)[e^{k u dt}
    (v_s(t_n - dt/2) - v_t) - (v_s(t_c) - v_t)], v_t = -g/k. Its maximum over the plate phase
    and u, with x = k dt/2, y = ω dt/2 and e = :func:`bullet_salt.params.max_restitution`, is

        B_n = (1 + e) [ay ω sqrt((e^x - cos y)² + sin² y) + g expm1(x) / k]

    (k -> 0: about (1 + e)(ay ω² + g) dt / 2, the drag-free bound of docs/bullet.md);
    tangentially B_t = max(μ B_n, ax ω sqrt(...)). Returns max(B_n, B_t). The factor e^x is
    what fixed stepping cannot remove: the solver acts at one time in the step while a stiff
    particle's velocity relative to its terminal velocity changes by e^{k dt/2} in half a step.
    """
    p, q = scene.plate, scene.particle
    w, k, g = p.omega, scene.kdrag, scene.gravity
    e = max_restitution(scene)
    x, y = 0.5 * k * dt, 0.5 * w * dt
    if x > 700.0:
        return math.inf
    em = math.expm1(x)
    shift = math.hypot(em + 2.0 * math.sin(0.5 * y) ** 2, math.sin(y))   # |e^x - e^{iy}|
    grav = g * em / k if k > 0.0 else g * 0.5 * dt
    bn = (1.0 + e) * (p.ay * w * shift + grav)
    return max(bn, q.friction * bn, p.ax * w * shift)
