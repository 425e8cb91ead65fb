"""Accuracy of the Schiller-Naumann flight: the integrator against scipy, PyBullet against the
integrator (docs/assumptions.md, "Drag beyond Stokes").

    python scripts/nonlinear_drag_accuracy.py [--out FILE.json]

1. ``bullet_salt.nonlinear_flight`` (DOP853, rtol 1e-13) against ``solve_ivp`` (DOP853 and
   Radau at rtol 1e-13, atol 1e-20) for flights of the paper particles A, B, C launched at
   (v_x, v_y) = (±0.05, 0.1 .. 0.4) m/s for 5-60 ms: largest error of position [m] and
   velocity [m/s], relative to the solution's scale; the two scipy solutions' difference is
   the reference's own noise. Also drops from 1 mm onto the paper plate: impact time and speed
   against solve_ivp's terminal event, and the integration steps per flight.
2. PyBullet's Schiller-Naumann free flight (Stokes part as damping, the rest a midpoint force)
   against the integrator over 20 ms, for dt = 1e-5, 2e-5, 4e-5 s: the largest velocity error
   [Aω] and the observed order.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bullet_salt import load_scene  # noqa: E402
from bullet_salt import nonlinear_flight as nlf  # noqa: E402
from bullet_salt.io import dumps  # noqa: E402

SCENE = Path(__file__).resolve().parent.parent / "models" / "paper.toml"


def rhs_of(F):
    gx, gn, k, c = F[nlf.FGX], F[nlf.FGN], F[nlf.FK], F[nlf.FC]

    def rhs(t, z):
        vx, vy = z[2], z[3]
        kf = k * (1.0 + 0.15 * (c * math.hypot(vx, vy)) ** 0.687)
        return [vx, vy, gx - kf * vx, -gn - kf * vy]
    return rhs


def integrator_vs_scipy(scene) -> dict:
    F = nlf.scene_flight_params(scene)
    rhs = rhs_of(F)
    wk = nlf.work_array()
    worst = {"pos": 0.0, "vel": 0.0, "scipy_pos": 0.0, "scipy_vel": 0.0}
    steps = []
    for vx0 in (-0.05, 0.05):
        for vy0 in (0.1, 0.2, 0.4):
            for s in (0.005, 0.02, 0.06):
                z0 = [0.0, 0.0, vx0, vy0]
                a = solve_ivp(rhs, (0, s), z0, method="DOP853", rtol=1e-13, atol=1e-20).y[:, -1]
                b = solve_ivp(rhs, (0, s), z0, method="Radau", rtol=1e-13, atol=1e-20).y[:, -1]
                X, Y, vx, vy, _h, n = nlf.advance(0.0, 0.0, vx0, vy0, s, 0.0, F[nlf.FGX], F[nlf.FGN],
                                                  F[nlf.FK], F[nlf.FC], F[nlf.FATX], F[nlf.FATV], wk)
                steps.append(n)
                pscale = max(abs(a[0]), abs(a[1]))
                vscale = math.hypot(vx0, vy0)
                worst["pos"] = max(worst["pos"], max(abs(X - a[0]), abs(Y - a[1])) / pscale)
                worst["vel"] = max(worst["vel"], max(abs(vx - a[2]), abs(vy - a[3])) / vscale)
                worst["scipy_pos"] = max(worst["scipy_pos"], float(np.abs(a[:2] - b[:2]).max()) / pscale)
                worst["scipy_vel"] = max(worst["scipy_vel"], float(np.abs(a[2:] - b[2:]).max()) / vscale)
    # drops onto the moving plate
    p = scene.plate
    drops = []
    for t0 in (0.0, 0.0012, 0.0025):
        th0 = (p.omega * t0 + p.phase) % (2 * math.pi)

        def gap(t, z, th0=th0):
            return z[1] - p.ay * math.sin(th0 + p.omega * t)
        gap.terminal, gap.direction = True, -1
        r = solve_ivp(rhs, (0, 1), [0.0, 1e-3, 0.0, 0.0], method="DOP853", rtol=1e-13, atol=1e-20,
                      events=gap)
        te, ze = r.t_events[0][0], r.y_events[0][0]
        st = np.zeros(6)
        nlf.gap_root(F, th0, 1e-3, 0.0, 0.0, 0.0, 10.0, 0.0, wk, st)
        drops.append({"t_impact_s": te, "dt_rel": (st[0] - te) / te,
                      "dv_rel": (math.hypot(st[3], st[4]) - math.hypot(ze[2], ze[3])) / math.hypot(ze[2], ze[3])})
    return {**worst, "steps_median": float(np.median(steps)), "steps_max": int(max(steps)),
            "drops": drops}


def bullet_vs_integrator(scene, dts=(1e-5, 2e-5, 4e-5), t_flight=0.02) -> dict:
    from bullet_salt.backends.bullet import free_flight
    F = nlf.scene_flight_params(scene)
    aw = scene.plate.speed_amplitude
    out = []
    for dt in dts:
        n = int(round(t_flight / dt))
        b = free_flight(scene, 0.0, 0.0, 0.05, 0.3, n, dt=dt)
        err = 0.0
        for i in range(0, n + 1, max(1, n // 40)):
            x, y, vx, vy = nlf.flight(F, b["t"][i], 0.0, 0.0, 0.05, 0.3)
            err = max(err, abs(b["vx"][i] - vx), abs(b["vy"][i] - vy))
        out.append({"dt": dt, "max_velocity_error_aw": err / aw})
    for a, b in zip(out, out[1:]):
        b["order"] = math.log(b["max_velocity_error_aw"] / a["max_velocity_error_aw"]) / math.log(b["dt"] / a["dt"])
    return {"flight_s": t_flight, "rows": out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="write the numbers as JSON")
    args = ap.parse_args()
    res = {}
    for name in "ABC":
        sc = load_scene(SCENE, name).replace(**{"fluid.drag_law": "schiller-naumann"})
        res[name] = {"integrator": integrator_vs_scipy(sc), "bullet": bullet_vs_integrator(sc)}
        i, b = res[name]["integrator"], res[name]["bullet"]
        print(f"{name}: integrator vs DOP853 rel err pos {i['pos']:.1e} vel {i['vel']:.1e} "
              f"(scipy DOP853 vs Radau: {i['scipy_pos']:.1e}, {i['scipy_vel']:.1e}); steps median "
              f"{i['steps_median']:.0f} max {i['steps_max']}; drop |dt|/t <= "
              f"{max(abs(d['dt_rel']) for d in i['drops']):.1e}, |dv|/v <= "
              f"{max(abs(d['dv_rel']) for d in i['drops']):.1e}")
        print("   PyBullet vs integrator: " + "; ".join(
            f"dt {r['dt']:.0e}: {r['max_velocity_error_aw']:.2e} Aω" + (f" (order {r['order']:.2f})" if "order" in r else "")
            for r in b["rows"]))
    if args.out:
        Path(args.out).write_text(dumps(res, indent=1))


if __name__ == "__main__":
    main()
