"""Plausibility monitor: counts of event-table results the physics cannot produce (issue 11).

One backend-independent checker over the event table, run by :func:`bullet_salt.simulate` for
every backend, so a new backend gets it for free. A backend may add what the table cannot show
in ``df.attrs["monitor"]`` (all keys optional):

- ``counts``: {check name: int} found inside the backend (e.g. PyBullet's in-loop contacts),
  added to the table's counts; ``first``: {check name: description} of the first such finding;
- ``rebound_tolerance`` [m/s]: the backend's stated per-impact error bound of the rebound
  normal velocity (PyBullet fixed stepping: twice :func:`backends.bullet.impact_error_bound`);
- ``depth_allowance`` [m]: how far below the plate the backend's particles may legitimately be
  (PyBullet: the plate box's half thickness; see below).

Checks (:data:`CHECKS`; ``df.attrs["plausibility"]`` always has every name, zeros included):

``rebound_above_restitution``
    impact rows whose rebound normal speed relative to the plate exceeds what the plate can
    give: |vy_out - vsy| > e_max |vy_in - vsy| + tol. e_max = :func:`max_restitution` (the
    largest restitution the scene allows: e, or 1 with a per-impact scatter of e). tol =
    ``ROUNDOFF`` × (Aω + |vy_in| + |vsy|) + the backend's ``rebound_tolerance``. For a grain
    that is not a sphere (``Particle.shape``; docs/grains.md) the normal rebound is no bound
    (a corner impact turns spin into normal velocity): the check is its energy instead,
    impacts whose kinetic energy per mass in the plate frame, ½|v - v_s|² + ½ κ² ω² (κ² =
    I_z/m, the planar spin), grows by more than tol (|v_in - v_s| + κ|ω_in| + Aω). ROUNDOFF =
    1e-9: the exact reference evaluates Eq. (6) at the impact instant with a few dozen double
    operations (error ~1e-14 of the speeds involved; hard cases hold it to 1e-12 Aω), so 1e-9
    never trips on round-off, yet it is 1e4 times below the smallest physical error (the
    0.02 Aω target).
``non_finite``
    event rows with a NaN or infinite value in t, phase, x, y, vx_in, vy_in, vx_out, vy_out,
    vsx, vsy (and spin_in, spin_out when present), plus the backend's non-finite states.
``below_plate``
    event rows and final states (``attrs["final_state"]`` of runs that ended at t_end or at rest) whose y lies more than the stated
    depth D/2 + ``depth_allowance`` below the plate surface (rows: ay sin(phase); final states:
    ay sin(ωt + φ), widened by the round-off of ω t), plus the backend's own finds. D/2: a particle deeper than its radius has its centre inside the plate, where no
    contact law holds (the exact model never penetrates; PyBullet's table rows are placed on
    the plate at the impact root). PyBullet's spheres do penetrate inside a step, up to the
    relative speed times dt; its box contact stays correct while the sphere centre is above
    the box's mid-plane, so its allowance is the half thickness (deeper, the contact normal
    flips and the sphere is pushed through the plate).

A bed's table (``Scene.bed``, columns ``grain``, ``loaded``; docs/beds.md) adds the check
``grain_overlap`` (:data:`BED_CHECKS`): the backend's count of grain-grain contacts (per step and
pair) overlapping by more than its stated ``overlap_tolerance``; and its ``loaded`` impacts
(other grains or a wall pushed the grain in the same step, so the rebound is not the plate's
alone) are exempt from ``rebound_above_restitution``.

``strict=True`` in :func:`bullet_salt.simulate` raises :class:`ImplausibleResult`
(:mod:`bullet_salt.errors`; the command line's ``simulate --strict``: one line, exit code 3)
naming the first violation (particle, bounce, t, values).

Layer: an analysis module over the table (like :mod:`bullet_salt.stats`) that
:mod:`bullet_salt.simulate` runs; it imports only the ground floor and loads no engine.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from .errors import ImplausibleResult
from .params import Scene, max_restitution

__all__ = ["BED_CHECKS", "CHECKS", "ImplausibleResult", "evaluate", "max_restitution", "row_violations",
           "run_counts", "summary_line"]

CHECKS = ("rebound_above_restitution", "non_finite", "below_plate")
#: the checks a bed's table adds (module docstring); counted by the backend
BED_CHECKS = ("grain_overlap",)
#: relative round-off tolerance of the rebound check (module docstring)
ROUNDOFF = 1e-9
#: event columns that must be finite (``spin_in``, ``spin_out`` too when present)
FINITE_COLUMNS = ("t", "phase", "x", "y", "vx_in", "vy_in", "vx_out", "vy_out", "vsx", "vsy")


def _violations(df: pd.DataFrame, scene: Scene, monitor: dict[str, Any]) -> dict[str, np.ndarray]:
    """Boolean row masks of the table-based checks.

    This runs on every table, so it must stay cheap next to the reference's ~1 µs per event:
    plain numpy over the float columns; the two costly parts (the plate height ay sin(phase)
    and the string test of ``kind``) are evaluated only on the few candidate rows
    (scripts/bench_plausibility.py measures the cost)."""
    a = {c: df[c].to_numpy(dtype=np.float64) for c in FINITE_COLUMNS}
    for c in ("spin_in", "spin_out"):
        if c in df.columns:
            a[c] = df[c].to_numpy(dtype=np.float64)
    masks = row_violations(a, lambda idx: df["kind"].to_numpy()[idx] == "impact", scene, monitor)
    if "loaded" in df.columns:             # a bed: rebounds pushed by other grains are exempt
        masks["rebound_above_restitution"] &= ~df["loaded"].to_numpy(dtype=bool)
    return masks


def row_violations(a: dict[str, np.ndarray], is_impact, scene: Scene,
                   monitor: dict[str, Any]) -> dict[str, np.ndarray]:
    """The row checks' boolean masks over the columns ``a`` (:data:`FINITE_COLUMNS`, and
    ``spin_in``/``spin_out`` when present; float64 arrays of equal length); ``is_impact(idx)``
    says which of the rows ``idx`` are impacts. The streaming statistics run it per chunk."""
    p = scene.plate
    bad = np.zeros(len(a["t"]), dtype=bool)
    for c in a:
        bad |= ~np.isfinite(a[c])
    depth = 0.5 * scene.particle.diameter + float(monitor.get("depth_allowance", 0.0))
    vy_in, vy_out, vsy = a["vy_in"], a["vy_out"], a["vsy"]
    with np.errstate(invalid="ignore", over="ignore"):
        tol = ROUNDOFF * (p.speed_amplitude + np.abs(vy_in) + np.abs(vsy)) \
            + float(monitor.get("rebound_tolerance", 0.0))
        if scene.particle.is_sphere or "spin_in" not in a:
            gain = (np.abs(vy_out - vsy) > max_restitution(scene) * np.abs(vy_in - vsy) + tol) & ~bad
        else:
            gain = _energy_gain(a, scene, tol) & ~bad
        y = a["y"]
        below = (y < p.ay - depth) & ~bad                # y_s <= ay: only these rows can be below
    cand = np.flatnonzero(below)                         # the row's phase: no ω t round-off
    below[cand] = y[cand] < p.ay * np.sin(a["phase"][cand]) - depth
    cand = np.flatnonzero(gain)                          # few rows: the kind test on those only
    gain[cand] = is_impact(cand)
    return {"rebound_above_restitution": gain, "non_finite": bad, "below_plate": below}


def _energy_gain(a: dict[str, np.ndarray], scene: Scene, tol: np.ndarray) -> np.ndarray:
    """Rows whose kinetic energy per mass in the plate frame (translation and planar spin)
    grows by more than ``tol`` times the speed scale (module docstring): a grain's check."""
    kappa = math.sqrt(scene.particle.grain.planar_gyration)
    vsx, vsy = a["vsx"], a["vsy"]
    ux_i, uy_i, ux_o, uy_o = a["vx_in"] - vsx, a["vy_in"] - vsy, a["vx_out"] - vsx, a["vy_out"] - vsy
    w_i, w_o = kappa * a["spin_in"], kappa * a["spin_out"]
    e_in = 0.5 * (ux_i * ux_i + uy_i * uy_i + w_i * w_i)
    e_out = 0.5 * (ux_o * ux_o + uy_o * uy_o + w_o * w_o)
    scale = np.sqrt(2.0 * e_in) + scene.plate.speed_amplitude
    return e_out - e_in > tol * scale


