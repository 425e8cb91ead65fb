"""The MuJoCo backend's rebound is e k dt |v_n| too fast with drag (issue 23, part 4), and a fix
shown by a monkeypatch (the backend itself is not edited here: docs/mujoco_particle_b.md).

MuJoCo's normal row asks for the post-step relative normal velocity -e × the pre-step one
(solref = (0, -(1 + e)/dt)), and no drag acts in that step; the exact model has drag over the
whole step around the impact, v_post = -e e^{-k dt} v_pre (to first order in the plate's share),
and the backend's reading carries both velocities to the impact instant with the exact drag.
PyBullet gets it right by damping the plate like the sphere (the solver sees the relative
velocity damped as a whole: bullet.plate_velocity_offset). The fix: solref damping
(1 + e e^{-k dt})/dt.

    python scripts/mujoco_restitution_drag_fix.py [--phases 24] [--ks-seeds 0,1,2 --dump DIR]

1. Single impacts (``studies.fidelity.impact_errors``, the README's grid): the paired rebound
   difference MuJoCo − PyBullet per normal-speed class, as the backend is and with the fix.
2. With ``--ks-seeds``: the validate study of particle B (scripts/mujoco_b_seeds.py) with the
   fix applied to MuJoCo, samples dumped for the pooled KS test (``--pooled``).
"""
from __future__ import annotations

import argparse
import math
import sys
from contextlib import contextmanager
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from bullet_salt import load_scene  # noqa: E402
from bullet_salt.backends import mujoco as M  # noqa: E402
from bullet_salt.io import default_scene  # noqa: E402
from bullet_salt.studies import fidelity as F  # noqa: E402


@contextmanager
def drag_consistent_restitution():
    """MuJoCo's solref written with e e^{-k dt} instead of e (the restitution the rest of the
    backend uses, e.g. the gravity offset g dt/(1 + e), is left as it is)."""
    original = M.MujocoWorld._xml

    def _xml(self, viscosity):
        e = self.restitution
        self.restitution = e * math.exp(-self.k * self.dt)
        try:
            return original(self, viscosity)
        finally:
            self.restitution = e
    M.MujocoWorld._xml = _xml
    try:
        yield
    finally:
        M.MujocoWorld._xml = original


def single_impacts(phases: int) -> None:
    print("Paired rebound difference MuJoCo − PyBullet, mean over the grid [Aω] (± s.e.), by normal speed:")
    print("| particle | k dt | e k dt | MuJoCo as is: 0.3 / 1 / 3 Aω | with the fix: 0.3 / 1 / 3 Aω |")
    print("|---|---|---|---|---|")
    for name in "ABC":
        sc = load_scene(default_scene(), name)
        kdt = 1e-5 / sc.tau
        b = F.impact_errors(sc, backend="bullet", dt=1e-5, n_phases=phases)
        cells = []
        for fix in (False, True):
            if fix:
                with drag_consistent_restitution():
                    m = F.impact_errors(sc, backend="mujoco", dt=1e-5, n_phases=phases)
            else:
                m = F.impact_errors(sc, backend="mujoco", dt=1e-5, n_phases=phases)
            d = (m.dvy - b.dvy).groupby(m.normal_speed)
            cells.append(" / ".join(f"{v.mean():+.1e}±{v.std(ddof=1) / math.sqrt(len(v)):.0e}" for _, v in d))
        print(f"| {name} | {kdt:.2e} | {sc.particle.restitution * kdt:.2e} | {cells[0]} | {cells[1]} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phases", type=int, default=24)
    ap.add_argument("--ks-seeds", default=None)
    ap.add_argument("--dump", default=None)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    if args.ks_seeds is None:
        single_impacts(args.phases)
        return
    import mujoco_b_seeds as S
    with drag_consistent_restitution():
        sys.argv = ["mujoco_b_seeds.py", "--seeds", args.ks_seeds, "--variants", "default",
                    "--workers", str(args.workers)] + (["--dump", args.dump] if args.dump else [])
        S.main()


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    main()
