"""How paper C's statistics move with the engines' own contact and resting tolerances
(docs/collapse.md, "The engines' own thresholds").

    python scripts/engine_tolerances.py [--t-end 10] [--particles 16] [--dt 1e-5] [--json out.json]

For each engine setting that decides how a slow impact or a resting contact is treated, paper C
(models/paper.toml) runs ``--particles`` seeded random starts for ``--t-end`` simulated seconds
with the setting changed one at a time. Per setting: the largest KS distance over the resolved
quantities (both bounce definitions, the first quarter dropped) against the engine's default
settings, against the engine's own noise floor (the default settings, the next seed) and against
the exact reference (same starts). Settings (internal units of each backend: lengths in L,
speeds in L/T; the script converts the physical values it varies):

- PyBullet: ``restitution_velocity_threshold`` (Bullet zeroes e below it; default 0, Bullet's own
  0.2 L/T), ``contact_breaking_threshold`` (manifold persistence, default 0.02),
  ``contact_processing_threshold`` (speculative contacts, default 0).
- MuJoCo: ``margin`` (contacts before touching, default 0), ``recovery_residual`` (penetration
  left by the recovery, default 1e-12 L), ``solimp`` (impedance, default rigid).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np
from scipy.stats import ks_2samp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bullet_salt import load_scene, simulate  # noqa: E402
from bullet_salt.stats import Resolution, quantity_values  # noqa: E402


def values(df, t0):
    late = df[df["t"] > t0]
    out = {}
    for definition in ("flight", "landing"):
        for q, v in quantity_values(late, Resolution(), True, definition).items():
            v = np.asarray(v, dtype=float)
            out[f"{definition}.{q}"] = v[np.isfinite(v)]
    return out


def max_ks(a, b):
    ks = {q: ks_2samp(a[q], b[q], method="asymp").statistic
          for q in a if len(a[q]) > 10 and len(b.get(q, ())) > 10}
    if not ks:
        return math.nan, None
    q = max(ks, key=ks.get)
    return float(ks[q]), q


def variants(scene, dt):
    """(engine, label, settings or None) of every run."""
    from bullet_salt.backends.bullet import BulletSettings
    aw = scene.plate.speed_amplitude
    p, d = scene.plate, scene.particle.diameter
    length = min(max(p.ax, p.ay), d)              # PyBullet's L (BulletSettings.length_unit None)
    v_unit = length / dt                          # its speed unit L/T with T = dt
    out = [("bullet", "default", None)]
    for f in (1e-3, 1e-2, 1e-1):
        out.append(("bullet", f"restitution_velocity_threshold {f:g} Aω",
                    BulletSettings(restitution_velocity_threshold=f * aw / v_unit)))
    out.append(("bullet", "restitution_velocity_threshold 0.2 L/T (Bullet's default)",
                BulletSettings(restitution_velocity_threshold=0.2)))
    for v in (0.002, 0.2):
        out.append(("bullet", f"contact_breaking_threshold {v:g}", BulletSettings(contact_breaking_threshold=v)))
    out.append(("bullet", "contact_processing_threshold 0.01 L", BulletSettings(contact_processing_threshold=0.01)))
    try:
        from bullet_salt.backends.mujoco import MujocoSettings
    except Exception:                              # the mujoco extra is not installed
        return out
    base = MujocoSettings()
    out.append(("mujoco", "default", None))
    out.append(("mujoco", "margin 1e-3 L", dataclasses.replace(base, margin=1e-3)))
    for v in (1e-13, 1e-11):
        out.append(("mujoco", f"recovery_residual {v:g} L", dataclasses.replace(base, recovery_residual=v)))
    out.append(("mujoco", "solimp (0.99, 0.99, 0.001, 0.5, 2)",
                dataclasses.replace(base, solimp=(0.99, 0.99, 0.001, 0.5, 2.0))))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--particles", type=int, default=16)
    ap.add_argument("--dt", type=float, default=1e-5)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    scene = load_scene("models/paper.toml", particle="C")
    t0 = 0.25 * args.t_end

    def run(backend, seed, settings=None):
        opts = {} if backend == "reference" else {"dt": args.dt}
        if settings is not None:
            opts["settings"] = settings
        return simulate(scene, backend=backend, n_bounces=None, t_end=args.t_end,
                        n_particles=args.particles, seed=seed, **opts)

    ref = values(run("reference", 0), t0)
    defaults, floors, rows = {}, {}, []
    print(f"{'engine':7s} {'setting':58s} {'KS vs default':>13s} {'floor':>6s} {'KS vs ref':>9s}  worst")
    for engine, label, settings in variants(scene, args.dt):
        try:
            v = values(run(engine, 0, settings), t0)
        except ValueError as exc:                   # refused before the run
            print(f"{engine:7s} {label:58s} refused: {exc}")
            rows.append({"engine": engine, "setting": label, "refused": str(exc)})
            continue
        if settings is None:
            defaults[engine] = v
            floors[engine] = max_ks(v, values(run(engine, 1), t0))[0]
        ks_d, q = max_ks(v, defaults[engine]) if settings is not None else (0.0, None)
        ks_r, qr = max_ks(v, ref)
        rows.append({"engine": engine, "setting": label, "ks_vs_default": ks_d,
                     "noise_floor": floors[engine], "ks_vs_reference": ks_r, "quantity": q or qr})
        print(f"{engine:7s} {label:58s} {ks_d:13.4f} {floors[engine]:6.4f} {ks_r:9.4f}  {q or qr}",
              flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps({"t_end": args.t_end, "particles": args.particles,
                                               "dt": args.dt, "rows": rows}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