def _final_below(attrs: dict[str, Any], scene: Scene, monitor: dict[str, Any]) -> list[tuple[int, dict]]:
    """(particle, final state) of final states (attrs) below the plate or non-finite."""
    p = scene.plate
    depth = 0.5 * scene.particle.diameter + float(monitor.get("depth_allowance", 0.0))
    out = []
    ends = attrs.get("ended_by") or []
    for i, f in enumerate(attrs.get("final_state") or []):
        t, y = f.get("t", math.nan), f.get("y", math.nan)
        # only runs that ended at t_end or at rest: the reference's final state of a run that
        # ended by n_bounces pairs a later t with the last event's y (measured: 2.5e-4 s apart)
        if not (math.isfinite(t) and math.isfinite(y)) or (i < len(ends) and ends[i] == "n_bounces"):
            continue
        # the plate phase recomputed from t carries round-off ~ε|ω t| (ω t reaches 1e12 rad in
        # long high-frequency runs): widen the depth by it, or skip if the phase is unknown
        dth = 8.0 * np.finfo(float).eps * (abs(p.omega * t) + abs(p.phase) + 1.0)
        if dth < 1.0 and y < p.ay * math.sin(p.omega * t + p.phase) - depth - p.ay * dth:
            out.append((i, f))
    return out


