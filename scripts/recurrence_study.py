"""Exact recurrences of the reference, and what a tiny physical scatter of e does to them.

    python scripts/recurrence_study.py [--seeds 8] [--events 20000] [--json out.json]
    python scripts/recurrence_study.py --search [--e-step 0.01] [--d-step 10e-6]

Part 1 (recurrences): for each scene one reference run (seed 0) and ``recurrence.recurrence`` with
kicks of 1e-15 ... 1e-6: period in events and plate cycles, releases per period, and for each
kick whether the next two periods are the same orbit.

Part 2 (convergence): each scene with ``restitution_spread`` 0, 1e-9, 1e-6, 1e-3, ``--seeds``
seeds of one particle and ``--events`` events each (after the default transient). The seeds
are split into two halves; for every spread the KS distance between its halves is the noise
floor, and spreads a, b are compared half against half (a's first vs b's second and b's first
vs a's second, mean), so every KS distance is between samples of the same size. Quantities:
height and flight time of resolved bounces (stats.Resolution()), and the transport velocity
(Σ Δx / Σ Δt per seed: mean ± standard deviation over seeds); besides KS, the Wasserstein-1
distance over the standard deviation, which (unlike KS) does not jump when the few atoms of a
periodic orbit's distribution move by a tiny amount. For every release of a scattered run it
also counts the following events that still repeat the spread-0 segment (vy_out and phase to
1e-3 of Aω and 2π): the memory a release leaves at that spread. Tables are printed as Markdown
(the numbers in docs/recurrence.md).
"""
from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from scipy.stats import ks_2samp, wasserstein_distance

from bullet_salt.io import default_scene, dumps
from bullet_salt.params import Particle, Scene, load_scene
from bullet_salt.simulate import simulate
from bullet_salt.recurrence import recurrence
from bullet_salt.stats import Resolution, quantity_values
from bullet_salt.studies.sweep import summary_row


def transport_velocity(df) -> float:
    """Σ (x_last − x_first) / Σ (t_last − t_first) over the particles of a table [m/s] (the
    sweep summary's)."""
    return summary_row(df)["transport_velocity"]
SPREADS = (0.0, 1e-9, 1e-6, 1e-3)
KICKS = (1e-15, 1e-13, 1e-12, 1e-9, 1e-6)
QUANTITIES = ("height", "flight_time")


#: particles A and B of models/paper.toml as they were when issue 11 was measured (the "flight"
#: fit; issue 16 refitted them under "landing"): explicit, so the documented numbers hold
ISSUE_A = Particle(diameter=500e-6, density=516.0168, restitution=0.8761, friction=0.1012)
ISSUE_B = Particle(diameter=50e-6, density=4161.896, restitution=0.8315, friction=0.0896)


def issue_a() -> "Scene":
    """Paper plate and fluid with particle A of issue 11 (:data:`ISSUE_A`)."""
    return load_scene(default_scene(), "A").replace(**{f"particle.{k}": v for k, v in vars(ISSUE_A).items()})


def scenes() -> dict:
    """The knife-edge scenes of issue 11 (paper plate, particle A's other values as in issue 11)
    and paper A, B (issue-11 values, :data:`ISSUE_A`, :data:`ISSUE_B`) and C."""
    paper = default_scene()
    a = issue_a()
    b = load_scene(paper, "B").replace(**{f"particle.{k}": v for k, v in vars(ISSUE_B).items()})
    return {
        "e=0.6, D=232 µm": a.replace(**{"particle.restitution": 0.6, "particle.diameter": 232e-6}),
        "e=0.75, D=300 µm": a.replace(**{"particle.restitution": 0.75, "particle.diameter": 300e-6}),
        "paper A": a,
        "paper B": b,
        "paper C": load_scene(paper, "C"),
    }


def part_recurrences(all_scenes: dict, n_events: int) -> list[dict]:
    out = []
    print(f"\n### Recurrences (reference, seed 0, {n_events} events)\n")
    print("| scene | periodic | period [events] | period [cycles] | releases/period | onset [event] "
          "| repeats seen | " + " | ".join(f"κ={k:g}" for k in KICKS) + " |")
    print("|---|---|---|---|---|---|---|" + "---|" * len(KICKS))
    for name, sc in all_scenes.items():
        df = simulate(sc, n_bounces=n_events, seed=0)
        q = recurrence(df, kicks=KICKS).particles[0]
        kicks = {f"{k.kick:g}": {"same": k.same, "kicked_cycles": k.period_cycles,
                                 "max_deviation": k.max_deviation} for k in q.kicks}
        cells = [("same" if v["same"] else f"changed ({v['kicked_cycles']:.0f} cyc)") for v in kicks.values()]
        print(f"| {name} | {q.periodic} | {q.period_events} | {q.period_cycles} | {q.period_releases} | "
              f"{q.onset_event} | {q.n_repeats and round(q.n_repeats, 1)} | " + " | ".join(cells or ["–"] * len(KICKS)) + " |")
        out.append({"scene": name, "periodic": q.periodic, "period_events": q.period_events,
                    "period_cycles": q.period_cycles, "period_releases": q.period_releases,
                    "onset_event": q.onset_event, "n_repeats": q.n_repeats, "robust": q.robust, "kicks": kicks})
    return out


