"""One flight law for every caller (the PyBullet and MuJoCo backends, the studies, the kick
test): :class:`FlightLaw` runs a Stokes flight in closed form (:mod:`bullet_salt.physics`) and a
Schiller-Naumann one with this package's integrator and searches; :func:`stokes_time_to_level`
is the Stokes flight's lower bound on the time to a level.
"""
from __future__ import annotations

import math

import numpy as np

from ..physics import (apex_time, flight as stokes_flight, flight_tilted, flight_velocity,
                       flight_velocity_tilted, gravity_components)
from .dop853 import work_array
from .gap import apex, drag_bounds, next_contact
from .integrator import flight
from .parameters import FW, flight_params, speed_scale

__all__ = ["FlightLaw", "stokes_time_to_level"]


class FlightLaw:
    """The free flight between contacts, in any consistent units (SI, or a backend's internal
    ones): gravity (gx, -gn), Stokes rate k and, for Schiller-Naumann drag, Re per unit speed
    c > 0. Stokes flights are closed form (:func:`bullet_salt.physics.flight`, the tilted
    version only when gx != 0, so the paper's scenes run the code they always ran); nonlinear
    ones are integrated (:func:`.integrator.flight`). ay, w: the plate's normal amplitude and angular
    frequency; v_ref, g: the speed scale and the full gravity of the tolerances."""

    def __init__(self, gx: float, gn: float, k: float, c: float = 0.0, ay: float = 0.0,
                 w: float = 0.0, v_ref: float = 1.0, g: float | None = None):
        self.gx, self.gn, self.k, self.c = gx, gn, k, c
        self.nonlinear = c > 0.0 and k > 0.0
        self.tilted = gx != 0.0
        self.F = flight_params(gx, gn, k, c, ay, w, v_ref, g) if self.nonlinear else None
        self.wk = work_array()

    @classmethod
    def of_scene(cls, scene) -> "FlightLaw":
        """The flight of a :class:`bullet_salt.Scene` in SI (its drag law)."""
        p, q = scene.plate, scene.particle
        gx, gn = gravity_components(scene.gravity, p.inclination)
        c = scene.fluid.reynolds_per_speed(q.diameter) if scene.drag and scene.fluid.nonlinear else 0.0
        return cls(gx, gn, scene.kdrag, c, p.ay, p.omega,
                   speed_scale(p.speed_amplitude, scene.gravity, q.diameter), scene.gravity)

    def state(self, s: float, x: float, y: float, vx: float, vy: float) -> tuple[float, float, float, float]:
        """(x, y, vx, vy) after time s (either sign)."""
        if self.nonlinear:
            return flight(self.F, s, x, y, vx, vy, self.wk)
        if self.tilted:
            return flight_tilted(s, x, y, vx, vy, self.gx, self.gn, self.k)
        return stokes_flight(s, x, y, vx, vy, self.gn, self.k)

    def velocity(self, s: float, vx: float, vy: float) -> tuple[float, float]:
        """(vx, vy) after time s (either sign)."""
        if self.nonlinear:
            return flight(self.F, s, 0.0, 0.0, vx, vy, self.wk)[2:]
        if self.tilted:
            return flight_velocity_tilted(s, vx, vy, self.gx, self.gn, self.k)
        return flight_velocity(s, vx, vy, self.gn, self.k)

    def apex(self, y: float, vx: float, vy: float) -> tuple[float, float]:
        """(time to the apex, its height) of a rising flight (vy > 0) from height y."""
        if self.nonlinear:
            st = np.zeros(6)
            apex(self.F, vx, vy, 0.0, self.wk, st)
            return float(st[0]), y + float(st[2])
        ua = apex_time(vy, self.gn, self.k)
        return ua, stokes_flight(ua, 0.0, y, 0.0, vy, self.gn, self.k)[1]

    def time_to_level(self, y: float, vx: float, vy: float, level: float) -> float:
        """A lower bound on the time until the flight from (y, vx, vy) descends to ``level``
        (0 if y <= level), for schedules that must err early."""
        if not self.nonlinear:
            return stokes_time_to_level(y, vy, level, self.gn, self.k)
        if y <= level:
            return 0.0
        # a_y >= lo for the rest of the flight (drag_bounds): y(u) >= y + vy u + lo u²/2
        lo = drag_bounds(self.F, vx, vy)[0]
        d = y - level
        return (vy + math.sqrt(vy * vy - 2.0 * lo * d)) / (-lo)

    def next_contact(self, t: float, y: float, vx: float, vy: float, phase: float, s_max: float,
                     s_start: float = 0.0) -> float:
        """Nonlinear flights only: :func:`.gap.next_contact` (time to the first contact, inf if
        none before ``s_max``)."""
        return next_contact(self.F, t, y, vx, vy, self.F[FW], phase, s_max, s_start)[0]


def stokes_time_to_level(y: float, vy: float, level: float, g: float, k: float) -> float:
    """A lower bound on the time until a Stokes flight from (y, vy) descends to ``level``.

    From the exact apex (or from now when falling), the drag-free fall time is shorter than
    the true one (drag only slows a fall). Returns 0 if y <= level."""
    if y <= level:
        return 0.0
    s, v0 = 0.0, -vy
    if vy > 0.0:
        s = apex_time(vy, g, k)
        y = stokes_flight(s, 0.0, y, 0.0, vy, g, k)[1]
        v0 = 0.0
    f = y - level
    if f <= 0.0:
        return s
    return s + 2.0 * f / (v0 + math.sqrt(v0 * v0 + 2.0 * g * f))
