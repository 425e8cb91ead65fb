"""Do the reference's long-run statistics depend on its lock tolerance? (docs/collapse.md)

    python scripts/lock_tolerance.py [--t-end 40] [--particles 16] [--json out.json]

For the scene of the tolerance question (e 0.5, μ 0.12, D 200 µm, ρ 2500 on the paper plate),
paper C and a sweep e ∈ {0.1, 0.3, 0.5} × D ∈ {50, 200, 500} µm (μ 0.12, ρ 2500), the reference
runs ``--particles`` seeded random starts for ``--t-end`` simulated seconds at lock_velocity
1e-5, 1e-6 (default), 1e-7 and 1e-8 × Aω. Per scene and tolerance it reports:

- the largest KS distance over the resolved quantities (both bounce definitions, the first
  quarter of the run dropped as transient) between that tolerance and the default, against the
  reference-vs-reference noise floor (the same tolerance, the next seed); values that agree to
  1e-9 of their scale count as equal (a periodic orbit repeats its values to round-off);
- whether every particle ends on a periodic orbit (recurrence.recurrence), and then the largest
  difference of the orbit's release rows (phase [rad], v_x [m/s]) from the default's;
- at the default tolerance, whether the orbit survives kicks of 1e-12 and 1e-9 of its state
  (``kick-robust``) and the 10x tolerance change (``lock-robust``, recurrence.recurrence): on a
  kick-fragile orbit the statistics are those of one segment selected by round-off, and a
  changed tolerance (a round-off-level change of the run) selects another, as a kick would;
- resolved bounces and summed / explicit chatter sequences per particle.

Runs on any checkout (public API only): `PYTHONPATH=OTHER python scripts/lock_tolerance.py`
gives the same table for another version of the kernel.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np
from scipy.stats import ks_2samp

from bullet_salt import load_scene, simulate
from bullet_salt.recurrence import recurrence
from bullet_salt.stats import Resolution, quantity_values

LOCKS = (1e-5, 1e-6, 1e-7, 1e-8)
DEFAULT = 1e-6


def scenes():
    a = load_scene("models/paper.toml", particle="A")

    def particle(e, d, mu=0.12, rho=2500.0):
        return a.replace(**{"particle.restitution": e, "particle.friction": mu,
                            "particle.diameter": d, "particle.density": rho})

    out = {"issue (e 0.5, D 200 um)": particle(0.5, 200e-6),
           "paper C": load_scene("models/paper.toml", particle="C")}
    for e in (0.1, 0.3, 0.5):
        for d in (50e-6, 200e-6, 500e-6):
            out[f"e {e}, D {d * 1e6:.0f} um"] = particle(e, d)
    return out


def run(sc, lock, seed, t_end, n):
    return simulate(sc, n_bounces=None, t_end=t_end, n_particles=n, seed=seed,
                    lock_velocity=lock * sc.plate.speed_amplitude)


def values(df, t0):
    late = df[df["t"] > t0]
    out = {}
    for definition in ("flight", "landing"):
        for q, v in quantity_values(late, Resolution(), True, definition).items():
            v = np.asarray(v, dtype=float)
            out[f"{definition}.{q}"] = v[np.isfinite(v)]
    return out


def snapped(a, b, rtol=1e-9):
    """a, b with values that agree to ``rtol`` of the samples' scale made equal (the same
    cluster of the sorted union): a periodic orbit's values differ by round-off between runs,
    and KS would count those as different values."""
    u = np.sort(np.concatenate([a, b]))
    if len(u) == 0:
        return a, b
    tol = rtol * max(float(np.abs(u).max()), 1e-300)
    start = np.concatenate([[True], np.diff(u) > tol])
    centres = u[start]
    return (centres[np.searchsorted(centres, a + tol, side="right") - 1],
            centres[np.searchsorted(centres, b + tol, side="right") - 1])


def max_ks(a, b):
    ks = {q: ks_2samp(*snapped(a[q], b[q]), method="asymp").statistic
          for q in a if len(a[q]) > 10 and len(b.get(q, ())) > 10}
    if not ks:
        return math.nan, None
    q = max(ks, key=ks.get)
    return float(ks[q]), q


def orbit(df):
    """(periodic for every particle, release rows (phase, vx_out) of each particle's last period)."""
    r = recurrence(df, kicks=())
    if not all(q.periodic for q in r.particles):
        return False, None
    rows = []
    for q in r.particles:
        rel = df[(df.particle == q.particle) & (df.kind == "release")]
        k = max(int(q.period_releases or 1), 1)
        rows.append(rel[["phase", "vx_out"]].to_numpy()[-k:])
    return True, rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=40.0)
    ap.add_argument("--particles", type=int, default=16)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    t0 = 0.25 * args.t_end
    results = []
    print(f"{'scene':24s} {'lock/Aw':>7s} {'KS max':>7s} {'floor':>7s} {'KS/floor':>8s}  "
          f"{'periodic':8s} {'orbit dphase':>12s} {'orbit dvx':>10s} {'bounces/p':>9s} "
          f"{'summed':>7s} {'explicit':>8s} {'kick-rob.':>9s} {'lock-rob.':>9s}  worst quantity")
    for name, sc in scenes().items():
        base = run(sc, DEFAULT, 0, args.t_end, args.particles)
        vb = values(base, t0)
        floor, _ = max_ks(vb, values(run(sc, DEFAULT, 1, args.t_end, args.particles), t0))
        per_b, orb_b = orbit(base)
        rec = recurrence(base)
        kick_robust = rec.robust
        for lock in LOCKS:
            df = base if lock == DEFAULT else run(sc, lock, 0, args.t_end, args.particles)
            ks, q = (0.0, None) if lock == DEFAULT else max_ks(values(df, t0), vb)
            per, orb = orbit(df)
            dph = dvx = math.nan
            if per and per_b and all(len(a) == len(b) for a, b in zip(orb, orb_b)):
                dph = max(float(np.abs(a[:, 0] - b[:, 0]).max()) for a, b in zip(orb, orb_b))
                dvx = max(float(np.abs(a[:, 1] - b[:, 1]).max()) for a, b in zip(orb, orb_b))
            ch = df.attrs.get("chatter", {})
            nb = len(values(df, t0)["flight.incident_vy"]) / args.particles
            row = {"scene": name, "lock": lock, "ks_max": ks, "noise_floor": floor,
                   "quantity": q, "periodic": per, "orbit_dphase": dph, "orbit_dvx": dvx,
                   "bounces_per_particle": nb, "summed": ch.get("summed"),
                   "explicit": ch.get("explicit"), "kick_robust": kick_robust,
                   "lock_robust": getattr(rec, "lock_robust", None)}
            results.append(row)
            print(f"{name:24s} {lock:7.0e} {ks:7.4f} {floor:7.4f} {ks / floor if floor else math.nan:8.2f}  "
                  f"{str(per):8s} {dph:12.2e} {dvx:10.2e} {nb:9.0f} {str(row['summed']):>7s} "
                  f"{str(row['explicit']):>8s} {str(kick_robust):>9s} {str(row['lock_robust']):>9s}  "
                  f"{q or ''}", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"t_end": args.t_end, "particles": args.particles, "rows": results}, fh,
                      indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
