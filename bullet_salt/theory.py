"""Closed-form analysis of Sections 3.3-3.4: collision-phase law, impulse law, Tables 2-3.

Phase convention (see ``docs/conventions.md``). The event table stores the plate phase
θ = (ωt + φ_plate) mod 2π of Eq. (2), y_s = A_y sin θ: the plate moves up for θ in (-π/2, π/2).
Section 3.3 uses a phase φ for which the plate moves up for π/2 < φ < 3π/2, and Eqs. (13)-(16)
hold only for φ = θ + π (mod 2π), i.e. y_s = -A_y sin φ. Every function here that takes a phase
called ``phi`` uses the paper's φ; :func:`paper_phase` and :func:`plate_phase` convert.

Collision-phase law for a particle arriving at constant downward speed v at a uniformly random
time, r = v / (A_y ω):
- r >= 1, Eq. (13): P(φ) = [1 - cos(φ)/r] / 2π on [0, 2π).
- r < 1, Eq. (14): the same density on [φ0, φ1] and 0 outside. φ1 (Eq. 15, cos(2π - φ1) = r) is
  the grazing phase: the plate, moving down, reaches speed v, and the particle touches it
  tangentially. From there the plate outruns the particle; the particle meets it again at
  φ0 + 2π, where its straight path first re-crosses the plate (Eq. 16), once the plate has
  slowed below v: on the plate's way back up for r < RISING_RECONTACT_RATIO ≈ 0.7246, still
  on its way down (more slowly than v) above. Phases in (φ1, φ0 + 2π) are shadowed: no
  straight path reaches them first. With Eq. (16) the density integrates to exactly 1 over
  [φ0, φ1].
- CDF, r < 1: F(φ) = [φ - φ0 - (sin φ - sin φ0)/r] / 2π on [φ0, φ1]. Eq. (18) as printed
  reads "... - (A_y ω/v) sin φ - sin φ0"; integrating Eq. (14) gives "+ (A_y ω/v) sin φ0"
  (the bracket around sin φ - sin φ0 is missing in the print). F is continuous (F(φ1) = 1
  follows from Eq. 16); the density jumps at φ0 and falls continuously to 0 at φ1.

Scope with the optional scene parameters (:func:`applicability`; docs/assumptions.md).
Eqs. (13)-(18) involve only the plate's normal motion y_s = A_y sin θ and a particle arriving
at constant normal speed v, so they hold unchanged for an elliptical drive (θ is the normal
phase, the one the event table stores), on an inclined plate (only the normal gravity g cos α
shapes the arrival speed, which r = v/(A_y ω) takes as measured) and with Schiller-Naumann drag
(again only through v). What no longer holds: Fig. 7's plate state v_sx = v_sy = -30 mm/s
exists only for the in-phase stroke with A_x = A_y (with φ_x != 0 the two components peak at
different phases); and on an inclined plate a bounce can go backward with a forward rebound
(gravity pulls it downhill in flight), so the backward threshold of Eqs. (11)-(12) no longer
decides the direction of a bounce. Table 2's F_d is the Stokes drag of Eq. (5) as in the paper;
it now also gives the Schiller-Naumann factor at the same Re_p.

The classical throw-conveyor theory the paper departs from (:func:`inelastic_conveyor`,
docs/conveyor_theory.md): a perfectly inelastic, non-slipping, drag-free mass point on a
trough vibrating along β; its take-off phase, flight fraction n and conveying velocity
v / (A ω cos β) for every throw number Γ (closed regimes: rest Γ <= 1, single flight Γ <=
sqrt(1 + π²), period-1 bouncing to sqrt(4 + π²); beyond, its exact orbit).
"""
from __future__ import annotations

import math
from typing import Any, Mapping, NamedTuple

import numpy as np
import pandas as pd

from . import stats
from .errors import InputError, number
from .events import paper_phase, plate_phase  # noqa: F401  (the phase convention, defined once)
from .params import SCHILLER_NAUMANN_MAX_RE, Scene

