"""Coverage of calibrate's uncertainties: do the reported σ cover known truths? (docs/calibrate_uncertainty.md)

    python scripts/calibrate_coverage.py camera --out out/coverage_camera.jsonl   # 12 truths x 1 seed
    python scripts/calibrate_coverage.py paper  --out out/coverage_paper.jsonl    # Table 1-style fits
    python scripts/calibrate_coverage.py summary out/coverage_camera.jsonl [more.jsonl ...]
    python scripts/calibrate_coverage.py camera --bootstrap 12 --workers 1 --out out/coverage_boot.jsonl

**camera**: for each truth (e, μ) of :data:`CAMERA_TRUTHS` (D = 400 µm, ρ = 2300 kg/m³, the paper
plate, as in issue 26) and each seed, the reference makes one particle's camera table (its first
300 landing-to-landing bounces, :func:`calibrate.camera_table`), and ``calibrate.fit`` fits e, μ
to it exactly as ``bullet-salt calibrate --measured CSV --fit e,mu`` does (full FitSettings,
landing definition), except the starting grid (:data:`CAMERA_GRID`, coarser: it only picks the
start, and it does not contain the truths) and the seed refits (``--replicates``, default 0:
the sandwich σ alone is tested; the reported σ adds the refit scatter in quadrature, so it
can only cover more).

**paper**: Table 1-style fits. For each truth of :data:`PAPER_TRUTHS` (A- and B-like) the
"paper" numbers are the statistics of ONE 200-bounce sample of the truth (another seed),
rounded to the paper's quoted digit (each target's ``step``), as the paper's would be; e, μ and
log10 τ are fitted with the full FitSettings (landing definition, grid as stated).

``--bootstrap K`` (``FitSettings.n_bootstrap``) adds the parametric-bootstrap σ to every fit; its
z's are then reported for the bootstrap σ alone and for the adopted σ = max(sandwich ⊕ seeds,
bootstrap), the one ``calibrate --bootstrap K`` writes as ``{name}_sigma``.

Every fit writes one JSON line: truth, fitted values, every σ component (curvature, sandwich,
seeds, bootstrap) and the z = (fit − truth)/σ of each. ``summary`` prints the share of |z| <= 2 per σ
variant (the target: about 95 %). Runs on a process pool (``--workers``, default 2).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from bullet_salt.params import Fluid, Particle, Plate, Scene
from bullet_salt.simulate import simulate
from bullet_salt.studies import calibrate as C

PLATE = Plate(35e-6, 35e-6, 280.0, 0.0)
#: issue 26's camera particle: D = 400 µm, ρ = 2300 kg/m³; truths spread over e and μ where its
#: motion is chaotic (e >= 0.7: at e <= 0.65 every start locks onto one periodic orbit, the
#: statistics have no sampling noise and no local σ applies; docs/calibrate_uncertainty.md)
CAMERA_D, CAMERA_RHO = 400e-6, 2300.0
CAMERA_TRUTHS = tuple((e, mu) for e in (0.72, 0.78, 0.84, 0.9) for mu in (0.08, 0.18, 0.28))
CAMERA_BOUNCES = 300
CAMERA_GRID = {"grid_e": (0.7, 0.8, 0.88, 0.95), "grid_mu": (0.05, 0.12, 0.22, 0.35)}
#: Table 1-style truths (e, μ, D, ρ): A-like (500 µm) and B-like (50 µm), chaotic regions
PAPER_TRUTHS = ((0.85, 0.11, 500e-6, 2500.0), (0.75, 0.15, 500e-6, 2500.0), (0.9, 0.08, 500e-6, 1000.0),
                (0.8, 0.1, 50e-6, 4400.0), (0.7, 0.12, 50e-6, 3000.0), (0.85, 0.08, 50e-6, 5000.0))
PAPER_GRID = {"grid_e": (0.6, 0.8, 0.95), "grid_mu": (0.05, 0.1, 0.2), "grid_density": (300.0, 1500.0, 6000.0)}


def camera_task(truth: tuple[float, float], seed: int, settings: C.FitSettings) -> dict:
    e, mu = truth
    scene = Scene(PLATE, Particle(CAMERA_D, CAMERA_RHO, e, mu), Fluid())
    n_events = 4 * CAMERA_BOUNCES
    while True:
        df = simulate(scene, n_bounces=n_events, seed=seed)
        cam = C.camera_table(df, settings.resolution, "landing").iloc[:CAMERA_BOUNCES]
        if len(cam) == CAMERA_BOUNCES:
            break
        n_events *= 2
    targets = C.measured_targets(cam, "X")
    start = scene.replace(**{"particle.restitution": 0.5, "particle.friction": 0.1})
    res = C.fit(start, targets, ["e", "mu"], settings)
    return _record("camera", {"e": e, "mu": mu}, seed, res, n_rows=len(cam), truth_tuple=list(truth))


def paper_task(truth: tuple[float, float, float, float], seed: int, settings: C.FitSettings) -> dict:
    e, mu, d, rho = truth
    scene = Scene(PLATE, Particle(d, rho, e, mu), Fluid())
    defs = [t for t in C.PAPER_TARGETS if t.particle == ("A" if d > 100e-6 else "B")]
    one = replace(settings, n_samples=1)
    ev = C.evaluate(scene, defs, one, seed=seed)
    targets = []
    for t, v in zip(defs, ev["values"][0]):
        if not math.isfinite(v):
            continue
        targets.append(C.Target(**{**t.__dict__, "value": round(float(v) / t.step) * t.step if t.step else float(v)}))
    start = scene.replace(**{"particle.restitution": 0.5, "particle.friction": 0.1})
    res = C.fit(start, targets, list(C.PARAMETERS), settings)
    return _record("paper", {"e": e, "mu": mu, "log10_tau": math.log10(scene.tau)}, seed, res,
                   diameter=d, density=rho, truth_tuple=list(truth))


def _record(kind: str, truth: dict, seed: int, res: dict, **extra) -> dict:
    out = {"kind": kind, "truth": truth, "seed": seed, "fit": res["params"], "chi2": res["chi2"],
           "chi2_p_value": res.get("chi2_p_value"),
           "dof": res["dof"], "n_evals": res["n_evals"], **extra}
    for comp in ("sigma_curvature", "sigma_sandwich", "sigma_seeds", "sigma_roughness", "sigma_bootstrap",
                 "bootstrap", "surface"):
        out[comp] = res.get(comp, {})
    for n in res["params"]:
        out.setdefault("z", {})[n] = {}
        for label, s in sigma_variants(res, n).items():
            out["z"][n][label] = (res["params"][n] - truth[n]) / s if s > 0 else math.inf
    return out


def sigma_variants(res: dict, n: str) -> dict[str, float]:
    """The σ each variant reports for parameter ``n`` (seed term NaN -> 0)."""
    seed = res["sigma_seeds"].get(n, math.nan)
    seed = 0.0 if not math.isfinite(seed) else seed
    out = {"curvature+seeds": math.hypot(res["sigma_curvature"][n], seed)}
    if "sigma_sandwich" in res:
        out["sandwich+seeds"] = math.hypot(res["sigma_sandwich"][n], seed)
        out["sandwich"] = res["sigma_sandwich"][n]
    if res.get("sigma_bootstrap"):
        out["bootstrap"] = res["sigma_bootstrap"][n]
        out["adopted"] = max(out.get("sandwich+seeds", out["curvature+seeds"]), out["bootstrap"])
    return out


def p_value_of(rec: dict, settings: C.FitSettings) -> float:
    """The fit's χ² p-value (fitter.chi2_p_value) recomputed from a record (same seeds, same code
    path: the fitted scene's samples and validation samples), for records written before it existed."""
    if rec["kind"] == "camera":
        e, mu = rec["truth_tuple"]
        scene = Scene(PLATE, Particle(CAMERA_D, CAMERA_RHO, e, mu), Fluid())
        n_events = 4 * CAMERA_BOUNCES
        while True:
            cam = C.camera_table(simulate(scene, n_bounces=n_events, seed=rec["seed"]), settings.resolution,
                                 "landing").iloc[:CAMERA_BOUNCES]
            if len(cam) == CAMERA_BOUNCES:
                break
            n_events *= 2
        targets = C.measured_targets(cam, "X")
    else:
        return math.nan
    fitted = C.with_params(scene, rec["fit"])
    ev = C.evaluate(fitted, targets, settings)
    ev_val = C.evaluate(fitted, targets, settings, settings.seed + C.VALIDATION_SEED_OFFSET)
    noise = C.noise_model(targets, ev, settings.n_samples)
    return C.chi2_p_value(C.chi2_of(targets, ev, noise), targets, ev, ev_val, noise)


