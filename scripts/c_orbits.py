"""Per-orbit check of a calibration: does any single sample reproduce the paper's numbers?

    python scripts/c_orbits.py out/cal_C_scan_landing C

The calibration's χ² compares the *mean* of each statistic over 40 seeded samples with the
paper's single sample, with σ = the spread over samples (plus rounding). That is right for a
chaotic particle (A, B: every sample scatters around one mean). A low-restitution particle can
instead settle on one of a few periodic orbits (docs/table1.md): the samples then take a few
exact values, and a mixture of two orbits can put the mean, with a large σ, near a number that
no single sample produces.

This script re-simulates the fitted scene of ``DIR/table1.json`` (exact parameters, the fit's
seeds, sample size and bounce definition), groups samples whose fitted statistics agree to 4
significant digits (a periodic orbit repeats them exactly), and prints for each group its share
and its residuals (group value − paper)/σ_floor, with σ_floor = rounding ⊕ range reading ⊕ (ratios)
the binomial noise of 200 bounces: the noise a single run on that orbit would have.
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from bullet_salt.studies import calibrate as C
from bullet_salt import stats
from bullet_salt.params import Scene


def orbit_groups(folder: str, particle: str) -> dict:
    data = json.loads((Path(folder) / "table1.json").read_text(encoding="utf-8"))
    meta, fit = data["meta"], data["fits"][particle]
    scene = Scene.from_dict(fit["scene"])
    res = stats.Resolution(**meta["resolution"])
    settings = replace(C.FitSettings(), n_samples=meta["n_samples"], seed=meta["seed"], resolution=res,
                       definition=meta.get("definition", "flight"),
                       height_reference=meta.get("height_reference", "height"))
    targets = C.targets_for(particle)
    ev = C.evaluate(scene, targets, settings)
    vals = ev["values"]
    fitted = [j for j, t in enumerate(targets) if t.fit]
    keys = [tuple(float(f"{v:.4g}") for v in row[fitted]) for row in vals]
    groups: dict[tuple, list[int]] = {}
    for k, key in enumerate(keys):
        groups.setdefault(key, []).append(k)
    floor = np.array([t.floor_sigma for t in targets])
    for j, t in enumerate(targets):
        if t.kind == "ratio":
            p = min(max(t.value, 1 / t.n_bounces), 1 - 1 / t.n_bounces)
            floor[j] = math.hypot(floor[j], math.sqrt(p * (1 - p) / t.n_bounces))
    out = []
    for key, members in sorted(groups.items(), key=lambda kv: -len(kv[1])):
        v = vals[members[0]]
        r = (v - np.array([t.value for t in targets])) / floor
        chi2 = float(np.nansum(r[fitted] ** 2))
        out.append({"share": len(members) / len(vals), "n": len(members), "chi2_floor": chi2,
                    "values": {t.name: float(v[j]) for j, t in enumerate(targets)},
                    "residual_floor": {t.name: float(r[j]) for j, t in enumerate(targets)}})
    return {"folder": folder, "particle": particle, "definition": settings.definition,
            "params": {"e": scene.particle.restitution, "mu": scene.particle.friction, "tau_s": scene.tau},
            "chi2_fit": fit["chi2"], "dof": fit["dof"], "n_samples": len(vals), "groups": out}


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    rep = orbit_groups(sys.argv[1], sys.argv[2])
    p = rep["params"]
    print(f"{rep['folder']}: definition {rep['definition']}, e = {p['e']:.4g}, mu = {p['mu']:.4g}, "
          f"tau = {p['tau_s']:.4g} s; fit chi2 {rep['chi2_fit']:.1f} / {rep['dof']}; "
          f"{len(rep['groups'])} groups of {rep['n_samples']} samples")
    names = [n for n in rep["groups"][0]["values"]]
    for g in rep["groups"][:4]:
        print(f"\n  group of {g['n']} samples ({g['share']:.0%}): chi2 with floor sigmas only = {g['chi2_floor']:.0f}")
        for n in names:
            scale = 1.0 if ("fraction" in n or "phase" in n) else 1e3
            print(f"    {n:22s} {g['values'][n] * scale:9.4g}  r_floor {g['residual_floor'][n]:+7.1f}")


if __name__ == "__main__":
    main()
