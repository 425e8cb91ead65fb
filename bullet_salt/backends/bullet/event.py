"""PyBullet's event stepping (``stepping="event"``): exact flights, one Bullet step exactly at
each contact instant, fixed steps only during contact intervals (docs/bullet.md, "Event
stepping"). Rows, row book and release rows are the stepping recorder's (:mod:`..stepping.rows`)."""
from __future__ import annotations

import math
import time as _time
from typing import Any

import pandas as pd

from ... import nonlinear_flight as nlf
from ...params import Scene
from ...physics import gravity_components, release_phases
from ..reference.contact import next_contact, params_vector
from ..stepping import END_NAMES, RestitutionScatter, RowBook, impact_row, release_row, rows_to_si
from ..stepping import rows as R
from .fixed import plate_velocity_offset, plate_velocity_offset_x
from .world import BulletWorld

__all__ = ["EVENT_PENETRATION", "EVENT_T_CAP", "EventRun", "run_event"]

#: penetration [L] given to a sphere placed at a predicted contact, so that Bullet's box-sphere
#: test reports the contact (distance <= 0); split impulse removes it without adding velocity
EVENT_PENETRATION = 1e-9


#: simulated seconds per sphere without t_end (event stepping)
EVENT_T_CAP = 100.0


class EventRun:
    """The event-stepping loop (``stepping="event"``), one sphere after another in a
    single-sphere world (each on its own clock).

    Flights are exact (closed form, the same law Bullet integrates with the exact drag
    coupling); the contact instant t_c is the exact first root of the gap. At t_c one Bullet
    step resolves the impact (:meth:`impact_step`): the sphere is placed touching the plate
    (penetration ``EVENT_PENETRATION``), with a stored velocity that Bullet's gravity and
    damping turn into the exact incoming velocity, and the plate is given its exact state at
    t_c. Bullet's solver (restitution, friction) produces the rebound, read back as vx_out,
    vy_out. If the next exact flight would be shorter than dt, the impact row gets
    ``contact=True`` and the sphere stays in Bullet, stepped at dt (plate driven as in fixed
    stepping) until a step without impulse at which the plate pulls away (exact normal force
    < 0) (:meth:`contact_interval`): the release, placed at the exact instant N fell through 0
    (not before the contact began); the next contact is searched from where N rises through
    0 again.
    """

    def __init__(self, world: BulletWorld, scene: Scene, n_bounces: int, skip: int,
                 dt_si: float, max_steps: int | None, scatter: RestitutionScatter | None = None):
        u, p = world.units, scene.plate
        self.scatter = scatter          # per-impact restitution: set just before each impact step
        self.particle = 0               # start row of the sphere being run
        self.world, self.scene = world, scene
        self.n_bounces, self.skip, self.dt_si = n_bounces, skip, dt_si
        self.P = params_vector(scene)
        self.cap = max_steps if max_steps is not None else int(math.ceil(100.0 / dt_si))
        self.L, self.T, self.V = u.length, u.time, u.velocity
        self.ax, self.ay = p.ax / u.length, p.ay / u.length
        self.w, self.phx = p.omega * u.time, p.phase_x
        self.drive_plate, self.step = world.hot_calls()
        gx, gn = gravity_components(scene.gravity, p.inclination)
        self.law_si = nlf.FlightLaw(gx, gn, scene.kdrag)          # exact flights between contacts [SI]
        self.gn_si = gn
        self.counters = {"unbracketed": 0, "steps": 0, "contact_queries": 0, "loop_s": 0.0,
                         "missed_contacts": 0, "presolve_error": 0.0}

    def impact_step(self, tc: float, vx1: float, vy1: float) -> tuple[list[float], float, float]:
        """One Bullet step at the exact contact instant tc [s] with incoming velocity (vx1,
        vy1) [m/s]: returns the impact row (x filled in by the caller) and Bullet's rebound
        (vx2, vy2) [L/T]."""
        world, counters = self.world, self.counters
        p = self.scene.plate
        ax, ay, w, V, dt = self.ax, self.ay, self.w, self.V, world.dt
        thc = p.omega * tc + p.phase
        sn, cs = math.sin(thc), math.cos(thc)
        snx, csx = (sn, cs) if not self.phx else (math.sin(thc + self.phx), math.cos(thc + self.phx))
        yc = ay * sn
        vsx, vsy = ax * w * csx, ay * w * cs
        # solver sees v_s(t_c): the plate's own gravity increment is added back
        self.drive_plate(ax * snx, yc, vsx - world.gx_bullet * dt, vsy + world.g_bullet * dt)
        vx1i, vy1i = vx1 / V, vy1 / V
        vxs, vzs = world.flight.velocity(-dt, vx1i, vy1i)          # Bullet's step turns it into v_in
        world.set_sphere(0, 0.0, yc - EVENT_PENETRATION, vxs, vzs)
        if self.scatter is not None:
            self.scatter.set(self.particle, 0)
        self.step()
        counters["steps"] += 1
        counters["contact_queries"] += 1
        cp = world.solved_contact()
        vx2, vy2 = world.sphere_velocity(0)
        if cp is None:
            counters["missed_contacts"] += 1
        else:
            jx, jz = world.velocity_change(cp)
            err = max(abs(vx2 - jx - vx1i), abs(vy2 - jz - vy1i)) / (max(ax, ay) * w or 1.0)
            counters["presolve_error"] = max(counters["presolve_error"], err)
        return impact_row(tc / self.T, thc, math.nan, yc, vx1i, vy1i, vx2, vy2, vsx, vsy), vx2, vy2

    def contact_interval(self, tc: float, x_base: float, t_stop: float
                         ) -> tuple[list[float], tuple[float, ...], float] | None:
        """Fixed steps at dt from the impact at tc [s] (sphere at x_base [L] then) until the
        release; returns (release row, flight state (t, x, y, vx, vy) [SI] after it, time from
        the release from which the next contact is searched [s]), or None at t_stop or the
        step cap."""
        world, counters, p = self.world, self.counters, self.scene.plate
        ax, ay, w, L, T, V = self.ax, self.ay, self.w, self.L, self.T, self.V
        dt, g, k, law = world.dt, world.g, world.k, world.flight
        omega, ph, phx = p.omega, p.phase, self.phx
        lag = world.settings.plate_velocity_lag
        dz = plate_velocity_offset(world)
        dzx = plate_velocity_offset_x(world)
        drive_plate, step = self.drive_plate, self.step
        tn = tc
        while True:
            tn += self.dt_si
            if tn >= t_stop or counters["steps"] >= self.cap:
                return None
            th = omega * tn + ph
            sn, cs = math.sin(th), math.cos(th)
            cs_l = math.cos(th - w * lag * dt)
            if phx or dzx:
                drive_plate(ax * math.sin(th + phx), ay * sn, ax * w * math.cos(th + phx - w * lag * dt) + dzx,
                            ay * w * cs_l + dz)
            else:
                drive_plate(ax * sn, ay * sn, ax * w * cs_l, ay * w * cs_l + dz)
            step()
            counters["steps"] += 1
            counters["contact_queries"] += 1
            # a release needs the plate to pull away (gap curvature > 0 for a particle
            # moving with it, i.e. normal force < 0 in the exact model) and no impulse
            if -g - k * ay * w * cs + ay * w * w * sn <= 0.0 or world.solved_contact() is not None:
                continue
            x_now, _, vx_now, vz_now = world.sphere_state(0)
            vx0 = law.velocity(-0.5 * dt, vx_now, vz_now)[0]
            x0 = x_now - dt * vx_now
            # The release (triggered by Bullet: a step without impulse while the exact N < 0)
            # is placed at the exact instant N fell through 0, at or before this step start
            # and not before the contact began (like impacts at the exact gap root); x, vx
            # are carried back to it with the drag law. The next contact is searched from
            # where N rises through 0 again (docs/bullet_vs_reference_C.md).
            th_fall, th_rise = release_phases(self.gn_si, self.scene.kdrag, p.ay, omega)
            back = (((omega * tn + ph) - th_fall) % (2.0 * math.pi)) / omega
            t_r = max(tn - back, tc)
            xb, _, vxb, _ = law.state((t_r - tn) / T, x0, 0.0, vx0, 0.0)
            th_r = omega * t_r + ph
            sn_r, cs_r = math.sin(th_r), math.cos(th_r)
            state = (t_r, (x_base + xb) * L, p.ay * sn_r, vxb * V, p.ay * omega * cs_r)
            s_from = ((th_rise - th_r) % (2.0 * math.pi)) / omega
            csx_r = cs_r if not phx else math.cos(th_r + phx)
            row = release_row(t_r / T, th_r, x_base + xb, vxb, sn_r, cs_r, csx_r, ax, ay, w)
            return row, state, s_from

    def sphere(self, start, t_end: float | None) -> str:
        """Run sphere ``self.particle`` from its start row (t, x, y, vx, vy) [SI] into the
        row book; returns its end reason."""
        world, counters, p = self.world, self.counters, self.scene.plate
        L, V, i, record = self.L, self.V, self.particle, self.book.record
        t0 = float(start.t)
        t_stop = t0 + EVENT_T_CAP if t_end is None else float(t_end)
        t, x, y, vx, vy = t0, float(start.x), float(start.y), float(start.vx), float(start.vy)
        s_from = 0.0
        while True:
            s = next_contact(self.P, t, y, vy, p.omega, p.phase, t_stop - t, s_from)
            s_from = 0.0
            if not math.isfinite(s) or counters["steps"] >= self.cap:
                return END_NAMES[1]
            tc = t + s
            xc, _, vx1, vy1 = self.law_si.state(s, x, y, vx, vy)
            row, vx2, vy2 = self.impact_step(tc, vx1, vy1)
            row[R.X] = xc / L
            if record(i, row):
                return END_NAMES[0]
            t, x, y, vx, vy = tc, xc, row[R.Y] * L, vx2 * V, vy2 * V
            if not math.isfinite(next_contact(self.P, t, y, vy, p.omega, p.phase, self.dt_si)):
                # flight of at least one step: park the sphere so that Bullet drops the pair
                world.park_sphere(0)
                continue
            row[R.CONTACT] = 1.0
            released = self.contact_interval(tc, xc / L, t_stop)
            if released is None:
                return END_NAMES[1]
            row, (t, x, y, vx, vy), s_from = released
            full = record(i, row)
            world.park_sphere(0)
            if full:
                return END_NAMES[0]

    def run(self, starts: pd.DataFrame, t_end: float | None) -> tuple[list, list[str], dict[str, Any]]:
        """Every sphere of ``starts``; returns (rows, ended_by, counters)."""
        world = self.world
        # Bullet refreshes a body's world inverse inertia only while stepping: until the first step
        # the sphere keeps the solid-sphere inertia of its creation (measured: a first-step impact
        # then removes 2/7 of the slip, like a rolling ball). One parked step makes it a mass point.
        world.park_sphere(0, collide=False)
        self.step()
        world.collide()
        t_loop = _time.perf_counter()
        self.book = RowBook(len(starts), self.n_bounces, self.skip)
        ends = []
        for i, start in enumerate(starts.itertuples(index=False)):
            self.particle = i
            ends.append(self.sphere(start, t_end))
        self.counters["loop_s"] = _time.perf_counter() - t_loop
        return self.book.rows, ends, self.counters


def run_event(world: BulletWorld, scene: Scene, starts: pd.DataFrame, n_bounces: int,
              t_end: float | None, skip: int, dt_si: float, max_steps: int | None,
              scatter: RestitutionScatter | None = None):
    """The event-stepping loop (:class:`EventRun`); returns what :func:`~.fixed.run_fixed` returns."""
    rows, ends, counters = EventRun(world, scene, n_bounces, skip, dt_si, max_steps,
                                    scatter).run(starts, t_end)
    u = world.units
    return rows_to_si(rows, scene, u, world.flight, world.rotating), ends, counters