def summary(paths: list[str], p_min: float = 1.5 / 41) -> None:
    recs = [json.loads(line) for p in paths for line in Path(p).read_text().splitlines() if line.strip()]
    print(f"{len(recs)} fits")
    settings = C.FitSettings(definition="landing")
    for r in recs:
        if r.get("chi2_p_value") is None:
            r["chi2_p_value"] = p_value_of(r, settings)
    for r in recs:
        zs = "  ".join(f"{n}: " + " ".join(f"{v:+.2f}" for v in r["z"][n].values()) for n in r["z"])
        print(f"  {r['kind']} truth {r['truth']} seed {r['seed']}: chi2 {r['chi2']:.1f}/{r['dof']} "
              f"(p {r['chi2_p_value']:.3f})  z {zs}")
    labels = sorted({lab for r in recs for n in r["z"] for lab in r["z"][n]})
    for lab in labels:
        for n in sorted({n for r in recs for n in r["z"]}):
            z = np.array([r["z"][n][lab] for r in recs if n in r["z"] and lab in r["z"][n]])
            if len(z):
                print(f"{lab:>18} {n:>9}: |z|<=2 in {np.mean(np.abs(z) <= 2):.0%} of {len(z)}, "
                      f"rms z {np.sqrt(np.mean(z ** 2)):.2f}, max |z| {np.max(np.abs(z)):.2f}")
        z = np.array([r["z"][n][lab] for r in recs for n in r["z"] if lab in r["z"][n]])
        print(f"{lab:>18} {'all':>9}: |z|<=2 in {np.mean(np.abs(z) <= 2):.0%} of {len(z)}")
        ok = [r for r in recs if not r["chi2_p_value"] < p_min]   # p at its floor 1/41: flagged
        z = np.array([r["z"][n][lab] for r in ok for n in r["z"] if lab in r["z"][n]])
        if len(z):
            print(f"{lab:>18} {'unflagged':>9}: |z|<=2 in {np.mean(np.abs(z) <= 2):.0%} of {len(z)} "
                  f"({len(recs) - len(ok)} fits flagged by their chi2 p-value left out)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mode", choices=("camera", "paper", "summary"))
    ap.add_argument("files", nargs="*")
    ap.add_argument("--out", default=None)
    ap.add_argument("--seeds", default="11", help="comma list of truth seeds")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--replicates", type=int, default=0,
                    help="seed refits per fit (FitSettings.n_replicates; default 0: the sandwich σ alone is "
                         "tested, the seed term can only widen it)")
    ap.add_argument("--bootstrap", type=int, default=0, metavar="K",
                    help="parametric-bootstrap refits per fit (FitSettings.n_bootstrap; default 0: off)")
    ap.add_argument("--limit", type=int, default=None, help="first N truths only")
    a = ap.parse_args(argv)
    if a.mode == "summary":
        summary(a.files)
        return 0
    seeds = [int(s) for s in a.seeds.split(",")]
    base = replace(C.FitSettings(definition="landing"), n_replicates=a.replicates, n_bootstrap=a.bootstrap)
    if a.mode == "camera":
        settings = replace(base, **CAMERA_GRID)
        tasks = [(camera_task, t, s) for s in seeds for t in CAMERA_TRUTHS[:a.limit]]
    else:
        settings = replace(base, **PAPER_GRID)
        tasks = [(paper_task, t, s) for s in seeds for t in PAPER_TRUTHS[:a.limit]]
    out = Path(a.out or f"coverage_{a.mode}.jsonl")
    done = set()
    if out.exists():   # resume: skip the (truth, seed) pairs already written
        done = {(tuple(json.loads(line)["truth_tuple"]), json.loads(line)["seed"])
                for line in out.read_text().splitlines() if line.strip() and "truth_tuple" in line}
    tasks = [(f, t, s) for f, t, s in tasks if (tuple(t), s) not in done]
    with ProcessPoolExecutor(a.workers) as pool, out.open("a") as fh:
        futs = [pool.submit(f, t, s, settings) for f, t, s in tasks]
        for fut in futs:
            rec = fut.result()
            fh.write(json.dumps(rec) + "\n")
            fh.flush()
            print(json.dumps({k: rec[k] for k in ("truth", "seed", "fit", "z")}), flush=True)
    summary([str(out)])
    return 0


if __name__ == "__main__":
    sys.exit(main())