__all__ = ["AIR_DENSITY", "phase_limits", "phase_pdf", "phase_cdf", "down_fraction_theory",
           "RISING_RECONTACT_RATIO", "rebound_vx", "backward_threshold",
           "impulse_factor_from_threshold", "fig7_analysis", "applicability", "drag_factor",
           "table2_row", "table2_from_events", "table3", "incident_ratio", "SINGLE_FLIGHT_LIMIT",
           "PERIOD_ONE_LIMIT", "REST", "SINGLE_FLIGHT", "LOCKED", "BOUNCING", "IRREGULAR",
           "CONVEYOR_REGIMES", "InelasticConveyor", "CYCLE_RECORD_MAX", "conveyor_flight",
           "inelastic_conveyor", "conveyor_parameters", "inelastic_conveyor_velocity"]

TWO_PI = 2.0 * math.pi
#: Air density used for the particle Reynolds number of Table 2 [kg/m³] (air at about 20 °C).
AIR_DENSITY = 1.2


# --- helpers ---------------------------------------------------------------------------------

def _brentq(*args: Any, **kwargs: Any) -> float:
    """scipy.optimize.brentq, imported on first use (scipy costs 0.3 s to import, and most
    users of this module never need it)."""
    # lazy: importing theory loads no scipy (tests/test_layout.py)
    from scipy.optimize import brentq
    return brentq(*args, **kwargs)


def _rising_recontact_ratio() -> float:
    """Ratio r at which φ0 = π/2 (Eq. 16 with φ0 = π/2): 1 + sqrt(1 - r²) = r (π/2 + arccos r).

    Bisection on [0.1, 0.99] (the left side minus the right falls strictly there) down to
    adjacent floats, so importing this module needs no scipy."""
    def f(r: float) -> float:
        return 1.0 + math.sqrt(1.0 - r * r) - r * (math.pi / 2 + math.acos(r))
    lo, hi = 0.1, 0.99
    while True:
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            return lo if abs(f(lo)) <= abs(f(hi)) else hi
        lo, hi = (mid, hi) if f(mid) > 0.0 else (lo, mid)


# --- collision-phase law, Eqs. (13)-(18) -------------------------------------------------------

def _check_ratio(ratio: float) -> float:
    r = float(ratio)
    if not (r > 0.0) or math.isnan(r):
        raise InputError(f"ratio = |v_py1|/(A_y ω) must be > 0, got {ratio!r}")
    return r


def phase_limits(ratio: float) -> tuple[float, float]:
    """Allowed paper-phase range (φ0, φ1) [rad] of Eqs. (15)-(16); (0, 2π) for ratio >= 1.

    φ1 = 2π - arccos(r) solves Eq. (15); φ0 is the root of Eq. (16),
    sin φ0 + sin(2π - φ1) = (φ0 + 2π - φ1) r, on (2π - φ1, φ1) (unique there: the left side
    minus the right decreases strictly and changes sign), found with brentq.
    """
    r = _check_ratio(ratio)
    if r >= 1.0:
        return 0.0, TWO_PI
    s = math.acos(r)                      # 2π - φ1
    phi1 = TWO_PI - s

    def g(p: float) -> float:
        return math.sin(p) + math.sin(s) - r * (p + s)

    lo, hi = s, phi1
    if g(lo) <= 0.0:                      # r -> 1 (s < ~1e-5): g(s) = 2(sin s - s cos s) underflows
        return s, phi1
    phi0 = _brentq(g, lo, hi, xtol=1e-14, rtol=4 * np.finfo(float).eps)
    return float(phi0), float(phi1)


