"""The whole calibration (``bullet-salt calibrate``): check every input, fit each particle, refit
at the material density where τ is unconstrained, run the checks, write the outputs."""
from __future__ import annotations

import datetime as _dt
import math
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable, Sequence

from ...errors import InputError
from ...io import prepare_out_dir
from ...params import Scene, load_scene, scene_particles
from .camera import measured_targets, read_measured
from .fitter import definition_check, fit, resolution_check
from .outputs import fitted_particles, table1_row, write_outputs, write_scene
from .parameters import PAPER_MATERIAL_DENSITY, PARAMETERS, TAU_SIGMA_LIMIT
from .settings import FitSettings
from .targets import PAPER_DIAMETERS, targets_for

__all__ = ["calibrate"]

def calibrate(scene_path: str | Path, out: str | Path, settings: FitSettings, *,
              particle: str | None = None, measured: str | Path | None = None,
              fit_names: Sequence[str] | None = None, check_resolution: bool = False,
              check_definitions: bool = False,
              rewrite_scene: bool = False, quick: bool = False, command: str = "",
              log: Callable[[str], None] = lambda s: None,
              progress: Callable[[str, int], None] = lambda p, n: None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Fit Table 1 (paper mode) or e, μ from a camera CSV (``measured``, for ``particle``) and
    write table1.csv/.json, residuals.csv and calibration.md into ``out``; with
    ``rewrite_scene`` also the fitted values into the scene file. Every input is checked
    before any output is written. Returns (Table 1 rows, run record ``meta``); ``command`` is
    recorded in both (the command line that reproduces the run).

    Bounces and heights are those of ``settings.definition`` / ``settings.height_reference``.
    A paper particle whose τ the data do not constrain (σ(log10 τ) > :data:`TAU_SIGMA_LIMIT`)
    with a material density (:data:`PAPER_MATERIAL_DENSITY`) gets a second row, variant
    "material density": e and μ refitted at that density; it is the adopted one (written into
    the scene). ``check_resolution`` / ``check_definitions``: the adopted values scored under
    every-flight resolution / every definition x height reference (:func:`definition_check`)."""
    t0 = time.perf_counter()
    scene_path = Path(scene_path)
    names_in_file = scene_particles(scene_path)
    if rewrite_scene and quick:
        raise InputError("--write-scene needs a full calibration (drop --quick)")
    if measured:
        if not particle:
            raise InputError("--measured needs --particle NAME (the scene particle whose e, mu are fitted)")
        table_in = read_measured(measured)
        fit_names = list(fit_names or ["e", "mu"])
        jobs = [(particle, measured_targets(table_in, particle))]
        mode = f"camera CSV {Path(measured).name}"
    else:
        fit_names = list(fit_names or PARAMETERS)
        parts = [particle] if particle else [p for p in PAPER_DIAMETERS if p in names_in_file]
        for p in parts:
            if p not in PAPER_DIAMETERS:
                raise InputError(f"paper targets exist for particles A, B, C only, got {p!r}")
        if not parts:
            raise InputError(f"{scene_path}: no particle A, B or C to calibrate against the paper")
        jobs = [(p, targets_for(p)) for p in parts]
        mode = "paper targets"
    for p, _ in jobs:
        if p not in names_in_file:
            raise InputError(f"{scene_path}: no particle {p!r} (file has: {', '.join(names_in_file)})")
    scenes = {p: load_scene(scene_path, p) for p, _ in jobs}  # every input checked before any output
    out = prepare_out_dir(out)
    table, residuals, results, checks, dchecks = [], [], {}, {}, {}
    for p, targets in jobs:
        scene = scenes[p]
        if not measured and not math.isclose(scene.particle.diameter, PAPER_DIAMETERS[p], rel_tol=1e-9):
            scene = scene.replace(**{"particle.diameter": PAPER_DIAMETERS[p]})
        log(f"particle {p}: fitting {', '.join(fit_names)} to {sum(t.fit for t in targets)} targets")
        res = fit(scene, targets, fit_names, settings, log=lambda s, p=p: log(f"  {p} {s}"))
        results[p] = res
        row = {**table1_row(p, scene, res), "variant": "free", "adopted": True}
        table.append(row)
        residuals += [{**r, "variant": "free"} for r in res["residuals"]]
        log(f"  {p}: e={row['restitution']:.3f} mu={row['friction']:.3f} "
            f"tau={row['tau_s']:.4g} s chi2={res['chi2']:.1f}/{res['dof']}")
        if res.get("n_locked_targets"):
            log(f"  {p}: WARNING {res['n_locked_targets']} fitted targets have no sampling spread at the optimum "
                f"(every sample on one periodic orbit): the σ of a local fit does not apply there")
        material = None if measured else PAPER_MATERIAL_DENSITY.get(p)
        if row.get("tau_constrained") is False and material is not None:
            # τ unconstrained: keep the material density, refit the rest there (docs/table1.md)
            rest = [n for n in fit_names if n != "log10_tau"]
            log(f"  {p}: sigma(log10 tau) = {row['log10_tau_sigma']:.2f} > {TAU_SIGMA_LIMIT}: tau unconstrained, "
                f"refitting {', '.join(rest)} at the material density {material:g} kg/m3")
            sc_m = scene.replace(**{"particle.density": material})
            res_m = fit(sc_m, targets, rest, settings, log=lambda s, p=p: log(f"  {p} (material) {s}"))
            results[f"{p}@material"] = res_m
            row["adopted"] = False
            table.append({**table1_row(p, sc_m, res_m), "variant": "material density", "adopted": True,
                          "tau_lower_bound_s": row["tau_lower_bound_s"], "tau_constrained": False})
            residuals += [{**r, "variant": "material density"} for r in res_m["residuals"]]
            log(f"  {p} (material): e={table[-1]['restitution']:.3f} mu={table[-1]['friction']:.3f} "
                f"chi2={res_m['chi2']:.1f}/{res_m['dof']}")
        adopted = Scene.from_dict((results.get(f"{p}@material") or res)["scene"])
        if check_resolution:
            checks[p] = resolution_check(adopted, targets, settings)
        if check_definitions:
            dchecks[p] = definition_check(adopted, targets, settings)
            for c in dchecks[p]:
                log(f"  {p} check: definition {c['definition']}, height reference {c['height_reference']}: "
                    f"chi2 = {c['chi2']:.1f} for {c['n_fitted_targets']} targets")
        progress(p, len(jobs))                  # particle p done, of len(jobs)
    meta = {"mode": mode, "command": command, "date": _dt.date.today().isoformat(),
            "resolution": asdict(settings.resolution), "definition": settings.definition,
            "height_reference": settings.height_reference, "n_samples": settings.n_samples,
            "n_bounces": max(t.n_bounces for _, ts in jobs for t in ts), "seed": settings.seed,
            "quick": bool(quick), "scene": str(scene_path), "wall_time_s": time.perf_counter() - t0}
    write_outputs(out, table, residuals, meta, {"fits": results, "resolution_check": checks,
                                                 "definition_check": dchecks})
    if rewrite_scene:
        write_scene(scene_path, fitted_particles(scene_path, table, meta))
        log(f"rewrote [particles.*] of {scene_path}")
    return table, meta
