"""MuJoCo's bed of grains (issue 25; docs/beds.md): :class:`MujocoBed`, a
:class:`~.world.MujocoWorld` with one driven plate carrying two side walls and ``scene.bed.grains``
grains that collide with each other and with the walls (rule 9 of
:mod:`bullet_salt.backends.stepping.engine`), :func:`bed_model_xml`, :func:`check_bed` and
:func:`run_bed_fixed`.

Contacts. Grain-plate contacts are the single sphere's explicit pairs (one per grain); grains
collide with each other and with the walls through MuJoCo's collision detection (grain geoms
contype = conaffinity = 1, walls contype 0, conaffinity 1, priority 1), every grain geom with the
plate pair's contact parameters: ``solref = (0, -(1+e)/dt)`` (restitution e of the normal
relative velocity within a step, for any two bodies), friction μ, elliptic cone, margin 0; the
walls' own friction μ_w (condim 1, frictionless, when μ_w = 0). The friction correction
(``friction_correction=True``) treats every contact with its own pair's inverse masses (2/m
between grains): exact for a contact alone, approximate inside a network of contacts.

Twins (the periodic seam's images, docs/beds.md): bodies after the grains (contype 2,
conaffinity 1: they touch grains only), their state copied from their grains before each step
and their constraint forces (``qfrc_constraint``) added to the grains' velocities after it.

Penetration recovery (zero contact stiffness never pushes bodies apart): after the step a grain
penetrating the plate is lifted as the single sphere is; two overlapping grains are moved apart
along their contact normal, half the excess each; a grain in a wall is moved out (velocities
untouched, as Bullet's split impulse)."""
from __future__ import annotations

import math
from typing import Any, Callable

import mujoco
import numpy as np

from ...errors import RefusedSetting
from ...params import Scene
from ..stepping import ImpactReading, Units, overlap_tolerance, rows_to_si, run_bed, twin_pool
from .model import model_xml
from .settings import MujocoSettings
from .world import MujocoWorld

__all__ = ["WALL_HEIGHT", "MujocoBed", "bed_model_xml", "check_bed", "run_bed_fixed"]

#: side walls' height [D] (as PyBullet's)
WALL_HEIGHT = 200.0
#: geom kinds of a bed's model
PLATE, WALL, GRAIN = 0, 1, 2


def check_bed(scene: Scene, rotation: bool) -> None:
    """Refuse (:class:`RefusedSetting`) rotating grains with a bed (not modelled yet)."""
    if rotation:
        raise RefusedSetting("rotation=True with a bed is not modelled yet (the grains are mass points); "
                             "use rotation=False")


def _f(v: float) -> str:
    return repr(float(v))


