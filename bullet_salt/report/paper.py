"""What the paper's text reports, in SI units (phases in the paper's φ), and which statistic of
an event table each number is compared with."""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..stats import check_key

__all__ = ["QUANTITIES", "PAPER", "FIG7_VS", "FIG7_THRESHOLD", "Reported", "REPORTED"]

#: resolved-bounce quantities whose distributions are compared (KS) and drawn
QUANTITIES = ("height", "distance", "incident_vy", "phase", "rebound_vx", "mean_vx", "rise", "flight_time")

#: The paper's marks, figure/quantity -> particle -> {"range": (lo, hi), "median": m} or a value.
PAPER = {
    "fig1": {"A": {"height": 6e-3, "distance": (-0.8e-3, 1.6e-3)},
             "B": {"height": 1.7e-3, "distance": (-0.1e-3, 1.0e-3)},
             "C": {"height": 0.3e-3, "distance": (0.1e-3, 0.6e-3)}},
    "height": {"A": {"range": (0.0, 8e-3)}, "B": {"range": (0.0, 2e-3)}, "C": {"range": (0.0, 0.3e-3)}},
    "distance": {"A": {"range": (-2e-3, 5e-3)}, "B": {"range": (-0.3e-3, 1.2e-3)}, "C": {"range": (0.0, 0.6e-3)}},
    "incident_vy": {"A": {"range": (0.0, 0.5), "median": 0.18}, "B": {"range": (0.0, 0.18), "median": 0.10},
                    "C": {"range": (0.0, 0.08), "median": 0.05}},
    "phase": {"A": {"range": (0.0, 2 * math.pi)}, "B": {"range": (0.0, 2 * math.pi)},
              "C": {"range": (0.75 * math.pi, 1.75 * math.pi)}},
    "rebound_vx": {"A": {"range": (-0.045, 0.062), "median": 0.015}, "B": {"range": (-0.018, 0.062), "median": 0.019},
                   "C": {"range": (0.0, 0.062), "median": 0.037}},
    "mean_vx": {"A": {"range": (-0.045, 0.062), "median": 0.015}, "B": {"range": (-0.013, 0.035), "median": 0.010},
                "C": {"range": (0.0, 0.062), "median": 0.033}},
    "backward_fraction": {"A": 0.33, "B": 0.21, "C": 0.0},
    "down_fraction": {"A": 0.33, "B": 0.23, "C": 0.16},
    "fig7_threshold": {"A": 0.029, "B": 0.011, "C": 0.003},
}
#: Fig. 7 plate velocity (v_sx = v_sy = -30 mm/s, Section 3.4) [m/s]
FIG7_VS = -0.03
#: the Fig. 7 threshold: not a statistic of the table but derived from the median |v_py1|
FIG7_THRESHOLD = "fig7_threshold"


@dataclass(frozen=True)
class Reported:
    """One number the paper reports. ``key``: the statistic compared (a checked
    :data:`bullet_salt.stats.STAT_KEYS` key, or :data:`FIG7_THRESHOLD`); ``paper``: where the
    value is in :data:`PAPER` (quantity, part: "lo", "hi", "median" or None for a single
    value); ``unit`` and ``scale`` (SI -> unit) for display."""
    figure: str
    label: str
    key: str
    paper: tuple[str, str | None]
    unit: str
    scale: float

    def __post_init__(self) -> None:
        if self.key != FIG7_THRESHOLD:
            check_key(self.key)

    def paper_value(self, particle: str) -> float | None:
        """The paper's value for ``particle`` (None if it reports none)."""
        table = PAPER.get(self.paper[0], {}).get(particle)
        part = self.paper[1]
        if table is None:
            return None
        if part is None:
            return float(table)
        if part in ("lo", "hi"):
            rng = table.get("range")
            return None if rng is None else float(rng[0 if part == "lo" else 1])
        v = table.get(part)
        return None if v is None else float(v)


#: every number Sections 3.1-3.5 report, with the statistic it is compared with
REPORTED = (
    Reported("Fig. 2", "height, min", "resolved.height.min", ("height", "lo"), "mm", 1e3),
    Reported("Fig. 2", "height, max", "resolved.height.max", ("height", "hi"), "mm", 1e3),
    Reported("Fig. 3", "distance, min", "resolved.distance.min", ("distance", "lo"), "mm", 1e3),
    Reported("Fig. 3", "distance, max", "resolved.distance.max", ("distance", "hi"), "mm", 1e3),
    Reported("Fig. 3/6, Table 3", "N_back/N_total", "resolved.backward_fraction", ("backward_fraction", None), "", 1.0),
    Reported("Fig. 4", "|v_py1|, min", "resolved.incident_vy.min", ("incident_vy", "lo"), "mm/s", 1e3),
    Reported("Fig. 4", "|v_py1|, max", "resolved.incident_vy.max", ("incident_vy", "hi"), "mm/s", 1e3),
    Reported("Fig. 4", "|v_py1|, median", "resolved.incident_vy.median", ("incident_vy", "median"), "mm/s", 1e3),
    Reported("Fig. 5", "impact phase φ, min", "resolved.phase.min", ("phase", "lo"), "rad", 1.0),
    Reported("Fig. 5", "impact phase φ, max", "resolved.phase.max", ("phase", "hi"), "rad", 1.0),
    Reported("Fig. 5, Table 3", "N_down/N_total", "resolved.down_fraction", ("down_fraction", None), "", 1.0),
    Reported("Fig. 6", "v_px2, min", "resolved.rebound_vx.min", ("rebound_vx", "lo"), "mm/s", 1e3),
    Reported("Fig. 6", "v_px2, max", "resolved.rebound_vx.max", ("rebound_vx", "hi"), "mm/s", 1e3),
    Reported("Fig. 6", "v_px2, median", "resolved.rebound_vx.median", ("rebound_vx", "median"), "mm/s", 1e3),
    Reported("Fig. 7", "backward threshold v_px1", FIG7_THRESHOLD, ("fig7_threshold", None), "mm/s", 1e3),
    Reported("Fig. 8", "mean v_x, min", "resolved.mean_vx.min", ("mean_vx", "lo"), "mm/s", 1e3),
    Reported("Fig. 8", "mean v_x, max", "resolved.mean_vx.max", ("mean_vx", "hi"), "mm/s", 1e3),
    Reported("Fig. 8", "mean v_x, median", "resolved.mean_vx.median", ("mean_vx", "median"), "mm/s", 1e3),
)
