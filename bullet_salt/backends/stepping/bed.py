"""Beds of grains on the fixed-step recorder (issue 25; docs/beds.md): what every engine's bed
shares. The engine's side is rule 9 of :mod:`.engine` (``place_grains``, ``grain_arrays``,
``settling``, ``bed_counts``); this module holds no engine handle.

- :func:`pack_grains`: the initial packing, drawn from the run's seed: a jittered lattice of
  non-overlapping grains over the strip, layer after layer, the last layer a random subset;
- :func:`settle_steps`, :func:`settle`: the packing falls and settles under gravity on the still
  plate (held at the top of its stroke, where the drive starts with zero velocity), restitution 0;
  then each grain gets a seeded random velocity, uniform in ±``Bed.agitation`` A ω per component
  (identical grains out of contact that start alike move in lockstep forever: the plate is
  uniform and the engines' arithmetic does not depend on x);
- :class:`BedSampler`: the recorder's ``sampler`` (every ``Bed.sample_interval``): the periodic
  seam (a grain past x = ±L/2 is moved by L, its rows keep the unwrapped x) and one row of the
  bed's state (:data:`STATE_COLUMNS`);
- :func:`run_bed`: packing, settling, the recorder over the bed, the final-state check; the
  bed's record (``attrs["bed"]``).

Boundaries. Neither engine has periodic boundaries: the strip is periodic in x by moving grains
(at most ``sample_interval`` late: a grain may stand up to v dt_sample past the end) and by
periodic images. Every grain within a margin (2 D plus its drift until the next sample) of the
+L/2 end has a *twin*, a body of its own at x - L, whose position and velocity are copied from
the grain before each step and whose contact impulses (with the grains near -L/2) are added to
the grain's velocity after it: contacts across the seam are seen, each pair once. What is
missed: the twin's impulse is solved apart from the grain's own contacts at its end (in the same
step, not jointly: exact for a binary collision, a one-step splitting inside a dense pack), the
twin's position correction is dropped (the partner grain's is kept), and a grain beyond the
margin at the moment of a sample, or beyond the pool of twins (``twin_overflow``), has none.
:class:`BedSampler` counts the pairs closer than D within the strip (``contacts``) and across
the seam (``seam_contacts``). A grain moved across the seam lands where its twin was; overlaps
of grains moved at the last sample are counted as ``seam_overlaps``, apart from the monitor's
``grain_overlap``. Across the strip the bed lies between two side walls.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from .engine import Engine
from .recorder import FixedStepRecorder

__all__ = ["BED_SEED_KEY", "OVERLAP_FRACTION", "PACKING_SPACING", "STATE_COLUMNS", "BedSampler",
           "drive_start_step", "overlap_tolerance", "pack_grains", "run_bed", "sample_every", "settle",
           "settle_steps", "twin_margin", "twin_pool"]

#: spawn key of the packing's random stream (``SeedSequence(seed, spawn_key=(BED_SEED_KEY,))``:
#: independent of the per-particle start streams of ``simulate``, which use (i,))
BED_SEED_KEY = 2 ** 31 - 25
#: lattice spacing of the initial packing [D]; each grain is jittered by up to 0.45 of the gap
PACKING_SPACING = 1.25
#: the stated grain-grain overlap tolerance: OVERLAP_FRACTION D + 4 A ω dt (:func:`overlap_tolerance`)
OVERLAP_FRACTION = 0.01
#: the bed's state, one row per sample (SI; docs/beds.md): time; mean unwrapped x and mean
#: velocities; mean centre height above the plate, top of the bed (highest grain top), the
#: expansion (mean centre height over its value after settling); the granular temperature
#: (mean squared velocity fluctuation per component); plate contacts in the last step, grain-grain
#: collisions so far; the grain pairs closer than D the engine sees (``contacts``) and those across
#: the periodic seam it cannot see (``seam_contacts``); the largest overlap in the sample
STATE_COLUMNS = ("t", "x_mean", "vx_mean", "vy_mean", "height_mean", "height_top", "expansion",
                 "temperature", "plate_contacts", "grain_collisions", "contacts", "seam_contacts",
                 "max_overlap")


def sample_every(scene: Any, dt_si: float) -> int:
    """Steps between two samples of the bed (``Bed.sample_interval``, default 1/16 period)."""
    bed = scene.bed
    interval = bed.sample_interval if bed.sample_interval is not None else scene.plate.period / 16.0
    return max(1, int(round(interval / dt_si)))


def twin_margin(scene: Any, dt_si: float) -> float:
    """Grains within this distance [m] of the +L/2 end get a twin: 2 D (contact reach) plus 4 A ω
    times the time between samples (their drift until the next assignment), at most L/3."""
    drift = 4.0 * scene.plate.speed_amplitude * sample_every(scene, dt_si) * dt_si
    return min(2.0 * scene.particle.diameter + drift, scene.bed.length / 3.0)


def twin_pool(scene: Any, dt_si: float) -> int:
    """Twin bodies an engine creates: twice the grains expected within the margin, plus 8 (at
    most one per grain); a grain beyond the pool gets none (``twin_overflow``)."""
    bed = scene.bed
    expected = bed.grains * twin_margin(scene, dt_si) / bed.length
    return int(min(bed.grains, math.ceil(2.0 * expected) + 8))


def overlap_tolerance(scene: Any, dt: float) -> float:
    """The largest grain-grain overlap [m] a bed run may show: OVERLAP_FRACTION D + 4 A ω dt
    (two grains approach at up to about 2 A ω each within the step before their contact is
    found; both engines remove an overlap in the next step: PyBullet's split impulse, the
    MuJoCo bed's position projection)."""
    return OVERLAP_FRACTION * scene.particle.diameter + 4.0 * scene.plate.speed_amplitude * dt


def pack_grains(scene: Any, seed: int, length_unit: float) -> np.ndarray:
    """Centres [n, 3] (x, cross, height above the plate's top) [L] of the scene's bed before
    settling: lattice sites spaced at least :data:`PACKING_SPACING` D over the strip (periodic
    in x, within the walls across), layer on layer from just above the plate, the last layer a
    random subset, each grain jittered by up to 0.45 of the lattice gap (no two overlap), all
    drawn from ``SeedSequence(seed, spawn_key=(BED_SEED_KEY,))``."""
    bed, d = scene.bed, scene.particle.diameter / length_unit
    lx, w = bed.length / length_unit, bed.width / length_unit
    s = PACKING_SPACING * d
    nx = max(1, int(math.floor(lx / s)))
    ny = max(1, int(math.floor((w - d) / s)) + 1)
    sx = lx / nx
    sy = (w - d) / (ny - 1) if ny > 1 else 0.0
    gap = min(sx, sy if ny > 1 else math.inf, s) - d
    jit = 0.45 * gap
    per_layer = nx * ny
    n = bed.grains
    layers = int(math.ceil(n / per_layer))
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(BED_SEED_KEY,)))
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    site_x = (-0.5 * lx + (ix.ravel() + 0.5) * sx)
    site_y = (-0.5 * (w - d) + iy.ravel() * sy) if ny > 1 else np.zeros(per_layer)
    out = np.empty((n, 3))
    k = 0
    for layer in range(layers):
        take = min(per_layer, n - k)
        idx = np.arange(per_layer) if take == per_layer else np.sort(rng.choice(per_layer, take, replace=False))
        z = 0.5 * d + jit + 0.01 * d + layer * s
        out[k:k + take, 0] = site_x[idx]
        out[k:k + take, 1] = site_y[idx]
        out[k:k + take, 2] = z
        k += take
    out += rng.uniform(-jit, jit, size=(n, 3))
    half_y = 0.5 * (w - d)
    np.clip(out[:, 1], -half_y, half_y, out=out[:, 1])
    return out