def _ks(a: np.ndarray, b: np.ndarray) -> float:
    return float(ks_2samp(a, b).statistic) if len(a) and len(b) else math.nan


def _w1(a: np.ndarray, b: np.ndarray) -> float:
    """Wasserstein-1 distance over the pooled standard deviation: unlike KS it stays small when
    atoms of a discrete distribution (a periodic orbit's few values) move by a tiny amount."""
    if not (len(a) and len(b)):
        return math.nan
    sd = float(np.concatenate([a, b]).std())
    return float(wasserstein_distance(a, b)) / sd if sd > 0 else 0.0


def post_release_prefix(df, segment, aw: float, tol: float = 1e-3) -> list[int]:
    """For every release of ``df``: how many following events still match ``segment`` (the
    spread-0 events after a release: vy_out and phase) to ``tol`` of Aω and of 2π."""
    kind, vy, ph = df["kind"].to_numpy(), df["vy_out"].to_numpy(), df["phase"].to_numpy()
    svy, sph = segment
    out = []
    for r in np.flatnonzero(kind == "release"):
        n = 0
        while r + 1 + n < len(df) and n < len(svy):
            dph = abs(ph[r + 1 + n] - sph[n]) / (2 * math.pi)
            if abs(vy[r + 1 + n] - svy[n]) > tol * aw or min(dph, 1 - dph) > tol:
                break
            n += 1
        if r + 1 + n < len(df):      # censored prefixes (the table ended) are not counted
            out.append(n)
    return out


def _matrix(name: str, key: str, rows: list[dict]) -> None:
    print(f"\n{name} (row spread vs column spread; diagonal: the noise floor, halves of one spread)\n")
    print("| scene | spread | " + " | ".join(f"{s:g}" for s in SPREADS) + " |")
    print("|---|---|" + "---|" * len(SPREADS))
    for r in rows:
        cells = [(f"({r[key][j]:.3f})" if s == r["spread"] else f"{r[key][j]:.3f}") for j, s in enumerate(SPREADS)]
        print(f"| {r['scene']} | {r['spread']:g} | " + " | ".join(cells) + " |")


