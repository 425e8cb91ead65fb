"""Single-impact fidelity harness: a backend's rebound against the exact impact law.

A case is a plate phase θ at impact, a relative normal approach speed w = v_sy - v_y1 > 0 and a
tangential slip class. The particle is started a few time steps before the impact on the exact
flight run backwards from the chosen incident velocity (so integration drift of a long flight
does not mix into the impact error), passed to :func:`bullet_salt.simulate` as
``initial_state``, and the first event is compared with Eqs. (6), (11), (12) evaluated at the
true impact instant. Errors of velocities are reported in units of the plate speed amplitude Aω.

Scenes with an inclined plate, an elliptical drive or Schiller-Naumann drag work too: the
incoming flight is the scene's (:class:`bullet_salt.nonlinear_flight.FlightLaw`) and v_sx =
ax ω cos(θ + φ_x).

Slip classes (u = v_x1 - v_sx, Δ = μ (1 + e) w is the largest slip friction can remove):
"forward" u = +3Δ (slides forward throughout), "backward" u = -3Δ, "cap" u = +Δ/2 (the slip is
stopped: v_x2 = v_sx, the no-reversal cap of Eq. 12).

Rotating sphere (``inertia_factor`` c finite, I = c m r², Q = 1/c; docs/rotation.md): the case
also has an incident spin (``spin`` = ω r / (Aω)), the slip is u = v_x1 - ω r - v_sx and each
class's u is scaled by (1 + Q), because friction moves u (1 + Q) times as fast as v_x (so
"forward"/"backward" still slide and "cap" still sticks); the exact rebound is
:func:`bullet_salt.physics.impact_law_spin` and the spin error is reported as
Δ(ω r)/(Aω).
"""
from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np
import pandas as pd

from ..backends import get as get_backend
from ..nonlinear_flight import FlightLaw
from ..params import Scene
from ..physics import impact_law, impact_law_spin, rotation_rates
from ..simulate import simulate

__all__ = ["SLIPS", "NORMAL_SPEEDS", "impact_case", "start_before", "single_impact", "case_phases",
           "impact_errors", "summarize", "drop_drift", "first_impacts", "clears_plate_backwards",
           "settled_starts", "reachable_start", "first_impact_vs_reference", "reachable_impact_errors"]

SLIPS = {"forward": 3.0, "backward": -3.0, "cap": 0.5}
#: default relative normal approach speeds, in units of Aω
NORMAL_SPEEDS = (0.3, 1.0, 3.0)


def impact_case(scene: Scene, phase: float, normal_speed: float, slip: str,
                cycles: int = 10, inertia_factor: float = math.inf, spin: float = 0.0
                ) -> dict[str, float]:
    """Incident state of one case: impact time t_c [s] (plate phase ``phase`` after ``cycles``
    periods), position and incident velocity, plate velocity and the exact rebound; with a
    finite ``inertia_factor`` also the incident and exact rebound spin ``spin1``, ``spin2``
    [rad/s] (``spin`` = incident ω r / (Aω)) and the spin decay rate ``kr`` [1/s]."""
    p, q = scene.plate, scene.particle
    aw = p.speed_amplitude
    th = phase % (2 * math.pi)
    tc = (th - p.phase) / p.omega
    tc += cycles * p.period if tc >= 0 else (cycles + 1) * p.period
    vsx, vsy = p.ax * p.omega * math.cos(th + p.phase_x), p.ay * p.omega * math.cos(th)
    vy1 = vsy - normal_speed * aw
    dv = q.friction * (1.0 + q.restitution) * (vsy - vy1)
    out = {"t_c": tc, "x": 0.0, "y": p.ay * math.sin(th), "vy1": vy1, "vsx": vsx, "vsy": vsy}
    if math.isinf(inertia_factor):
        vx1 = vsx + SLIPS[slip] * dv
        vx2, vy2 = impact_law(vx1, vy1, vsx, vsy, q.restitution, q.friction)
        return {**out, "vx1": vx1, "vx2": float(vx2), "vy2": float(vy2)}
    qq, kr, _ = rotation_rates(scene, inertia_factor)
    r = 0.5 * q.diameter
    wr1 = spin * aw
    vx1 = vsx + wr1 + SLIPS[slip] * dv * (1.0 + qq)
    vx2, vy2, wr2 = impact_law_spin(vx1, vy1, wr1, vsx, vsy, q.restitution, q.friction, qq)
    return {**out, "vx1": vx1, "vx2": float(vx2), "vy2": float(vy2), "spin1": wr1 / r,
            "spin2": float(wr2) / r, "kr": kr}


