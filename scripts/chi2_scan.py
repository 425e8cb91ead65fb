"""χ² of the paper targets on a grid of (e, μ, ρ), each point with its own noise model.

    python scripts/chi2_scan.py C --definition landing [--out scan.json]

The calibration's grid step, shown in full: every point is simulated with the calibration's
default samples (40 seeded drops, seed 1000) and scored by `bullet_salt.studies.calibrate.score`.
Used in docs/table1.md to show the narrow low-e basin of particle C. Default grid: e in
{0.1, 0.2, 0.3, 0.4, 0.5}, mu in {0.1, 0.15, 0.2, 0.3}, rho in {300, 600, 1200, 2500} kg/m³.
"""
from __future__ import annotations

import argparse
import itertools
from dataclasses import replace
from pathlib import Path

from bullet_salt.studies import calibrate as C
from bullet_salt import stats
from bullet_salt.io import default_scene, dumps
from bullet_salt.params import load_scene



def floats(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(","))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("particle", choices=sorted(C.PAPER_DIAMETERS))
    ap.add_argument("--definition", choices=stats.DEFINITIONS, default="flight")
    ap.add_argument("--e", type=floats, default=(0.1, 0.2, 0.3, 0.4, 0.5))
    ap.add_argument("--mu", type=floats, default=(0.1, 0.15, 0.2, 0.3))
    ap.add_argument("--density", type=floats, default=(300.0, 600.0, 1200.0, 2500.0))
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    sc0 = load_scene(default_scene(), a.particle)
    sc0 = sc0.replace(**{"particle.diameter": C.PAPER_DIAMETERS[a.particle]})
    targets = C.targets_for(a.particle)
    settings = replace(C.FitSettings(), definition=a.definition)
    rows = []
    for e, mu, rho in itertools.product(a.e, a.mu, a.density):
        sc = sc0.replace(**{"particle.restitution": e, "particle.friction": mu, "particle.density": rho})
        s = C.score(sc, targets, settings)
        rows.append({"e": e, "mu": mu, "density_kg_m3": rho, "chi2": s["chi2"],
                     "residuals": {r["target"]: r["residual"] for r in s["residuals"]}})
        print(f"e {e:5.3f}  mu {mu:5.3f}  rho {rho:7.1f}  chi2 {s['chi2']:10.1f}", flush=True)
    if a.out:
        Path(a.out).write_text(dumps({"particle": a.particle, "definition": a.definition, "rows": rows},
                                     indent=1), encoding="utf-8")


if __name__ == "__main__":
    main()
