"""Bit-identity of the time-stepping engines' tables across a code change: run a fixed set of
scenes (the paper's particles, every stepping path and scene option, the hard cases, the
probes) and store every table; then compare two such files bit for bit.

    python scripts/ab_tables.py run --out new.pkl [--only bullet,mujoco] [--quick]
    python scripts/ab_tables.py compare old.pkl new.pkl

Run it once with the checkout before the change and once after (``bullet_salt`` is imported
from wherever the interpreter finds it, so an editable install of each checkout selects it;
the first line printed names the package file used). ``compare`` exits 1 on any difference:
every column's bytes (NaN payloads and the sign of zero included) and every attr except the
wall-clock timings.
"""
from __future__ import annotations

import argparse
import math
import pickle
import sys
import time
from pathlib import Path

import numpy as np

import bullet_salt
from bullet_salt import load_scene, simulate
from bullet_salt.io import default_scene

#: attrs that are wall-clock measurements (never compared)
TIMING = {"loop_time_s", "wall_time_s"}
N_BOUNCES = 60


def _cases(quick: bool):
    """name -> (backend, scene, simulate keywords)."""
    paper = {p: load_scene(default_scene(), p) for p in "ABC"}
    run = {"n_bounces": 25 if quick else N_BOUNCES, "n_particles": 3, "seed": 1, "skip": 3}
    tilt = {"plate.inclination": 0.05}
    out = {}
    for p, sc in paper.items():
        out[f"bullet_fixed_{p}"] = ("bullet", sc, {**run, "dt": 1e-5})
        out[f"bullet_event_{p}"] = ("bullet", sc, {**run, "dt": 1e-5, "stepping": "event"})
        out[f"mujoco_{p}"] = ("mujoco", sc, {**run, "dt": 1e-5})
    a, b, c = paper["A"], paper["B"], paper["C"]
    spread = b.replace(**{"particle.restitution_spread": 0.1})
    out.update({
        "bullet_fixed_B_rot": ("bullet", b, {**run, "rotation": True, "initial_spin": 30.0}),
        "bullet_fixed_C_rot_force": ("bullet", c, {**run, "rotation": True, "drag_coupling": "force"}),
        "bullet_fixed_B_force": ("bullet", b, {**run, "drag_coupling": "force"}),
        "bullet_fixed_B_scatter": ("bullet", spread, {**run}),
        "bullet_event_B_scatter": ("bullet", spread, {**run, "stepping": "event"}),
        "bullet_fixed_B_tilt": ("bullet", b.replace(**tilt), {**run}),
        "bullet_event_B_tilt": ("bullet", b.replace(**tilt), {**run, "stepping": "event"}),
        "bullet_fixed_B_ellipse": ("bullet", b.replace(**{"plate.phase_x": 0.5}), {**run}),
        "bullet_event_B_ellipse": ("bullet", b.replace(**{"plate.phase_x": 0.5}), {**run, "stepping": "event"}),
        "bullet_fixed_A_sn": ("bullet", a.replace(**{"fluid.drag_law": "schiller-naumann"}), {**run}),
        "bullet_fixed_B_batch16": ("bullet", b, {**run, "n_particles": 16}),
        "bullet_fixed_B_tend": ("bullet", b, {**run, "n_bounces": None, "t_end": 0.05}),
        "bullet_fixed_B_cap": ("bullet", b, {**run, "max_steps": 3000}),
        "bullet_event_C_tend": ("bullet", c, {**run, "n_bounces": None, "t_end": 0.1, "stepping": "event"}),
        "mujoco_B_rot": ("mujoco", b, {**run, "rotation": True, "initial_spin": 30.0}),
        "mujoco_C_rot": ("mujoco", c, {**run, "rotation": True}),
        "mujoco_B_nocorr": ("mujoco", b, {**run, "friction_correction": False}),
        "mujoco_A_viscosity": ("mujoco", a, {**run, "drag_coupling": "viscosity"}),
        "mujoco_B_batch16": ("mujoco", b, {**run, "n_particles": 16}),
        "mujoco_B_tend": ("mujoco", b, {**run, "n_bounces": None, "t_end": 0.05}),
        "mujoco_B_cap": ("mujoco", b, {**run, "max_steps": 3000}),
    })
    if not quick:
        from bullet_salt.backends.bullet import BulletSettings
        from bullet_salt.backends.mujoco import MujocoSettings
        out.update({
            "bullet_fixed_A_recenter": ("bullet", a, {**run, "settings": BulletSettings(recenter_distance=3.0)}),
            "mujoco_A_recenter": ("mujoco", a, {**run, "settings": MujocoSettings(recenter_distance=3.0)}),
            "mujoco_B_norecovery": ("mujoco", b, {**run, "settings": MujocoSettings(penetration_recovery=False)}),
            "mujoco_B_pyramidal": ("mujoco", b, {**run, "friction_correction": False,
                                                 "settings": MujocoSettings(cone="pyramidal")}),
            "bullet_fixed_C_rot_batch16": ("bullet", c, {**run, "rotation": True, "n_particles": 16}),
            "mujoco_C_rot_batch16": ("mujoco", c, {**run, "rotation": True, "n_particles": 16}),
        })
    return out


