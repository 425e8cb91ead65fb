"""Reference kernel cost of the scene options (issue 15) against the paper's model, as ratios
measured in one run (the machine is shared: only the ratios mean anything).

    python scripts/bench_options_cost.py [--events 2000] [--particles 8] [--repeats 3]

For particles A, B, C of ``models/paper.toml``: the paper's scene (Stokes), Schiller-Naumann
drag, and inclination 2° with phase_x π/4; each timed ``repeats`` times (seeds 0, 1, ...,
after a warm-up), median wall time of ``simulate`` and the ratios option / Stokes. Also prints
the kernel's forced-root and forced-transition counters (0 expected).
"""
from __future__ import annotations

import argparse
import math
import statistics
import time

from bullet_salt import load_scene, simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--events", type=int, default=2000)
    ap.add_argument("--particles", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    for name in "ABC":
        sc = load_scene("models/paper.toml", name)
        cases = {"stokes": sc, "schiller-naumann": sc.replace(**{"fluid.drag_law": "schiller-naumann"}),
                 "inclination+phase_x": sc.replace(**{"plate.inclination": math.radians(2.0),
                                                       "plate.phase_x": math.pi / 4})}
        med = {}
        for label, s2 in cases.items():
            simulate(s2, n_bounces=50, seed=99)
            ts = []
            for rep in range(a.repeats):
                t = time.perf_counter()
                df = simulate(s2, n_bounces=a.events, n_particles=a.particles, seed=rep)
                ts.append(time.perf_counter() - t)
            med[label] = statistics.median(ts)
            print(f"{name} {label}: forced_roots {df.attrs['forced_roots']}, "
                  f"forced_transition_steps {df.attrs['forced_transition_steps']}")
        print(f"{name}: time / Stokes: " + ", ".join(f"{k} {v / med['stokes']:.2f}" for k, v in med.items()))


if __name__ == "__main__":
    main()