def _final_non_finite(attrs: dict[str, Any]) -> list[tuple[int, dict]]:
    return [(i, f) for i, f in enumerate(attrs.get("final_state") or [])
            if not all(math.isfinite(float(v)) for k, v in f.items() if k in ("t", "x", "y", "vx", "vy"))]


def evaluate(df: pd.DataFrame, scene: Scene) -> tuple[dict[str, int], str | None]:
    """(counts per check, description of the first violation or None) for an event table.

    Counts: table rows per check (:func:`_violations`) + final states + the backend's own
    ``attrs["monitor"]["counts"]``. Never raises on non-finite values (it counts them).
    """
    attrs, df.attrs = df.attrs, {}      # pandas deep-copies attrs on every column access
    try:
        monitor = attrs.get("monitor") or {}
        masks = _violations(df, scene, monitor)
    finally:
        df.attrs = attrs
    finals_below = _final_below(attrs, scene, monitor)
    finals_nan = _final_non_finite(attrs)
    backend = monitor.get("counts") or {}
    counts = {name: int(masks[name].sum()) + int(backend.get(name, 0)) for name in CHECKS}
    counts["below_plate"] += len(finals_below)
    counts["non_finite"] += len(finals_nan)
    extra = BED_CHECKS if "grain" in df.columns else ()
    for name in extra:
        counts[name] = int(backend.get(name, 0))
    first = None
    for name in CHECKS:
        if masks[name].any():
            r = df.iloc[int(np.flatnonzero(masks[name])[0])]
            v = {c: float(r[c]) for c in ("t", "y", "vy_in", "vy_out", "vsy")}
            first = (f"{name}: particle {int(r.particle)}, bounce {int(r.bounce)} ({r.kind}), t = {v['t']!r} s: "
                     f"y = {v['y']!r} m, vy_in = {v['vy_in']!r}, vy_out = {v['vy_out']!r}, vsy = {v['vsy']!r} m/s, "
                     f"e_max = {max_restitution(scene)!r}")
            break
    if first is None and (finals_below or finals_nan):
        i, f = (finals_below or finals_nan)[0]
        first = f"{'below_plate' if finals_below else 'non_finite'}: particle {i}, final state {f}"
    if first is None:
        for name in CHECKS + extra:
            if backend.get(name):
                first = f"{name} (in the backend): {(monitor.get('first') or {}).get(name, 'no details')}"
                break
    return counts, first


def run_counts(attrs: dict[str, Any], scene: Scene) -> dict[str, int]:
    """The counts that come from a run's attrs rather than its rows: final states below the
    plate or non-finite, and the backend's own ``monitor`` counts (the streaming statistics
    add them to their per-chunk :func:`row_violations` counts)."""
    monitor = attrs.get("monitor") or {}
    backend = monitor.get("counts") or {}
    counts = {name: int(backend.get(name, 0)) for name in CHECKS}
    counts["below_plate"] += len(_final_below(attrs, scene, monitor))
    counts["non_finite"] += len(_final_non_finite(attrs))
    return counts


def summary_line(counts: dict[str, int]) -> str | None:
    """One warning line if any count is non-zero (the CLI prints it), else None."""
    bad = {k: v for k, v in counts.items() if v}
    if not bad:
        return None
    return ("warning: implausible results: " + ", ".join(f"{k} = {v}" for k, v in bad.items())
            + " (df.attrs['plausibility']; docs/plausibility.md)")
