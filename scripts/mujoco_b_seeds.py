"""MuJoCo on particle B (issue 23, part 4): the validate report's KS rows (each engine's
distributions against the reference's noise floor) for particle B at several seeds, and the
same with one MuJoCo setting changed at a time, to find what puts MuJoCo above the floor.

    python scripts/mujoco_b_seeds.py --seeds 0,1,2 [--variants default,dt5e-6,...] [--json out.json]
                                     [--dump DIR]     # keep the samples for the pooled test
    python scripts/mujoco_b_seeds.py --pooled DIR     # KS of the seeds pooled: 3x the samples

Each run is the report's own study (``report.study.run_study``, full plan: 48 engine samples of
~200 resolved bounces, 40 reference groups of 48, the "landing" definition of validate) on a
scene file holding only particle B. Variants (MuJoCo only; PyBullet runs its defaults alongside
as the control): ``default``; ``dt5e-6`` / ``dt2e-6`` (both engines at that step);
``nocorr`` (friction_correction=False); ``lag0`` / ``lag1`` (plate_velocity_lag 0 / 1);
``nogoff`` (gravity_offset 0); ``viscosity`` (drag_coupling="viscosity"); ``nodrag`` (B without
drag, both engines and the reference).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bullet_salt.backends.mujoco import MujocoSettings  # noqa: E402
from bullet_salt.io import default_scene, dumps  # noqa: E402
from bullet_salt.params import read_scene_file  # noqa: E402
import numpy as np  # noqa: E402

from bullet_salt.report.compare import ks_distances  # noqa: E402
from bullet_salt.report.paper import QUANTITIES  # noqa: E402
from bullet_salt.report.plan import PLANS  # noqa: E402
from bullet_salt.report.study import run_study  # noqa: E402

VARIANTS = {
    "default": ({}, {}),
    "dt5e-6": ({"dt": 5e-6}, {"dt": 5e-6}),
    "dt2e-6": ({"dt": 2e-6}, {"dt": 2e-6}),
    "nocorr": ({"friction_correction": False}, {}),
    "lag0": ({"settings": MujocoSettings(plate_velocity_lag=0.0)}, {}),
    "lag1": ({"settings": MujocoSettings(plate_velocity_lag=1.0)}, {}),
    "nogoff": ({"settings": MujocoSettings(gravity_offset=0.0)}, {}),
    "viscosity": ({"drag_coupling": "viscosity"}, {}),
    "nodrag": ({}, {}),
}


def b_only_scene(folder: Path, drag: bool = True) -> Path:
    """A copy of the paper scene with only particle B (and ``drag`` as given)."""
    data = read_scene_file(default_scene())
    lines = ["[plate]"] + [f"{k} = {v!r}" for k, v in data["plate"].items() if k not in ("source", "note")]
    lines += ["[fluid]"] + [f"{k} = {v!r}" for k, v in data.get("fluid", {}).items() if isinstance(v, float)]
    scene = {k: v for k, v in data.get("scene", {}).items() if isinstance(v, (bool, float))}
    scene["drag"] = bool(scene.get("drag", True)) and drag
    lines += ["[scene]"] + [f"{k} = {str(v).lower() if isinstance(v, bool) else repr(v)}" for k, v in scene.items()]
    lines += ["[particles.B]"] + [f"{k} = {v!r}" for k, v in data["particles"]["B"].items()
                                  if isinstance(v, float)]
    path = folder / ("B.toml" if drag else "B_nodrag.toml")
    path.write_text("\n".join(lines) + "\n")
    return path


def dump(study, path: Path) -> None:
    """The samples of one study: each backend's groups of resolved values, per quantity."""
    arrays = {}
    for backend, an in study.particles["B"].backends.items():
        for i, g in enumerate(an.groups):
            for q in QUANTITIES:
                arrays[f"{backend}|{i}|{q}"] = np.asarray(g[q], dtype=float)
    np.savez_compressed(path, **arrays)


def pooled(folder: Path, variant: str = "default") -> list[dict]:
    """KS rows with the seeds pooled: each engine's samples of every seed against reference
    groups made of one group per seed (as many as the smallest seed has), noise floor from
    disjoint pairs of those pooled groups: the same test with the seeds' samples together."""
    files = sorted(folder.glob(f"{variant}_seed*.npz"))
    data = [np.load(f) for f in files]
    out = []
    for engine in ("bullet", "mujoco"):
        for q in QUANTITIES:
            eng = {q: np.concatenate([d[k] for d in data for k in d.files if k.startswith(f"{engine}|")
                                      and k.endswith(f"|{q}")])}
            n_groups = min(len({k.split("|")[1] for k in d.files if k.startswith("reference|")}) for d in data)
            groups = [{q: np.concatenate([d[f"reference|{i}|{q}"] for d in data])} for i in range(n_groups)]
            r = ks_distances(eng, groups, q, engine)
            out.append({"engine": engine, "quantity": q, "seeds": len(files), "n": r[f"n_{engine}"],
                        "ks_over_q95": round(r[f"ks_{engine}_reference"] / r["noise_q95"], 2),
                        "exceeds": r["exceeds_noise"]})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--variants", default="default")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--definition", default="landing")
    ap.add_argument("--json", default=None)
    ap.add_argument("--dump", default=None, help="folder for the samples of every run (npz)")
    ap.add_argument("--pooled", default=None, help="folder of dumps: print the pooled KS rows and exit")
    args = ap.parse_args()
    if args.pooled:
        rows = pooled(Path(args.pooled), args.variants.split(",")[0])
        for r in rows:
            print(json.dumps(r))
        for engine in ("bullet", "mujoco"):
            mine = [r for r in rows if r["engine"] == engine]
            print(f"{engine}: {sum(r['exceeds'] for r in mine)} of {len(mine)} pooled rows above the noise floor")
        return
    folder = Path(tempfile.mkdtemp(prefix="mujoco_b_"))
    out = []
    for variant in args.variants.split(","):
        mj, bl = VARIANTS[variant]
        scene = b_only_scene(folder, drag=variant != "nodrag")
        base = PLANS.full
        opts = {"bullet": {"dt": 1e-5, **bl}, "mujoco": {"dt": 1e-5, **mj}}
        plan = replace(base, engines=("bullet", "mujoco"), engine_options=opts)
        for seed in (int(s) for s in args.seeds.split(",")):
            t0 = time.perf_counter()
            study = run_study(scene, quick=False, workers=args.workers, seed=seed, fidelity=False,
                              sections=False, plan=plan, definition=args.definition)
            if args.dump:
                Path(args.dump).mkdir(parents=True, exist_ok=True)
                dump(study, Path(args.dump) / f"{variant}_seed{seed}.npz")
            rows = study.ks
            for engine in ("bullet", "mujoco"):
                mine = [r for r in rows if r["backend"] == engine]
                n_exc = sum(bool(r["exceeds_noise"]) for r in mine)
                detail = {r["quantity"]: round(r[f"ks_{engine}_reference"] / r["noise_q95"], 2) for r in mine}
                rec = {"variant": variant, "seed": seed, "engine": engine, "exceeds": n_exc, "of": len(mine),
                       "ks_over_q95": detail, "wall_s": round(time.perf_counter() - t0, 1),
                       "load": os.getloadavg()[0]}
                out.append(rec)
                print(json.dumps(rec), flush=True)
    if args.json:
        Path(args.json).write_text(dumps(out, indent=1))


if __name__ == "__main__":
    main()
