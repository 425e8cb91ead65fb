"""Hard-case suite: named scenes, each with the physics checks it must pass, for every backend
(the exact reference, PyBullet, MuJoCo).

The cases live in ``models/hard_cases.toml`` (bundled: :data:`bullet_salt.io.MODELS`) (one ``[cases.NAME]`` table each: the scene, the
start, the run length, per-backend options and tolerances, the checks; layout in
docs/hard_cases.md). :func:`load_cases` reads and validates the file, :func:`run_case` runs one
case on one backend and :func:`evaluate` applies its checks. Every check returns a measured
number and the limit it was held to, so a report can print what each backend achieved.

Checks are plain functions ``check(run, tol) -> (measured, limit, detail)`` in :data:`CHECKS`;
a check fails when ``measured > limit`` or when it raises :class:`CheckFailed` (a structural
violation such as "no release row at all"). Tolerances are in the unit each check states.
SI units throughout; velocities in tolerances are in units of the plate speed amplitude Aω.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd
from scipy.optimize import brentq

from .. import errors
from ..errors import InputError, RefusedSetting
from ..backends import names as backend_names
from ..events import check_table
from ..io import MODELS
from ..params import Fluid, Particle, Plate, Scene, read_toml
from ..physics import flight, flight_axis, impact_law, release_phases
from ..simulate import simulate
from ..theory import inelastic_conveyor_velocity
from ..backends.engine_limits import transport_error

__all__ = ["CASES_FILE", "CheckFailed", "BackendPlan", "HardCase", "CaseRun", "CheckResult",
           "load_cases", "grazing_start", "initial_state", "run_case", "REFUSAL_PARTS",
           "REFUSAL_PARTS_BY_BACKEND", "ENGINE_LIMIT_PARTS", "check_refusal", "evaluate",
           "normal_force_zero_phase", "coulomb_stop_time", "coulomb_slide", "slide_trace", "PROBES",
           "bullet_slide", "bullet_still_bounces", "Check", "transport_velocity", "CHECKS"]

CASES_FILE = MODELS / "hard_cases.toml"
TWO_PI = 2.0 * math.pi

#: keys of a case table besides one plan table per backend (any registered backend name)
_CASE_KEYS = {"description", "physics", "plate", "particle", "fluid", "scene", "start", "checks",
              "n_bounces", "t_end", "skip"}
_PLAN_KEYS = {"enabled", "reason", "n_bounces", "t_end", "skip", "tol", "dt", "stepping", "max_wall_s",
              "known_failures", "expect_refusal", "options", "pending_wiring"}
_START_KEYS = {"seed", "t", "x", "y", "vx", "vy", "grazing_depth", "lead"}


class CheckFailed(AssertionError):
    """A check's structural condition does not hold (e.g. an expected event never happens)."""


@dataclass(frozen=True)
class BackendPlan:
    """How one backend runs a case: run length, backend options, tolerances per check."""
    backend: str
    enabled: bool = True
    reason: str = ""
    n_bounces: int = 200
    t_end: float | None = None
    skip: int | None = None
    options: dict[str, Any] = field(default_factory=dict)
    tol: dict[str, float] = field(default_factory=dict)
    max_wall_s: float = 120.0
    known_failures: dict[str, str] = field(default_factory=dict)  # check -> reason (a bug or limit)
    expect_refusal: str = ""     # the backend must refuse the setting (RefusedSetting); why, if so
    pending_wiring: str = ""     # the refusal needs a check not yet wired into the backend (why)


@dataclass(frozen=True)
class HardCase:
    """One named scene with its start, checks and per-backend plans."""
    name: str
    description: str
    physics: str
    scene: Scene
    start: dict[str, float]
    checks: tuple[str, ...]
    plans: dict[str, BackendPlan]


@dataclass
class CaseRun:
    """The result of running one case on one backend."""
    case: HardCase
    backend: str
    df: pd.DataFrame | None
    wall_s: float
    refusal: str | None = None   # the backend's RefusedSetting message when it refused the setting

    @property
    def scene(self) -> Scene:
        return self.case.scene

    @property
    def plan(self) -> BackendPlan:
        return self.case.plans[self.backend]


@dataclass(frozen=True)
class CheckResult:
    """Outcome of one check: measured value, the limit it was held to, pass/fail, a note."""
    case: str
    backend: str
    check: str
    ok: bool
    measured: float
    limit: float
    unit: str
    detail: str


# ---------------------------------------------------------------------------- loading

def _number(where: str, value: Any, integer: bool = False) -> float | int:
    return errors.integer(where, value, 0) if integer else errors.number(where, value)


