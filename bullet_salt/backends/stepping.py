"""What the time-stepping engine backends share (PyBullet, MuJoCo): reading an engine's state
into the event table, written once.

Both engines step on the absolute grid t_n = n dt with a semi-implicit (staggered) Euler
scheme: positions are states at t_n, the stored velocity is the velocity at t_n - dt/2, and
a contact found at the start of step n is solved on that pre-step velocity. From that reading:

- :class:`Units`: an engine's internal unit system (length L, time T, mass M);
- :func:`grid_start`: a start state moved back along its exact flight to the grid step it
  enters at (refused if that flight crosses the plate);
- :func:`gap_root`: the impact time inside a step, the root of the exact gap of the incoming
  flight;
- :func:`rows_to_si`: the backends' internal event rows -> the data dict of
  :func:`bullet_salt.events.build_table` (SI), with each row's ``height`` from the exact flight;
- :func:`impact_error_bound`: the first-order rebound error of a contact solved once per step
  at the step's start, with drag (the stated tolerance both engines give the plausibility
  monitor, and the base of PyBullet's refusal rule).

Every function takes and returns internal units unless it says SI; nothing here holds an
engine handle. The flight is a :class:`bullet_salt.nonlinear_flight.FlightLaw` (closed-form
Stokes on the paper's plate, tilted or integrated for the scene options).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np

from .. import errors
from ..errors import InputError
from ..params import Scene, max_restitution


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


def grid_start(i: int, row: Any, step: int, dt: float, units: Units, law: Any,
               ay: float, w: float, ph: float, dt_si: float) -> tuple[float, float, float, float]:
    """State (x, y, vx, vy) [L, L/T] at the grid time ``step`` dt of start row ``i`` (``row``:
    t, x, y, vx, vy in SI), moved back along its exact flight by less than dt.

    Raises InputError if that backward flight crosses the plate (checked at 32 points): the
    particle cannot start on its grid step then. ``dt``: the step [T]; ``dt_si``: the step
    [s] (for the message); ``law``: the flight in internal units
    (:class:`bullet_salt.nonlinear_flight.FlightLaw`); ``ay`` [L], ``w`` [1/T], ``ph`` [rad]:
    the plate."""
    L, T, V = units.length, units.time, units.velocity
    ti = row.t / T
    x, y, vx, vy = row.x / L, row.y / L, row.vx / V, row.vy / V
    s_back = step * dt - ti    # in (-dt, 0]
    state = law.state(s_back, x, y, vx, vy)
    for j in range(1, 33):
        s = s_back * j / 32
        yy = law.state(s, x, y, vx, vy)[1]
        if yy < ay * math.sin(w * (ti + s) + ph) - 1e-9 * max(ay, 1.0):
            raise InputError(f"initial_state row {i}: the particle's flight back to the time "
                             f"step before its start ({step * dt_si!r} s) crosses the plate")
    return state


def gap_root(t_n: float, dt: float, x_n: float, y_n: float, vx_n: float, vy_n: float,
             law: Any, ay: float, w: float, ph: float) -> tuple[float, bool]:
    """Impact time in [t_n - dt, t_n] of the incoming exact flight whose state at t_n is
    (x_n, y_n) (the sphere's lowest point) and (vx_n, vy_n): the root of the gap
    y(t) - ay sin(w t + ph), by Newton from the linear interpolation of the gap, safeguarded
    by bisection. Returns (t_c, bracketed); not bracketed: (t_n, False)."""
    def h(s: float) -> tuple[float, float]:
        _, yy, _, vv = law.state(s, x_n, y_n, vx_n, vy_n)
        th = w * (t_n + s) + ph
        return yy - ay * math.sin(th), vv - ay * w * math.cos(th)

    h0 = h(0.0)[0]
    hm = h(-dt)[0]
    if not (hm > 0.0 and h0 <= 0.0):
        return t_n, False
    lo, hi = -dt, 0.0
    s = -dt * h0 / (h0 - hm)          # linear interpolation of the gap
    for _ in range(20):
        hv, dv = h(s)
        if hv > 0.0:
            lo = s
        else:
            hi = s
        step = hv / dv if dv != 0.0 else 0.0
        s_new = s - step
        if not (lo < s_new < hi):
            s_new = 0.5 * (lo + hi)
        if abs(s_new - s) <= 1e-14 * dt:
            s = s_new
            break
        s = s_new
    return t_n + s, True


#: event row layout of the stepping backends (internal units): kind (0 impact, 1 release), t,
#: θ = ω t + φ, x, y, vx_in, vy_in, vx_out, vy_out, vsx, vsy, contact (0/1), (unused); rotating
#: spheres append spin_in, spin_out [1/T]
ROW_FIELDS = ("kind", "t", "theta", "x", "y", "vx_in", "vy_in", "vx_out", "vy_out", "vsx", "vsy",
              "contact", "unused", "spin_in", "spin_out")


def rows_to_si(rows: Sequence[Sequence[Sequence[float]]], scene: Scene, units: Units, law: Any,
               rotating: bool) -> dict[str, np.ndarray]:
    """Rows per sphere (internal units, layout :data:`ROW_FIELDS`) -> the data dict of
    :func:`bullet_salt.events.build_table` (SI), with the ``height`` column: the highest y
    until the next row, from the exact flight after the row (its apex, if reached before the
    next row) or, for a contact interval, the plate's top if the plate passes it. ``law``: the
    flight in internal units (:class:`bullet_salt.nonlinear_flight.FlightLaw`)."""
    T, L, V = units.time, units.length, units.velocity
    ay = scene.plate.ay / L
    cols = {c: [] for c in ("particle", "kind_code", "t", "phase", "x", "y", "vx_in", "vy_in",
                            "vx_out", "vy_out", "vsx", "vsy", "contact", "height")}
    for i, rr in enumerate(rows):
        for j, row in enumerate(rr):
            nxt = rr[j + 1] if j + 1 < len(rr) else None
            y0 = row[4]
            hmax = y0
            if nxt is not None:
                hmax = max(hmax, nxt[4])
                if row[11] > 0.5:
                    # contact interval: the particle rides on the plate: max of y_s over it
                    th_a, th_b = row[2], nxt[2]
                    if ((0.5 * math.pi - th_a) % (2 * math.pi)) <= th_b - th_a:
                        hmax = max(hmax, ay)
                elif row[8] > 0.0:
                    ua, y_apex = law.apex(y0, row[7], row[8])
                    if ua < nxt[1] - row[1]:
                        hmax = max(hmax, y_apex)
            cols["particle"].append(i)
            cols["kind_code"].append(int(row[0]))
            cols["t"].append(row[1] * T)
            cols["phase"].append(row[2] % (2 * math.pi))
            cols["x"].append(row[3] * L)
            cols["y"].append(row[4] * L)
            cols["vx_in"].append(row[5] * V)
            cols["vy_in"].append(row[6] * V)
            cols["vx_out"].append(row[7] * V)
            cols["vy_out"].append(row[8] * V)
            cols["vsx"].append(row[9] * V)
            cols["vsy"].append(row[10] * V)
            cols["contact"].append(row[11] > 0.5)
            cols["height"].append(hmax * L)
    if rotating:
        cols["spin_in"] = [row[13] / T for rr in rows for row in rr]
        cols["spin_out"] = [row[14] / T for rr in rows for row in rr]
    data = {kname: np.asarray(v) for kname, v in cols.items()}
    data["particle"] = data["particle"].astype(np.int64)
    data["kind_code"] = data["kind_code"].astype(np.int64)
    data["contact"] = data["contact"].astype(bool)
    for kname in data:
        if kname not in ("particle", "kind_code", "contact"):
            data[kname] = data[kname].astype(np.float64)
    return data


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


# --- option checks both engines declare --------------------------------------------------------

def settings_check(cls: type) -> Callable[[Any], Any]:
    """The check of a ``settings`` option: None (the defaults) or an instance of the frozen
    settings record ``cls``; anything else is an InputError naming the record."""
    def check(v: Any):
        if v is None or isinstance(v, cls):
            return v
        raise InputError(f"settings must be a {cls.__name__}, got {type(v).__name__}")
    return check


def check_max_steps(v: Any) -> int | None:
    """The check of a ``max_steps`` option: None (the backend's default cap) or an integer >= 1."""
    return None if v is None else errors.integer("max_steps", v, 1)
