"""Impacts simulated per second by the exact reference backend, particles A, B and C.

Reports the one-off numba JIT/cache load time separately, then the median over repeats of
(a) the kernel alone (``attrs['wall_time_s']``: event loop only) and (b) ``simulate`` end to end
(kernel + building the pandas table), on one core.

    python scripts/bench_reference.py [--events 200000] [--repeats 7] [--json out.json]
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--events", type=int, default=200_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()

    t0 = time.perf_counter()
    from bullet_salt import load_scene, simulate
    t_import = time.perf_counter() - t0
    scenes = {p: load_scene(ROOT / "models" / "paper.toml", p) for p in "ABC"}
    t0 = time.perf_counter()
    simulate(scenes["A"], n_bounces=10)
    t_jit = time.perf_counter() - t0
    out = {"import_s": t_import, "jit_warmup_s": t_jit, "events": args.events, "repeats": args.repeats,
           "particles": {}}
    print(f"import {t_import:.2f} s, first call (numba compile or cache load) {t_jit:.2f} s")
    print(f"{'particle':>8} {'kernel impacts/s':>18} {'end-to-end impacts/s':>22}")
    for name, sc in scenes.items():
        kern, full = [], []
        for r in range(args.repeats):
            t0 = time.perf_counter()
            df = simulate(sc, n_bounces=args.events, seed=r, skip=0)
            full.append(time.perf_counter() - t0)
            kern.append(df.attrs["wall_time_s"])
        k = args.events / statistics.median(kern)
        f = args.events / statistics.median(full)
        out["particles"][name] = {"kernel_impacts_per_s": k, "end_to_end_impacts_per_s": f,
                                  "kernel_s": kern, "end_to_end_s": full}
        print(f"{name:>8} {k:18.3e} {f:22.3e}")
    if args.json:
        from bullet_salt.io import dumps
        Path(args.json).write_text(dumps(out, indent=2))


if __name__ == "__main__":
    main()
