"""The per-impact scatter of e in a time-stepping engine: the engine's restitution of a body
is set before each of its contacts (``Particle.restitution_spread`` > 0)."""
from __future__ import annotations

from typing import Any

from ...params import Scene
from ...scatter import restitution_draw, stream_key

__all__ = ["RestitutionScatter"]


class RestitutionScatter:
    """Per-impact restitution e_i of each particle (``Particle.restitution_spread`` > 0).

    ``set(i, body)`` gives world body ``body`` (the one that runs start row i) the
    restitution of particle i's next impact, e_j = :func:`bullet_salt.scatter.restitution_draw`
    (key of (seed, i), j = impacts of i so far), with one engine call
    (:meth:`~.engine.Engine.set_restitution`). Called once per particle before its first
    impact and again right after each of its impacts (fixed stepping), or just before each
    impact step (PyBullet's event stepping).
    """

    def __init__(self, scene: Scene, seed: int, n: int, world: Any):
        q = scene.particle
        self.e, self.spread, self.world = q.restitution, q.restitution_spread, world
        self.keys = [stream_key(seed, i) for i in range(n)]
        self.count = [0] * n

    def set(self, i: int, body: int) -> None:
        e_i = restitution_draw(self.keys[i], self.count[i], self.e, self.spread)
        self.count[i] += 1
        self.world.set_restitution(body, e_i)
