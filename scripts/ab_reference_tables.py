"""Bit-identity of the exact reference's output across a code change (A/B of two checkouts).

    python scripts/ab_reference_tables.py ab OTHER_CHECKOUT [--quick | --events N] [--digest] [--keep DIR]
    python scripts/ab_reference_tables.py run --out FILE [--quick | --events N] [--digest]
    python scripts/ab_reference_tables.py compare OLD NEW

``ab`` runs the same fixed set of reference runs in this checkout and in OTHER_CHECKOUT, each
in its own process (PYTHONPATH = the checkout, its own empty numba cache: every kernel is
compiled from that tree), and compares them; ``run`` stores the results of the bullet_salt the
interpreter imports (the first line printed names its file), ``compare`` compares two stored
files. Compared bit for bit: every column of every table (float bytes: NaN payloads and the
sign of zero included), every attr except the wall-clock timings (``wall_time_s``,
``kernel_time_s``), the chunks a streamed run hands its sink (chunk sizes 2, 3, 17, 1000: the
kernel's resume path), the streamed statistics and the hard cases. Exit status 1 on any
difference. ``--events N``: events per particle of the long runs (default 4000; ``--quick``
600); ``--digest`` stores a SHA-256 of every array's bytes instead of the array (long runs in
little memory; equal digests mean equal bytes).

The runs: paper particles A, B, C with several seeds and skips; each with the rotating sphere
(two inertia factors, an initial spin), Schiller-Naumann drag, an inclined plate (both signs),
phase_x, restitution_spread, no drag, a coarse lock_velocity, every option at once, t_end runs;
a weak plate (Γ = 0.5: chatter collapses to rest), e = 0, a still plate with sliding, explicit
starts; every enabled reference plan of ``models/hard_cases.toml``.
"""
from __future__ import annotations

import argparse
import hashlib
import math
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
from ab_tables import differences  # noqa: E402  (the engines' A/B script: one bitwise comparison)
#: attrs that are wall-clock measurements (never compared)
TIMING = {"wall_time_s", "kernel_time_s", "loop_time_s"}
#: store digests of arrays instead of the arrays (--digest)
DIGEST = False


def _keep(a):
    """An array as stored: itself, or (dtype, shape, SHA-256 of its bytes) with --digest."""
    a = np.asarray(a)
    if not DIGEST:
        return a
    data = repr(a.tolist()).encode() if a.dtype == object else np.ascontiguousarray(a).tobytes()
    return (str(a.dtype), a.shape, hashlib.sha256(data).hexdigest())


