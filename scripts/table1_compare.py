"""Markdown tables of docs/table1.md from calibrate runs under both bounce definitions.

    bullet-salt calibrate --out out/cal_flight  --definition flight  --resolution-check --definition-check
    bullet-salt calibrate --out out/cal_landing --definition landing --resolution-check --definition-check
    python scripts/table1_compare.py out/cal_flight out/cal_landing

Prints: the fitted parameters of every run (free fit and, where τ is unconstrained, the
material-density refit), the definition x height-reference χ² of the adopted values, and the
residual of every target under each run side by side.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path


def load(folder: str) -> dict:
    return json.loads((Path(folder) / "table1.json").read_text(encoding="utf-8"))


def fmt(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:.{digits}g}"


def params_table(runs: dict[str, dict]) -> list[str]:
    out = ["| definition | particle | variant | e | μ | τ [s] | ρ [kg/m³] | σ(log10 τ) | μ(1+e) | χ² / dof |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for d, run in runs.items():
        for r in run["table1"]:
            tau = (f"{r['tau_s']:.3g}" if r.get("variant", "free") == "free"
                   else f"{r['tau_s']:.3g} (fixed; free-fit bound ≥ {r['tau_lower_bound_s']:.2g})")
            out.append(f"| {d} | {r['particle']} | {r.get('variant', 'free')}{' (adopted)' if r.get('adopted') else ''} "
                       f"| {r['restitution']:.3f} ± {r['e_sigma']:.3f} | {r['friction']:.3f} ± {r['mu_sigma']:.3f} "
                       f"| {tau} | {r['density_kg_m3']:.4g} | {fmt(r.get('log10_tau_sigma'), 2)} "
                       f"| {r['mu_1pe']:.3f} | {r['chi2']:.1f} / {r['dof']} |")
    return out


def checks_table(runs: dict[str, dict]) -> list[str]:
    out = ["| fitted under | particle | scored: flight, height | flight, rise | landing, height | landing, rise |",
           "|---|---|---|---|---|---|"]
    for d, run in runs.items():
        for p, cs in run.get("definition_check", {}).items():
            by = {(c["definition"], c["height_reference"]): c["chi2"] for c in cs}
            out.append(f"| {d} | {p} | " + " | ".join(f"{by[(a, b)]:.1f}" for a in ("flight", "landing")
                                                    for b in ("height", "rise")) + " |")
    return out


def residuals_table(runs: dict[str, dict], particle: str) -> list[str]:
    names = list(runs)
    head = "| target | fitted | paper | " + " | ".join(f"{d}: sim (r)" for d in names) + " |"
    out = [head, "|---|---|---|" + "---|" * len(names)]
    rows = {}
    for d, run in runs.items():
        adopted = next(r for r in run["table1"] if r["particle"] == particle and r.get("adopted", True))
        key = particle if adopted.get("variant", "free") == "free" else f"{particle}@material"
        for r in run["fits"][key]["residuals"]:
            rows.setdefault(r["target"], {"fitted": r["fitted"], "paper": r["paper"]})[d] = (r["simulated"], r["residual"])
    for t, v in rows.items():
        unit = 1e3 if any(k in t for k in ("height", "distance", "vy", "vx", "threshold")) else 1.0
        cells = []
        for d in names:
            s, r = v.get(d, (math.nan, math.nan))
            cells.append(f"{fmt(s * unit)} ({r:+.1f})")
        out.append(f"| {t} | {'yes' if v['fitted'] else '†'} | {fmt(v['paper'] * unit)} | " + " | ".join(cells) + " |")
    return out


def main() -> None:
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    runs = {}
    for folder in sys.argv[1:]:
        run = load(folder)
        runs[run["meta"].get("definition", "flight")] = run
    print("\n".join(params_table(runs)), "\n")
    print("\n".join(checks_table(runs)), "\n")
    for p in ("A", "B", "C"):
        if all(any(r["particle"] == p for r in run["table1"]) for run in runs.values()):
            print(f"### {p} (adopted values; simulated in mm, mm/s, rad; r = (sim - paper)/σ)\n")
            print("\n".join(residuals_table(runs, p)), "\n")


if __name__ == "__main__":
    main()