def phase_pdf(phi: Any, ratio: float) -> np.ndarray:
    """Collision-phase density P(φ) [1/rad] of Eqs. (13)-(14) at paper phase φ (taken mod 2π)."""
    r = _check_ratio(ratio)
    p = np.mod(np.asarray(phi, dtype=float), TWO_PI)
    dens = (1.0 - np.cos(p) / r) / TWO_PI
    if r >= 1.0:
        return dens
    phi0, phi1 = phase_limits(r)
    return np.where((p >= phi0) & (p <= phi1), np.maximum(dens, 0.0), 0.0)


def phase_cdf(phi: Any, ratio: float) -> np.ndarray:
    """Collision-phase CDF F(φ) of Eqs. (17)-(18) (corrected) for φ in [0, 2π]; clipped outside."""
    r = _check_ratio(ratio)
    p = np.clip(np.asarray(phi, dtype=float), 0.0, TWO_PI)
    if r >= 1.0:
        return (p - np.sin(p) / r) / TWO_PI
    phi0, phi1 = phase_limits(r)
    q = np.clip(p, phi0, phi1)
    f = (q - phi0 - (np.sin(q) - math.sin(phi0)) / r) / TWO_PI
    return np.clip(f, 0.0, 1.0)


def down_fraction_theory(ratio: float) -> float:
    """Share of collisions with the plate moving down implied by Eqs. (13)-(14).

    The plate moves down for paper phase φ in (0, π/2) ∪ (3π/2, 2π).
    """
    f = phase_cdf
    return float(f(math.pi / 2, ratio) + 1.0 - f(1.5 * math.pi, ratio))


#: Below this ratio the first contact after the shadow (φ0) happens while the plate rises.
RISING_RECONTACT_RATIO = _rising_recontact_ratio()


# --- impulse analysis, Eqs. (11)-(12) and Fig. 7 ---------------------------------------------

def rebound_vx(vx1: Any, vsx: float, vsy: float, vy1: float, e: float, mu: float) -> np.ndarray:
    """Rebound v_px2 [m/s] from Eqs. (11.1)-(11.3) with the no-reversal cap of Eq. (12).

    vx1: incident tangential velocity(ies); vsx, vsy: plate velocity; vy1 < vsy: incident
    normal velocity (negative when falling); e, μ: restitution and friction.
    """
    vx1 = np.asarray(vx1, dtype=float)
    dv = mu * (1.0 + e) * (vsy - vy1)       # μ J_y / m
    fwd = np.maximum(vx1 - dv, vsx)         # slip u > 0: Eq. (11.1), capped at v_sx
    bwd = np.minimum(vx1 + dv, vsx)         # slip u < 0: Eq. (11.3), capped at v_sx
    return np.where(vx1 > vsx, fwd, np.where(vx1 < vsx, bwd, vx1))


def backward_threshold(vsx: float, vsy: float, vy1: float, e: float, mu: float) -> float:
    """Incident v_px1 [m/s] below which the rebound is backward (v_px2 < 0).

    With Δ = μ(1+e)(v_sy - v_py1): for v_sx < 0 the rebound is backward iff v_px1 < Δ
    (Eq. 11.1 above v_sx, and any v_px1 < v_sx stays below v_sx < 0); for v_sx >= 0 it is
    backward iff v_px1 < -Δ (Eq. 11.3; above v_sx the cap keeps v_px2 >= v_sx >= 0).
    """
    dv = mu * (1.0 + e) * (vsy - vy1)
    return float(dv if vsx < 0.0 else -dv)


def impulse_factor_from_threshold(threshold: float, vsx: float, vsy: float, vy1: float) -> float:
    """μ(1+e) implied by a backward threshold (inverse of :func:`backward_threshold`)."""
    dv = threshold if vsx < 0.0 else -threshold
    return float(dv / (vsy - vy1))