def _cases(nb: int) -> dict:
    """name -> (scene, simulate keywords); nb events per particle of the long runs."""
    from bullet_salt import load_scene
    from bullet_salt.io import default_scene
    paper = {p: load_scene(default_scene(), p) for p in "ABC"}
    quick = nb <= 600
    run = {"n_bounces": nb, "n_particles": 3, "seed": 1, "skip": 20}
    out = {}
    for p, sc in paper.items():
        aw = sc.plate.speed_amplitude
        out[f"{p}"] = (sc, run)
        out[f"{p}_seed7_skip0"] = (sc, {**run, "seed": 7, "skip": 0})
        out[f"{p}_seed11_skip500"] = (sc, {**run, "seed": 11, "skip": 500})
        out[f"{p}_rot"] = (sc, {**run, "rotation": True})
        out[f"{p}_rot_spin"] = (sc, {**run, "rotation": True, "initial_spin": 40.0, "seed": 3})
        out[f"{p}_rot_hollow"] = (sc, {**run, "rotation": True, "inertia_factor": 2.0 / 3.0})
        out[f"{p}_rot_tend"] = (sc, {**run, "rotation": True, "n_bounces": None, "t_end": 0.5})
        out[f"{p}_sn"] = (sc.replace(**{"fluid.drag_law": "schiller-naumann"}), {**run, "n_bounces": nb // 2})
        out[f"{p}_tilt"] = (sc.replace(**{"plate.inclination": 0.05}), run)
        out[f"{p}_tilt_neg"] = (sc.replace(**{"plate.inclination": -0.03}), {**run, "seed": 4})
        out[f"{p}_phx"] = (sc.replace(**{"plate.phase_x": 0.7}), run)
        out[f"{p}_phx_half_pi"] = (sc.replace(**{"plate.phase_x": math.pi / 2}), {**run, "seed": 5})
        out[f"{p}_spread"] = (sc.replace(**{"particle.restitution_spread": 0.1}), {**run, "seed": 5})
        out[f"{p}_rot_spread"] = (sc.replace(**{"particle.restitution_spread": 0.05}),
                                  {**run, "rotation": True, "seed": 6})
        out[f"{p}_nodrag"] = (sc.replace(drag=False), run)
        out[f"{p}_lock_coarse"] = (sc, {**run, "lock_velocity": 1e-3 * aw})
        out[f"{p}_lock_fine"] = (sc, {**run, "lock_velocity": 1e-8 * aw})
        out[f"{p}_tend"] = (sc, {**run, "n_bounces": None, "t_end": 1.0})
        out[f"{p}_options"] = (sc.replace(**{"plate.inclination": 0.03, "plate.phase_x": 0.4,
                                             "fluid.drag_law": "schiller-naumann",
                                             "particle.restitution_spread": 0.05}),
                               {**run, "n_bounces": None, "t_end": 0.4 if quick else 1.5})
    a, b, c = paper["A"], paper["B"], paper["C"]
    weak = {"plate.ay": 0.5 * a.gravity / a.plate.omega ** 2}
    out.update({
        "A_weak_rest": (a.replace(**weak), {**run, "seed": 4, "skip": 0}),
        "A_weak_tend": (a.replace(**weak), {**run, "n_bounces": None, "t_end": 0.3, "seed": 4}),
        "A_weak_rot": (a.replace(**weak), {**run, "rotation": True, "seed": 4, "skip": 0}),
        # (t_end: without it a Schiller-Naumann particle that slips on a Γ < 1 plate never
        # ends, stick and slide alternating forever without an event)
        "A_weak_sn": (a.replace(**weak, **{"fluid.drag_law": "schiller-naumann"}),
                      {**run, "n_bounces": None, "t_end": 0.3, "seed": 4, "skip": 0}),
        "B_e0": (b.replace(**{"particle.restitution": 0.0}), run),
        "B_e0_rot": (b.replace(**{"particle.restitution": 0.0}), {**run, "rotation": True}),
        "C_e09": (c.replace(**{"particle.restitution": 0.9}), run),
        "C_mu0": (c.replace(**{"particle.friction": 0.0}), run),
        "B_still_slide": (b.replace(**{"plate.ay": 0.0}),
                          {"n_bounces": None, "t_end": 0.2, "skip": 0,
                           "initial_state": {"t": [0.0, 0.0], "x": [0.0, 0.0], "y": [0.0, 0.0],
                                             "vx": [0.05, -0.02], "vy": [0.0, 0.0]}}),
        "C_explicit_starts": (c, {"n_bounces": nb, "skip": 0,
                                  "initial_state": {"t": [0.0, 1e-3, 2.5e-3], "x": [0.0, 1e-3, -2e-3],
                                                    "y": [1e-3, 5e-4, 2e-4], "vx": [0.0, 0.01, -0.02],
                                                    "vy": [0.0, 0.05, -0.01]}}),
        "C_explicit_spin": (c, {"n_bounces": nb, "skip": 0, "rotation": True,
                                "initial_state": {"t": [0.0, 1e-3], "x": [0.0, 0.0], "y": [1e-3, 5e-4],
                                                  "vx": [0.0, 0.01], "vy": [0.0, 0.0],
                                                  "spin": [100.0, -50.0]}}),
        "B_phase": (b.replace(**{"plate.phase": 1.0}), run),
        "B_threads1": (b, {**run, "n_particles": 4, "threads": 1}),
        "B_batch8": (b, {**run, "n_particles": 8, "n_bounces": nb // 2}),
    })
    return out


#: streamed runs through run_chunks: name -> (case name, chunk sizes)
CHUNKED = {"A": (2, 3, 17, 1000), "B_seed7_skip0": (3, 17), "C_rot_spin": (2, 17), "A_sn": (3, 17),
           "B_options": (2, 17), "A_weak_rest": (3,), "C_tend": (17, 1000), "B_spread": (3, 17)}


def _record(df) -> dict:
    attrs = {k: v for k, v in df.attrs.items() if k not in TIMING}
    return {"columns": {c: _keep(df[c].to_numpy()) for c in df.columns}, "attrs": attrs,
            "rows": len(df)}


def _chunked(scene, kw: dict, chunk_rows: int) -> dict:
    """Every chunk a streamed run hands its sink (per particle, in order) and its attrs."""
    from bullet_salt.backends import get
    from bullet_salt.simulate import check_starts, random_starts
    be = get("reference")
    kw = dict(kw)
    n = kw.pop("n_particles", 1)
    seed = kw.pop("seed", 0)
    nb, te, skip = kw.pop("n_bounces", None), kw.pop("t_end", None), kw.pop("skip", 0)
    init = kw.pop("initial_state", None)
    starts = random_starts(scene, n, seed) if init is None else check_starts(scene, init, None)
    got: dict[int, list] = {}

    def sink(i, rows, final):
        got.setdefault(i, []).append((_keep(rows.copy()), len(rows), bool(final)))

    attrs = be.run_chunks(scene, starts, nb, te, skip, sink, chunk_rows, seed=seed,
                          **be.check_options(kw))
    return {"chunks": {i: got[i] for i in sorted(got)},
            "attrs": {k: v for k, v in attrs.items() if k not in TIMING}}


def run(out: Path, nb: int) -> None:
    import bullet_salt
    from bullet_salt import run_statistics, simulate
    from bullet_salt.studies.cases import load_cases, run_case
    print(f"bullet_salt from {bullet_salt.__file__}", flush=True)
    cases = _cases(nb)
    res = {}
    t0 = time.perf_counter()
    for name, (scene, kw) in cases.items():
        try:
            res[name] = _record(simulate(scene, backend="reference", **kw))
        except Exception as exc:  # a refusal or error is part of the result
            res[name] = {"error": f"{type(exc).__name__}: {exc}"}
    print(f"{len(cases)} tables: {time.perf_counter() - t0:.1f} s", flush=True)
    for name, sizes in CHUNKED.items():
        scene, kw = cases[name]
        for cr in sizes:
            res[f"chunks_{name}_{cr}"] = _chunked(scene, kw, cr)
    for name in ("B", "C_rot", "A_options"):
        scene, kw = cases[name]
        kw = {k: v for k, v in kw.items() if k not in ("n_bounces", "t_end")}
        st = run_statistics(scene, t_end=0.5, **kw)
        st.pop("run", None)                 # its timings
        res[f"stream_{name}"] = st
    for name, case in load_cases().items():
        plan = case.plans.get("reference")
        if plan is None or not plan.enabled:
            continue
        r = run_case(case, "reference")
        res[f"case_{name}"] = {"refusal": r.refusal} if r.df is None else _record(r.df)
    out.write_bytes(pickle.dumps(res))
    print(f"wrote {len(res)} results to {out} ({time.perf_counter() - t0:.1f} s)")


def _rows(v) -> int:
    if isinstance(v, dict) and "rows" in v:
        return v["rows"]
    if isinstance(v, dict) and "chunks" in v:
        return sum(n for ch in v["chunks"].values() for _, n, _ in ch)
    return 0


def compare(old: Path, new: Path) -> int:
    a, b = pickle.loads(old.read_bytes()), pickle.loads(new.read_bytes())
    bad = differences(a, b)
    errors = sorted(k for k, v in a.items() if isinstance(v, dict) and "error" in v)
    print(f"{len(a)} results ({sum(_rows(v) for v in a.values())} rows) compared: {len(bad)} differ"
          + (f"; runs that raised (in both, same message): {errors}" if errors else ""))
    for line in bad:
        print("  " + line)
    return 1 if bad else 0


def _run_tree(tree: Path, out: Path, cache: Path, nb: int, digest: bool) -> None:
    env = {**os.environ, "PYTHONPATH": str(tree), "NUMBA_CACHE_DIR": str(cache),
           "PYTHONDONTWRITEBYTECODE": "1"}
    cmd = ([sys.executable, str(Path(__file__).resolve()), "run", "--out", str(out), "--events", str(nb)]
           + (["--digest"] if digest else []))
    subprocess.run(cmd, env=env, cwd=tempfile.gettempdir(), check=True)


def ab(other: Path, nb: int, digest: bool, keep: Path | None) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        d = keep or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        files = {}
        for name, tree in (("other", other.resolve()), ("this", ROOT)):
            files[name] = d / f"{name}.pkl"
            _run_tree(tree, files[name], Path(tmp) / f"cache_{name}", nb, digest)
        return compare(files["other"], files["this"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("ab")
    a.add_argument("other", type=Path)
    a.add_argument("--keep", type=Path, default=None, help="keep both result files in this folder")
    r = sub.add_parser("run")
    r.add_argument("--out", type=Path, required=True)
    for p in (a, r):
        p.add_argument("--quick", action="store_true")
        p.add_argument("--events", type=int, default=4000)
        p.add_argument("--digest", action="store_true")
    c = sub.add_parser("compare")
    c.add_argument("old", type=Path)
    c.add_argument("new", type=Path)
    args = ap.parse_args(argv)
    if args.cmd in ("ab", "run"):
        nb = 600 if args.quick else args.events
        if args.cmd == "ab":
            return ab(args.other, nb, args.digest, args.keep)
        global DIGEST
        DIGEST = args.digest
        run(args.out, nb)
        return 0
    return compare(args.old, args.new)


if __name__ == "__main__":
    sys.exit(main())
