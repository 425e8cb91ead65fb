"""The fixed-step recorder: one step loop and one event machine for every time-stepping engine.

Every step lies on the grid t_n = n dt. Per step the recorder computes the plate's drive
(pose at t_n, velocity v_s(t_n - lag dt) plus the engine's offsets), calls the engine's
``advance`` once, and, on steps where some body may touch the plate, reads the engine's
contacts and turns them into events:

- impact: a body in flight gets a contact. The engine's reading (contact point at t_n,
  pre-solve velocity) defines the incoming exact flight; the impact time is the root of the
  exact gap y(t) - y_s(t) inside the step (:func:`~.grid.gap_root`). vx_in, vy_in are that
  flight at the root; vx_out, vy_out the post-solve velocity (at t_n + dt/2) carried back to
  the root with the exact flight law; x, y and the plate state at the root.
- contact: if the body is in contact again at the next step, the impact row gets
  ``contact=True`` and the body stays on the plate until a step without contact.
- release: the first step without contact after a contact interval; placed at that step's
  start t_n, with the velocity carried from t_n + dt/2 to t_n and y = y_s(t_n).

With a :class:`~.engine.WatchPolicy` contacts are read only while some body is "watched":
from a few steps before its exact flight (from the state read at its last event) descends to
the top of the plate stroke plus a margin. The engine side is :class:`~.engine.Engine` (its
rules are in :mod:`.engine`); the rows are :mod:`.rows`.

The step loop in :meth:`FixedStepRecorder.run` is one function on purpose: it runs once per
step (~1 µs of Python per step at N = 1), so its locals are bound before the loop and each
step makes exactly one call into the engine (``advance``) plus one contact query on watched
steps.
"""
from __future__ import annotations

import heapq
import math
import time as _time
from typing import Any

import numpy as np
import pandas as pd

from .engine import Engine
from .grid import entry_states, gap_root
from .rows import CONTACT, SPIN_IN, RowBook, impact_row, release_row

__all__ = ["CONTACT_MODE", "END_NAMES", "FLIGHT", "FixedStepRecorder", "PENDING", "monitor_counts",
           "wrap_angle"]

#: why a body's run ended: its n_bounces rows, or the end of the run (t_end or the step cap)
END_NAMES = ("n_bounces", "t_end")

#: body modes of the event machine: in flight, impact recorded (is the next step a contact
#: too?), resting or sliding on the plate
FLIGHT, PENDING, CONTACT_MODE = 0, 1, 2


