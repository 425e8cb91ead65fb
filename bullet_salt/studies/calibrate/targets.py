"""What a calibration fits to: :class:`Target` (one reported number and the statistic that
computes it from an event table) and :data:`PAPER_TARGETS`, every number Sections 3.1-3.5 of the
paper report about particles A, B and C (ranges, medians, ratios, Fig. 7 thresholds)."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

from ...errors import InputError

__all__ = ["PAPER_DIAMETERS", "RANGE_SIGMA_FRACTION", "FIG7_PLATE_VELOCITY", "PAPER_PHASE_WINDOW_C",
           "HEIGHT_REFERENCES",
           "STATISTICS", "KINDS", "Target", "PAPER_TARGETS", "targets_for", "check_height_reference"]

#: Fixed diameters of the paper's size classes [m] (Section 1): D_p50 = 500, 50 µm; D_ag50 = 150 µm.
PAPER_DIAMETERS = {"A": 500e-6, "B": 50e-6, "C": 150e-6}
#: σ of a reported range end as a fraction of the reported span: range ends are extremes of one
#: 200-bounce sample read off a plot whose axis limits may be the quoted numbers (weak weight).
RANGE_SIGMA_FRACTION = 0.1
#: Fig. 7 plate velocities v_sx = v_sy [m/s].
FIG7_PLATE_VELOCITY = -0.030
#: What a ``height`` target is compared with: the bounce's highest point above the oscillation
#: centre (``"height"``, Fig. 1's stated zero) or above its launch / landing point (``"rise"``).
HEIGHT_REFERENCES = ("height", "rise")

#: Fig. 5, particle C: "did not collide in the range of 0-3π/4 and 7π/4-2π" (the paper's phase φ,
#: docs/conventions.md §1): the impacts of the gap are those outside this window [rad].
PAPER_PHASE_WINDOW_C = (0.75 * math.pi, 1.75 * math.pi)

STATISTICS = ("median", "min", "max", "quantile", "backward_fraction", "down_fraction", "fig7_threshold",
              "gap_fraction")
KINDS = ("median", "ratio", "range", "threshold", "quantile")


@dataclass(frozen=True)
class Target:
    """One reported number: ``statistic`` of ``quantity`` over samples of ``n_bounces`` resolved bounces.

    value [SI]; step: last reported digit [SI] (rounding noise step/√12); span: reported range
    width [SI] (range ends only); fit: used in χ² (False: residual reported only); q: quantile level;
    window: (lo, hi) of a ``gap_fraction`` (the share of values outside [lo, hi]).
    """
    particle: str
    name: str
    source: str
    quantity: str
    statistic: str
    kind: str
    value: float
    step: float = 0.0
    span: float = 0.0
    n_bounces: int = 200
    fit: bool = True
    q: float = math.nan
    note: str = ""
    window: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.statistic not in STATISTICS:
            raise InputError(f"Target {self.name}: unknown statistic {self.statistic!r}")
        if self.kind not in KINDS:
            raise InputError(f"Target {self.name}: unknown kind {self.kind!r}")
        if not math.isfinite(self.value):
            raise InputError(f"Target {self.name}: value must be finite")
        if (self.statistic == "gap_fraction") != (len(self.window) == 2 and self.window[0] < self.window[1]):
            raise InputError(f"Target {self.name}: a gap_fraction (and only it) needs window = (lo, hi), lo < hi")

    @property
    def floor_sigma(self) -> float:
        """Noise that does not depend on the simulation: rounding and, for range ends, reading."""
        rnd = self.step / math.sqrt(12.0)
        rng = RANGE_SIGMA_FRACTION * self.span if self.kind == "range" else 0.0
        return math.hypot(rnd, rng)


def _paper_targets() -> tuple[Target, ...]:
    mm, mms = 1e-3, 1e-3
    out: list[Target] = []

    def rng(p, q, src, lo, hi, step, unit, n=200, fit=True, lo_fit=None, note=""):
        span = (hi - lo) * unit
        for stat, v in (("min", lo), ("max", hi)):
            f = fit if (stat == "max" or lo_fit is None) else lo_fit
            out.append(Target(p, f"{p}.{q}.{stat}" + ("" if n == 200 else f"{n}"), src, q, stat, "range",
                              v * unit, step * unit, span, n, f,
                              note=(note if stat == "min" and lo_fit is False else "")))

    def med(p, q, src, v, step, unit):
        out.append(Target(p, f"{p}.{q}.median", src, q, "median", "median", v * unit, step * unit))

    zero_note = "lower end 0 of a non-negative quantity: the axis origin, no information"
    for p, hi, step in (("A", 8, 1), ("B", 2, 1), ("C", 0.3, 0.1)):
        rng(p, "height", "Fig. 2", 0, hi, step, mm, lo_fit=False, note=zero_note)
    for p, lo, hi, step in (("A", -2, 5, 1), ("B", -0.3, 1.2, 0.1), ("C", 0, 0.6, 0.1)):
        rng(p, "distance", "Fig. 3", lo, hi, step, mm)
    for p, v in (("A", 0.33), ("B", 0.21), ("C", 0.0)):
        out.append(Target(p, f"{p}.backward_fraction", "Fig. 3, Fig. 6, Table 3", "distance",
                          "backward_fraction", "ratio", v, 0.01))
    for p, hi, m in (("A", 500, 180), ("B", 180, 100), ("C", 80, 50)):
        rng(p, "incident_vy", "Fig. 4", 0, hi, 10, mms, lo_fit=False, note=zero_note)
        med(p, "incident_vy", "Fig. 4", m, 10, mms)
    for p, v in (("A", 0.33), ("B", 0.23), ("C", 0.16)):
        out.append(Target(p, f"{p}.down_fraction", "Fig. 5, Table 3", "phase", "down_fraction", "ratio", v, 0.01))
    pi4 = math.pi / 4
    for p, lo, hi in (("A", 0, 8), ("B", 0, 8), ("C", 3, 7)):
        rng(p, "phase", "Fig. 5", lo, hi, 1, pi4)
    for p, lo, hi, m in (("A", -45, 62, 15), ("B", -18, 62, 19), ("C", 0, 62, 37)):
        rng(p, "rebound_vx", "Fig. 6", lo, hi, 1, mms)
        med(p, "rebound_vx", "Fig. 6", m, 1, mms)
    for p, v in (("A", 29), ("B", 11), ("C", 3)):
        out.append(Target(p, f"{p}.fig7_threshold", "Fig. 7", "incident_vy", "fig7_threshold", "threshold",
                          v * mms, 1 * mms))
    for p, lo, hi, m in (("A", -45, 62, 15), ("B", -13, 35, 10), ("C", 0, 62, 33)):
        rng(p, "mean_vx", "Fig. 8", lo, hi, 1, mms)
        med(p, "mean_vx", "Fig. 8", m, 1, mms)
    gap_note = ("share of impacts in 0-3π/4 and 7π/4-2π (Fig. 5 text: none); ratio noise "
                "(the binomial floor for an observed 0 of 200)")
    out.append(Target("C", "C.phase.gap_fraction", "Fig. 5", "phase", "gap_fraction", "ratio", 0.0,
                      note=gap_note, window=PAPER_PHASE_WINDOW_C))
    fig1 = "one illustrative trajectory of about 5 bounces (Fig. 1): reported, not fitted"
    for p, hmax, step, lo, hi, dstep in (("A", 6, 1, -0.8, 1.6, 0.1), ("B", 1.7, 0.1, -0.1, 1.0, 0.1),
                                         ("C", 0.3, 0.1, 0.1, 0.6, 0.1)):
        out.append(Target(p, f"{p}.height.max5", "Fig. 1", "height", "max", "range", hmax * mm, step * mm,
                          hmax * mm, 5, False, note=fig1))
        rng(p, "distance", "Fig. 1", lo, hi, dstep, mm, n=5, fit=False, note=fig1)
    return tuple(out)


#: Every number the paper's text reports about particles A, B, C, as targets (one place).
PAPER_TARGETS: tuple[Target, ...] = _paper_targets()


def targets_for(particle: str, targets: Sequence[Target] = PAPER_TARGETS) -> list[Target]:
    """The targets of one particle."""
    return [t for t in targets if t.particle == particle]


def check_height_reference(v: Any, where: str = "height_reference") -> str:
    """``v`` if it is one of :data:`HEIGHT_REFERENCES`, else InputError."""
    if not isinstance(v, str) or v not in HEIGHT_REFERENCES:
        raise InputError(f"{where} must be one of {', '.join(HEIGHT_REFERENCES)}, got {v!r}")
    return v