def drive_start_step(scene: Any, dt_si: float) -> int:
    """The grid step at which the drive starts: the first one at or after the top of the
    plate's stroke (ω t + φ = π/2 mod 2π), where its normal velocity is zero, so that the
    still plate the bed settled on starts moving without a jump in velocity."""
    p = scene.plate
    t0 = ((0.5 * math.pi - p.phase) % (2.0 * math.pi)) / p.omega
    return int(math.ceil(t0 / dt_si - 1e-9))


def settle_steps(scene: Any, dt_si: float, pos: np.ndarray, length_unit: float) -> int:
    """Steps of settling: ``Bed.settle_time`` or, by default, 4 free-fall times of the highest
    grain (sqrt(2 h / g), h its height [m]) and at least 0.01 s, in steps of ``dt_si``."""
    bed = scene.bed
    if bed.settle_time is not None:
        return int(math.ceil(bed.settle_time / dt_si))
    h = float(pos[:, 2].max()) * length_unit
    t = max(0.01, 4.0 * math.sqrt(2.0 * h / scene.gravity))
    return int(math.ceil(t / dt_si))


def settle(engine: Engine, scene: Any, n_steps: int, step0: int, wrap: Any = None, every: int = 1) -> None:
    """``n_steps`` steps with the plate held still at its pose of step ``step0`` (the velocity
    the solver sees: zero plus the engine's offsets), restitution 0 (``engine.settling``);
    ``wrap(pos)`` (the periodic seam) every ``every`` steps."""
    u, p = engine.units, scene.plate
    t = step0 * engine.dt
    th = p.omega * u.time * t + p.phase
    xs = p.ax / u.length * math.sin(th + p.phase_x)
    ys = p.ay / u.length * math.sin(th)
    dzx, dz = engine.plate_velocity_offsets()
    advance = engine.stepper(set())
    engine.settling(True)
    try:
        for k in range(n_steps):
            if wrap is not None and k % every == 0:
                wrap(engine.grain_arrays()[0])
            advance(xs, ys, dzx, dz)
    finally:
        engine.settling(False)


