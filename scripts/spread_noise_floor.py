"""How calibrate's noise floor is estimated when e scatters: across starts = along one run?

    python scripts/spread_noise_floor.py [--particle C] [--spread 0,0.2] [--e 0.2 --mu 0.2 --density 700]

calibrate's σ of a target is the std of its statistic over ``n_samples`` particles from
independent random drops, each cut to its first 200 bounces (docs/table1.md). That is the noise
of ONE 200-bounce sample of the paper only if every start samples the same long-run statistics.
With a constant e a low-e particle locks onto one of a few periodic orbits: the std over starts is
then the spread of a *mixture of orbits*, while consecutive windows of one run barely differ.
With a spread of e the dynamics is ergodic: windows of one long run and particles from different
starts sample one invariant measure, so both give the same mean and std.

For each spread this prints, per fitted target: the mean and std over 40 starts (calibrate's
samples, seed 1000) and over 40 consecutive 200-bounce windows of one long run (seed 7, after
a transient of 200 bounces), and the ratio of the stds. Definition: landing (``--definition``).
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from bullet_salt import stats
from bullet_salt.params import load_scene
from bullet_salt.simulate import simulate
from bullet_salt.studies import calibrate as C


def windows(df, n_windows: int, n_bounces: int, skip: int, res: stats.Resolution, definition: str):
    """One long run cut into consecutive n_bounces-bounce windows, each relabelled as a particle."""
    if definition == "landing":
        starts = stats.landing_bounces(df, res, True)["start"]
    else:
        starts = np.flatnonzero(stats.resolved_mask(df, res))
    out = df.copy()
    label = np.full(len(df), -1)
    for k in range(n_windows):
        a, b = skip + k * n_bounces, skip + (k + 1) * n_bounces
        if b >= len(starts):
            break
        label[starts[a]:starts[b]] = k
    out["particle"] = label
    return out[label >= 0].reset_index(drop=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="models/paper.toml")
    ap.add_argument("--particle", default="C")
    ap.add_argument("--spread", default="0,0.2")
    ap.add_argument("--e", type=float, default=None)
    ap.add_argument("--mu", type=float, default=None)
    ap.add_argument("--density", type=float, default=None)
    ap.add_argument("--definition", default="landing", choices=stats.DEFINITIONS)
    ap.add_argument("--samples", type=int, default=40)
    a = ap.parse_args(argv)
    base = load_scene(a.scene, a.particle)
    for k, v in (("particle.restitution", a.e), ("particle.friction", a.mu), ("particle.density", a.density)):
        if v is not None:
            base = base.replace(**{k: v})
    targets = [t for t in C.targets_for(a.particle) if t.fit]
    settings = C.FitSettings(definition=a.definition, n_samples=a.samples)
    res, nb = settings.resolution, 200
    print(f"particle {a.particle}: e {base.particle.restitution}, mu {base.particle.friction}, "
          f"rho {base.particle.density} kg/m3, definition {a.definition}")
    for spread in (float(s) for s in a.spread.split(",")):
        sc = base.replace(**{"particle.restitution_spread": spread})
        ev = C.evaluate(sc, targets, settings)
        n_events = 4000
        while True:
            long = simulate(sc, n_bounces=n_events, seed=7)
            w = windows(long, a.samples, nb, nb, res, a.definition)
            if w["particle"].nunique() >= a.samples or n_events > 2_000_000:
                break
            n_events *= 2
        vals = C.sample_values(w, [C.Target(**{**t.__dict__, "n_bounces": nb}) for t in targets], sc, res,
                               a.definition)
        wm, ws = np.nanmean(vals, axis=0), np.nanstd(vals, axis=0, ddof=1)
        print(f"\nspread {spread}: {w['particle'].nunique()} windows of one run vs {a.samples} starts")
        print(f"{'target':>24} {'mean starts':>12} {'mean run':>12} {'std starts':>11} {'std run':>11} {'ratio':>6}")
        ratios = []
        for j, t in enumerate(targets):
            r = ws[j] / ev["std"][j] if ev["std"][j] > 0 else float("nan")
            ratios.append(r)
            print(f"{t.name:>24} {ev['mean'][j]:12.4g} {wm[j]:12.4g} {ev['std'][j]:11.3g} {ws[j]:11.3g} {r:6.2f}")
        z = (wm - ev["mean"]) / np.sqrt(ev["std"] ** 2 / a.samples + ws ** 2 / vals.shape[0])
        print(f"median std ratio (run/starts) {np.nanmedian(ratios):.2f}; "
              f"|mean difference| / se: median {np.nanmedian(np.abs(z)):.2f}, max {np.nanmax(np.abs(z)):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