def start_before(scene: Scene, case: dict[str, float], lead: float) -> dict[str, list[float]]:
    """``initial_state`` a time ``lead`` [s] before the impact, on the exact incoming flight."""
    x, y, vx, vy = FlightLaw.of_scene(scene).state(-lead, case["x"], case["y"], case["vx1"], case["vy1"])
    out = {"t": [case["t_c"] - lead], "x": [x], "y": [y], "vx": [vx], "vy": [vy]}
    if "spin1" in case:
        out["spin"] = [case["spin1"] * math.exp(case["kr"] * lead)]   # exact spin decay
    return out


def single_impact(scene: Scene, phase: float, normal_speed: float, slip: str,
                  backend: str = "bullet", dt: float = 1e-5, lead_steps: float = 3.37,
                  inertia_factor: float = math.inf, spin: float = 0.0,
                  **options: Any) -> dict[str, Any]:
    """Run one case and return its errors (velocities / Aω, impact time in s and in steps);
    a finite ``inertia_factor`` runs the rotating sphere (incident ``spin`` = ω r/(Aω)) and
    adds the spin errors ``dspin``, ``dspin_in`` = Δ(ω r)/(Aω)."""
    case = impact_case(scene, phase, normal_speed, slip, inertia_factor=inertia_factor, spin=spin)
    start = start_before(scene, case, lead_steps * dt)
    if get_backend(backend).capabilities.time_step:
        options = {"dt": dt, **options}
    rotating = "spin1" in case
    if rotating:
        options = {**options, "rotation": True, "inertia_factor": inertia_factor}
    df = simulate(scene, backend=backend, n_bounces=1, initial_state=start, **options)
    aw = scene.plate.speed_amplitude
    if len(df) == 0 or df["kind"].iloc[0] != "impact":
        raise RuntimeError(f"no impact recorded for phase={phase}, w={normal_speed}, slip={slip}")
    r = df.iloc[0]
    out = {"phase": phase % (2 * math.pi), "normal_speed": normal_speed, "slip": slip,
           "dvx": (r.vx_out - case["vx2"]) / aw, "dvy": (r.vy_out - case["vy2"]) / aw,
           "dvx_in": (r.vx_in - case["vx1"]) / aw, "dvy_in": (r.vy_in - case["vy1"]) / aw,
           "dt_impact": r.t - case["t_c"], "dt_impact_steps": (r.t - case["t_c"]) / dt,
           "contact": bool(r.contact)}
    if rotating:
        rad = 0.5 * scene.particle.diameter
        out.update(spin=spin, dspin=(r.spin_out - case["spin2"]) * rad / aw,
                   dspin_in=(r.spin_in - case["spin1"]) * rad / aw)
    return out


def case_phases(n_phases: int) -> list[float]:
    """Impact phases of the grid: 2π(j + 1/4)/n_phases, so no case sits on a turning point."""
    return [2 * math.pi * (j + 0.25) / n_phases for j in range(n_phases)]


def impact_errors(scene: Scene, backend: str = "bullet", dt: float = 1e-5, n_phases: int = 12,
                  normal_speeds: Iterable[float] = NORMAL_SPEEDS,
                  slips: Iterable[str] = tuple(SLIPS), spins: Iterable[float] = (0.0,),
                  **options: Any) -> pd.DataFrame:
    """The grid of cases (phases 2πj/n_phases + π/(2 n_phases), so no case sits on a turning
    point) as one row per case; ``spins`` (ω r/(Aω)) only with a finite ``inertia_factor``."""
    rows = []
    for phase in case_phases(n_phases):
        for w in normal_speeds:
            for s in slips:
                for sp in spins:
                    extra = {"spin": sp} if sp else {}
                    rows.append(single_impact(scene, phase, w, s, backend=backend, dt=dt,
                                              **options, **extra))
    return pd.DataFrame(rows)


def summarize(errors: pd.DataFrame) -> dict[str, float]:
    """Median and max of |Δvx|/Aω, |Δvy|/Aω, |impact time error| [s] (and |Δ(ω r)|/Aω if
    the cases carry it)."""
    out = {}
    for col in ("dvx", "dvy", "dt_impact") + (("dspin",) if "dspin" in errors else ()):
        a = errors[col].abs().to_numpy()
        out[f"median_{col}"] = float(np.median(a))
        out[f"max_{col}"] = float(a.max())
    out["n_cases"] = int(len(errors))
    return out