def fig7_analysis(particles: Mapping[str, tuple[float, float, float]], vsx: float = -0.03,
                  vsy: float = -0.03, vx1: Any = None) -> dict[str, Any]:
    """Fig. 7: v_px2(v_px1) and the backward threshold for each particle.

    ``particles`` maps a name to (e, μ, v_py1) with v_py1 [m/s] signed (negative = falling);
    the paper uses v_sx = v_sy = -30 mm/s and the median incident speeds of Fig. 4.
    Returns plain data: {"vsx", "vsy", "vx1": list, "particles": {name: {"e", "mu", "vy1",
    "threshold", "vx2": list}}}.
    """
    vx1 = np.linspace(-0.03, 0.06, 181) if vx1 is None else np.asarray(vx1, dtype=float)
    out: dict[str, Any] = {"vsx": vsx, "vsy": vsy, "vx1": vx1.tolist(), "particles": {}}
    for name, (e, mu, vy1) in particles.items():
        out["particles"][name] = {
            "e": float(e), "mu": float(mu), "vy1": float(vy1),
            "threshold": backward_threshold(vsx, vsy, vy1, e, mu),
            "vx2": rebound_vx(vx1, vsx, vsy, vy1, e, mu).tolist(),
        }
    return out


# --- scope ------------------------------------------------------------------------------------

def applicability(scene: Scene) -> dict[str, dict[str, Any]]:
    """Which results of this module hold for ``scene`` (module docstring, "Scope"): one entry
    per result with ``holds`` (bool) and ``why``. Keys: ``collision_phase_law`` (Eqs. 13-18),
    ``impulse_law`` (Eqs. 6, 10-12 at any plate state), ``fig7_plate_state`` (v_sx = v_sy is a
    state of this plate), ``backward_from_rebound`` (a bounce is backward iff v_px2 < 0),
    ``stokes_drag`` (Eq. 5, the Table 2 F_d, is the scene's drag law)."""
    p = scene.plate
    tilt, phx = p.inclination != 0.0, p.phase_x != 0.0
    sn = scene.drag and scene.fluid.nonlinear
    return {
        "collision_phase_law": {
            "holds": True,
            "why": "Eqs. 13-18 involve only the normal motion y_s = A_y sin θ and the arrival speed"
                   + ("; φ_x moves only the tangential motion" if phx else "")
                   + ("; only g cos α enters the arrival speed" if tilt else "")
                   + ("; the drag law enters only through the arrival speed" if sn else "")},
        "impulse_law": {"holds": True,
                        "why": "Eqs. 6, 10-12 are the model's impact law at the plate state "
                               "(v_sx = A_x ω cos(θ + φ_x), v_sy = A_y ω cos θ)"},
        "fig7_plate_state": {
            "holds": (not phx) and p.ax == p.ay,
            "why": ("v_sx = v_sy at every phase (in-phase stroke, A_x = A_y)" if (not phx) and p.ax == p.ay
                    else "v_sx = v_sy = -30 mm/s is not a state of this plate (φ_x != 0 or A_x != A_y): "
                         "Fig. 7's thresholds describe a different plate")},
        "backward_from_rebound": {
            "holds": not tilt,
            "why": ("drag never reverses v_x in flight" if not tilt else
                    "on an inclined plate gravity pulls the particle downhill in flight: a bounce "
                    "can go backward with v_px2 > 0")},
        "stokes_drag": {
            "holds": not sn,
            "why": ("the scene's drag is Stokes' (Eq. 5)" if not sn else
                    "the scene's drag is Schiller-Naumann, f(Re) = 1 + 0.15 Re^0.687 times Eq. 5")},
    }


def drag_factor(reynolds: float) -> float:
    """Schiller-Naumann factor 1 + 0.15 Re^0.687 (nan beyond its range, Re > 800)."""
    re = abs(float(reynolds))
    return 1.0 + 0.15 * re ** 0.687 if re <= SCHILLER_NAUMANN_MAX_RE else math.nan


# --- Tables 2 and 3 ---------------------------------------------------------------------------

