"""The time-stepping engines' baseline (tests/data/stepping_baseline.npz): its scenes and its
writer. ``tests/test_stepping.py`` checks that both engines' tables stay bit-identical to it.

    python tests/stepping_baseline.py        # rewrite the file (only when the tables change on purpose)

Written by the code just before the shared fixed-step recorder (commit 6ceb2d0: PyBullet's
``_FixedRun`` and MuJoCo's own ``_run_world``), to pin what moving both engines onto one
recorder must not change: MuJoCo's mass point (friction correction, penetration recovery after
the step), its rotating sphere (recovery before the solve) and a batch past its scalar-store
path; PyBullet's rotating sphere (upright watched spheres, spin readings), an inclined plate
(tangential offsets), Schiller-Naumann drag (forces between drive and step) and event
stepping with the per-impact scatter of e. Scenes are explicit, as in tests/bullet_baseline.py.
The MuJoCo entries were re-saved when the normal row's restitution became e e^{-k dt} (the
drag the contact step does not apply, docs/mujoco_particle_b.md); the PyBullet entries are
still 6ceb2d0's.
"""
from __future__ import annotations

from pathlib import Path

import bullet_baseline

from bullet_salt import Fluid, Particle, Plate, Scene, simulate

PATH = Path(__file__).resolve().parent / "data" / "stepping_baseline.npz"
COLS = bullet_baseline.COLS
PLATE = bullet_baseline.PLATE
B = Particle(5e-05, 4161.896, 0.8315, 0.0896)
C = Particle(0.00015, 1000.0, 0.2, 0.125)
#: name -> (backend, scene, simulate options)
CASES = {
    "mujoco_B": ("mujoco", Scene(PLATE, B, Fluid(1.8e-5)), {}),
    "mujoco_C_rotation": ("mujoco", Scene(PLATE, C, Fluid(1.8e-5)), {"rotation": True, "initial_spin": 50.0}),
    "mujoco_C_batch6": ("mujoco", Scene(PLATE, C, Fluid(1.8e-5)), {"n_particles": 6, "n_bounces": 12}),
    "bullet_B_rotation": ("bullet", Scene(PLATE, B, Fluid(1.8e-5)), {"rotation": True, "initial_spin": 50.0}),
    "bullet_B_inclined": ("bullet", Scene(Plate(35e-6, 35e-6, 280.0, inclination=0.05), B, Fluid(1.8e-5)), {}),
    "bullet_C_schiller_naumann": ("bullet", Scene(PLATE, C, Fluid(1.8e-5, drag_law="schiller-naumann")), {}),
    "bullet_C_event_scatter": ("bullet", Scene(PLATE, Particle(0.00015, 1000.0, 0.2, 0.125, 0.05),
                                                Fluid(1.8e-5)), {"stepping": "event"}),
}
RUN = {"n_bounces": 30, "n_particles": 2, "seed": 3, "skip": 5, "dt": 1e-5}


def tables() -> dict[str, object]:
    """The baseline's tables, run with the current code."""
    return {name: simulate(scene, backend=be, **{**RUN, **opts}) for name, (be, scene, opts) in CASES.items()}


def write(path: Path = PATH) -> None:
    bullet_baseline.save(tables(), path, COLS)


if __name__ == "__main__":
    import bullet_salt
    write()
    print(f"wrote {PATH} with {bullet_salt.__file__}")
