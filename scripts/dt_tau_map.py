"""Single-impact rebound error of PyBullet fixed stepping over dt/τ and ω·dt (issue 11).

    python scripts/dt_tau_map.py [--json map.json] [--figure map.png] [--quick]

For every (plate frequency, particle diameter D, time step dt) the fidelity grid of
bullet_salt/studies/fidelity.py (12 impact phases × 3 relative normal approach speeds × 2 slip classes)
is started on reachable states 1.37 and 3.37 steps before the impact
(``fidelity.reachable_impact_errors``: start speeds clipped to 4 Aω, so a stiff particle arrives
near its terminal velocity as a real one does), and Bullet's first rebound is compared with the
exact reference's from the same start. Errors are |Δv|/Aω; the acceptance bar of issue 11 is
max(0.02, 1.5 ω dt). Plate: the paper's (A = 35 µm) at 280 Hz and at other frequencies; particle
ρ = 2500 kg/m³, e = 0.9 (the error grows with 1 + e), μ = 0.1, air (η = 1.8e-5 Pa s).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bullet_salt.backends import bullet as B  # noqa: E402
from bullet_salt.io import dumps, pyplot  # noqa: E402
from bullet_salt.params import Fluid, Particle, Plate, Scene  # noqa: E402
from bullet_salt.studies import fidelity as F  # noqa: E402

DIAMETERS = (0.5e-6, 1e-6, 2e-6, 3e-6, 5e-6, 10e-6, 30e-6, 100e-6, 1e-3)
DTS = (1e-6, 3e-6, 1e-5, 3e-5, 1e-4, 1.5e-4)
FREQUENCIES = (280.0, 50.0, 1000.0)


def scene(diameter: float, frequency: float) -> Scene:
    return Scene(Plate(ax=35e-6, ay=35e-6, frequency=frequency),
                 Particle(diameter=diameter, density=2500.0, restitution=0.9, friction=0.1), Fluid())


def point(diameter: float, frequency: float, dt: float, n_phases: int) -> dict:
    sc = scene(diameter, frequency)
    t0 = time.perf_counter()
    df = F.reachable_impact_errors(sc, dt, n_phases=n_phases, slips=("forward", "cap"), refuse_inaccurate=False)
    ok = df[df["same_event"]] if "dvy" in df else df.iloc[:0].assign(dvy=[], dvx=[], dvy_in=[])
    w = sc.plate.omega
    nan = float("nan")
    return {"frequency": frequency, "D": diameter, "dt": dt, "tau": sc.tau, "dt_tau": dt / sc.tau,
            "omega_dt": w * dt, "bar": max(0.02, 1.5 * w * dt), "n_cases": int(len(df)),
            "n_compared": int(len(ok)),
            "max_dvy": float(ok["dvy"].abs().max()) if len(ok) else nan,
            "median_dvy": float(ok["dvy"].abs().median()) if len(ok) else nan,
            "max_dvx": float(ok["dvx"].abs().max()) if len(ok) else nan,
            "max_dvy_in": float(ok["dvy_in"].abs().max()) if len(ok) else nan,
            "bound": B.impact_error_bound(sc, dt) / sc.plate.speed_amplitude,
            "accepted": dt <= B.max_accurate_dt(sc),
            "wall_s": time.perf_counter() - t0}


def print_matrices(rows: list[dict]) -> None:
    """One matrix per frequency: rows D, columns dt; cell = max single-impact error / bar, and
    R where bullet.max_accurate_dt refuses the setting."""
    for f in sorted({r["frequency"] for r in rows}, key=lambda v: (v != 280.0, v)):
        sub = [r for r in rows if r["frequency"] == f]
        dts = sorted({r["dt"] for r in sub})
        print(f"\nf = {f:g} Hz: max(|Δvx|, |Δvy|) / bar (R: refused by max_accurate_dt)")
        print("| D [µm] | τ [s] | " + " | ".join(f"dt = {d:g}" for d in dts) + " |")
        print("|---|---|" + "---|" * len(dts))
        for d in sorted({r["D"] for r in sub}):
            cells = []
            for dt in dts:
                r = next((x for x in sub if x["D"] == d and x["dt"] == dt), None)
                if r is None:
                    cells.append("")
                    continue
                ratio = max(r["max_dvy"], r["max_dvx"]) / r["bar"]
                cells.append(("n/a" if ratio != ratio else f"{ratio:.2g}") + ("" if r["accepted"] else " R"))
            tau = next(x["tau"] for x in sub if x["D"] == d)
            print(f"| {d * 1e6:g} | {tau:.2g} | " + " | ".join(cells) + " |")


def plot(rows: list[dict], path: Path) -> None:
    """Scatter over (dt/τ, ω dt), colour = log10(max error / bar); crosses: refused settings."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for accepted, marker in ((True, "o"), (False, "X")):
        sub = [r for r in rows if r["accepted"] == accepted and r["n_compared"]]
        sc = ax.scatter([r["dt_tau"] for r in sub], [r["omega_dt"] for r in sub], marker=marker, s=40,
                        c=[math.log10(max(r["max_dvy"], r["max_dvx"]) / r["bar"]) for r in sub],
                        cmap="coolwarm", vmin=-1, vmax=1, label="runs" if accepted else "refused")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("dt / τ")
    ax.set_ylabel("ω dt")
    ax.legend(loc="lower left")
    fig.colorbar(sc, label="log10(max single-impact error / bar)")
    ax.set_title("PyBullet fixed stepping: error / max(0.02, 1.5 ω dt)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--phases", type=int, default=12)
    ap.add_argument("--quick", action="store_true", help="280 Hz only, 6 phases")
    ap.add_argument("--replot", type=Path, default=None, help="tables and figure from a --json file, no runs")
    args = ap.parse_args(argv)
    if args.replot:
        # strict JSON stores NaN as null: back to NaN for the tables and the figure
        rows = [{k: math.nan if v is None else v for k, v in r.items()}
                for r in json.loads(args.replot.read_text())]
        print_matrices(rows)
        if args.figure:
            plot(rows, args.figure)
        return 0
    freqs = FREQUENCIES[:1] if args.quick else FREQUENCIES
    phases = 6 if args.quick else args.phases
    rows = []
    print("| f [Hz] | D [µm] | dt [s] | dt/τ | ω dt | compared | median \\|Δvy\\| | max \\|Δvy\\| | max \\|Δvx\\| | "
          "bound | bar | within bar | rule |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for f in freqs:
        for d in DIAMETERS:
            for dt in DTS:
                if dt > 0.05 / f:
                    continue
                r = point(d, f, dt, phases)
                rows.append(r)
                ok = max(r["max_dvy"], r["max_dvx"]) <= r["bar"]
                print(f"| {f:g} | {d * 1e6:g} | {dt:g} | {r['dt_tau']:.3g} | {r['omega_dt']:.3g} | "
                      f"{r['n_compared']}/{r['n_cases']} | {r['median_dvy']:.4f} | {r['max_dvy']:.4g} | "
                      f"{r['max_dvx']:.4g} | {r['bound']:.4g} | {r['bar']:.3f} | {'yes' if ok else 'NO'} | "
                      f"{'run' if r['accepted'] else 'refused'} |", flush=True)
    print_matrices(rows)
    if args.json:
        args.json.write_text(dumps(rows, indent=1))
    if args.figure:
        plot(rows, args.figure)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