def table2_row(scene: Scene, speed: float, air_density: float | None = None) -> dict[str, float]:
    """Table 2 at particle speed v [m/s]: Re_p = ρ_air D v/η, F_d = 3πηDv [N], F_g = m g [N], F_d/F_g.

    F_d is the Stokes drag of Eq. (5) whatever Re_p is (as in the paper); ``scene.drag`` is
    ignored here because the table quantifies what drag would be. ``air_density`` ρ_air
    [kg/m³] (default: the scene's ``fluid.density``, 1.2 for air). ``sn_factor``: the
    Schiller-Naumann factor at that Re_p (:func:`drag_factor`), how much larger the drag is
    beyond Stokes.
    """
    p, eta = scene.particle, scene.fluid.viscosity
    rho = scene.fluid.density if air_density is None else air_density
    v = abs(float(speed))
    fd = 3.0 * math.pi * eta * p.diameter * v
    fg = p.mass * scene.gravity
    re = rho * p.diameter * v / eta
    return {"speed": v, "reynolds": re, "drag_force": fd,
            "gravity_force": fg, "ratio": fd / fg, "air_density": float(rho),
            "sn_factor": drag_factor(re) if math.isfinite(re) else math.nan}


def table2_from_events(scene: Scene, df: pd.DataFrame, resolution: Any = None,
                       air_density: float | None = None, definition: str = "flight"
                       ) -> dict[str, dict[str, float]]:
    """Table 2 at the median incident speed |v_py1| of an event table, resolved and all impacts.

    ``table2_row`` at the median of |vy_in| over resolved impacts (``"resolved"``) and over every
    impact (``"all"``). (The impacts are the same under both bounce ``definition`` values.)
    """
    res = stats.Resolution() if resolution is None else resolution
    out = {}
    for key, resolved in (("resolved", True), ("all", False)):
        v = np.abs(stats.quantity_values(df, res, resolved, definition)["incident_vy"])
        out[key] = table2_row(scene, float(np.median(v)) if len(v) else math.nan, air_density)
    return out


def table3(df: pd.DataFrame, resolution: Any = None, definition: str = "flight") -> dict[str, dict[str, float]]:
    """Table 3: N_down/N_total (collisions) and N_back/N_total (bounces), resolved and all,
    under the bounce ``definition`` (:data:`bullet_salt.stats.DEFINITIONS`)."""
    res = stats.Resolution() if resolution is None else resolution
    return {key: stats.ratios(df, res, resolved, definition)
            for key, resolved in (("resolved", True), ("all", False))}


def incident_ratio(speed: float, scene: Scene) -> float:
    """r = |v_py1| / (A_y ω) for a Scene."""
    return abs(float(speed)) / (scene.plate.ay * scene.plate.omega)


# --- the classical throw conveyor: perfectly inelastic, non-slipping mass point ---------------
#
# docs/conveyor_theory.md derives everything below. Trough inclined at α (+x uphill for α > 0),
# stroke along β from the trough surface: x_s = A cos β sin θ, y_s = A sin β sin θ, θ = ωt.
# Γ = A ω² sin β / (g cos α). The particle rides the trough (no slip, no bounce) while the
# normal force N/m = g cos α - A ω² sin β sin θ is positive, takes off where it vanishes,
# sin θ0 = 1/Γ (cos θ0 > 0), flies without drag and lands perfectly inelastically (e = 0,
# slip stopped: μ = ∞). A landing where N < 0 (sin θ > 1/Γ) throws it again at once with the
# trough's velocity. The flight from launch phase ψ lasts τ (in radians of drive phase), the
# first positive root of the gap
#     h(τ) = sin ψ + τ cos ψ - τ²/(2Γ) - sin(ψ + τ)        (in units of A sin β),
# and moves the particle relative to the trough by A cos β τ²/(2Γ) (1 - tan α tan β).

