"""The PyBullet mass-point baseline (tests/data/bullet_masspoint_baseline.npz): its scenes and
its writer. ``tests/test_scatter.py`` checks that tables without a restitution scatter
(``restitution_spread = 0``) stay bit-identical to it.

    python tests/bullet_baseline.py        # rewrite the file (only when the tables change on purpose)

Written by the code just before the scatter option existed (PyBullet with the issue-11 damped
plate, before ``restitution_spread``). Scenes are explicit (particles B and C of models/paper.toml
as they were then), so the pin does not move with the scene file: fixed stepping for B, event
stepping for C, 2 particles × 40 events, seed 3, 5 events skipped.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from bullet_salt import Fluid, Particle, Plate, Scene, simulate

PATH = Path(__file__).resolve().parent / "data" / "bullet_masspoint_baseline.npz"
COLS = ("t", "phase", "x", "y", "vx_in", "vy_in", "vx_out", "vy_out", "vsx", "vsy", "height")
PLATE = Plate(ax=35e-6, ay=35e-6, frequency=280.0)
#: name -> (scene, backend options)
CASES = {
    "B_fixed": (Scene(PLATE, Particle(5e-05, 4161.896, 0.8315, 0.0896), Fluid(1.8e-5)), {"dt": 1e-5}),
    "C_event": (Scene(PLATE, Particle(0.00015, 1000.0, 0.2, 0.125), Fluid(1.8e-5)),
                {"dt": 1e-5, "stepping": "event"}),
}
RUN = {"n_bounces": 40, "n_particles": 2, "seed": 3, "skip": 5}


def tables() -> dict[str, object]:
    """The baseline's tables, run with the current code."""
    return {name: simulate(scene, backend="bullet", **RUN, **opts) for name, (scene, opts) in CASES.items()}


def save(tables: dict[str, object], path: Path, cols: tuple[str, ...] = COLS) -> None:
    """Write ``tables`` ({name: event table}) as ``name.column`` arrays: ``cols`` (and the
    rotating sphere's spin columns where a table has them) and the contact flags."""
    arrays = {}
    for name, df in tables.items():
        for c in cols + tuple(c for c in ("spin_in", "spin_out") if c in df):
            arrays[f"{name}.{c}"] = df[c].to_numpy()
        arrays[f"{name}.contact"] = df["contact"].to_numpy()
    np.savez_compressed(path, **arrays)


def write(path: Path = PATH) -> None:
    save(tables(), path)


if __name__ == "__main__":
    write()
    print(f"wrote {PATH}")
