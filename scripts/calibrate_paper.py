"""Long calibration runs behind docs/table1.md.

    python scripts/calibrate_paper.py example   # write models/example_camera.csv (reference, known e, mu)
    bullet-salt calibrate --out runs/table1 --resolution-check          # the paper fit, A, B, C (minutes)
    bullet-salt calibrate --apply runs/table1                           # write it into models/paper.toml
    bullet-salt calibrate --measured models/example_camera.csv --particle A --out runs/camera

The example CSV: particle A of models/paper.toml (D = 500 um, rho = 2500 kg/m^3 as in the provisional
file at generation time; drag changes A's statistics by ~1 %) with e = EXAMPLE_E, mu = EXAMPLE_MU,
one reference particle from seed EXAMPLE_SEED (100 transient events skipped), its first
EXAMPLE_BOUNCES resolved bounces under the default Resolution, as a camera would list them.
"""
from __future__ import annotations

import sys
from pathlib import Path

from bullet_salt.studies import calibrate as C
from bullet_salt.params import Particle, Plate, Scene, Fluid
from bullet_salt.simulate import simulate

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE_E, EXAMPLE_MU, EXAMPLE_SEED, EXAMPLE_BOUNCES = 0.8, 0.12, 2024, 300


def example_scene() -> Scene:
    """The scene the example CSV was generated with (explicit, independent of later paper.toml edits)."""
    return Scene(Plate(35e-6, 35e-6, 280.0, 0.0), Particle(500e-6, 2500.0, EXAMPLE_E, EXAMPLE_MU), Fluid(1.8e-5))


def write_example(path: Path = ROOT / "models" / "example_camera.csv") -> None:
    df = simulate(example_scene(), n_bounces=4 * EXAMPLE_BOUNCES, seed=EXAMPLE_SEED)
    cam = C.camera_table(df).iloc[:EXAMPLE_BOUNCES]
    assert len(cam) == EXAMPLE_BOUNCES, len(cam)
    header = (f"# bullet-salt reference backend, particle D=500e-6 m rho=2500 kg/m3 e={EXAMPLE_E} mu={EXAMPLE_MU}, "
              f"plate 35e-6 m x 35e-6 m at 280 Hz, seed {EXAMPLE_SEED}; first {EXAMPLE_BOUNCES} resolved bounces "
              f"(>= 0.25 ms, >= 5e-6 m); scripts/calibrate_paper.py example\n")
    path.write_text(header + cam.to_csv(index=False, float_format="%.6e"), encoding="utf-8")
    print(f"wrote {path} ({len(cam)} bounces)")


if __name__ == "__main__":
    if sys.argv[1:] != ["example"]:
        sys.exit(__doc__)
    write_example()