def _record(df) -> dict:
    attrs = {k: v for k, v in df.attrs.items() if k not in TIMING}
    return {"columns": {c: df[c].to_numpy() for c in df.columns}, "attrs": attrs}


def _probes(quick: bool) -> dict:
    """The engines' own probes (free flight, still-plate stepping)."""
    from bullet_salt.backends import bullet as B
    from bullet_salt.studies import cases
    out = {}
    sc = load_scene(default_scene(), "B")
    still = sc.replace(**{"plate.ax": 0.0, "plate.ay": 0.0})
    n = 500 if quick else 3000
    out["bullet_free_flight"] = B.free_flight(sc, 0.0, 1e-3, 0.01, 0.2, n)
    out["bullet_free_flight_force"] = B.free_flight(sc, 0.0, 1e-3, 0.01, 0.2, n, drag_coupling="force")
    out["bullet_still_probe"] = np.array(list(cases.PROBES["bullet"](still, 0.0, 0.05, n, 1e-5)), dtype=float)
    try:
        from bullet_salt.backends import mujoco as M
    except ImportError:
        return out
    out["mujoco_free_flight"] = M.free_flight(sc, 0.0, 1e-3, 0.01, 0.2, n)
    out["mujoco_still_probe"] = np.array(list(M.still_plate_steps(still, 0.0, 0.05, n)), dtype=float)
    return out


def _hard_cases(backends: set[str]) -> dict:
    from bullet_salt.studies.cases import load_cases, run_case
    out = {}
    for name, case in load_cases().items():
        for be, plan in case.plans.items():
            if be not in backends or not plan.enabled:
                continue
            r = run_case(case, be)
            out[f"case_{name}_{be}"] = {"refusal": r.refusal} if r.df is None else _record(r.df)
    return out


def run(out: Path, only: set[str], quick: bool, hard: bool) -> None:
    print(f"bullet_salt from {bullet_salt.__file__}", flush=True)
    res = {}
    for name, (be, scene, kw) in _cases(quick).items():
        if be not in only:
            continue
        t0 = time.perf_counter()
        try:
            res[name] = _record(simulate(scene, backend=be, **kw))
        except Exception as exc:  # a refusal or error is part of the result
            res[name] = {"error": f"{type(exc).__name__}: {exc}"}
        print(f"{name}: {time.perf_counter() - t0:.1f} s", flush=True)
    res.update({f"probe_{k}": v for k, v in _probes(quick).items()})
    if hard:
        res.update(_hard_cases(only))
    out.write_bytes(pickle.dumps(res))
    print(f"wrote {len(res)} results to {out}")


def _same(a, b) -> bool:
    """Bitwise equality of arrays (floats by their bytes), or == of anything else (recursively)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype != b.dtype or a.shape != b.shape:
            return False
        if a.dtype == object:
            return all(_same(x, y) for x, y in zip(a.ravel(), b.ravel()))
        return a.tobytes() == b.tobytes()
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))
    return a == b


def differences(a: dict, b: dict) -> list[str]:
    """One line per result of two stored runs that is not bit-identical (or in one only),
    naming the table columns and attrs that differ."""
    bad = []
    for k in sorted(a.keys() | b.keys()):
        if k not in a or k not in b:
            bad.append(f"{k}: only in {'old' if k in a else 'new'}")
        elif not _same(a[k], b[k]):
            detail = ""
            if isinstance(a[k], dict) and "columns" in a[k] and "columns" in b[k]:
                cols = [c for c in a[k]["columns"] if not _same(a[k]["columns"][c], b[k]["columns"].get(c))]
                attrs = [c for c in a[k]["attrs"] if not _same(a[k]["attrs"][c], b[k]["attrs"].get(c))]
                detail = f" columns {cols} attrs {attrs}"
            bad.append(f"{k}: differs{detail}")
    return bad


def compare(old: Path, new: Path) -> int:
    a, b = pickle.loads(old.read_bytes()), pickle.loads(new.read_bytes())
    bad = differences(a, b)
    n_rows = sum(len(next(iter(v["columns"].values()))) for v in a.values()
                 if isinstance(v, dict) and v.get("columns"))
    print(f"{len(a)} results ({n_rows} table rows) compared: {len(bad)} differ")
    for line in bad:
        print("  " + line)
    return 1 if bad else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--only", default="bullet,mujoco")
    r.add_argument("--quick", action="store_true")
    r.add_argument("--no-hard-cases", action="store_true")
    c = sub.add_parser("compare")
    c.add_argument("old", type=Path)
    c.add_argument("new", type=Path)
    args = ap.parse_args(argv)
    if args.cmd == "run":
        run(args.out, set(args.only.split(",")), args.quick, not args.no_hard_cases)
        return 0
    return compare(args.old, args.new)


if __name__ == "__main__":
    sys.exit(main())