def wrap_angle(a: float) -> float:
    """An angle [rad] wrapped into [-π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def monitor_counts() -> dict[str, Any]:
    """The in-loop plausibility counts (:data:`bullet_salt.plausibility.CHECKS` names the loop
    can find) and a description of the first find of each."""
    return {"counts": {"below_plate": 0, "non_finite": 0}, "first": {}}


class FixedStepRecorder:
    """The fixed-stepping loop over an :class:`~.engine.Engine` (this module's docstring).

    The per-body bookkeeping lives here; :meth:`run` is the step loop, and each event is one
    method (:meth:`impact`, :meth:`contact_begins`, :meth:`leave`). Rows are lists in
    internal units (:mod:`.rows`); rotating bodies carry spin_in, spin_out. ``scatter``: the
    per-impact restitution (:class:`~.scatter.RestitutionScatter`), set before each body's
    first impact and after each impact.
    """

    def __init__(self, engine: Engine, scene: Any, n_bounces: float, skip: int,
                 scatter: Any | None = None):
        u, p, n = engine.units, scene.plate, engine.n
        self.engine, self.scene, self.n = engine, scene, n
        self.scatter = scatter
        self.dt, self.law, self.kr = engine.dt, engine.flight, engine.kr
        self.rotating = engine.rotating
        self.grain = engine.grain
        self.ax, self.ay = p.ax / u.length, p.ay / u.length
        self.w, self.ph, self.phx = p.omega * u.time, p.phase, p.phase_x
        self.watch = engine.watch
        self.watch_level = self.ay + (self.watch.margin if self.watch is not None else 0.0)
        self.book = RowBook(n, n_bounces, skip)
        self.mode = [FLIGHT] * n
        self.last_impact_row: list[list[float] | None] = [None] * n
        self.x_offset = [0.0] * n               # accumulated recentering shifts [L]
        self.heap: list[tuple[int, int, int, int]] = []   # (step, generation, kind, body)
        self.gen = [0] * n                      # schedule generation per body (stale heap entries skipped)
        self.watched: set[int] = set()
        self.counters = {"unbracketed": 0, "steps": 0, "contact_queries": 0, "loop_s": 0.0}
        self.monitor = monitor_counts()         # the engine's query may count into it
        self.t_final = math.nan                 # time [T] after the last step
        # a bed (rule 9): rows carry the impact's ``loaded`` flag; ``sampler(step)`` (the bed's
        # state, its periodic seam) runs before each step it asks for and returns the next one
        self.loaded_column = bool(getattr(engine, "bed", None))
        self.sampler: Any = None

    # --- scheduling -------------------------------------------------------------------------
    def schedule(self, i: int, step_now: int) -> None:
        """Body i is in flight after step ``step_now``: decide when it must be watched.

        Above the watch level: unwatch until a lower bound of its descent time minus the lead.
        Below it but rising past it: stay watched, re-decide once it should be above.
        Otherwise stay watched until its next event. Without a watch policy: always watched."""
        if self.watch is None:
            return
        dt, watch_level, law = self.dt, self.watch_level, self.law
        st = self.engine.body_state(i)
        yb = st.y
        vx1, vz1 = law.velocity(0.5 * dt, st.vx, st.vy)      # velocity at the next grid time
        self.gen[i] += 1
        if yb > watch_level:
            s_w = law.time_to_level(yb, vx1, vz1, watch_level)
            if not math.isfinite(s_w):
                return                 # a non-finite state stays watched (the monitor counts it)
            nxt = step_now + 1 + int(s_w / dt) - self.watch.lead_steps
            if nxt > step_now + 1:
                self.watched.discard(i)
                heapq.heappush(self.heap, (nxt, self.gen[i], 0, i))
            return
        if vz1 > 0.0:
            ua, y_apex = law.apex(yb, vx1, vz1)
            if y_apex > watch_level:
                d = watch_level - yb
                disc = vz1 * vz1 - 2.0 * law.gn * d
                s_up = 2.0 * d / (vz1 + math.sqrt(disc)) if disc > 0.0 else ua
                heapq.heappush(self.heap, (step_now + 2 + int(s_up / dt), self.gen[i], 1, i))

    # --- events -----------------------------------------------------------------------------
    def impact(self, i: int, handle: Any, t: float) -> None:
        """A new contact of body i at the step starting at t: its impact row, then the body
        is recentred in x if it has gone far (the plate is uniform in x)."""
        engine, dt, law = self.engine, self.dt, self.law
        ax, ay, w, ph = self.ax, self.ay, self.w, self.ph
        rd = engine.read_impact(i, handle)
        x_n, y_n = rd.x, rd.y
        vx_n, vy_n = law.velocity(-rd.s_pre, rd.vx_pre, rd.vy_pre)   # incoming flight at t
        tc, ok = gap_root(t, dt, x_n, y_n, vx_n, vy_n, law, ay, w, ph)
        if not ok:
            self.counters["unbracketed"] += 1
        s_in = tc - (t + 0.5 * dt)
        xc, yc, vxi, vyi = law.state(tc - t, x_n, y_n, vx_n, vy_n)
        vxo, vyo = law.velocity(s_in, rd.vx_post, rd.vy_post)
        thc = w * tc + ph
        sc, cc = math.sin(thc), math.cos(thc)
        ccx = cc if not self.phx else math.cos(thc + self.phx)
        row = impact_row(tc, thc, xc + self.x_offset[i], ay * sc if ok else yc, vxi, vyi, vxo, vyo,
                         ax * w * ccx, ay * w * cc)
        if self.rotating:
            # both spins carried to t_c by the exact flight decay e^{-k_r s}
            row += [rd.spin_pre * math.exp(-self.kr * (tc - (t + rd.s_pre))),
                    rd.spin_post * math.exp(-self.kr * s_in)]
        if self.grain:
            # the angle at t carried to t_c (|t_c - t| <= dt) with the incoming spin
            row += [wrap_angle(rd.angle + (tc - t) * row[SPIN_IN]), rd.px_body, rd.py_body]
        if self.loaded_column:
            row.append(rd.loaded)
        self.book.record(i, row)
        self.last_impact_row[i] = row
        if abs(rd.x_now) > engine.recenter_distance:
            shift = round(rd.x_now / 8192.0) * 8192.0
            engine.shift_body(i, shift)
            self.x_offset[i] += shift
        self.mode[i] = PENDING
        self.gen[i] += 1
        if self.scatter is not None:
            self.scatter.set(i, i)

    def contact_begins(self, i: int) -> None:
        """Body i is in contact at the step after its impact: the impact row gets
        ``contact=True`` and the body stays on the plate until a step without contact."""
        row = self.last_impact_row[i]
        if row is not None:
            row[CONTACT] = 1.0
        self.mode[i] = CONTACT_MODE

    def leave(self, i: int, step_n: int, t: float, th: float, sn: float, cs: float) -> None:
        """Body i has no contact in the step starting at t (phase th = ωt + φ): after a
        contact interval this is its release, placed at t with the velocity carried from
        t + dt/2 to t and y = y_s(t); then it is in flight."""
        if self.mode[i] == CONTACT_MODE:
            dt = self.dt
            st = self.engine.body_state(i)
            vx0 = self.law.velocity(-0.5 * dt, st.vx, st.vy)[0]
            x0 = st.x - dt * st.vx
            csx = cs if not self.phx else math.cos(th + self.phx)
            row = release_row(t, th, x0 + self.x_offset[i], vx0, sn, cs, csx, self.ax, self.ay, self.w)
            if self.rotating:
                sp0 = st.spin * math.exp(self.kr * (0.5 * dt))
                row += [sp0, sp0]
            if self.grain:
                row += [wrap_angle(st.angle - dt * st.spin), math.nan, math.nan]
            if self.loaded_column:
                row.append(0.0)
            self.book.record(i, row)
        self.mode[i] = FLIGHT
        self.schedule(i, step_n)

    def contacts(self, now: dict[int, Any], before: dict[int, Any], step_n: int, t: float,
                 th: float, sn: float, cs: float) -> dict[int, Any]:
        """Turn one step's contacts ``now`` ({body: handle}) and the bodies in contact at the
        step before into events; returns the bodies in contact now."""
        mode = self.mode
        for i, handle in now.items():
            md = mode[i]
            if md == FLIGHT:
                self.impact(i, handle, t)
            elif md == PENDING:
                self.contact_begins(i)
        for i in before:
            if i not in now:
                self.leave(i, step_n, t, th, sn, cs)
        return now

    # --- the plausibility monitor's final-state check ------------------------------------------
    def check_final_states(self, depth: float) -> None:
        """Count bodies whose state after the last step is non-finite, or whose lowest point
        lies more than ``depth`` [L] below the plate surface (into ``self.monitor``)."""
        engine, mon, u, t = self.engine, self.monitor, self.engine.units, self.t_final
        ys = self.ay * math.sin(self.w * t + self.ph)
        for i in range(engine.n):
            x, yb, vx, vz = engine.body_state(i)[:4]
            if not all(map(math.isfinite, (x, yb, vx, vz))):
                mon["counts"]["non_finite"] += 1
                mon["first"].setdefault("non_finite", f"particle {i}: state {(x, yb, vx, vz)} after "
                                        f"the last step (t = {t * u.time!r} s)")
            elif yb < ys - depth:
                mon["counts"]["below_plate"] += 1
                mon["first"].setdefault("below_plate", f"particle {i}: bottom {yb * u.length!r} m, "
                                        f"{(ys - yb) * u.length!r} m below the plate after the last step")

    # --- the loop ---------------------------------------------------------------------------
    def run(self, starts: pd.DataFrame | None, t_end: float | None, dt_si: float, max_steps: int | None,
            spins: np.ndarray | None, placed_step: int = 0) -> tuple[list, list[str], dict[str, Any]]:
        """Step until every body has its rows, t_end or the step cap; returns (rows per body,
        ended_by per body, counters). ``spins``: initial spin per start [rad/s] (rotating
        bodies only). ``starts=None``: the engine has placed every body already (a settled
        bed, rule 9); all enter at step ``placed_step``, none parked."""
        engine, n, book = self.engine, self.n, self.book
        if starts is None:
            n0, entries, watch_from = placed_step, [], [placed_step] * n
        else:
            n0, entries, watch_from = entry_states(engine, self.scene, starts, dt_si, spins)
        if self.scatter is not None:
            for i in range(n):
                self.scatter.set(i, i)
        n_entered = 0
        next_entry = entries[0][0] if entries else -1     # one int compare per step in the loop
        end_step = None if t_end is None else int(math.ceil(t_end / dt_si))
        cap = max_steps if max_steps is not None else int(math.ceil(100.0 / dt_si))
        last_step = n0 + cap if end_step is None else min(end_step, n0 + cap)

        dt, w, ph, ax, ay = self.dt, self.w, self.ph, self.ax, self.ay
        lag = engine.plate_velocity_lag
        cl, sl = math.cos(w * lag * dt), math.sin(w * lag * dt)
        axw, ayw = ax * w, ay * w
        dzx, dz = engine.plate_velocity_offsets()   # plate velocity v_s(t - lag dt) + (dzx, dz)
        phx, wl = self.phx, w * lag * dt
        general = bool(phx) or dzx != 0.0         # elliptical drive or an offset in x
        sin, cos = math.sin, math.cos
        set_body = engine.set_body
        heap, gen, mode, watched = self.heap, self.gen, self.mode, self.watched
        advance = engine.stepper(watched)
        query = engine.contact_query(self.monitor)
        heap.extend(sorted((watch_from[i], 0, 0, i) for i in range(n)))
        heapq.heapify(heap)
        counters = self.counters
        in_contact_prev: dict[int, Any] = {}
        reason = 1 if book.n_done < n else 0
        sampler = self.sampler
        next_sample = n0 if sampler is not None else -1
        step_n = n0 - 1
        t_loop = _time.perf_counter()
        for step_n in range(n0, last_step if reason else n0):
            if step_n == next_entry:
                while n_entered < len(entries) and entries[n_entered][0] == step_n:
                    set_body(entries[n_entered][1], entries[n_entered][2])
                    n_entered += 1
                next_entry = entries[n_entered][0] if n_entered < len(entries) else -1
            if step_n == next_sample:
                next_sample = sampler(step_n)
            t = step_n * dt
            th = w * t + ph
            sn, cs = sin(th), cos(th)
            cs_l = cs * cl + sn * sl       # cos(th - w lag dt)
            if general:
                xs, vxs = ax * sin(th + phx), axw * cos(th + phx - wl) + dzx
            else:
                xs, vxs = ax * sn, axw * cs_l
            hit = advance(xs, ay * sn, vxs, ayw * cs_l + dz)
            while heap and heap[0][0] <= step_n:
                _, gi, kind, i = heapq.heappop(heap)
                if gi != gen[i]:
                    continue
                if kind == 0:
                    watched.add(i)
                elif mode[i] == FLIGHT:
                    self.schedule(i, step_n)
            if not watched or not (hit or in_contact_prev):
                continue
            counters["contact_queries"] += 1
            now = query(t)
            if now or in_contact_prev:
                in_contact_prev = self.contacts(now, in_contact_prev, step_n, t, th, sn, cs)
                if book.n_done == n:
                    reason = 0
                    break
        counters["loop_s"] = _time.perf_counter() - t_loop
        counters["steps"] = step_n + 1 - n0
        self.t_final = (step_n + 1) * dt
        counters["monitor"] = self.monitor
        ends = [END_NAMES[0] if book.done[i] else END_NAMES[reason] for i in range(n)]
        return book.rows, ends, counters