class BedSampler:
    """The recorder's ``sampler`` for a bed (rule 9): before the step it is called at, it moves
    grains past the periodic seam (by a multiple of the strip length L, added to the recorder's
    x offsets so that rows keep the unwrapped x) and records one row of :data:`STATE_COLUMNS`
    (internal units; :meth:`table` converts). Returns the next step to be called at."""

    def __init__(self, engine: Engine, rec: FixedStepRecorder, scene: Any, every: int):
        u = engine.units
        self.engine, self.rec, self.every = engine, rec, max(1, int(every))
        self.lx = scene.bed.length / u.length
        self.w = scene.bed.width / u.length
        self.r = 0.5 * scene.particle.diameter / u.length
        p = scene.plate
        self.ay, self.wt, self.ph = p.ay / u.length, p.omega * u.time, p.phase
        self.rows: list[tuple[float, ...]] = []
        self.h0 = math.nan
        self.margin = twin_margin(scene, engine.dt * u.time) / u.length

    def wrap(self, pos: np.ndarray) -> None:
        """Move every grain whose centre is past x = ±L/2 back by a multiple of L (``pos``
        updated in place, the recorder's x offsets by the same shift)."""
        lx, eng, off = self.lx, self.engine, self.rec.x_offset
        moved = np.flatnonzero(np.abs(pos[:, 0]) > 0.5 * lx).tolist()
        for i in moved:
            dx = lx * round(pos[i, 0] / lx)
            eng.shift_body(i, dx)
            off[i] += dx
            pos[i, 0] -= dx
        # until the next sample, overlaps of these grains are the seam's (a grain moved onto one
        # it could not see across the seam): counted apart from the plausibility monitor's
        eng.seam_grains = set(moved)
        # the grains near +L/2 get their periodic images (twins) at x - L until the next sample
        eng.assign_twins(np.flatnonzero(pos[:, 0] > 0.5 * lx - self.margin))

    def contacts(self, pos: np.ndarray) -> tuple[int, int, float]:
        """(pairs closer than D, pairs closer than D only across the periodic seam, largest
        overlap 2r - distance [L], 0 if none) of the centres ``pos``."""
        # lazy: scipy.spatial is slow to import (docs/architecture.md, Imports); only beds need it
        from scipy.spatial import cKDTree
        d = 2.0 * self.r
        lo = pos.min(axis=0)
        span = np.maximum(pos.max(axis=0) - lo, d)
        q = pos - lo
        direct = cKDTree(q).query_pairs(d, output_type="ndarray")
        box = 4.0 * span + 4.0 * d
        box[0] = self.lx
        qp = q.copy()
        qp[:, 0] = np.mod(pos[:, 0] + 0.5 * self.lx, self.lx)
        wrapped = cKDTree(qp, boxsize=box).query_pairs(d, output_type="ndarray")
        over = 0.0
        if len(wrapped):
            diff = qp[wrapped[:, 0]] - qp[wrapped[:, 1]]
            diff[:, 0] -= self.lx * np.round(diff[:, 0] / self.lx)
            over = max(0.0, float(d - np.sqrt((diff * diff).sum(axis=1)).min()))
        return len(direct), max(0, len(wrapped) - len(direct)), over

    def state(self, step_n: int, pos: np.ndarray, vel: np.ndarray) -> tuple[float, ...]:
        """One state row at the step's start (internal units)."""
        t = step_n * self.engine.dt
        ys = self.ay * math.sin(self.wt * t + self.ph)
        xu = pos[:, 0] + np.asarray(self.rec.x_offset)
        h = pos[:, 2] - ys
        hm = float(h.mean())
        if not math.isfinite(self.h0):
            self.h0 = hm
        v = vel - vel.mean(axis=0)
        counts = self.engine.bed_counts()
        n_direct, n_seam, over = self.contacts(pos)
        return (t, float(xu.mean()), float(vel[:, 0].mean()), float(vel[:, 2].mean()), hm,
                float(h.max()) + self.r, hm / self.h0, float((v * v).sum(axis=1).mean() / 3.0),
                float(counts["plate_contacts"]), float(counts["grain_collisions"]), float(n_direct),
                float(n_seam), over)

    def __call__(self, step_n: int) -> int:
        pos, vel = self.engine.grain_arrays()
        self.wrap(pos)
        self.rows.append(self.state(step_n, pos, vel))
        return step_n + self.every

    def table(self) -> dict[str, list[float]]:
        """The samples as SI columns (:data:`STATE_COLUMNS`; JSON-ready lists)."""
        u = self.engine.units
        scale = {"t": u.time, "x_mean": u.length, "vx_mean": u.velocity, "vy_mean": u.velocity,
                 "height_mean": u.length, "height_top": u.length, "temperature": u.velocity ** 2,
                 "max_overlap": u.length}
        arr = np.asarray(self.rows, dtype=float).reshape(-1, len(STATE_COLUMNS))
        return {c: (arr[:, j] * scale.get(c, 1.0)).tolist() for j, c in enumerate(STATE_COLUMNS)}