#: Γ at which the single flight lasts exactly one drive period (n = 1): Γ² = 1 + π².
SINGLE_FLIGHT_LIMIT = math.sqrt(1.0 + math.pi ** 2)
#: Γ up to which the period-1 bouncing orbit (n = 1 exactly, landing at N < 0 and thrown again
#: at cos ψ* = π/Γ) is stable: its multiplier 1 - sqrt(Γ² - π²) reaches -1 at Γ² = 4 + π².
PERIOD_ONE_LIMIT = math.sqrt(4.0 + math.pi ** 2)

#: regimes of :func:`inelastic_conveyor` (named status constants)
REST, SINGLE_FLIGHT, LOCKED, BOUNCING, IRREGULAR = ("rest", "single_flight", "locked", "bouncing",
                                                   "irregular")
CONVEYOR_REGIMES = (REST, SINGLE_FLIGHT, LOCKED, BOUNCING, IRREGULAR)


class InelasticConveyor(NamedTuple):
    """The classical conveyor theory's answer at one throw number (:func:`inelastic_conveyor`).

    Phases are plate phases θ of the event table's convention (y_s = A sin β sin θ), in
    [0, 2π). ``flight_fraction`` n is the mean flight time per flight in drive periods;
    ``velocity_ratio`` v / (A ω cos β), the mean conveying velocity in the horizontal-trough
    form (on an inclined trough it includes the factor 1 - tan α tan β). ``cycle_periods`` and
    ``flights_per_cycle``: drive periods and flights of the attractor's cycle (0 periods for an
    irregular orbit, whose means are over ``flights_averaged`` flights). ``contact_fraction``:
    share of the time the particle rides the trough. ``takeoff_phases``, ``flight_fractions``:
    each flight of the cycle (the first ``CYCLE_RECORD_MAX`` flights for a long cycle).
    """
    throw_number: float
    regime: str
    takeoff_phase: float
    landing_phase: float
    flight_fraction: float
    velocity_ratio: float
    cycle_periods: int
    flights_per_cycle: int
    contact_fraction: float
    vibration_angle: float
    inclination: float
    flights_averaged: int
    takeoff_phases: tuple
    flight_fractions: tuple


#: flights of a cycle kept in :attr:`InelasticConveyor.takeoff_phases`
CYCLE_RECORD_MAX = 64


def _gap(psi: float, tau: float, gamma: float) -> float:
    return math.sin(psi) + tau * math.cos(psi) - 0.5 * tau * tau / gamma - math.sin(psi + tau)


def _gap_slope(psi: float, tau: float, gamma: float) -> float:
    return math.cos(psi) - tau / gamma - math.cos(psi + tau)


def conveyor_flight(launch_phase: float, throw_number: float) -> float:
    """Flight duration τ [rad of drive phase] of the inelastic conveyor's particle thrown at
    plate phase ψ = ``launch_phase`` with the trough's velocity (drag-free, Γ = ``throw_number``).

    τ is the first positive root of h(τ) = sin ψ + τ cos ψ - τ²/(2Γ) - sin(ψ + τ). The launch
    needs N <= 0, i.e. sin ψ >= 1/Γ with ψ in [θ0, π - θ0]; then h > 0 until N returns to zero
    at ψ + τ = π - θ0 (h'' = sin(ψ + τ) - 1/Γ >= 0 there), so the search starts there and
    steps safely: with |h''| <= M = 1 + 1/Γ the next root lies beyond the positive root of
    h + h' s - M s²/2, never skipped. Converges to the root to ~1e-15 rad.
    """
    g = float(throw_number)
    if not g > 1.0:
        raise InputError(f"throw_number Γ must be > 1 for a flight, got {throw_number!r}")
    psi = float(launch_phase) % TWO_PI
    th0 = math.asin(1.0 / g)
    if not (th0 - 1e-12 <= psi <= math.pi - th0 + 1e-12):
        raise InputError(f"launch_phase = {launch_phase!r} rad: the particle leaves the trough only "
                         f"where N <= 0, θ in [{th0:.6g}, {math.pi - th0:.6g}]")
    tau = max(math.pi - th0 - psi, 0.0)
    if _gap(psi, tau, g) <= 0.0:          # launched at the end of the N < 0 window: creep out
        tau = max(tau, 1e-6)
        while _gap(psi, tau, g) <= 0.0 and tau < 1.0:
            tau *= 2.0
    m = 1.0 + 1.0 / g
    for _ in range(100000):
        h = _gap(psi, tau, g)
        if h <= 0.0:
            break
        s = _gap_slope(psi, tau, g)
        step = (s + math.sqrt(s * s + 2.0 * m * h)) / m
        if step <= 4e-16 * (1.0 + tau):
            break
        tau += step
    return tau