def bed_model_xml(world: "MujocoBed", viscosity: float) -> str:
    """The MJCF of a bed: :func:`~.model.model_xml`'s options, one plate body (box ``p0`` and
    the walls ``w0``, ``w1``), the grains ``s{i}`` (three slide joints each) and the grain-plate
    pairs (module docstring)."""
    s, n, h, r, m = world.settings, world.n, world.dt, world.radius, world.mass
    e, mu, mu_w = world.restitution, world.friction, world.wall_friction
    head = model_xml(world, viscosity)
    head = head[:head.index("<worldbody>")]
    hx, hz = s.plate_half_extent, s.plate_half_thickness
    d = 2.0 * r
    wx, wh, wy = world.half_length + 4.0 * d, 0.5 * WALL_HEIGHT * d, world.half_width + d
    solref = f'solref="0 {_f(-(1.0 + e) / h)}" solimp="{" ".join(_f(x) for x in s.solimp)}"'
    wall_dim = 3 if mu_w > 0.0 else 1
    out = [head, '<worldbody>',
           f'<body name="plate0" gravcomp="1">'
           f'<joint name="px0" type="slide" axis="1 0 0" damping="0" armature="0"/>'
           f'<joint name="pz0" type="slide" axis="0 0 1" damping="0" armature="0"/>'
           f'<inertial pos="0 0 0" mass="{_f(world.plate_mass)}" diaginertia="1 1 1"/>'
           f'<geom name="p0" type="box" size="{_f(hx)} {_f(hx)} {_f(hz)}" pos="0 0 {_f(-hz)}" '
           f'contype="0" conaffinity="0"/>']
    for k, sign in enumerate((1.0, -1.0)):
        out.append(f'<geom name="w{k}" type="box" size="{_f(wx)} {_f(d)} {_f(wh)}" '
                   f'pos="0 {_f(sign * wy)} {_f(wh)}" contype="0" conaffinity="1" priority="1" '
                   f'condim="{wall_dim}" friction="{_f(max(mu_w, 0.0))} 0 0" {solref} margin="0" gap="0"/>')
    out.append('</body>')
    inertia, b = _f(world.inertia), _f(world.damping)
    for i in range(n):
        out.append(
            f'<body name="sphere{i}">'
            f'<inertial pos="0 0 0" mass="{_f(m)}" diaginertia="{inertia} {inertia} {inertia}"/>'
            f'<joint name="sx{i}" type="slide" axis="1 0 0" damping="{b}" armature="0"/>'
            f'<joint name="sy{i}" type="slide" axis="0 1 0" damping="{b}" armature="0"/>'
            f'<joint name="sz{i}" type="slide" axis="0 0 1" damping="{b}" armature="0"/>'
            f'<geom name="s{i}" type="sphere" size="{_f(r)}" contype="1" conaffinity="3" condim="3" '
            f'friction="{_f(mu)} {_f(mu)} 0" {solref} margin="0" gap="0"/></body>')
    for k in range(world.n_twins):        # periodic images: collide with grains only
        out.append(
            f'<body name="twin{k}">'
            f'<inertial pos="0 0 0" mass="{_f(m)}" diaginertia="{inertia} {inertia} {inertia}"/>'
            f'<joint name="tx{k}" type="slide" axis="1 0 0" damping="{b}" armature="0"/>'
            f'<joint name="ty{k}" type="slide" axis="0 1 0" damping="{b}" armature="0"/>'
            f'<joint name="tz{k}" type="slide" axis="0 0 1" damping="{b}" armature="0"/>'
            f'<geom name="t{k}" type="sphere" size="{_f(r)}" contype="2" conaffinity="1" condim="3" '
            f'friction="{_f(mu)} {_f(mu)} 0" {solref} margin="0" gap="0"/></body>')
    out.append('</worldbody><contact>')
    for i in range(n):
        out.append(
            f'<pair geom1="s{i}" geom2="p0" condim="3" friction="{_f(mu)} {_f(mu)} 0 0 0" '
            f'solref="0 {_f(-(1.0 + e) / h)}" '
            f'solreffriction="0 {_f(-1.0 / (s.friction_timescale * h))}" '
            f'solimp="{" ".join(_f(x) for x in s.solimp)}" margin="{_f(s.margin)}" gap="0"/>')
    out.append('</contact></mujoco>')
    return "\n".join(out)