def run_bed(engine: Engine, scene: Any, n_bounces: float, skip: int, t_end: float | None,
            dt_si: float, max_steps: int | None, seed: int, depth: float
            ) -> tuple[list, list[str], dict[str, Any], dict[str, Any]]:
    """A bed's run: packing from ``seed`` (:func:`pack_grains`), settling (:func:`settle`), the
    agitation (``Bed.agitation``; seeded), then the recorder from the drive's start step (:func:`drive_start_step`) with the
    :class:`BedSampler`, and the final-state check at ``depth`` [L]. Returns (rows per grain,
    ended_by per grain, counters, the bed's record for ``attrs["bed"]``: its settings, the
    settling, the collision counts and the state columns)."""
    import scipy.spatial  # noqa: F401  (imported here, not on the first sample inside the timed loop)
    u, bed = engine.units, scene.bed
    pos = pack_grains(scene, seed, u.length)
    step0 = drive_start_step(scene, dt_si)
    t0 = step0 * engine.dt
    ys0 = scene.plate.ay / u.length * math.sin(scene.plate.omega * u.time * t0 + scene.plate.phase)
    pos[:, 2] += ys0                      # heights above the plate's top at the drive's start
    engine.place_grains(pos, np.zeros_like(pos))
    n_settle = settle_steps(scene, dt_si, pos - [0.0, 0.0, ys0], u.length)
    rec = FixedStepRecorder(engine, scene, n_bounces, skip)
    sampler = rec.sampler = BedSampler(engine, rec, scene, sample_every(scene, dt_si))
    settle(engine, scene, n_settle, step0, sampler.wrap, sampler.every)
    rec.x_offset[:] = [0.0] * engine.n          # the run's x starts where the settled bed lies
    p_settled, v_settled = engine.grain_arrays()
    ke = 0.5 * float((v_settled * v_settled).sum(axis=1).mean())
    if bed.agitation > 0.0:               # independent grains: not in lockstep (docs/beds.md)
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(BED_SEED_KEY, 1)))
        amp = bed.agitation * scene.plate.speed_amplitude / u.velocity
        engine.place_grains(p_settled, v_settled + rng.uniform(-amp, amp, size=v_settled.shape))
    rows, ends, counters = rec.run(None, t_end, dt_si, max_steps, None, placed_step=step0)
    rec.check_final_states(depth)
    counts = engine.bed_counts()
    record = {
        "grains": bed.grains, "length": bed.length, "width": bed.width,
        "wall_friction": bed.wall_friction,
        "coverage": bed.grains * 0.25 * math.pi * scene.particle.diameter ** 2 / (bed.length * bed.width),
        "boundaries": "periodic in x (grains moved across the seam at each sample), side walls across",
        "seed": int(seed),
        "drive_start_s": t0 * u.time,
        "agitation": bed.agitation,
        "settle": {"steps": n_settle, "time_s": n_settle * dt_si, "restitution": 0.0,
                   "mean_kinetic_energy_per_mass_m2_s2": ke * u.velocity ** 2,
                   "height_mean_m": float((p_settled[:, 2] - ys0).mean()) * u.length},
        "sample_every_steps": sampler.every,
        "collisions": {"grain_grain": int(counts["grain_collisions"]),
                       "grain_wall": int(counts["wall_collisions"]),
                       "per_grain": [int(c) for c in counts["per_grain"]]},
        "seam_overlaps": int(counts["seam_overlaps"]),
        "twins": {"pool": int(counts["twin_pool"]), "margin_m": sampler.margin * u.length,
                  "overflow": int(counts["twin_overflow"])},
        "overlap_tolerance_m": engine.overlap_tolerance * u.length,
        "max_overlap_m": counts["max_overlap"] * u.length,
        "state": sampler.table(),
    }
    return rows, ends, counters, record