def part_convergence(all_scenes: dict, n_seeds: int, n_events: int) -> list[dict]:
    res = Resolution()
    half = n_seeds // 2
    out = []
    print(f"\n### Convergence with the spread of e ({n_seeds} seeds × {n_events} events, halves of "
          f"{half} seeds compared)\n")
    print("| scene | spread | periodic seeds | transport velocity [mm/s] (mean ± std over seeds) "
          "| resolved bounces per half | events after a release that repeat the spread-0 segment "
          "(median, max) | share of events in such prefixes | wall [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for name, sc in all_scenes.items():
        runs = {}
        aw = sc.plate.speed_amplitude
        base = simulate(sc, n_bounces=n_events, seed=0)
        rel = np.flatnonzero(base["kind"].to_numpy() == "release")
        segment = ((base["vy_out"].to_numpy()[rel[-2] + 1:rel[-1] + 1], base["phase"].to_numpy()[rel[-2] + 1:rel[-1] + 1])
                   if len(rel) >= 2 else (np.empty(0), np.empty(0)))
        for s in SPREADS:
            t0 = time.perf_counter()
            scs = sc.replace(**{"particle.restitution_spread": s})
            vals = {q: [] for q in QUANTITIES}
            tv, n_per, prefix, n_ev = [], 0, [], 0
            for seed in range(n_seeds):
                df = simulate(scs, n_bounces=n_events, seed=seed)
                v = quantity_values(df, res, True)
                for q in QUANTITIES:
                    vals[q].append(v[q])
                tv.append(transport_velocity(df))
                n_per += recurrence(df, kicks=()).periodic
                prefix += post_release_prefix(df, segment, aw)
                n_ev += len(df)
            runs[s] = {"halves": {q: (np.concatenate(vals[q][:half]), np.concatenate(vals[q][half:2 * half]))
                                  for q in QUANTITIES}, "tv": np.array(tv), "n_periodic": n_per,
                       "prefix": prefix, "n_events": n_ev, "wall": time.perf_counter() - t0}
        rows = []
        for s in SPREADS:
            r = runs[s]
            pre = np.array(r["prefix"]) if r["prefix"] else np.zeros(1, dtype=int)
            row = {"scene": name, "spread": s, "n_periodic": r["n_periodic"], "n_seeds": n_seeds,
                   "transport_mm_s": float(r["tv"].mean() * 1e3), "transport_std_mm_s": float(r["tv"].std(ddof=1) * 1e3),
                   "n_releases": len(r["prefix"]), "prefix_median": float(np.median(pre)), "prefix_max": int(pre.max()),
                   "prefix_share": float(np.sum(r["prefix"]) / r["n_events"]), "wall_s": r["wall"]}
            for q in QUANTITIES:
                a1, a2 = r["halves"][q]
                row[f"{q}_n"] = int(len(a1))
                for metric, f in (("ks", _ks), ("w1", _w1)):
                    row[f"{q}_{metric}"] = [
                        f(a1, a2) if t == s else 0.5 * (f(a1, runs[t]["halves"][q][1]) + f(runs[t]["halves"][q][0], a2))
                        for t in SPREADS]
            rows.append(row)
            print(f"| {name} | {s:g} | {r['n_periodic']}/{n_seeds} | {row['transport_mm_s']:.3f} ± "
                  f"{row['transport_std_mm_s']:.3f} | {row['height_n']} | {row['prefix_median']:.0f}, {row['prefix_max']} "
                  f"({row['n_releases']} releases) | {row['prefix_share']:.3f} | {row['wall_s']:.1f} |")
        out.extend(rows)
    for q in QUANTITIES:
        _matrix(f"KS distance of {q} (resolved bounces)", f"{q}_ks", out)
    _matrix("Wasserstein-1 distance of height / its standard deviation", "height_w1", out)
    return out


def release_segment(sc, max_events: int = 400) -> tuple[int, float] | None:
    """(events, plate cycles) from a release after sticking to the next release, or None.

    Starts on the plate at the phase where N/m = g - ay ω² sin θ + k ay ω cos θ falls through 0,
    moving with it, with v_y raised by 1e-14 (relative) so that the flight starts; the state
    agrees with the reference's own releases to round-off, which can change a fragile segment:
    confirm a hit with a full run (part 1)."""
    p = sc.plate
    r = p.ay * p.omega * math.hypot(p.omega, sc.kdrag)
    if r <= sc.gravity:
        return None
    th = (math.acos(-sc.gravity / r) - math.atan2(p.omega, sc.kdrag)) % (2 * math.pi)
    start = {"t": [0.0], "x": [0.0], "y": [p.ay * math.sin(th)], "vx": [p.ax * p.omega * math.cos(th)],
             "vy": [p.ay * p.omega * math.cos(th) * (1 + 1e-14)]}
    df = simulate(sc.replace(**{"plate.phase": th}), n_bounces=max_events, initial_state=start, skip=0,
                  t_end=max_events * p.period)
    rel = np.flatnonzero(df["kind"].to_numpy() == "release")
    if not len(rel):
        return None
    return int(rel[0] + 1), float(df["t"].iloc[rel[0]] * p.frequency)


def part_search(events: int, cycles: int, e_grid, d_grid) -> list[dict]:
    """Scan e × D (particle A's other values, paper plate) for a post-release segment of
    ``events`` events or ``cycles`` plate cycles."""
    a = issue_a()
    hits, n = [], 0
    t0 = time.perf_counter()
    for e in e_grid:
        for d in d_grid:
            seg = release_segment(a.replace(**{"particle.restitution": float(e), "particle.diameter": float(d)}))
            n += 1
            if seg and (seg[0] == events or abs(seg[1] - cycles) < 0.5):
                hits.append({"e": float(e), "diameter": float(d), "events": seg[0], "cycles": seg[1]})
    print(f"\n### Search: post-release segments of {events} events or {cycles} cycles "
          f"({n} scenes, {time.perf_counter() - t0:.0f} s)\n")
    print("| e | D [µm] | events | cycles |\n|---|---|---|---|")
    for h in hits:
        print(f"| {h['e']:.4g} | {h['diameter'] * 1e6:.4g} | {h['events']} | {h['cycles']:.2f} |")
    both = [h for h in hits if h["events"] == events and abs(h["cycles"] - cycles) < 0.5]
    print(f"\n{len(both)} scenes with both.")
    return hits


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8, help="seeds per spread (split into two halves)")
    ap.add_argument("--events", type=int, default=20000, help="events per run")
    ap.add_argument("--scene", action="append", help="only these scenes (names as printed)")
    ap.add_argument("--json", help="write the results to this JSON file")
    ap.add_argument("--search", action="store_true",
                    help="only scan e x D (steps --e-step, --d-step) for the issue's 83-event / 87-cycle segment")
    ap.add_argument("--e-step", type=float, default=0.01)
    ap.add_argument("--d-step", type=float, default=10e-6, help="diameter step [m]")
    args = ap.parse_args(argv)
    if args.search:
        hits = part_search(83, 87, np.arange(0.50, 0.95 + 1e-9, args.e_step),
                           np.arange(100e-6, 700e-6 + 1e-12, args.d_step))
        if args.json:
            Path(args.json).write_text(dumps({"search": hits}, indent=1))
        return 0
    all_scenes = scenes()
    if args.scene:
        all_scenes = {k: v for k, v in all_scenes.items() if k in args.scene}
    simulate(next(iter(all_scenes.values())), n_bounces=2)  # compile outside the timings
    out = {"recurrences": part_recurrences(all_scenes, args.events),
           "convergence": part_convergence(all_scenes, args.seeds, args.events),
           "seeds": args.seeds, "events": args.events, "spreads": SPREADS, "kicks": KICKS}
    if args.json:
        Path(args.json).write_text(dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