def _conveyor_orbit(gamma: float, max_flights: int, average_flights: int):
    """The orbit from the take-off at θ0: (kind, flights, ride) where flights are
    (launch phase, τ) and ride the total riding phase of the cycle [rad]."""
    th0 = math.asin(1.0 / gamma)
    s0 = 1.0 / gamma
    psi = th0
    flights: list[tuple[float, float]] = []
    for _ in range(max_flights):
        tau = conveyor_flight(psi, gamma)
        flights.append((psi, tau))
        land = (psi + tau) % TWO_PI
        if math.sin(land) <= s0:          # N >= 0: the particle rides until the next θ0
            return LOCKED, flights, (th0 - land) % TWO_PI
        psi = land                        # N < 0: thrown again at once
    # no ride: the relaunch map's attractor; look for a cycle in the last flights
    phases = [p for p, _ in flights]
    tail = phases[-average_flights:]
    for period in range(1, min(len(tail) // 4, 256) + 1):
        if all(abs(math.remainder(tail[-1 - j] - tail[-1 - j - period], TWO_PI)) < 1e-9
               for j in range(3 * period)):
            return BOUNCING, flights[-period:], 0.0
    return IRREGULAR, flights[-average_flights:], 0.0


def inelastic_conveyor(throw_number: float, vibration_angle: float = math.pi / 4,
                       inclination: float = 0.0, max_flights: int = 4000,
                       average_flights: int = 2000) -> InelasticConveyor:
    """The classical throw-conveyor theory (Böttcher; VDI 2333; Sloot & Kruyt 1996) for a
    perfectly inelastic (e = 0), non-slipping (μ = ∞), drag-free mass point.

    Parameters
    ----------
    throw_number : float
        Γ = A ω² sin β / (g cos α) (the scene's A_y ω² / (g cos α)).
    vibration_angle : float
        β [rad], stroke direction from the trough surface, in (0, π/2]; enters only
        the inclined trough's factor 1 - tan α tan β.
    inclination : float
        α [rad], trough inclination, conveying direction uphill for α > 0.
    max_flights, average_flights : int
        Flights followed from the first take-off before the orbit counts as a pure bouncing
        (no-ride) attractor, and flights a cycle is sought in / an irregular orbit averaged over.

    Returns
    -------
    InelasticConveyor
        Regimes (docs/conveyor_theory.md): Γ <= 1 ``rest`` (n = 0, v = 0); 1 < Γ <=
        :data:`SINGLE_FLIGHT_LIMIT` (3.297) ``single_flight``: take-off at sin θ0 = 1/Γ, one
        flight of n < 1 per period, v/(Aω cos β) = π n²/Γ (1 - tan α tan β); beyond, the
        orbit from θ0 followed exactly: ``locked`` (a ride ends every cycle: exactly periodic),
        ``bouncing`` (landings all at N < 0, a cycle of relaunches; for Γ up to
        :data:`PERIOD_ONE_LIMIT` the period-1 orbit n = 1, v/(Aω cos β) = π/Γ), or
        ``irregular`` (means over ``average_flights`` flights).
    """
    g = number("throw_number Γ", throw_number, 0.0, 1e6)
    beta = number("vibration_angle β [rad]", vibration_angle, 0.0, math.pi / 2, lo_open=True)
    alpha = number("inclination α [rad]", inclination, -math.pi / 2, math.pi / 2,
                          lo_open=True, hi_open=True)
    factor = 1.0 - math.tan(alpha) * math.tan(beta) if beta < math.pi / 2 else math.nan
    if g <= 1.0:
        return InelasticConveyor(g, REST, math.nan, math.nan, 0.0, 0.0, 1, 0, 1.0, beta, alpha, 0,
                                 (), ())
    kind, flights, ride = _conveyor_orbit(g, int(max_flights), int(average_flights))
    taus = [t for _, t in flights]
    total = sum(taus) + ride
    periods = round(total / TWO_PI) if kind != IRREGULAR else 0
    if kind != IRREGULAR:
        total = TWO_PI * periods          # exact: the cycle returns to its launch phase
    ratio = sum(t * t for t in taus) / (2.0 * g * total) * factor if beta < math.pi / 2 else math.nan
    if kind == LOCKED and len(flights) == 1 and periods == 1:
        kind = SINGLE_FLIGHT
    flights_kept = flights[:CYCLE_RECORD_MAX]
    psi0, tau0 = flights[0]
    return InelasticConveyor(
        throw_number=g, regime=kind, takeoff_phase=psi0 % TWO_PI,
        landing_phase=(psi0 + tau0) % TWO_PI,
        flight_fraction=sum(taus) / len(taus) / TWO_PI, velocity_ratio=ratio,
        cycle_periods=int(periods), flights_per_cycle=len(flights) if kind != IRREGULAR else 0,
        contact_fraction=ride / total, vibration_angle=beta, inclination=alpha,
        flights_averaged=len(flights),
        takeoff_phases=tuple(p % TWO_PI for p, _ in flights_kept),
        flight_fractions=tuple(t / TWO_PI for _, t in flights_kept))


def conveyor_parameters(scene: Scene) -> dict[str, float]:
    """The classical theory's parameters of a scene's trough: A = hypot(A_x, A_y) [m],
    β = atan2(A_y, A_x) [rad], α = the plate's inclination [rad], Γ = A ω² sin β / (g cos α)
    (= A_y ω² / (g cos α)), ω [rad/s] and the velocity scale A ω cos β (= A_x ω) [m/s].

    Needs the straight stroke (``phase_x`` = 0): an elliptical drive is not the theory's
    trough (InputError)."""
    p = scene.plate
    if p.phase_x != 0.0:
        raise InputError(f"the classical conveyor theory needs a straight stroke (plate.phase_x = 0), "
                         f"got phase_x = {p.phase_x!r} rad")
    amp = math.hypot(p.ax, p.ay)
    beta = math.atan2(p.ay, p.ax)
    w = p.omega
    gamma = p.ay * w * w / (scene.gravity * math.cos(p.inclination))
    return {"amplitude": amp, "vibration_angle": beta, "inclination": p.inclination,
            "throw_number": gamma, "omega": w, "speed_scale": p.ax * w}


def inelastic_conveyor_velocity(scene: Scene, **kwargs: Any) -> float:
    """The classical theory's mean conveying velocity [m/s] on the scene's trough (its
    :func:`inelastic_conveyor` velocity ratio times A ω cos β; the particle's own e, μ and the
    drag are what the theory leaves out). ``kwargs`` go to :func:`inelastic_conveyor`."""
    c = conveyor_parameters(scene)
    if c["vibration_angle"] == 0.5 * math.pi or c["throw_number"] <= 1.0:
        return 0.0                  # a normal stroke (or no throw) carries nothing on a level trough
    r = inelastic_conveyor(c["throw_number"], c["vibration_angle"], c["inclination"], **kwargs)
    return r.velocity_ratio * c["speed_scale"]