def drop_drift(scene: Scene, height: float = 1e-3, dt: float = 1e-5, backend: str = "bullet",
               **options: Any) -> dict[str, float]:
    """Free-flight drift of a time-stepping ``backend`` (default PyBullet): drop from rest
    ``height`` [m] onto a still plate; errors of the fall time [s] and of the impact speed
    (relative) against the exact flight."""
    still = scene.replace(**{"plate.ax": 0.0, "plate.ay": 0.0})
    law = FlightLaw.of_scene(still)
    # exact fall time: y(s) = height + flight = 0, Newton on the monotone fall
    s = math.sqrt(2 * height / scene.gravity)
    for _ in range(100):
        _, y, _, v = law.state(s, 0.0, height, 0.0, 0.0)
        ds = -y / v
        s += ds
        if abs(ds) < 1e-15 * s:
            break
    v_exact = law.state(s, 0.0, height, 0.0, 0.0)[3]
    df = simulate(still, backend=backend, n_bounces=1, dt=dt,
                  initial_state={"t": [0.0], "x": [0.0], "y": [height], "vx": [0.0], "vy": [0.0]},
                  **options)
    r = df.iloc[0]
    return {"fall_time_s": s, "fall_time_error_s": float(r.t - s),
            "impact_speed_m_s": -v_exact, "impact_speed_rel_error": float((r.vy_in - v_exact) / -v_exact)}


def first_impacts(scene: Scene, n: int = 3, dt: float = 1e-5, drop: float = 0.5e-3,
                  t0: float = 1.23e-3, backend: str = "bullet", **options: Any) -> pd.DataFrame:
    """A time-stepping ``backend`` (default PyBullet) against the exact reference over the first
    ``n`` impacts of one trajectory (dropped from rest ``drop`` above the top of the stroke at
    t0): time errors [s and steps] and rebound errors / Aω."""
    st = {"t": [t0], "x": [0.0], "y": [scene.plate.ay + drop], "vx": [0.0], "vy": [0.0]}
    b = simulate(scene, backend=backend, n_bounces=n, initial_state=st, dt=dt, **options)
    r = simulate(scene, backend="reference", n_bounces=n, initial_state=st)
    aw = scene.plate.speed_amplitude
    m = min(len(b), len(r))
    return pd.DataFrame({
        "impact": np.arange(m),
        "t_ref": r["t"].to_numpy()[:m],
        "dt_impact": (b["t"].to_numpy() - r["t"].to_numpy())[:m] if m else [],
        "dt_impact_steps": ((b["t"].to_numpy()[:m] - r["t"].to_numpy()[:m]) / dt),
        "dvx_out": (b["vx_out"].to_numpy()[:m] - r["vx_out"].to_numpy()[:m]) / aw,
        "dvy_out": (b["vy_out"].to_numpy()[:m] - r["vy_out"].to_numpy()[:m]) / aw,
        "kind_match": b["kind"].to_numpy()[:m] == r["kind"].to_numpy()[:m],
    })


# --- starts on the attractor -------------------------------------------------------------------

def clears_plate_backwards(scene: Scene, t: float, y: float, vy: float, span: float = 1.2e-4,
                           vx: float = 0.0) -> bool:
    """True if the exact flight from (t, y, vy) [s, m, m/s] (and vx, which a nonlinear drag
    couples in) run back by ``span`` [s] stays above the plate (so fixed stepping can move the
    start back to its grid point)."""
    p = scene.plate
    law = FlightLaw.of_scene(scene)
    for j in range(1, 25):
        s = -span * j / 24
        yy = law.state(s, 0.0, y, vx, vy)[1]
        if yy <= p.ay * math.sin(p.omega * (t + s) + p.phase) + 1e-9:
            return False
    return True


def settled_starts(scene: Scene, n: int, settle: float, seed: int, **options: Any) -> pd.DataFrame:
    """``n`` reference states at t = ``settle`` [s] of particles dropped at random (``seed``;
    ``options`` go to the reference, e.g. rotation, which adds a ``spin`` column): only
    particles in flight whose exact flight back 1.2e-4 s clears the plate are kept
    (:func:`clears_plate_backwards`), so that PyBullet can start there on its time grid."""
    m = 2 * n + 8
    df = simulate(scene, backend="reference", n_particles=m, seed=seed, t_end=settle,
                  n_bounces=int(3000 * settle) + 100, skip=0, **options)
    rows = [f for f in df.attrs["final_state"]
            if not f["in_contact"] and clears_plate_backwards(scene, f["t"], f["y"], f["vy"], vx=f["vx"])]
    if len(rows) < n:
        raise RuntimeError(f"only {len(rows)} of {m} settled particles are usable starts")
    cols = ["t", "x", "y", "vx", "vy"] + (["spin"] if options.get("rotation") else [])
    return pd.DataFrame(rows[:n])[cols].reset_index(drop=True)


# --- first impact against the exact reference from a reachable start (any dt/τ; issue 11) ------

