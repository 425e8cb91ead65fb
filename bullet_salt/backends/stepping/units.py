"""An engine's internal unit system (length L, time T, mass M).

Both engines run in units where their step and the particle are O(1) (a 60 µm sphere does
not compile in MuJoCo in SI; Bullet's tolerances are absolute lengths). Everything the
stepping recorder reads or writes is in these units; only the table leaves in SI.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Units"]


@dataclass(frozen=True)
class Units:
    """Internal unit system of an engine: length L [m], time T [s], mass M [kg]."""
    length: float
    time: float
    mass: float

    @property
    def velocity(self) -> float:
        return self.length / self.time

    @property
    def acceleration(self) -> float:
        return self.length / self.time ** 2
