"""Kernel speed of this checkout against another one, both kernels in ONE process, finely
interleaved: the paired measurement for a loaded machine.

    python scripts/bench_kernel_pair.py OTHER_CHECKOUT [--events 50000] [--pairs 10] [--processes 9]
        [--inertia-factor C] [--drag stokes | schiller-naumann] [--workdir DIR] [--json out.json]

The other checkout's ``bullet_salt`` is copied (file times kept) to ``--workdir`` as the package
``bullet_salt_other`` (its imports are relative), so both trees' reference kernels are loaded
side by side, each compiled from its own source and cached next to it (the first run compiles).
For particles A, B, C of ``models/paper.toml`` each pair calls the two kernels directly, back to
back in random order, on the same start for ``--events`` events (Stokes mass point, or with
``--inertia-factor C`` the rotating sphere of I = C m r²; with ``--drag schiller-naumann`` the
kernel's integrated flights and riding searches of ``bullet_salt.nonlinear_flight`` (mass point
only); no t_end, no skip), timing each call by the thread's CPU clock and the wall clock.
Machine load that drifts over seconds hits both calls of a pair alike. The two kernels are
built in random order and the whole measurement is repeated in ``--processes`` fresh
processes: within one process
the placement of code and buffers can favour one kernel by 5-10 % (two identical copies built
in a fixed order differed that much), and a new process draws a new placement. Reported per
particle and clock: the median over the processes of each process's median paired ratio
this / other, with the processes' extremes. Runs on any two checkouts since issue 12 (the
resumable kernel): the old signature ``run_particle(P, phase0, t0, x0, y0, vx0, vy0, wr0, n_rows,
t_end, skip, out, counters, fin, rkey, istate, fstate)`` or the new
``run_particle(P, start, n_rows, t_end, skip, rkey, out, counters, fin, istate, fstate)``.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


class Kernel:
    """One tree's kernel, called directly on a scene and a start."""

    def __init__(self, pkg: str, particle: str, n: int, inertia: float = float("inf"),
                 drag: str = "stokes"):
        mod = importlib.import_module(pkg)
        ref = importlib.import_module(f"{pkg}.backends.reference")
        scene = mod.load_scene(ROOT / "models" / "paper.toml", particle)
        if drag != "stokes":
            scene = scene.replace(**{"fluid.drag_law": drag})
        st = importlib.import_module(f"{pkg}.simulate").random_starts(scene, 1, 1).iloc[0]
        key = importlib.import_module(f"{pkg}.scatter").stream_key(1, 0)
        self.run_particle = ref.run_particle
        self.out = np.empty((n, ref.N_OUT))
        self.counters = np.zeros(ref.N_COUNTERS, dtype=np.int64)
        self.fin = np.zeros(8)
        self.istate, self.fstate = np.zeros(ref.I_SIZE, dtype=np.int64), np.zeros(ref.F_SIZE)
        t, x, y, vx, vy = float(st.t), float(st.x), float(st.y), float(st.vx), float(st.vy)
        if hasattr(ref, "START_SIZE"):                  # the kernel of the reference subpackage
            P = ref.params_vector(scene, inertia_factor=inertia)
            rec = importlib.import_module(f"{pkg}.backends.reference.records")
            start = np.zeros(ref.START_SIZE)
            start[[rec.S_T, rec.S_X, rec.S_Y, rec.S_VX, rec.S_VY]] = t, x, y, vx, vy
            self.args = (P, start, n, -1.0, 0, key, self.out, self.counters, self.fin,
                         self.istate, self.fstate)
        else:
            P = importlib.import_module(f"{pkg}.backends.contact").params_vector(
                scene, inertia_factor=inertia)
            self.args = (P, scene.plate.phase, t, x, y, vx, vy, 0.0, n, -1.0, 0, self.out,
                         self.counters, self.fin, key, self.istate, self.fstate)

    def __call__(self) -> tuple[float, float, int]:
        """One run from the start: (CPU seconds, wall seconds, rows)."""
        self.istate[:] = 0
        c, w = time.thread_time(), time.perf_counter()
        n, _reason = self.run_particle(*self.args)
        return time.thread_time() - c, time.perf_counter() - w, n