def _table(where: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise InputError(f"{where} must be a table")
    return value


def _plan(where: str, name: str, base: dict[str, Any], raw: Any) -> BackendPlan:
    if isinstance(raw, bool):
        raw = {"enabled": raw}
    raw = _table(where, {} if raw is None else raw)
    unknown = set(raw) - _PLAN_KEYS
    if unknown:
        raise InputError(f"{where}: unknown keys {sorted(unknown)} (allowed: {sorted(_PLAN_KEYS)})")
    enabled = raw.get("enabled", True)
    if not isinstance(enabled, bool):
        raise InputError(f"{where}.enabled must be true or false")
    reason = raw.get("reason", "")
    if not enabled and not reason:
        raise InputError(f"{where}: a disabled backend needs a 'reason'")
    merged = {**base, **{k: raw[k] for k in ("n_bounces", "t_end", "skip") if k in raw}}
    n_bounces = int(_number(f"{where}.n_bounces", merged.get("n_bounces", 200), integer=True))
    t_end = merged.get("t_end")
    t_end = None if t_end is None else float(_number(f"{where}.t_end", t_end))
    skip = merged.get("skip")
    skip = None if skip is None else int(_number(f"{where}.skip", skip, integer=True))
    tol = {str(k): float(_number(f"{where}.tol.{k}", v)) for k, v in _table(f"{where}.tol", raw.get("tol", {})).items()}
    options = {"dt": float(_number(f"{where}.dt", raw["dt"]))} if "dt" in raw else {}
    if "stepping" in raw:
        if not isinstance(raw["stepping"], str):
            raise InputError(f"{where}.stepping must be a string")
        options["stepping"] = raw["stepping"]
    for k, v in _table(f"{where}.options", raw.get("options", {})).items():
        if k in ("dt", "stepping") or not isinstance(v, (bool, int, float, str)):
            raise InputError(f"{where}.options.{k}: a scalar backend option other than dt and stepping")
        options[str(k)] = v
    refusal = raw.get("expect_refusal", "")
    if not isinstance(refusal, str):
        raise InputError(f"{where}.expect_refusal must be a reason string")
    pending = raw.get("pending_wiring", "")
    if not isinstance(pending, str) or (pending and not refusal):
        raise InputError(f"{where}.pending_wiring must be a reason string, with expect_refusal")
    max_wall = float(_number(f"{where}.max_wall_s", raw.get("max_wall_s", 120.0)))
    known = _table(f"{where}.known_failures", raw.get("known_failures", {}))
    if not all(isinstance(v, str) and v for v in known.values()):
        raise InputError(f"{where}.known_failures: each entry needs a reason string")
    return BackendPlan(name, enabled, str(reason), n_bounces, t_end, skip, options, tol, max_wall,
                       dict(known), refusal, pending)


def _case(path: Path, name: str, raw: Any) -> HardCase:
    where = f"{path.name}: cases.{name}"
    raw = _table(where, raw)
    unknown = set(raw) - _CASE_KEYS - set(backend_names())
    if unknown:
        raise InputError(f"{where}: unknown keys {sorted(unknown)} (plan tables: one per backend, "
                         f"{', '.join(backend_names())})")
    for key in ("plate", "particle", "checks", "start"):
        if key not in raw:
            raise InputError(f"{where}: missing key '{key}'")
    try:
        scene = Scene(Plate(**_table(f"{where}.plate", raw["plate"])),
                      Particle(**_table(f"{where}.particle", raw["particle"])),
                      Fluid(**_table(f"{where}.fluid", raw.get("fluid", {}))),
                      **_table(f"{where}.scene", raw.get("scene", {})))
    except TypeError as exc:  # unknown or missing dataclass field
        raise InputError(f"{where}: {exc}") from None
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    if not scene.ideal:
        raise InputError(f"{where}: hard cases test the paper's model and their analytic checks assume it; "
                         f"{', '.join(scene.departures())} must stay at the default (tests/test_scene_options.py "
                         f"and tests/test_nonlinear_drag.py check those options)")
    start = _table(f"{where}.start", raw["start"])
    if set(start) - _START_KEYS:
        raise InputError(f"{where}.start: unknown keys {sorted(set(start) - _START_KEYS)}")
    for k, v in start.items():
        _number(f"{where}.start.{k}", v, integer=(k == "seed"))
    checks = raw["checks"]
    if not isinstance(checks, list) or not checks or not all(isinstance(c, str) for c in checks):
        raise InputError(f"{where}.checks must be a non-empty list of check names")
    for c in checks:
        if c not in CHECKS:
            raise InputError(f"{where}: unknown check {c!r} (known: {', '.join(sorted(CHECKS))})")
    base = {k: raw[k] for k in ("n_bounces", "t_end", "skip") if k in raw}
    plans = {b: _plan(f"{where}.{b}", b, base, raw[b]) for b in backend_names() if b in raw}
    for b, plan in plans.items():
        if not plan.enabled or plan.expect_refusal:
            continue
        for c in checks:
            if CHECKS[c].unit and c not in plan.tol:
                raise InputError(f"{where}.{b}: check {c!r} needs a tolerance tol.{c} [{CHECKS[c].unit}]")
        extra = (set(plan.tol) | set(plan.known_failures)) - set(checks)
        if extra:
            raise InputError(f"{where}.{b}: tol/known_failures name checks not listed: {sorted(extra)}")
    return HardCase(name, str(raw.get("description", "")), str(raw.get("physics", "")), scene,
                    dict(start), tuple(checks), plans)


def load_cases(path: str | Path = CASES_FILE) -> dict[str, HardCase]:
    """Read the hard-case file; every problem raises InputError naming the case and key."""
    path = Path(path)
    data = read_toml(path, "hard-case file")
    cases = _table(f"{path.name}: cases", data.get("cases"))
    return {name: _case(path, name, raw) for name, raw in cases.items()}


# ---------------------------------------------------------------------------- running

def grazing_start(scene: Scene, depth: float, lead: float) -> dict[str, list[float]]:
    """Drag-free start whose apex is ``depth`` [m] below the plate crest exactly when the plate
    peaks (θ = π/2); the particle is placed ``lead`` [s] earlier on that parabola."""
    p, g = scene.plate, scene.gravity
    t_peak = ((math.pi / 2 - p.phase) % TWO_PI) / p.omega + p.period
    y_apex = p.ay - depth
    return {"t": [t_peak - lead], "x": [0.0], "y": [y_apex - 0.5 * g * lead ** 2], "vx": [0.0],
            "vy": [g * lead]}


def initial_state(case: HardCase) -> tuple[dict[str, list[float]] | None, int]:
    """(initial_state for :func:`simulate` or None for a seeded random drop, seed)."""
    s = case.start
    if "grazing_depth" in s:
        return grazing_start(case.scene, s["grazing_depth"], s.get("lead", 1e-3)), 0
    if "seed" in s:
        return None, int(s["seed"])
    return {k: [float(s.get(k, 0.0))] for k in ("t", "x", "y", "vx", "vy")}, 0


def run_case(case: HardCase, backend: str) -> CaseRun:
    """Run ``case`` on ``backend`` with its plan; raises InputError if the case has no plan
    for the backend or it is disabled.

    A plan with ``expect_refusal`` catches the backend's :class:`RefusedSetting` and returns
    its message as ``refusal`` (no table); any other plan lets it propagate."""
    if backend not in case.plans:
        raise InputError(f"case {case.name}: no plan for backend {backend!r} "
                         f"(plans: {', '.join(case.plans)})")
    plan = case.plans[backend]
    if not plan.enabled:
        raise InputError(f"case {case.name}: backend {backend} disabled ({plan.reason})")
    state, seed = initial_state(case)
    t0 = time.perf_counter()
    try:
        df = simulate(case.scene, backend=backend, n_bounces=plan.n_bounces, t_end=plan.t_end,
                      seed=seed, skip=plan.skip, initial_state=state, **plan.options)
    except RefusedSetting as exc:
        if not plan.expect_refusal:
            raise
        return CaseRun(case, backend, None, time.perf_counter() - t0, refusal=str(exc))
    return CaseRun(case, backend, df, time.perf_counter() - t0)


#: what a refusal message must name (issue 11): dt, τ, dt/τ, the largest accurate dt, the way out
REFUSAL_PARTS = ("dt = ", "tau = ", "dt/tau = ", "largest accurate dt", 'stepping="event"')
#: the same per backend (MuJoCo: dt, τ, the limit on k dt, the largest dt and the way out)
REFUSAL_PARTS_BY_BACKEND = {"bullet": REFUSAL_PARTS,
                            "mujoco": ("dt = ", "of the drag time (τ = ", "k dt = ", "use dt <= ",
                                       "or the reference backend")}


#: what an engine-limit refusal must name (backends/engine_limits.py: the value, its limit, the
#: way out); plans whose expect_refusal starts with "engine limit"
ENGINE_LIMIT_PARTS = ("cannot run this scene as given", " = ", "; use ")


def check_refusal(run: CaseRun) -> list[str]:
    """Problems with a run whose plan expects a refusal (empty if it was refused as required)."""
    if run.refusal is None:
        return [f"expected a refusal ({run.plan.expect_refusal}) but the backend ran"]
    parts = (ENGINE_LIMIT_PARTS if run.plan.expect_refusal.startswith("engine limit")
             else REFUSAL_PARTS_BY_BACKEND.get(run.backend, ("dt = ",)))
    return [f"refusal message lacks {p!r}: {run.refusal}" for p in parts if p not in run.refusal]


def evaluate(run: CaseRun) -> list[CheckResult]:
    """Apply every check of the run's case; never raises for a failing check (a refused run
    has no table and no check results: see :func:`check_refusal`)."""
    out = []
    if run.df is None:
        return out
    for name in run.case.checks:
        chk = CHECKS[name]
        tol = run.plan.tol.get(name)
        try:
            measured, limit, detail = chk.fn(run, tol)
            ok = bool(measured <= limit)
        except CheckFailed as exc:
            measured, limit, detail, ok = math.nan, math.nan if tol is None else tol, str(exc), False
        out.append(CheckResult(run.case.name, run.backend, name, ok, float(measured), float(limit),
                               chk.unit, detail))
    return out


# ---------------------------------------------------------------------------- helpers

def _aw(scene: Scene) -> float:
    aw = scene.plate.speed_amplitude
    return aw if aw > 0 else 1.0


def _imp(df: pd.DataFrame, free_only: bool = False) -> pd.DataFrame:
    m = df["kind"] == "impact"
    if free_only:
        m &= ~df["contact"]
    return df[m]


def _require(rows: pd.DataFrame, what: str) -> None:
    if len(rows) == 0:
        raise CheckFailed(f"no {what} in the table")


def _max(values: Any) -> float:
    a = np.asarray(values, dtype=float)
    return float(np.max(a)) if a.size else 0.0


def _wrap(d: np.ndarray) -> np.ndarray:
    """Phase differences wrapped to [-π, π]."""
    return np.angle(np.exp(1j * np.asarray(d, dtype=float)))


def normal_force_zero_phase(scene: Scene) -> float:
    """Phase θ in [0, 2π) where N/m = g - ay ω² sin θ + k ay ω cos θ falls through zero."""
    p = scene.plate
    phases = release_phases(scene.gravity, scene.kdrag, p.ay, p.omega)
    if phases is None:
        raise CheckFailed(f"N never reaches zero (Γ = {p.gamma(scene.gravity):.3g} with drag)")
    return phases[0]


def coulomb_stop_time(scene: Scene, v0: float) -> float:
    """Time [s] a mass point sliding at v0 [m/s] on a still plate takes to stop (friction + drag)."""
    mu, g, k = scene.particle.friction, scene.gravity, scene.kdrag
    if mu == 0.0:
        return math.inf
    if k == 0.0:
        return abs(v0) / (mu * g)
    return math.log1p(k * abs(v0) / (mu * g)) / k


def coulomb_slide(scene: Scene, v0: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact (x, vx) at times t [s] of a mass point sliding on a still plate from x = 0 with
    velocity v0 under kinetic friction μ m g and Stokes drag: dv/dt = -k v - μ g sign v, until
    it stops (then it stays): the exact flight law with the constant deceleration μ g."""
    mu, g, k = scene.particle.friction, scene.gravity, scene.kdrag
    sgn = math.copysign(1.0, v0)
    t_stop = coulomb_stop_time(scene, v0)
    x = np.empty(len(t))
    v = np.empty(len(t))
    for i, ti in enumerate(np.asarray(t, dtype=float)):
        xi, vi = flight_axis(min(ti, t_stop), 0.0, abs(v0), -mu * g, k)
        x[i], v[i] = sgn * xi, 0.0 if ti >= t_stop else sgn * vi
    return x, v


def slide_trace(run: CaseRun, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, vx) of the run's backend at ``times`` for the case's start on a still plate."""
    state, _ = initial_state(run.case)
    if run.backend == "reference":
        xs, vs = [], []
        for t in times:
            df = simulate(run.scene, n_bounces=10, t_end=float(t), initial_state=state)
            fin = df.attrs["final_state"][0]
            xs.append(fin["x"])
            vs.append(fin["vx"])
        return np.array(xs), np.array(vs)
    dt = run.plan.options.get("dt", 1e-5)
    return bullet_slide(run.scene, state["vx"][0], np.asarray(times), dt, run.backend)


# ---------------------------------------------------------------------------- engine probes
#
# The backend's event table says nothing about a sphere between events (sliding, penetration,
# its true energy), so these probes step the engine on a still plate themselves, driving the
# plate exactly as the backend's fixed stepping does (each engine's ``still_plate_steps``).

def _still_world_steps(scene: Scene, y0: float, vx0: float, n_steps: int, dt: float):
    """PyBullet's probe: :func:`bullet_salt.backends.bullet.still_plate_steps`; yields per step
    (t_n [s], x [m], y_bottom [m], vx [m/s], vy [m/s], in_contact)."""
    # lazy: the engine only for its own still-plate probe
    from ..backends.bullet import still_plate_steps
    return still_plate_steps(scene, y0, vx0, n_steps, dt)


def _mujoco_still_steps(scene: Scene, y0: float, vx0: float, n_steps: int, dt: float):
    """MuJoCo's probe: :func:`bullet_salt.backends.mujoco.still_plate_steps` (the backend's own
    plate driving, friction correction and penetration recovery), same yields as
    :func:`_still_world_steps`."""
    # lazy: MuJoCo is an optional extra
    from ..backends.mujoco import still_plate_steps
    return still_plate_steps(scene, y0, vx0, n_steps, dt)


#: the still-plate probe of each time-stepping engine
PROBES = {"bullet": _still_world_steps, "mujoco": _mujoco_still_steps}


def _probe(backend: str):
    if backend not in PROBES:
        raise CheckFailed(f"no still-plate probe for backend {backend!r} (probes: {', '.join(PROBES)})")
    return PROBES[backend]


def bullet_slide(scene: Scene, v0: float, times: np.ndarray, dt: float,
                 backend: str = "bullet") -> tuple[np.ndarray, np.ndarray]:
    """The engine's (x, vx) at ``times`` [s] of a sphere started on a still plate with
    vx = v0 [m/s] (``backend``: whose probe, :data:`PROBES`; PyBullet by default)."""
    steps = np.maximum(np.rint(np.asarray(times) / dt).astype(int), 1)
    want = {int(s): i for i, s in enumerate(steps)}
    x = np.empty(len(steps))
    v = np.empty(len(steps))
    for n, (_, xs, _, vx, _, _) in enumerate(_probe(backend)(scene, 0.0, v0, int(steps.max()), dt), 1):
        if n in want:
            x[want[n]], v[want[n]] = xs, vx
    return x, v


def bullet_still_bounces(scene: Scene, h0: float, n_bounces: int, dt: float,
                         backend: str = "bullet") -> dict[str, Any]:
    """Drop a sphere from rest at height h0 [m] on a still plate and measure the engine's own
    state (``backend``: whose probe, :data:`PROBES`; PyBullet by default).

    Returns ``energy``: specific energy g y + v²/2 [J/kg] of each flight after a bounce (exact
    invariant of the engine's drag-free flight, read one step after the contact ends), and
    ``max_penetration``: the deepest sphere bottom below the plate top at a step [m]."""
    g = scene.gravity
    t_bounce = 2.0 * math.sqrt(2.0 * h0 / g)
    n_steps = int((n_bounces + 1.5) * t_bounce / dt)
    energy, pen, was = [], 0.0, False
    for _, _, y, vx, vy, touching in _probe(backend)(scene, h0, 0.0, n_steps, dt):
        pen = max(pen, -y)
        if was and not touching:
            energy.append(g * y + 0.5 * (vx * vx + vy * vy))
            if len(energy) == n_bounces:
                break
        was = touching
    return {"energy": np.array(energy), "max_penetration": pen}


# ---------------------------------------------------------------------------- checks

@dataclass(frozen=True)
class Check:
    fn: Callable[[CaseRun, float | None], tuple[float, float, str]]
    unit: str   # unit of the tolerance; "" if the check takes none
    doc: str


def _finite(run: CaseRun, tol: float | None):
    df = run.df
    try:
        check_table(df)
    except ValueError as exc:
        raise CheckFailed(str(exc)) from None
    _require(df, "event")
    num = df[["t", "x", "y", "vx_in", "vy_in", "vx_out", "vy_out", "vsx", "vsy"]].to_numpy()
    if not np.isfinite(num).all():
        raise CheckFailed("non-finite values in the event columns")
    inner = df[df["bounce"] < df.groupby("particle")["bounce"].transform("max")]
    if not np.isfinite(inner[["flight_time", "height", "rise", "distance"]].to_numpy()).all():
        raise CheckFailed("non-finite flight columns before a particle's last event")
    ends = df.attrs.get("ended_by", [])
    if not ends or any(e not in ("n_bounces", "t_end", "at_rest") for e in ends):
        raise CheckFailed(f"unexpected ended_by {ends!r}")
    if run.wall_s > run.plan.max_wall_s:
        raise CheckFailed(f"took {run.wall_s:.1f} s > max_wall_s = {run.plan.max_wall_s} s")
    return 0.0, 0.0, f"{len(df)} events in {run.wall_s:.2f} s wall, ended by {ends[0]}"


def _impact_law_normal(run: CaseRun, tol: float | None):
    e = run.scene.particle.restitution
    rows = _imp(run.df, free_only=True)
    _require(rows, "free impact")
    err = (rows.vy_out - rows.vsy + e * (rows.vy_in - rows.vsy)).abs() / _aw(run.scene)
    return _max(err), tol, f"max |vy_out - vsy + e (vy_in - vsy)| / Aω over {len(rows)} impacts"


def _impact_law_tangential(run: CaseRun, tol: float | None):
    q = run.scene.particle
    rows = _imp(run.df)
    _require(rows, "impact")
    want = np.array([impact_law(a, b, c, d, q.restitution, q.friction)[0]
                     for a, b, c, d in zip(rows.vx_in, rows.vy_in, rows.vsx, rows.vsy)])
    err = np.abs(rows.vx_out.to_numpy() - want) / _aw(run.scene)
    return _max(err), tol, f"max |vx_out - Eqs. 11-12| / Aω over {len(rows)} impacts"


def _impact_columns_equal(run: CaseRun, tol: float | None, got: str, want: str):
    """max |got - want| / Aω over the impact rows (two event-table columns)."""
    rows = _imp(run.df)
    _require(rows, "impact")
    err = (rows[got] - rows[want]).abs() / _aw(run.scene)
    return _max(err), tol, f"max |{got} - {want}| / Aω over {len(rows)} impacts"


def _mu_zero_keeps_vx(run: CaseRun, tol: float | None):
    if run.scene.particle.friction != 0.0:
        raise CheckFailed("mu_zero_keeps_vx needs μ = 0")
    return _impact_columns_equal(run, tol, "vx_out", "vx_in")


def _slip_stopped(run: CaseRun, tol: float | None):
    q = run.scene.particle
    rows = _imp(run.df, free_only=True)
    _require(rows, "free impact")
    cap = q.friction * (1 + q.restitution) * (rows.vsy - rows.vy_in)
    stop = cap >= (rows.vx_in - rows.vsx).abs()
    _require(rows[stop], "impact whose slip friction can stop")
    err = (rows.vx_out - rows.vsx)[stop].abs() / _aw(run.scene)
    return _max(err), tol, (f"max |vx_out - vsx| / Aω over the {int(stop.sum())} of {len(rows)} impacts "
                            f"where μ(1+e)|Δvy| >= |slip|")


def _vx_constant_in_flight(run: CaseRun, tol: float | None):
    if run.scene.drag:
        raise CheckFailed("vx_constant_in_flight needs drag = false")
    df = run.df
    nxt = df.shift(-1)
    m = (~df["contact"]) & (nxt["particle"] == df["particle"]) & (nxt["kind"] == "impact")
    _require(df[m], "free flight ending in an impact")
    err = (nxt["vx_in"][m] - df["vx_out"][m]).abs() / _aw(run.scene)
    return _max(err), tol, f"max |vx_in(next) - vx_out| / Aω over {int(m.sum())} flights"


def _locks(run: CaseRun, tol: float | None):
    if run.scene.particle.restitution != 0.0:
        raise CheckFailed("locks needs e = 0")
    return _impact_columns_equal(run, tol, "vy_out", "vsy")


def _release_at_zero_normal_force(run: CaseRun, tol: float | None):
    rel = run.df[run.df["kind"] == "release"]
    _require(rel, "release")
    th = normal_force_zero_phase(run.scene)
    err = np.abs(_wrap(rel.phase.to_numpy() - th))
    return _max(err), tol, f"max |phase - θ_N=0| [rad] over {len(rel)} releases (θ_N=0 = {th:.6f})"


def _thrown_each_cycle(run: CaseRun, tol: float | None):
    df = run.df
    c = df[df["contact"] & df["flight_time"].notna()]
    _require(c, "contact interval")
    nxt_kind = df.shift(-1)["kind"][c.index]
    if not (nxt_kind == "release").all():
        raise CheckFailed("a contact interval does not end in a release")
    longest = float(c.flight_time.max()) / run.scene.plate.period
    return longest, 1.0, f"longest of {len(c)} contact intervals, in plate periods (must be < 1)"


def _never_leaves(run: CaseRun, tol: float | None):
    df = run.df
    first = np.flatnonzero(df["contact"].to_numpy())
    if len(first) == 0:
        raise CheckFailed("the particle never settled on the plate")
    after = df.iloc[first[0]:]
    n_rel = int((after["kind"] == "release").sum())
    if not df["contact"].iloc[-1]:
        raise CheckFailed("the last event is not a contact: the particle is not on the plate")
    return float(n_rel), 0.0, f"release rows after settling at event {first[0]} (Γ = {run.scene.plate.gamma(run.scene.gravity):.3g})"


def _terminal_velocity_at_impact(run: CaseRun, tol: float | None):
    sc = run.scene
    df = run.df
    vt = sc.gravity * sc.tau
    nxt = df.shift(-1)
    m = (~df["contact"]) & (df["flight_time"] > 40 * sc.tau) & (nxt["kind"] == "impact")
    _require(df[m], "flight longer than 40 τ")
    err = (nxt["vy_in"][m] + vt).abs() / vt
    return _max(err), tol, f"max |vy_in + gτ| / gτ over {int(m.sum())} flights > 40 τ (τ = {sc.tau:.3g} s)"


def _grazing_hit(run: CaseRun, tol: float | None):
    sc = run.scene
    if sc.drag:
        raise CheckFailed("grazing_hit needs drag = false")
    st, _ = initial_state(run.case)
    p, g = sc.plate, sc.gravity
    t0, y0, vy0 = st["t"][0], st["y"][0], st["vy"][0]

    def gap(t: float) -> float:
        return y0 + vy0 * (t - t0) - 0.5 * g * (t - t0) ** 2 - p.ay * math.sin(p.omega * t + p.phase)

    t_apex = t0 + vy0 / g
    # the gap is positive a quarter period before the crest and negative at the crest
    t_hit = brentq(gap, t_apex - 0.25 * p.period, t_apex, xtol=1e-17, rtol=1e-15)
    first = run.df.iloc[0]
    if first.kind != "impact":
        raise CheckFailed("the first event is not an impact")
    return abs(first.t - t_hit), tol, f"|t_first - t_exact| [s], t_exact = {t_hit:.9f} s (brentq on the gap)"


def _impacts_approach(run: CaseRun, tol: float | None):
    rows = _imp(run.df)
    _require(rows, "impact")
    gap_rate = (rows.vy_in - rows.vsy) / _aw(run.scene)
    worst = int(np.argmax(gap_rate.to_numpy()))
    return _max(gap_rate), tol, (f"max (vy_in - vsy) / Aω over {len(rows)} impacts (must be <= 0: an "
                                 f"impact approaches the plate); worst at t = {rows.t.iloc[worst]:.6g} s")


def _impacts_on_plate(run: CaseRun, tol: float | None):
    p = run.scene.plate
    rows = _imp(run.df)
    _require(rows, "impact")
    err = (rows.y - p.ay * np.sin(rows.phase)).abs() / max(p.ay, 1e-300)
    return _max(err), tol, f"max |y - ay sin(phase)| / ay over {len(rows)} impacts"


def _phase_consistent(run: CaseRun, tol: float | None):
    p = run.scene.plate
    d = np.abs(_wrap(p.omega * run.df.t.to_numpy() + p.phase - run.df.phase.to_numpy()))
    return _max(d), tol, f"max |ωt + φ - phase| [rad] over {len(run.df)} events (t up to {run.df.t.max():.4g} s)"


def _flights_land_on_plate(run: CaseRun, tol: float | None):
    sc = run.scene
    df = run.df
    nxt = df.shift(-1)
    m = ((~df["contact"]) & (nxt["particle"] == df["particle"])).to_numpy()
    _require(df[m], "free flight")
    a, b = df[m], nxt[m]
    y_end = np.array([flight(s, 0.0, y, 0.0, v, sc.gravity, sc.kdrag)[1]
                      for s, y, v in zip(a.flight_time, a.y, a.vy_out)])
    err = np.abs(y_end - b.y.to_numpy())
    return _max(err), tol, f"max |y(re-flown) - y_next| [m] over {int(m.sum())} flights"


def _coulomb_sliding(run: CaseRun, tol: float | None):
    sc = run.scene
    if sc.plate.ax != 0.0 or sc.plate.ay != 0.0:
        raise CheckFailed("coulomb_sliding needs a still plate (ax = ay = 0)")
    st, _ = initial_state(run.case)
    v0 = st["vx"][0]
    q = sc.particle
    t_stop = coulomb_stop_time(sc, v0)
    if not math.isfinite(t_stop):
        raise CheckFailed("coulomb_sliding needs μ > 0")
    times = np.linspace(0.0, 1.3 * t_stop, 14)[1:]
    x_b, v_b = slide_trace(run, times)
    x_c, v_c = coulomb_slide(sc, v0, times)
    err = float(np.max(np.abs(v_b - v_c)))
    xerr = float(np.max(np.abs(x_b - x_c)))
    return err, tol, (f"max |vx - Coulomb| [m/s] at {len(times)} times to 1.3 t_stop "
                      f"(t_stop = {t_stop:.4g} s, μ g = {q.friction * sc.gravity:.4g} m/s²); "
                      f"max |x - Coulomb| = {xerr:.3g} m, stop distance {x_c[-1]:.6g} m")


def _energy_conserved(run: CaseRun, tol: float | None):
    sc = run.scene
    if sc.plate.ax or sc.plate.ay or sc.particle.restitution != 1.0 or sc.drag:
        raise CheckFailed("energy_conserved needs a still plate, e = 1 and no drag")
    st, _ = initial_state(run.case)
    g, h0 = sc.gravity, st["y"][0]
    e0 = g * h0 + 0.5 * (st["vx"][0] ** 2 + st["vy"][0] ** 2)
    if run.backend == "reference":
        imp = _imp(run.df)
        e = (0.5 * (imp.vx_out ** 2 + imp.vy_out ** 2) + g * imp.y).to_numpy()
        gain = np.diff(np.r_[e0, e]) / e0
        return _max(gain), tol, (f"largest energy gain per bounce / E0 over {len(e)} bounces "
                                 f"(table); drift after the last {e[-1] / e0 - 1:.3g}")
    dt = run.plan.options.get("dt", 1e-5)
    pr = bullet_still_bounces(sc, h0, run.plan.n_bounces, dt, run.backend)
    gain = np.diff(np.r_[e0, pr["energy"]]) / e0
    return _max(gain), tol, (f"largest energy gain per bounce / E0 of {run.backend}'s state over "
                             f"{len(pr['energy'])} bounces; mean change per bounce {np.mean(gain):.3g}, "
                             f"total {pr['energy'][-1] / e0 - 1:.3g}; max penetration "
                             f"{pr['max_penetration']:.3g} m = {pr['max_penetration'] / sc.particle.diameter:.3g} D")


def _plausible(run: CaseRun, tol: float | None):
    counts = run.df.attrs.get("plausibility")
    if counts is None:
        raise CheckFailed("the table has no attrs['plausibility']")
    return float(sum(counts.values())), 0.0, f"plausibility monitor counts {counts}"


def _first_impact_vs_reference(run: CaseRun, tol: float | None):
    """First impact of the run against the exact reference's from the same start."""
    state, seed = initial_state(run.case)
    if state is None:
        raise CheckFailed("first_impact_vs_reference needs an explicit start")
    ref = simulate(run.scene, n_bounces=1, initial_state=state, t_end=run.plan.t_end)
    a, b = _imp(run.df), _imp(ref)
    _require(a, "impact")
    _require(b, "reference impact")
    a, b = a.iloc[0], b.iloc[0]
    dt = run.plan.options.get("dt", 1e-5)
    if abs(a.t - b.t) > 2.0 * dt:
        raise CheckFailed(f"first impacts differ: t = {a.t!r} s vs the reference's {b.t!r} s")
    err = max(abs(a.vx_out - b.vx_out), abs(a.vy_out - b.vy_out)) / _aw(run.scene)
    return err, tol, (f"max |Δvx_out|, |Δvy_out| / Aω of the first impact against the reference "
                      f"(t = {b.t:.6g} s, |Δt| = {abs(a.t - b.t):.2g} s)")


def transport_velocity(df: pd.DataFrame, t0: float = 0.0) -> float:
    """Mean x velocity [m/s] over the impacts after ``t0``: per particle from its first impact to
    the last impact at the same plate phase (to 1e-9 rad: whole cycles of an exactly periodic
    orbit, as the reference's), else to its last impact; Σ displacement / Σ time."""
    disp = span = 0.0
    for _, g in df[(df["kind"] == "impact") & (df["t"] >= t0)].groupby("particle"):
        if len(g) < 2:
            continue
        ph = g["phase"].to_numpy()
        same = np.flatnonzero(np.abs(_wrap(ph - ph[0])) < 1e-9)
        j = same[-1] if len(same) > 1 else len(g) - 1
        disp += float(g["x"].iloc[j] - g["x"].iloc[0])
        span += float(g["t"].iloc[j] - g["t"].iloc[0])
    if span <= 0.0:
        raise CheckFailed("no two impacts to measure a transport velocity")
    return disp / span


def _transport_theory(run: CaseRun, tol: float | None):
    sc = run.scene
    if sc.particle.restitution != 0.0 or sc.drag:
        raise CheckFailed("transport_theory needs the classical theory's scene: e = 0, drag off")
    v, th = transport_velocity(run.df), inelastic_conveyor_velocity(sc)
    return abs(v / th - 1.0), tol, (f"|v / v_theory - 1|: v = {v:.6g} m/s, theory {th:.6g} m/s "
                                    f"(theory.inelastic_conveyor; the reference's error is C(Γ)/μ)")


def _reference_transport(run: CaseRun, t0: float) -> float:
    state, seed = initial_state(run.case)
    ref = simulate(run.scene, n_bounces=run.plan.n_bounces, t_end=run.plan.t_end, seed=seed,
                   skip=run.plan.skip, initial_state=state)
    return transport_velocity(ref, t0)


def _transport_within_rule(run: CaseRun, tol: float | None):
    """The engine's transport velocity against the reference's from the same start over the same
    window (after the first quarter of the run: the drop's transient), held to the step rule's
    expected error at the plan's dt (:func:`bullet_salt.backends.engine_limits.transport_error`)
    times ``tol`` (a safety factor, 1 = the rule itself)."""
    t_end = run.plan.t_end or float(run.df["t"].max())
    t0 = 0.25 * t_end
    v, vr = transport_velocity(run.df, t0), _reference_transport(run, t0)
    dt = run.plan.options.get("dt", 1e-5)
    bound = transport_error(run.scene, dt) * (1.0 if tol is None else tol)
    return abs(v / vr - 1.0), bound, (f"|v / v_reference - 1| (v = {v:.6g}, reference {vr:.6g} m/s) against "
                                      f"the step rule's {bound:.3g} at dt = {dt:g} s")


def _spin_kept(run: CaseRun, tol: float | None):
    """No drag: the spin is constant in flight, and the first impact arrives with the start's spin."""
    df = run.df
    if "spin_in" not in df.columns:
        raise CheckFailed("spin_kept needs a rotating run (spin columns)")
    if run.scene.drag:
        raise CheckFailed("spin_kept needs drag off")
    spin0 = float(run.plan.options.get("initial_spin", 0.0))
    scale = max(abs(spin0), float(df["spin_out"].abs().max()), 1e-30)
    nxt = df.shift(-1)
    m = (~df["contact"]) & (nxt["particle"] == df["particle"])
    err = float((nxt["spin_in"][m] - df["spin_out"][m]).abs().max()) if m.any() else 0.0
    first = abs(float(df["spin_in"].iloc[0]) - spin0)
    return max(err, first) / scale, tol, (f"max |Δspin| in flight and |spin_in(first) - initial_spin| "
                                          f"over the largest spin {scale:.3g} rad/s")


CHECKS: dict[str, Check] = {
    "finite": Check(_finite, "", "table passes check_table, finite values, bounded wall time"),
    "impact_law_normal": Check(_impact_law_normal, "Aω", "vy_out - vsy = -e (vy_in - vsy) at free impacts"),
    "impact_law_tangential": Check(_impact_law_tangential, "Aω", "vx_out follows Eqs. 11-12 at every impact"),
    "mu_zero_keeps_vx": Check(_mu_zero_keeps_vx, "Aω", "μ = 0: vx_out = vx_in at every impact"),
    "slip_stopped": Check(_slip_stopped, "Aω", "vx_out = vsx wherever friction can stop the slip"),
    "vx_constant_in_flight": Check(_vx_constant_in_flight, "Aω", "no drag: vx unchanged in flight"),
    "locks": Check(_locks, "Aω", "e = 0: every impact leaves with the plate's normal velocity"),
    "release_at_zero_normal_force": Check(_release_at_zero_normal_force, "rad",
                                          "releases at the phase where N = 0 falls through zero"),
    "thrown_each_cycle": Check(_thrown_each_cycle, "", "each contact ends in a release within a period"),
    "never_leaves": Check(_never_leaves, "", "Γ < 1: once on the plate, never released"),
    "terminal_velocity_at_impact": Check(_terminal_velocity_at_impact, "gτ",
                                         "stiff drag: flights > 40 τ land at the terminal speed gτ"),
    "grazing_hit": Check(_grazing_hit, "s", "a grazing first contact is found at the exact root"),
    "impacts_approach": Check(_impacts_approach, "Aω", "every impact approaches the plate: vy_in <= vsy"),
    "impacts_on_plate": Check(_impacts_on_plate, "ay", "impact y = plate y at the impact phase"),
    "phase_consistent": Check(_phase_consistent, "rad", "phase column = ωt + φ mod 2π (no drift)"),
    "flights_land_on_plate": Check(_flights_land_on_plate, "m", "re-flown flights end at the next event"),
    "coulomb_sliding": Check(_coulomb_sliding, "m/s", "still plate: slip decays at μg (+ drag) and sticks"),
    "energy_conserved": Check(_energy_conserved, "E0", "still plate, e = 1: no energy gain per bounce"),
    "plausible": Check(_plausible, "", "every plausibility-monitor count is 0 (bullet_salt.plausibility)"),
    "first_impact_vs_reference": Check(_first_impact_vs_reference, "Aω",
                                       "first rebound = the exact reference's from the same start"),
    "transport_theory": Check(_transport_theory, "", "conveying velocity = the classical theory's (e = 0, no slip)"),
    "transport_within_rule": Check(_transport_within_rule, "",
                                   "engine transport within the step rule's error of the reference's"),
    "spin_kept": Check(_spin_kept, "", "no drag: spin constant in flight, first impact has the start's spin"),
}