class MujocoBed(MujocoWorld):
    """A MuJoCo model of a bed (module docstring; internal units): qpos holds the plate's x, z
    then each grain's x, y, z (slide joints, world axes)."""

    def __init__(self, scene: Scene, dt: float, settings: MujocoSettings, units: Units,
                 drag_coupling: str = "exact", friction_correction: bool = False):
        bed = scene.bed
        self.bed = bed
        self.half_length = 0.5 * bed.length / units.length
        self.half_width = 0.5 * bed.width / units.length
        self.wall_friction = bed.wall_friction
        self.n_twins = twin_pool(scene, dt)
        super().__init__(scene, bed.grains, dt, settings, units, drag_coupling, math.inf, friction_correction)
        self.watch = None                   # rule 9: every step's contacts are read
        self.recenter_distance = math.inf   # the bed's periodic seam moves grains instead
        self.overlap_tolerance = overlap_tolerance(scene, dt) / units.length
        m = self.model
        kind = np.full(m.ngeom, GRAIN, dtype=np.int64)
        self.plate_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "p0")
        kind[self.plate_geom] = PLATE
        for k in range(2):
            kind[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"w{k}")] = WALL
        self.twin_geoms = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"t{k}")
                                    for k in range(self.n_twins)], dtype=np.int64)
        self.geom_kind = kind                  # twins are grains (of the grain they image)
        start = 2 + 3 * self.n
        d = self.data
        self.twin_qpos = d.qpos[start:start + 3 * self.n_twins].reshape(self.n_twins, 3)
        self.twin_qvel = d.qvel[start:start + 3 * self.n_twins].reshape(self.n_twins, 3)
        self.twin_frc = d.qfrc_constraint[start:start + 3 * self.n_twins].reshape(self.n_twins, 3)
        self.twin_of = np.empty(0, dtype=np.int64)       # grain of each active twin
        self.twin_overflow = 0
        self._twin_dv: dict[int, np.ndarray] = {}
        self.park = np.zeros((self.n_twins, 3))
        self.park[:, 0] = 6.0 * self.radius * np.arange(self.n_twins)
        self.park[:, 2] = 1e4
        self.twin_qpos[:] = self.park
        self.pair_solref = m.pair_solref.copy()
        self.geom_solref = m.geom_solref.copy()
        inv_m = 1.0 / self.mass
        self.inv_grain_pair = 2.0 * inv_m
        self.inv_wall = inv_m + 1.0 / self.plate_mass
        self.grain_collisions = self.wall_collisions = self.plate_contacts = 0
        self.per_grain = np.zeros(bed.grains, dtype=np.int64)
        self.max_overlap = 0.0
        self.seam_overlaps = 0
        self.seam_grains: set[int] = set()      # moved across the seam at the last sample
        self._pairs = np.empty(0, dtype=np.int64)
        self._walls = np.empty(0, dtype=np.int64)
        self._loaded: set[int] = set()

    def plate_count(self, n: int) -> int:
        return 1

    def model_text(self, viscosity: float) -> str:
        return bed_model_xml(self, viscosity)

    # --- rule 9 ---------------------------------------------------------------------------------
    def place_grains(self, pos: np.ndarray, vel: np.ndarray) -> None:
        self.sphere_qpos[:, :3] = pos
        self.sphere_qvel[:, :3] = vel

    def grain_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return self.sphere_qpos[:, :3].copy(), self.sphere_qvel[:, :3].copy()

    def settling(self, on: bool) -> None:
        """Restitution 0 for every contact while the bed settles (``on``): the normal damping of
        the plate pairs and the geoms set to 1/dt; restored after."""
        m = self.model
        if on:
            m.pair_solref[:, 1] = -1.0 / self.dt
            m.geom_solref[:, 1] = -1.0 / self.dt
        else:
            m.pair_solref[:] = self.pair_solref
            m.geom_solref[:] = self.geom_solref

    def assign_twins(self, grains: np.ndarray) -> None:
        """Give ``grains`` (near the +L/2 end) twins until the next call; the other twins parked
        at rest; a twin's geom counts as its grain's (contacts, recovery)."""
        k = min(len(grains), self.n_twins)
        self.twin_overflow += len(grains) - k
        self.sphere_of_geom[self.twin_geoms] = -1
        self.twin_of = np.asarray(grains[:k], dtype=np.int64)
        self.sphere_of_geom[self.twin_geoms[:k]] = self.twin_of
        self.twin_qpos[k:] = self.park[k:]
        self.twin_qvel[k:] = 0.0

    def stepper(self, watched: set[int]) -> Callable[[float, float, float, float], int]:
        """The single sphere's ``advance`` with the twins: their grains' states copied (at x - L)
        before the step, their constraint impulses added to the grains after it."""
        inner = super().stepper(watched)
        sq, sv, tq, tv, tf = self.sphere_qpos, self.sphere_qvel, self.twin_qpos, self.twin_qvel, self.twin_frc
        lx, scale, dvs = 2.0 * self.half_length, self.dt / self.mass, self._twin_dv

        def advance(xs, ys, vxs, vys):
            g = self.twin_of
            dvs.clear()
            if len(g):
                k = len(g)
                tq[:k] = sq[g, :3]
                tq[:k, 0] -= lx
                tv[:k] = sv[g, :3]
            ncon = inner(xs, ys, vxs, vys)
            if len(g) and ncon:
                dv = tf[:len(g)] * scale
                hit = np.flatnonzero(np.abs(dv).sum(axis=1) > 0.0)
                if len(hit):
                    np.add.at(sv[:, :3], g[hit], dv[hit])
                    for j in hit.tolist():
                        dvs[int(g[j])] = dvs.get(int(g[j]), 0.0) + dv[j]
            return ncon
        return advance

    def bed_counts(self) -> dict[str, Any]:
        return {"grain_collisions": self.grain_collisions, "wall_collisions": self.wall_collisions,
                "per_grain": self.per_grain, "max_overlap": self.max_overlap,
                "seam_overlaps": self.seam_overlaps, "plate_contacts": self.plate_contacts,
                "twin_pool": self.n_twins, "twin_overflow": self.twin_overflow}

    def contact_masses(self, j: int) -> tuple[float, float, float, float]:
        """(inverse masses normal, tangent x, tangent y, μ) of contact j (the friction correction)."""
        con = self.data.contact
        k1, k2 = self.geom_kind[con.geom1[j]], self.geom_kind[con.geom2[j]]
        mu = float(con.friction[j, 0])
        if k1 == GRAIN and k2 == GRAIN:
            a = self.inv_grain_pair
            return a, a, a, mu
        if PLATE in (k1, k2):
            return self.inv_mass_normal, self.inv_mass_tangent_x, self.inv_mass_tangent_y, mu
        return self.inv_wall, self.inv_wall, self.inv_wall, mu

    # --- contacts, impacts, recovery -------------------------------------------------------------
    def _classify(self, ncon: int):
        """(grain of geom1, grain of geom2, kinds 1 and 2) of the first ``ncon`` contacts."""
        con = self.data.contact
        g1, g2 = con.geom1[:ncon], con.geom2[:ncon]
        return self.sphere_of_geom[g1], self.sphere_of_geom[g2], self.geom_kind[g1], self.geom_kind[g2]

    def contact_query(self, monitor: dict[str, Any]) -> Callable[[float], dict[int, None]]:
        """``contacts(t)``: {grain: None} of the grains whose plate contact carried a positive
        normal force in the last step; grain-grain and wall contacts counted on the way."""
        d, u, tol, n = self.data, self.units, self.overlap_tolerance, self.n
        counts, first = monitor["counts"], monitor["first"]
        counts.setdefault("grain_overlap", 0)

        def contacts(t):
            ncon = d.ncon
            if not ncon:
                self._pairs = self._walls = np.empty(0, dtype=np.int64)
                self._loaded = set()
                self.plate_contacts = 0
                return {}
            con = d.contact
            adr = con.efc_address[:ncon]
            active = adr >= 0
            active[active] = d.efc_force[adr[active]] > 0.0
            s1, s2, k1, k2 = self._classify(ncon)
            plate = active & ((k1 == PLATE) | (k2 == PLATE))
            grain = active & (k1 == GRAIN) & (k2 == GRAIN)
            wall = active & ~plate & ~grain
            now = {int(g): None for g in np.where(k1[plate] == GRAIN, s1[plate], s2[plate])}
            a, b = s1[grain], s2[grain]
            keys = np.unique(np.minimum(a, b) * n + np.maximum(a, b))
            new = np.setdiff1d(keys, self._pairs, assume_unique=True)
            if len(new):
                self.grain_collisions += len(new)
                np.add.at(self.per_grain, new // n, 1)
                np.add.at(self.per_grain, new % n, 1)
            wg = np.unique(np.where(k1[wall] == GRAIN, s1[wall], s2[wall]))
            self.wall_collisions += len(np.setdiff1d(wg, self._walls, assume_unique=True))
            self._pairs, self._walls = keys, wg
            self._loaded = set(a.tolist()) | set(b.tolist()) | set(wg.tolist())
            if grain.any():
                over = -con.dist[:ncon][grain]
                if self.seam_grains:        # overlaps of grains just moved across the seam
                    seam = np.isin(a, list(self.seam_grains)) | np.isin(b, list(self.seam_grains))
                    self.seam_overlaps += int((seam & (over > tol)).sum())
                    over = over[~seam] if (~seam).any() else np.zeros(1)
                worst = float(over.max())
                self.max_overlap = max(self.max_overlap, worst)
                bad = int((over > tol).sum())
                if bad:
                    counts["grain_overlap"] += bad
                    first.setdefault("grain_overlap", f"step at t = {t * u.time!r} s: grain overlap "
                                                      f"{worst * u.length!r} m")
            self.plate_contacts = len(now)
            return now

        return contacts

    def read_impact(self, i: int, handle: Any) -> ImpactReading:
        """The single sphere's reading (MuJoCo's pre-solve velocity v - dt qacc is the grain's
        velocity before every impulse of the step), ``loaded`` if other grains or a wall pushed it."""
        rd = super().read_impact(i, handle)
        dv = self._twin_dv.get(i)
        if dv is not None:             # the twin's impulse, added after the step, is not in qacc
            rd = rd._replace(vx_pre=rd.vx_pre - dv[0], vy_pre=rd.vy_pre - dv[2])
        return rd._replace(loaded=1.0 if i in self._loaded else 0.0)

    def lift(self, ncon: int, before: bool) -> None:
        """Penetration recovery after the step (module docstring): grains in the plate lifted
        (their z before the lift kept for :meth:`read_impact`), overlapping grains moved apart
        along the normal by half the excess each, grains in a wall moved out."""
        con, sq, eps = self.data.contact, self.sphere_qpos, self.settings.recovery_residual
        self._lifted.clear()
        pre = self._pre_lift
        pre.clear()
        dist = con.dist[:ncon]
        deep = np.flatnonzero(dist < -eps)
        if not len(deep):
            return
        s1, s2, k1, k2 = self._classify(ncon)
        excess = -(dist[deep] + eps)
        normal = con.frame[:ncon, :3][deep]          # from geom1 towards geom2
        moved = np.unique(np.concatenate([s1[deep], s2[deep]]))
        for g in moved[moved >= 0].tolist():
            pre.setdefault(g, float(sq[g, 2]))
        kk1, kk2, a, b = k1[deep], k2[deep], s1[deep], s2[deep]
        on_plate = (kk1 == PLATE) | (kk2 == PLATE)
        if on_plate.any():
            g = np.where(kk1[on_plate] == GRAIN, a[on_plate], b[on_plate])
            np.add.at(sq[:, 2], g, excess[on_plate])
        pair = (kk1 == GRAIN) & (kk2 == GRAIN)
        if pair.any():
            half = 0.5 * excess[pair][:, None] * normal[pair]
            np.add.at(sq[:, :3], a[pair], -half)
            np.add.at(sq[:, :3], b[pair], half)
        wall = ~on_plate & ~pair
        if wall.any():
            push = excess[wall][:, None] * normal[wall]
            g1 = kk1[wall] == GRAIN
            np.add.at(sq[:, :3], a[wall][g1], -push[g1])
            np.add.at(sq[:, :3], b[wall][~g1], push[~g1])


def run_bed_fixed(world: MujocoBed, scene: Scene, n_bounces: float, t_end: float | None, skip: int,
                  dt_si: float, max_steps: int | None, seed: int):
    """The shared bed run over this model; returns (data dict in SI, ended_by, counters, the
    bed's record)."""
    rows, ends, counters, record = run_bed(world, scene, n_bounces, skip, t_end, dt_si, max_steps, seed,
                                           world.settings.plate_half_thickness)
    counters["contact_steps"] = counters.pop("contact_queries")
    counters["corrections"] = world.corrections
    record["engine"] = {"grain_contacts": "MuJoCo collision detection, the plate pair's solref/solimp",
                        "penetration_recovery": "position projection after the step"}
    return rows_to_si(rows, scene, world.units, world.flight, False, loaded=True), ends, counters, record
