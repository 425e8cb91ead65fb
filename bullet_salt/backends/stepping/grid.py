"""The time grid both engines step on, and the two readings of it that every event needs.

Both engines step on the absolute grid t_n = n dt with a semi-implicit (staggered) Euler
scheme: positions are states at t_n, the stored velocity is the velocity at t_n - dt/2, and
a contact found at the start of step n is solved on that pre-step velocity. From that reading:

- :func:`grid_start`: a start state moved back along its exact flight to the grid step it
  enters at (refused if that flight crosses the plate);
- :func:`entry_states`: where and when each body of a batch enters the world (staggered
  starts: later bodies wait parked high above the plate);
- :func:`gap_root`: the impact time inside a step, the root of the exact gap of the incoming
  flight.

Internal units throughout (:class:`~.units.Units`); the flight is a
:class:`bullet_salt.nonlinear_flight.FlightLaw` in those units.
"""
from __future__ import annotations

import math
from typing import Any

import pandas as pd

from ...errors import InputError
from .engine import BodyState, Engine
from .units import Units

__all__ = ["entry_states", "gap_root", "grid_start"]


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


def entry_states(engine: Engine, scene: Any, starts: pd.DataFrame, dt_si: float,
                 spins: Any | None) -> tuple[int, list[tuple[int, int, BodyState]], list[int]]:
    """Where and when each body enters the world, in internal units.

    Body i enters at its own grid step a_i = floor(t_i / dt), moved back along its exact
    flight by less than dt (positions at t_a, velocities at t_a - dt/2, spin decayed to
    t_a - dt/2); the batch steps from the earliest a_i (returned as ``n0``) and later bodies
    wait parked high above the plate (``engine.park_clearance`` above the watch level, plus
    their free fall until they enter), so each body's run is the one it has alone. Returns
    (n0, the later entries sorted by step as (step, body, state), the first step at which each
    body must be watched: ``n0`` for an engine without a watch policy). Places every body (at
    its start or parked) with :meth:`Engine.set_body`. ``spins``: initial spin per start
    [rad/s] (rotating bodies; None otherwise); a grain's start angle is the starts' ``angle``
    column [rad] (0 without it)."""
    u, p = engine.units, scene.plate
    L, T = u.length, u.time
    dt, law, watch = engine.dt, engine.flight, engine.watch
    ay, w, ph = p.ay / L, p.omega * T, p.phase
    watch_level = ay + (watch.margin if watch is not None else 0.0)
    t_si = starts["t"].to_numpy(dtype=float)
    enter = [int(math.floor(ti / dt_si)) for ti in t_si]
    angles = starts["angle"].to_numpy(dtype=float) if "angle" in starts.columns else None
    n0 = min(enter)
    watch_from = [n0] * engine.n
    entries: list[tuple[int, int, BodyState]] = []
    for i, row in enumerate(starts.itertuples(index=False)):
        s_back = enter[i] * dt - row.t / T    # in (-dt, 0]
        xb, yb, vxb, vyb = grid_start(i, row, enter[i], dt, u, law, ay, w, ph, dt_si)
        vxh, vyh = law.velocity(-0.5 * dt, vxb, vyb)
        # spin at t_a - dt/2: exact decay e^{-k_r s} over the flight s = s_back - dt/2 (<= 0)
        spin_h = 0.0 if spins is None else spins[i] * T * math.exp(-engine.kr * (s_back - 0.5 * dt))
        # a grain's angle at t_a: the start angle turned back by the spin over s_back
        ang = 0.0 if angles is None else angles[i] + (0.0 if spins is None else spins[i] * T * s_back)
        entries.append((enter[i], i, BodyState(xb, yb, vxh, vyh, ang, spin_h)))
        if watch is not None:
            s_w = law.time_to_level(yb, vxb, vyb, watch_level)
            watch_from[i] = enter[i] + max(0, int(s_w / dt) - watch.lead_steps)
    # parked bodies fall freely until they enter: start them high enough never to reach the plate
    wait = (max(enter) - n0) * dt
    park = watch_level + engine.park_clearance + 0.5 * law.gn * wait * wait
    entries.sort(key=lambda e: (e[0], e[1]))
    for a, i, state in entries:
        engine.set_body(i, state if a == n0 else BodyState(0.0, park, 0.0, 0.0))
    return n0, [e for e in entries if e[0] > n0], watch_from