def _child(args) -> dict:
    """One process: every particle's kernels built and called in random order."""
    rng = random.Random(args.child)
    sys.path[:0] = [str(ROOT), str(args.workdir)]
    out = {"load_average": [], "particles": {}}
    for p in "ABC":
        pkgs = ["bullet_salt", "bullet_salt_other"]
        rng.shuffle(pkgs)
        built = {pkg: Kernel(pkg, p, args.events, args.inertia_factor, args.drag) for pkg in pkgs}
        ks = {"this": built["bullet_salt"], "other": built["bullet_salt_other"]}
        rows = {t: k()[2] for t, k in ks.items()}          # compile / load, and warm up
        assert rows["this"] == rows["other"] == args.events, rows
        assert np.array_equal(ks["this"].out, ks["other"].out, equal_nan=True), "tables differ"
        res = {t: {"cpu": [], "wall": []} for t in ks}
        for _r in range(args.pairs):
            order = ["this", "other"]
            rng.shuffle(order)
            for t in order:
                c, w, _n = ks[t]()
                res[t]["cpu"].append(c)
                res[t]["wall"].append(w)
        out["load_average"].append(os.getloadavg()[0])
        out["particles"][p] = {c: {"this_s": statistics.median(res["this"][c]),
                                   "other_s": statistics.median(res["other"][c]),
                                   "ratio": statistics.median(a / b for a, b in
                                                              zip(res["this"][c], res["other"][c]))}
                               for c in ("cpu", "wall")}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("other", help="the other checkout (a folder with bullet_salt/)")
    ap.add_argument("--events", type=int, default=50_000)
    ap.add_argument("--pairs", type=int, default=10)
    ap.add_argument("--inertia-factor", type=float, default=float("inf"),
                    help="c of I = c m r^2: the rotating sphere's kernel path (0.4: a solid "
                         "sphere); default inf, the mass point")
    ap.add_argument("--processes", type=int, default=9)
    ap.add_argument("--drag", choices=("stokes", "schiller-naumann"), default="stokes",
                    help="the scenes' drag law (default: stokes, the paper's)")
    ap.add_argument("--workdir", type=Path, default=Path(tempfile.gettempdir()) / "bench_kernel_pair")
    ap.add_argument("--json", default=None)
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        print(json.dumps(_child(args)))
        return
    dest = args.workdir / "bullet_salt_other"
    shutil.copytree(Path(args.other).resolve() / "bullet_salt", dest, dirs_exist_ok=True,
                    ignore=shutil.ignore_patterns("__pycache__"))      # copy2: file times kept
    runs = []
    for i in range(args.processes):
        cmd = [sys.executable, str(Path(__file__).resolve()), str(args.other), "--events",
               str(args.events), "--pairs", str(args.pairs), "--workdir", str(args.workdir),
               "--inertia-factor", str(args.inertia_factor), "--drag", args.drag,
               "--child", str(i)]
        res = subprocess.run(cmd, capture_output=True, text=True, check=True)
        runs.append(json.loads(res.stdout.strip().splitlines()[-1]))
        print(f"process {i}: " + ", ".join(f"{p} {runs[-1]['particles'][p]['cpu']['ratio']:.3f}"
                                           for p in "ABC") + " (cpu ratio)", flush=True)
    loads = [x for r in runs for x in r["load_average"]]
    print(f"\n{args.drag} drag, {args.events} events, {args.pairs} pairs per process, "
          f"{args.processes} processes; load average {_spread(loads)}")
    print(f"{'particle':>8} {'clock':>5} {'this [s]':>9} {'other [s]':>9}  this/other: median over "
          f"processes [min, max]")
    for p in "ABC":
        for c in ("cpu", "wall"):
            v = [r["particles"][p][c] for r in runs]
            print(f"{p:>8} {c:>5} {statistics.median(x['this_s'] for x in v):9.4f} "
                  f"{statistics.median(x['other_s'] for x in v):9.4f}  {_spread([x['ratio'] for x in v])}")
    if args.json:
        Path(args.json).write_text(json.dumps({"drag": args.drag, "events": args.events,
                                               "pairs": args.pairs, "processes": runs}, indent=1))


def _spread(v: list[float]) -> str:
    return f"{statistics.median(v):.4f} [{min(v):.4f}, {max(v):.4f}]"


if __name__ == "__main__":
    main()
