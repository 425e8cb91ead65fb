"""Cost of the plausibility monitor relative to the run it checks (issue 11).

    python scripts/bench_plausibility.py [--repeats 5]

Table checker (``plausibility.evaluate``, run by every ``simulate``): its time on the table
against the whole ``simulate`` call, medians of the repeats, for the reference (8 particles ×
2000 events of paper particle A) and PyBullet (4 particles × 100 events, dt = 1e-5).
PyBullet's in-loop check (one comparison per solved contact point): the time of that
comparison, measured with ``timeit`` on a real contact point, times the number of contact
points the run read, against the run's loop time. Ratios only (the machine is shared).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bullet_salt import load_scene, simulate  # noqa: E402
from bullet_salt import plausibility  # noqa: E402
from bullet_salt.io import default_scene  # noqa: E402

SCENE = default_scene()


def table_cost(scene, repeats: int, **kw) -> tuple[float, float, int]:
    sims, checks = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        df = simulate(scene, **kw)
        sims.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        plausibility.evaluate(df, scene)
        checks.append(time.perf_counter() - t0)
    return statistics.median(sims), statistics.median(checks), len(df)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    sc = load_scene(SCENE, "A")
    simulate(sc, n_bounces=10)                                   # numba compile outside the timing
    for name, kw in (("reference", dict(n_bounces=2000, n_particles=8, seed=0)),
                     ("bullet", dict(backend="bullet", n_bounces=100, n_particles=4, seed=0, skip=0))):
        sim, chk, n = table_cost(sc, args.repeats, **kw)
        print(f"{name}: {n} events, simulate {sim * 1e3:.3g} ms (incl. the check), check {chk * 1e3:.3g} ms "
              f"= {chk / sim:.2%} of the run")
    # in-loop: the comparison PyBullet's fixed stepping makes per solved contact
    cp = (0, 1, 2, -1, -1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), -0.01, 1.0, 0.0,
          (1.0, 0.0, 0.0), 0.0, (0.0, 1.0, 0.0))
    deep = -3.0
    n_loop = 10 ** 6
    per = timeit.timeit("cp[8] < deep or cp[7][2] > 0.0", globals={"cp": cp, "deep": deep}, number=n_loop) / n_loop
    df = simulate(sc, backend="bullet", n_bounces=100, n_particles=4, seed=0, skip=0)
    # solved contacts: at most one per sphere per contact query (isolated sphere-plate pairs)
    n_points = df.attrs["contact_queries"] * 4
    print(f"bullet in-loop check: {per * 1e9:.3g} ns per contact point; <= {n_points} points in a loop of "
          f"{df.attrs['loop_time_s'] * 1e3:.3g} ms: <= {per * n_points / df.attrs['loop_time_s']:.2%} of the loop")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
