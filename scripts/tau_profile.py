"""χ² profile over τ for one paper particle: is its drag time constrained by the paper's numbers?

    python scripts/tau_profile.py A --definition landing --out out/tau_profile_A.json

For each density ρ (τ = ρD²/18η at the size-class D) e and μ are refitted (Nelder-Mead from the
free fit's e, μ, `bullet_salt.studies.calibrate.fit` with a one-point grid, no seed replicates),
so each row is a point of the profile χ²(τ) = min over e, μ. The free optimum's e, μ come from
``--start e,mu`` (default: the particle's values in the scene file). The reference is the
mass-point reference backend with the calibration's default samples (40 seeded drops, seed 1000).
Output: one line per density (ρ, τ, e, μ, χ²) on stdout and, with ``--out``, a JSON file.
"""
from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from pathlib import Path

from bullet_salt.studies import calibrate as C
from bullet_salt import stats
from bullet_salt.io import default_scene, dumps
from bullet_salt.params import load_scene

DENSITIES = (100.0, 250.0, 500.0, 1000.0, 2500.0, 10000.0)


def profile(particle: str, definition: str, densities=DENSITIES, start: tuple[float, float] | None = None,
            max_evals: int = 40) -> list[dict]:
    scene = load_scene(default_scene(), particle)
    scene = scene.replace(**{"particle.diameter": C.PAPER_DIAMETERS[particle]})
    e0, mu0 = start or (scene.particle.restitution, scene.particle.friction)
    targets = C.targets_for(particle)
    settings = replace(C.FitSettings(), definition=definition, grid_e=(e0,), grid_mu=(mu0,),
                       max_evals=max_evals, n_replicates=0)
    rows = []
    for rho in densities:
        t0 = time.perf_counter()
        sc = scene.replace(**{"particle.density": float(rho)})
        res = C.fit(sc, targets, ["e", "mu"], settings)
        rows.append({"density_kg_m3": rho, "tau_s": sc.tau, "log10_tau": math.log10(sc.tau),
                     "e": res["params"]["e"], "mu": res["params"]["mu"], "chi2": res["chi2"],
                     "dof": res["dof"], "n_evals": res["n_evals"], "wall_s": time.perf_counter() - t0})
        r = rows[-1]
        print(f"rho {rho:8.1f} kg/m3  tau {sc.tau:.4g} s  e {r['e']:.3f}  mu {r['mu']:.3f}  chi2 {r['chi2']:.2f}",
              flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("particle", choices=sorted(C.PAPER_DIAMETERS))
    ap.add_argument("--definition", choices=stats.DEFINITIONS, default="flight")
    ap.add_argument("--start", default=None, help="e,mu to start each refit from (default: the scene's)")
    ap.add_argument("--densities", default=None, help="comma list of densities [kg/m3]")
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    start = tuple(float(v) for v in a.start.split(",")) if a.start else None
    dens = tuple(float(v) for v in a.densities.split(",")) if a.densities else DENSITIES
    rows = profile(a.particle, a.definition, dens, start)
    if a.out:
        Path(a.out).write_text(dumps({"particle": a.particle, "definition": a.definition, "rows": rows},
                                     indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
