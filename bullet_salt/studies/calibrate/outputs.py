"""What a calibration writes: Table 1 rows, table1.csv/.json, residuals.csv, calibration.md, and
the fitted values with their provenance into a scene file."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any, Sequence

import pandas as pd

from ...errors import InputError
from ...io import atomic_write, write_json
from ...params import Scene, load_scene, read_scene_file
from .parameters import FIT_PARAMETERS, TAU_SIGMA_LIMIT

__all__ = ["table1_row", "report_markdown", "scene_text_with_particles", "write_scene", "write_outputs",
           "apply_result", "fitted_particles"]

def table1_row(name: str, scene: Scene, result: dict[str, Any]) -> dict[str, Any]:
    """One Table 1 row: D, ρ, τ, e, μ (and the spread of e when fitted) with uncertainties, χ², dof (SI).

    ``{name}_sigma`` = sandwich σ (validation samples) ⊕ seed-refit scatter
    (docs/calibrate_uncertainty.md); the curvature σ (JᵀJ)⁻¹ is kept as ``{name}_sigma_curvature``.
    With a bootstrap (``FitSettings.n_bootstrap``) its σ is ``{name}_sigma_boot`` and the adopted
    ``{name}_sigma`` is the larger of the two.
    """
    fitted = Scene.from_dict(result["scene"])
    p = fitted.particle
    row: dict[str, Any] = {"particle": name, "diameter_m": p.diameter, "density_kg_m3": p.density,
                           "tau_s": fitted.tau, "restitution": p.restitution, "friction": p.friction}
    if "spread" in result["params"] or p.restitution_spread:
        row["restitution_spread"] = p.restitution_spread
    sandwich = result.get("sigma_sandwich", result["sigma_curvature"])
    for n in FIT_PARAMETERS:
        if n in result["params"]:
            sc, ss, sw = result["sigma_curvature"][n], result["sigma_seeds"][n], sandwich[n]
            row[f"{n}_sigma"] = math.hypot(sw, 0.0 if math.isnan(ss) else ss)
            row[f"{n}_sigma_curvature"], row[f"{n}_sigma_sandwich"], row[f"{n}_sigma_seeds"] = sc, sw, ss
            if "sigma_bootstrap" in result:
                row[f"{n}_sigma_boot"] = sb = result["sigma_bootstrap"][n]
                row[f"{n}_sigma"] = max(row[f"{n}_sigma"], sb)
    if "log10_tau" in result["params"]:
        s = row["log10_tau_sigma"]
        row["density_lo_kg_m3"], row["density_hi_kg_m3"] = p.density * 10 ** -s, p.density * 10 ** s
        row["tau_constrained"] = bool(s <= TAU_SIGMA_LIMIT)
        row["tau_lower_bound_s"] = fitted.tau * 10 ** (-2.0 * s)   # 2σ below the fit
    row["mu_1pe"] = p.friction * (1 + p.restitution)
    if "n_locked_targets" in result:
        row["n_locked_targets"] = result["n_locked_targets"]
    if "chi2_p_value" in result:
        row["chi2_p_value"] = result["chi2_p_value"]
    row.update({"chi2": result["chi2"], "dof": result["dof"], "n_fitted_targets": result["n_fitted_targets"],
                "fitted": ",".join(result["names"])})
    return row


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def _md_table(rows: list[dict[str, Any]], cols: Sequence[str]) -> list[str]:
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    return lines


def report_markdown(table: list[dict[str, Any]], residuals: list[dict[str, Any]], meta: dict[str, Any],
                    checks: dict[str, list[dict[str, Any]]] | None = None) -> str:
    """Short calibration.md: command, settings, fitted table, off-by-3σ targets, χ², and the
    definition check (``checks``) when it ran."""
    lines = [f"# Calibration ({meta['mode']})", "", f"- command: `{meta['command']}`",
             f"- date: {meta['date']}", f"- resolution: {meta['resolution']}",
             f"- bounce definition: {meta.get('definition', 'flight')}; heights compared as "
             f"'{meta.get('height_reference', 'height')}'",
             f"- samples per evaluation: {meta['n_samples']} x {meta['n_bounces']} resolved bounces, seed {meta['seed']}",
             f"- wall time: {meta['wall_time_s']:.1f} s", "", "## Fitted parameters", ""]
    spread = ["restitution_spread", "spread_sigma"] if any("restitution_spread" in r for r in table) else []
    lines += _md_table(table, ["particle", "variant", "adopted", "diameter_m", "density_kg_m3", "tau_s",
                               "restitution", "e_sigma", "friction", "mu_sigma", "log10_tau_sigma", *spread,
                               "tau_lower_bound_s", "mu_1pe", "chi2", "dof"])
    lines += ["", "σ = sandwich G C Gᵀ on validation samples ⊕ refit scatter over seeds; not scaled by χ²/dof "
              "(docs/calibrate_uncertainty.md; the curvature σ (JᵀJ)⁻¹ is in table1.csv).",
              f"τ is unconstrained when σ(log10 τ) > {TAU_SIGMA_LIMIT}: then the bound τ ≥ 10^(log10 τ − 2σ) is "
              "reported and, for a paper particle with a material density, e and μ are refitted there "
              "(variant 'material density', adopted).", "",
              "## Targets off by more than 3σ", ""]
    off = [r for r in residuals if r["off_3sigma"] and r.get("variant", "free") == "free"]
    if off:
        lines += _md_table(off, ["target", "source", "kind", "fitted", "paper", "simulated", "sigma", "residual"])
    else:
        lines.append("none")
    lines += ["", "All residuals: residuals.csv (simulated = mean over samples; σ as in the module docstring).", ""]
    if checks:
        lines += ["## Definition check (adopted values scored under every definition x height reference)", ""]
        lines += _md_table([{"particle": p, **{k: v for k, v in c.items() if k != "residuals"}}
                            for p, cs in checks.items() for c in cs],
                           ["particle", "definition", "height_reference", "chi2", "n_fitted_targets"])
        lines.append("")
    return "\n".join(lines)


def _toml_str(s: str) -> str:
    return json.dumps(s, ensure_ascii=False)


def scene_text_with_particles(text: str, particles: dict[str, dict[str, Any]]) -> str:
    """Scene-file text with every ``[particles.*]`` table replaced by ``particles``.

    Everything before the first ``[particles.`` header (comments, plate, fluid, scene) is kept
    verbatim. ``particles`` maps name -> {"comment": str, "diameter", "density", "restitution",
    "friction", other numbers (``restitution_spread``) and free-text keys like "provenance",
    "calibration"}.
    """
    m = re.search(r"^\[particles\.", text, flags=re.M)
    head = text[:m.start()] if m else text.rstrip() + "\n\n"
    parts = [head.rstrip() + "\n"]
    for name, d in particles.items():
        parts.append(f"\n[particles.{name}]\n")
        for line in str(d.get("comment", "")).splitlines():
            parts.append(f"# {line}\n".replace("# \n", "#\n"))
        for k in ("diameter", "density", "restitution", "friction"):
            parts.append(f"{k} = {float(d[k])!r}\n")
        for k, v in d.items():
            if k in ("comment", "diameter", "density", "restitution", "friction"):
                continue
            number = isinstance(v, (int, float)) and not isinstance(v, bool)
            parts.append(f"{k} = {float(v)!r}\n" if number else f"{k} = {_toml_str(str(v))}\n")
    return "".join(parts)


def write_scene(path: Path, particles: dict[str, dict[str, Any]]) -> None:
    """Rewrite the scene file's particle tables atomically; the result must load as a scene."""
    text = scene_text_with_particles(path.read_text(encoding="utf-8"), particles)

    def write(tmp: Path) -> None:
        tmp.write_text(text, encoding="utf-8")
        for name in particles:
            load_scene(tmp, name)

    atomic_write(path, write)


def write_outputs(out: Path, table: list[dict[str, Any]], residuals: list[dict[str, Any]],
                  meta: dict[str, Any], extra: dict[str, Any]) -> None:
    """Write table1.csv, residuals.csv, table1.json (``meta``, the table and ``extra``) and
    calibration.md into the folder ``out``, each atomically."""
    atomic_write(out / "table1.csv", lambda p: pd.DataFrame(table).to_csv(p, index=False))
    atomic_write(out / "residuals.csv", lambda p: pd.DataFrame(residuals).to_csv(p, index=False))
    write_json(out / "table1.json", {"meta": meta, "table1": table, **extra})
    atomic_write(out / "calibration.md", lambda p: p.write_text(
        report_markdown(table, residuals, meta, extra.get("definition_check")), encoding="utf-8"))


def apply_result(scene_path: Path, result_json: Path) -> list[str]:
    """Rewrite ``scene_path``'s particle tables from an earlier run's ``table1.json``; returns the names."""
    try:
        data = json.loads(Path(result_json).read_text(encoding="utf-8"))
        table, meta = data["table1"], data["meta"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{result_json}: not a calibrate table1.json ({exc})") from None
    if meta.get("quick"):
        raise InputError(f"{result_json}: a --quick result cannot be written into a scene")
    write_scene(scene_path, fitted_particles(scene_path, table, meta))
    return list(dict.fromkeys(r["particle"] for r in table))


def fitted_particles(scene_path: Path, table: list[dict[str, Any]], meta: dict[str, Any]) -> dict[str, dict]:
    """The scene file's particle tables with the fitted ones replaced (the adopted row of each
    fitted particle), each with its provenance: the command that fitted it (paths relative to
    the scene file), the bounce definition, σ and χ² (no date: the committed scene files carry
    none)."""
    raw = read_scene_file(scene_path)["particles"]
    fitted = {r["particle"]: r for r in table if r.get("adopted", True)}
    free = {r["particle"]: r for r in table if r.get("variant", "free") == "free"}
    definition = meta.get("definition", "flight")
    hr = meta.get("height_reference", "height")
    res = meta["resolution"]
    out = {}
    for name, old in raw.items():
        if name not in fitted:
            out[name] = {k: v for k, v in old.items()}
            continue
        r = fitted[name]
        sig = {k: r.get(f"{k}_sigma", math.nan) for k in FIT_PARAMETERS}
        how = (f"bounce definition '{definition}', resolution {res['min_flight_time']:g} s / {res['min_rise']:g} m, "
               f"heights as '{hr}'")
        if r.get("variant") == "material density":
            f = free.get(name, {})
            tau_text = (f"tau NOT constrained by the data (free fit: tau = {f.get('tau_s', math.nan):.3g} s, "
                        f"log10 sigma {f.get('log10_tau_sigma', math.nan):.2f} > {TAU_SIGMA_LIMIT}; bound "
                        f"tau >= {r['tau_lower_bound_s']:.3g} s): density kept at the assumed material value "
                        f"{r['density_kg_m3']:g} kg/m^3 (glass), e and mu refitted there")
        else:
            tau_text = (f"tau = {r['tau_s']:.4g} s (log10 sigma {sig['log10_tau']:.2f}); D fixed at the size class, "
                        f"rho = 18 eta tau / D^2")
        has_spread = "restitution_spread" in r
        spread_text = (f", spread of e = {r['restitution_spread']:.3f} ± {sig['spread']:.3f}" if has_spread else "")
        out[name] = {
            "comment": (f"Fitted by `{meta['command']}` (paths relative to this file; docs/table1.md):\n"
                        f"e = {r['restitution']:.3f} ± {sig['e']:.3f}, mu = {r['friction']:.3f} ± {sig['mu']:.3f}"
                        f"{spread_text};\n{tau_text}.\nchi2 = {r['chi2']:.1f} for dof {r['dof']} ({how})."),
            "diameter": r["diameter_m"], "density": round(r["density_kg_m3"], 6 - int(math.floor(math.log10(r["density_kg_m3"])))),
            "restitution": round(r["restitution"], 4), "friction": round(r["friction"], 4),
            **({"restitution_spread": round(r["restitution_spread"], 4)} if has_spread else {}),
            "provenance": (f"fitted to the paper's reported numbers with the reference backend ({meta['mode']}; "
                           f"bounce definition '{definition}')"),
            "calibration": (f"{meta['command']}; chi2={r['chi2']:.1f} dof={r['dof']}; "
                            f"sigma e={sig['e']:.3f} mu={sig['mu']:.3f}"
                            + (f" spread={sig['spread']:.3f}" if has_spread else "")
                            + (f" log10_tau={sig['log10_tau']:.2f}" if r.get("variant", "free") == "free" else
                               f"; tau unconstrained, bound tau >= {r['tau_lower_bound_s']:.3g} s")),
        }
    return out
