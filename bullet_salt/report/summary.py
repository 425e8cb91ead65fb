"""The JSON form of a study (summary.json), the versions it records, and the terminal lines."""
from __future__ import annotations

import os
import platform
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from ..io import json_clean
from ..params import read_scene_file
from ..stats import key as stat_key
from .compare import fig7_data, phase_gap
from .markup import fmt
from .record import Study
from .verdict import noise_floors, verdict_lines, verdicts

__all__ = ["BACKWARD", "DOWN", "versions", "scene_info", "summary", "headline_lines"]


BACKWARD, DOWN = stat_key("resolved", "backward_fraction"), stat_key("resolved", "down_fraction")


def versions() -> dict[str, Any]:
    """Python, numpy, scipy, pandas, matplotlib, numba, pybullet API and mujoco versions (mujoco
    None without the optional extra); machine."""
    # lazy: imported only to read their versions (mujoco an optional extra)
    import matplotlib
    import numba
    import pandas
    import pybullet
    import scipy
    try:
        import mujoco  # the optional extra
        mj = mujoco.__version__
    except ImportError:
        mj = None
    return {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "pandas": pandas.__version__, "matplotlib": matplotlib.__version__, "numba": numba.__version__,
            "pybullet_api": pybullet.getAPIVersion(), "mujoco": mj, "platform": platform.platform(),
            "cpu_count": os.cpu_count()}


def scene_info(scene_path: str | Path) -> dict[str, Any]:
    """The scene file's tables including the free-text provenance strings."""
    return read_scene_file(scene_path)


def summary(study: Study) -> dict[str, Any]:
    """The JSON form of a study (no raw values): every reported number, KS rows, fidelity,
    Tables 2-3, attractors, settings, versions, seeds and wall times; per particle one entry
    per backend (``reference`` and each engine, an engine's with its ``fidelity``) and
    ``recurrence`` (the digest per backend and of the long reference run)."""
    parts = {}
    for n, p in study.particles.items():
        parts[n] = {}
        for b in study.backends:
            a = p[b]
            parts[n][b] = {"attrs": a.attrs, "statistics": a.statistics, "table2": a.table2,
                           "table3": a.table3, "attractors": a.attractors,
                           "spread_samples": a.spread["n_samples"],
                           "wall_simulate_s": a.wall_simulate_s, "wall_analyze_s": a.wall_analyze_s}
            if b in p.fidelity:
                parts[n][b]["fidelity"] = p.fidelity[b]
        parts[n]["recurrence"] = {"long_reference_run": p.recurrence_long,
                                  **{b: p[b].recurrence for b in study.backends}}
        parts[n]["scene"] = study.scenes[n].to_dict()
    fig7 = {b: {n: v["threshold"] for n, v in fig7_data(study, b)["particles"].items()} for b in study.backends}
    seeds = {"reference": study.seed, **{e: study.seed + 1 for e in study.engines}, "pilot": study.seed + 2,
             "recurrence": study.seed + 3}
    return json_clean({
        "scene_file": study.scene_path, "scene_tables": scene_info(study.scene_path),
        "quick": study.quick, "size": study.size, "backends": list(study.backends), "notes": list(study.notes), "seeds": seeds,
        "plan": asdict(study.plan), "resolution": asdict(study.resolution),
        "definition": study.definition,
        "pilots": {n: asdict(p) for n, p in study.pilots.items()},
        "verdicts": verdicts(study), "noise_floors": noise_floors(study),
        "reported": study.reported, "reported_by_definition": study.reported_by_definition, "ks": study.ks, "fig7_thresholds": fig7,
        "phase_gap": phase_gap(study), "particles": parts,
        "sections": [s.record() for s in study.sections],
        "versions": versions(), "wall_times_s": study.walls,
    })


def headline_lines(study: Study) -> list[str]:
    """A few lines for the terminal: the verdict per particle and engine
    (:func:`bullet_salt.report.verdict.verdict_lines`), then per particle the backward and down
    shares and the distributions above the noise floor."""
    lines = [f"note: {n}" for n in study.notes]
    verdict = verdict_lines(study)
    if verdict:
        lines += ["verdict (KS distance of each engine to the exact reference against the reference's own "
                  "noise floor):", *verdict]
    by = {(r["particle"], r["key"]): r for r in study.reported}
    for n in study.particles:
        parts = []
        for key, lab in ((BACKWARD, "N_back/N"), (DOWN, "N_down/N")):
            r = by.get((n, key))
            if r:
                engines = " ".join(f"{e} {fmt(r[e]['mean'], 1, 3)}" for e in study.engines)
                parts.append(f"{lab} paper {fmt(r['paper'], 1, 3)} ref {fmt(r['reference']['mean'], 1, 3)} {engines}")
        ex = [f"{r['quantity']}" + (f" ({r['backend']})" if len(study.engines) > 1 else "")
              for r in study.ks if r["particle"] == n and r["exceeds_noise"]]
        parts.append(f"KS above noise: {', '.join(ex) if ex else 'none'}")
        lines.append(f"particle {n}: " + "; ".join(parts))
    return lines