def reachable_start(scene: Scene, case: dict[str, float], lead: float, dt: float,
                    speed_cap: float) -> dict[str, list[float]] | None:
    """``initial_state`` about ``lead`` [s] before the case's impact, on the grid t = n dt, whose
    exact flight reaches the plate at t_c at the case's point.

    The start velocity is the case's incoming flight run back to the start, each component
    clipped to ±``speed_cap`` [m/s]. With stiff drag (τ ≲ lead) the incident velocities of the
    plain grid need start speeds of order e^{lead/τ} Aω, which no particle has; clipped, the
    particle arrives at whatever velocity a start at most ``speed_cap`` fast gives (near the
    terminal velocity once lead ≫ τ). Without clipping this is :func:`start_before` moved to
    the grid. The start lies on the grid (1e-6 dt after a step) so the backend does not carry
    it back along the drag law (a factor e^{k dt} on velocity round-off). None if that start
    lies below the plate (the clipped flight cannot reach the case's point).
    """
    law = FlightLaw.of_scene(scene)
    n = math.floor((case["t_c"] - lead) / dt)
    t0 = (n + 1e-6) * dt
    s = case["t_c"] - t0
    _, _, vx0, vy0 = law.state(-s, case["x"], case["y"], case["vx1"], case["vy1"])
    vx0 = min(max(vx0, -speed_cap), speed_cap)
    vy0 = min(max(vy0, -speed_cap), speed_cap)
    dx, dy, _, _ = law.state(s, 0.0, 0.0, vx0, vy0)      # displacement over the lead
    p = scene.plate
    y0 = case["y"] - dy
    if y0 < p.ay * math.sin(p.omega * t0 + p.phase):
        return None
    return {"t": [t0], "x": [case["x"] - dx], "y": [y0], "vx": [vx0], "vy": [vy0]}


def first_impact_vs_reference(scene: Scene, start: dict[str, list[float]], dt: float,
                              t_max: float, backend: str = "bullet", **options: Any) -> dict[str, Any]:
    """First event of ``backend`` (run with time step ``dt`` if it has one) against the exact
    reference from the same start, both run for at most ``t_max`` [s].

    Returns the rebound errors ``dvx``, ``dvy`` (/Aω), the incident errors ``dvx_in``,
    ``dvy_in`` (/Aω), ``dt_impact`` [s], the reference's relative approach speed
    ``approach`` (/Aω) and ``same_event`` (both first events are impacts within 2 dt).
    """
    aw = scene.plate.speed_amplitude
    t_end = start["t"][0] + t_max
    if get_backend(backend).capabilities.time_step:
        options = {"dt": dt, **options}
    r = simulate(scene, backend="reference", n_bounces=1, initial_state=start, t_end=t_end)
    b = simulate(scene, backend=backend, n_bounces=1, initial_state=start, t_end=t_end, **options)
    if len(r) == 0 or len(b) == 0:
        return {"same_event": False}
    r, b = r.iloc[0], b.iloc[0]
    return {"dvx": (b.vx_out - r.vx_out) / aw, "dvy": (b.vy_out - r.vy_out) / aw,
            "dvx_in": (b.vx_in - r.vx_in) / aw, "dvy_in": (b.vy_in - r.vy_in) / aw,
            "dt_impact": b.t - r.t, "approach": (r.vsy - r.vy_in) / aw,
            "same_event": bool(b.kind == "impact" and r.kind == "impact" and abs(b.t - r.t) <= 2 * dt)}


def reachable_impact_errors(scene: Scene, dt: float, n_phases: int = 12,
                            normal_speeds: Iterable[float] = NORMAL_SPEEDS,
                            slips: Iterable[str] = tuple(SLIPS), lead_steps: Iterable[float] = (1.37, 3.37),
                            speed_cap: float = 4.0, backend: str = "bullet", **options: Any) -> pd.DataFrame:
    """The fidelity grid (phases × normal speeds × slips) with reachable starts
    (:func:`reachable_start`, ``speed_cap`` in Aω) ``lead_steps`` steps before each impact, each
    case's first impact of ``backend`` against the reference's (:func:`first_impact_vs_reference`)."""
    aw = scene.plate.speed_amplitude
    rows = []
    for phase in case_phases(n_phases):
        for w in normal_speeds:
            for s in slips:
                case = impact_case(scene, phase, w, s)
                for ls in lead_steps:
                    st = reachable_start(scene, case, ls * dt, dt, speed_cap * aw)
                    if st is None:
                        continue
                    rows.append({"phase": phase, "normal_speed": w, "slip": s, "lead_steps": ls,
                                 **first_impact_vs_reference(scene, st, dt, (ls + 3.0) * dt,
                                                             backend=backend, **options)})
    return pd.DataFrame(rows)
