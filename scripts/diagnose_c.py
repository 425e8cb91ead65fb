"""Why PyBullet's bounce statistics for paper particle C disagree with the exact reference.

Reproduces every number in docs/bullet_vs_reference_C.md:

    /tmp/venv/bin/python scripts/diagnose_c.py [--quick] [--json out.json]

Sections (printed in order):
  1. attractor   the reference's C attractor (one release -> lock cycle) and the release phase
  2. trajectory  one trajectory from the same mid-flight start, reference vs Bullet
                 (fixed / event stepping, dt 1e-5 and 1e-6, and the patched event stepping)
  3. sensitivity reference cycle started at release phase theta_r + delta
  4. next_contact the spurious near-zero roots of bullet._next_contact from a point on the plate
  5. release     release-phase errors over long runs (8 random starts) per mode
  6. coulomb     Bullet's tangential velocity over contact intervals vs an independent
                 Coulomb integration, and whether the flight after a release is the exact
                 flight from the plate surface with the plate velocity
  7. seeds       per-seed statistics (attractor check) and KS distances vs the reference for
                 three Resolution choices

The patched event stepping is built from the *installed* bullet.py source by the text
replacements in PATCH (the same change as the diff in the doc); the repo file is not touched.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
import types

import numpy as np
import pandas as pd
from scipy.stats import ks_2samp, wasserstein_distance

import bullet_salt as bs
from bullet_salt import simulate
from bullet_salt.backends.bullet import _next_contact, flight_state
from bullet_salt.backends.reference import params_vector
from bullet_salt.simulate import check_starts, random_starts
from bullet_salt.stats import Resolution, flight_mask, quantity_values, resolved_mask

SCENE = "models/paper.toml"

# ---------------------------------------------------------------------------------------------
# the proposed patch of bullet.py (event stepping): text replacements on the module source

PATCH = [
    # 1. _next_contact gets a start offset (the reference's start_free rule)
    ("""def _next_contact(P: np.ndarray, t: float, y: float, vy: float, omega: float, phase: float,
                  s_max: float) -> float:""",
     """def _next_contact(P: np.ndarray, t: float, y: float, vy: float, omega: float, phase: float,
                  s_max: float, s_start: float = 0.0) -> float:"""),
    ("""    s, status = _first_root(GAP, P, th0, y, vy, 0.0, 0.0, 0.0, 0.0, 0.0, s_max)
    return float(s) if status == 0 else math.inf""",
     """    s, status = _first_root(GAP, P, th0, y, vy, 0.0, 0.0, 0.0, 0.0, s_start, s_max)
    return float(s) if status == 0 else math.inf


def _release_phases(g: float, k: float, ay: float, omega: float) -> tuple[float, float] | None:
    \"\"\"Phases where N/m = g - ay w^2 sin(th) + k ay w cos(th) falls / rises through 0 (SI),
    or None if N never vanishes.\"\"\"
    r = ay * omega * math.hypot(omega, k)
    if r <= g:
        return None
    a, alpha = math.acos(-g / r), math.atan2(omega, k)
    return (a - alpha) % (2.0 * math.pi), (-a - alpha) % (2.0 * math.pi)"""),
    # 2. the main event loop searches the flight after a release from N's next rise
    ("""        end = None
        while end is None:
            s = _next_contact(P, t, y, vy, omega, ph, t_stop - t)""",
     """        end = None
        s_from = 0.0
        while end is None:
            s = _next_contact(P, t, y, vy, omega, ph, t_stop - t, s_from)
            s_from = 0.0"""),
    # 3. the release is placed at the exact N = 0 instant (Bullet's impulse-free step only
    #    triggers it), and the next contact search starts where N rises through 0 again
    ("""                # the flight that follows: from the plate surface with the plate's normal
                # velocity, evaluated as _next_contact does (gap and its slope exactly 0)
                th_r = (omega * tn + ph) % (2.0 * math.pi)
                t_r, x_r, vx_r = tn, (x_base + x0) * L, vx0 * V
                y_r, vy_r = p.ay * math.sin(th_r), p.ay * omega * math.cos(th_r)
                if not math.isfinite(_next_contact(P, t_r, y_r, vy_r, omega, ph, dt_si)):
                    row = [1.0, tni, th, x_base + x0, ay * sn, vx0, ay * w * cs, vx0, ay * w * cs,
                           ax * w * cs, ay * w * cs, 0.0, math.nan]""",
     """                # the release: the exact instant where N falls through 0, at or before this
                # step start (not before the contact began); x, vx carried back to it
                th_fall, th_rise = _release_phases(g_si, k_si, p.ay, omega)
                back = (((omega * tn + ph) - th_fall) % (2.0 * math.pi)) / omega
                t_r = max(tn - back, tc)
                xb, _, vxb, _ = flight_state((t_r - tn) / T, x0, 0.0, vx0, 0.0, 0.0, k)
                th_r = omega * t_r + ph
                sn_r, cs_r = math.sin(th_r), math.cos(th_r)
                t_r, x_r, vx_r = t_r, (x_base + xb) * L, vxb * V
                y_r, vy_r = p.ay * sn_r, p.ay * omega * cs_r
                s_from = ((th_rise - th_r) % (2.0 * math.pi)) / omega
                if True:
                    row = [1.0, t_r / T, th_r, x_base + xb, ay * sn_r, vxb, ay * w * cs_r, vxb,
                           ay * w * cs_r, ax * w * cs_r, ay * w * cs_r, 0.0, math.nan]"""),
]

#: fixed stepping: no release while the exact N > 0 (Bullet drops the impulse for single steps
#: as N -> 0); the release is placed at the exact N = 0 instant and the sphere restarted on the
#: exact flight from it
PATCH_FIXED = [
    ("""            for i in in_contact_prev:
                if i not in now:
                    if mode[i] == CONTACT:
                        x, yb, vx, vz = world.sphere_state(i)
                        vx0, vz0 = flight_velocity(-half, vx, vz, g, k)
                        x0 = x - dt * vx
                        record(i, [1.0, t, th, x0 + x_offset[i], ay * sn, vx0, ayw * cs, vx0,
                                   ayw * cs, axw * cs, ayw * cs, 0.0, math.nan])
                    mode[i] = FLIGHT
                    schedule(i, step_n)
            in_contact_prev = set(now)""",
     """            held = set()
            for i in in_contact_prev:
                if i not in now:
                    if mode[i] == CONTACT:
                        if g - ayw * w * sn + k * ayw * cs > 0.0:
                            held.add(i)          # the plate still pushes (N > 0): no release
                            continue
                        x, yb, vx, vz = world.sphere_state(i)
                        vx0, vz0 = flight_velocity(-half, vx, vz, g, k)
                        x0 = x - dt * vx
                        back = ((th - th_fall) % (2.0 * math.pi)) / w
                        tr = max(t - back, last_impact_row[i][1])
                        thr = w * tr + ph
                        xr, _, vxr, _ = flight_state(tr - t, x0, 0.0, vx0, 0.0, 0.0, k)
                        yr, vyr = ay * math.sin(thr), ayw * math.cos(thr)
                        record(i, [1.0, tr, thr, xr + x_offset[i], yr, vxr, vyr, vxr, vyr,
                                   axw * math.cos(thr), vyr, 0.0, math.nan])
                        # Bullet restarts on the exact flight from the release point:
                        # position at t + dt, velocity at t + dt/2 (the staggered reading)
                        xa, ya = flight_state(t + dt - tr, xr, yr, vxr, vyr, g, k)[:2]
                        vxa, vya = flight_velocity(t + half - tr, vxr, vyr, g, k)
                        world.set_sphere(i, xa, ya, vxa, vya)
                    mode[i] = FLIGHT
                    schedule(i, step_n)
            in_contact_prev = set(now) | held"""),
    ("""    in_contact_prev: set[int] = set()
    reason = 1 if n_done < n else 0""",
     """    in_contact_prev: set[int] = set()
    _r = ay * w * math.hypot(w, k)
    th_fall = ((math.acos(-g / _r) - math.atan2(w, k)) % (2.0 * math.pi)) if _r > g else math.inf
    reason = 1 if n_done < n else 0"""),
]

#: all Bullet runs (patched and unpatched) use bullet.py of this commit, so the script does not
#: depend on later edits of the backend
BASE_COMMIT = "0cd3788"


def load_module(name: str, replacements=()) -> types.ModuleType:
    """A private copy of the installed bullet backend, optionally with text replacements."""
    import os
    import subprocess
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    src = subprocess.run(["git", "show", f"{BASE_COMMIT}:bullet_salt/backends/bullet.py"], cwd=root,
                         check=True, capture_output=True, text=True).stdout
    src = (src.replace("from ..events", "from bullet_salt.events")
              .replace("from ..params", "from bullet_salt.params")
              .replace("from .reference", "from bullet_salt.backends.reference"))
    for old, new in replacements:
        n = src.count(old)
        if n != 1:
            raise RuntimeError(f"patch does not apply to bullet.py of {BASE_COMMIT} ({n} matches):\n{old[:200]}")
        src = src.replace(old, new)
    m = types.ModuleType(name)
    m.__file__ = f"<{name}>"
    sys.modules[name] = m
    exec(compile(src, m.__file__, "exec"), m.__dict__)
    return m


MODULES = {}


def run(sc, mode: str, starts: pd.DataFrame, n_bounces: int, skip: int = 0, t_end=None):
    """mode: 'ref', 'fixed:<dt>', 'event:<dt>' (bullet.py of BASE_COMMIT), 'patched:<dt>'
    (event stepping with PATCH), 'pfixed:<dt>' (fixed stepping with PATCH_FIXED)."""
    if mode == "ref":
        return bs.backends.reference.run(sc, starts, n_bounces, t_end, skip)
    kind, dt = mode.split(":")
    dt = float(dt)
    patch = {"patched": PATCH, "pfixed": PATCH_FIXED}.get(kind, [])
    if kind not in MODULES:
        MODULES[kind] = load_module(f"bullet_{kind}", patch)
    stepping = "event" if kind in ("event", "patched") else "fixed"
    return MODULES[kind].run(sc, starts, n_bounces, t_end, skip, dt=dt, stepping=stepping)


# ---------------------------------------------------------------------------------------------

def release_phases(sc):
    p = sc.plate
    r = p.ay * p.omega * math.hypot(p.omega, sc.kdrag)
    a, alpha = math.acos(-sc.gravity / r), math.atan2(p.omega, sc.kdrag)
    return (a - alpha) % (2 * math.pi), (-a - alpha) % (2 * math.pi)


def mid_flight_start(sc, ref_table):
    """Mid-point of the first post-release flight of a reference table (SI start row)."""
    r = ref_table[ref_table.kind == "release"].iloc[0]
    s = 0.5 * r.flight_time
    x, y, vx, vy = flight_state(s, r.x, r.y, r.vx_out, r.vy_out, sc.gravity, sc.kdrag)
    return check_starts(sc, {"t": [r.t + s], "x": [x], "y": [y], "vx": [vx], "vy": [vy]}, 1)


def first_divergence(a: pd.DataFrame, b: pd.DataFrame, tol_phase=1e-3) -> int:
    n = min(len(a), len(b))
    for i in range(n):
        if a.kind.iloc[i] != b.kind.iloc[i] or bool(a.contact.iloc[i]) != bool(b.contact.iloc[i]):
            return i
        d = abs((a.phase.iloc[i] - b.phase.iloc[i] + math.pi) % (2 * math.pi) - math.pi)
        if d > tol_phase:
            return i
    return n


def section_attractor(sc, out):
    th_fall, th_rise = release_phases(sc)
    ref = simulate(sc, backend="reference", n_bounces=400, seed=1, skip=100)
    rel = ref[ref.kind == "release"]
    per = np.diff(rel.t.to_numpy()) * sc.plate.frequency
    rm = resolved_mask(ref, Resolution())
    one = ref.iloc[rel.index[0]:rel.index[1]]
    rmo = resolved_mask(one, Resolution())
    print("\n== 1. attractor (reference, seed 1, events 100..500)")
    print(f"theta_r (N falls to 0) = {th_fall:.6f} rad, N rises again at {th_rise:.6f} rad")
    print(f"releases: {len(rel)}, phase min/max {rel.phase.min():.9f} / {rel.phase.max():.9f}; "
          f"cycle length {per.min():.6f} .. {per.max():.6f} plate periods")
    print(f"events per cycle {len(one)}; resolved flights per cycle {int(rmo.sum())}; their rises [um]: "
          f"{np.round(one.rise[rmo].to_numpy() * 1e6, 2).tolist()}")
    print(f"distinct resolved rises over the run (rounded to 1 nm): "
          f"{len(np.unique(np.round(ref.rise[rm].to_numpy() * 1e9)))}")
    out["attractor"] = {"theta_release": th_fall, "theta_rise": th_rise, "n_release": int(len(rel)),
                        "cycle_periods": [float(per.min()), float(per.max())],
                        "events_per_cycle": int(len(one)),
                        "resolved_rises_um": (one.rise[rmo].to_numpy() * 1e6).tolist()}
    return ref


def section_trajectory(sc, ref_long, out, modes):
    aw = sc.plate.speed_amplitude
    th_fall = release_phases(sc)[0]
    start = mid_flight_start(sc, ref_long)
    print("\n== 2. trajectory: same start (mid-flight after a reference release), 40 events")
    print("start:", {c: float(start[c][0]) for c in start.columns})
    ref = run(sc, "ref", start, 40)
    res = {}
    for mode in modes:
        df = run(sc, mode, start, 40)
        i = first_divergence(ref, df)
        rel = df[df.kind == "release"]
        dph = ((rel.phase - th_fall) / (sc.plate.omega * float(mode.split(":")[1]))).to_numpy()
        print(f"\n-- {mode}: first row differing (kind/contact or |dphase| > 1e-3 rad): {i}")
        cols = ["kind", "t", "phase", "vx_in", "vy_in", "vx_out", "vy_out", "contact", "flight_time"]
        lo, hi = max(0, i - 3), min(len(df), len(ref), i + 4)
        a = ref.iloc[lo:hi][cols].reset_index(drop=True)
        b = df.iloc[lo:hi][cols].reset_index(drop=True)
        for c in ("vx_in", "vy_in", "vx_out", "vy_out"):
            a[c] = a[c] / aw
            b[c] = b[c] / aw
        print("reference rows", lo, "..", hi - 1, "(velocities / A w)")
        print(a.to_string(float_format=lambda v: f"{v:.6f}"))
        print("bullet")
        print(b.to_string(float_format=lambda v: f"{v:.6f}"))
        print("release phase - theta_r [steps]:", np.round(dph, 2).tolist())
        # the 3 impacts after each release, against the reference's (all its cycles are equal)
        rr = ref.index[ref.kind == "release"][0]
        ref_ph = ref.phase.iloc[rr + 1:rr + 4].to_numpy()
        post = []
        for j in df.index[df.kind == "release"]:
            ph3 = df.phase.iloc[j + 1:j + 4].to_numpy()
            if len(ph3) == 3:
                post.append(float(np.max(np.abs((ph3 - ref_ph + math.pi) % (2 * math.pi) - math.pi))))
        print("max |phase - reference| of the 3 impacts after each release [rad]:",
              [f"{v:.1e}" for v in post])
        res[mode] = {"first_divergence": i, "release_dphase_steps": dph.tolist(), "post_release_dphase": post}
    out["trajectory"] = res


def section_sensitivity(sc, out):
    p = sc.plate
    g, k, w, ay, aw = sc.gravity, sc.kdrag, p.omega, p.ay, p.speed_amplitude
    th_fall = release_phases(sc)[0]
    print("\n== 3. sensitivity: reference cycle released at theta_r + delta (start 0.2 ms into the flight)")
    rows = []
    for d in [0.0, 1e-3, 3e-3, 7e-3, 0.0125, 0.0176, 0.02, 0.025, 0.03, 0.035]:
        th = th_fall + d
        t = (100 * 2 * math.pi + th - p.phase) / w
        x1, y1, vx1, vy1 = flight_state(2e-4, 0.0, ay * math.sin(th), 0.42 * aw, ay * w * math.cos(th), g, k)
        st = check_starts(sc, {"t": [t + 2e-4], "x": [x1], "y": [y1], "vx": [vx1], "vy": [vy1]}, 1)
        df = run(sc, "ref", st, 40)
        lock = np.flatnonzero(df.contact.to_numpy())
        n = int(lock[0]) if len(lock) else len(df) - 1
        first = df.iloc[:n + 1]
        rm = resolved_mask(first, Resolution())
        rises = np.round(first.rise[rm].to_numpy() * 1e6, 1).tolist()
        print(f"delta = {d:.4f} rad = {d / (w * 1e-5):.2f} steps of 1e-5 s: impacts to lock {n + 1}, "
              f"lock phase {first.phase.iloc[-1]:.3f}, resolved rises [um] {rises}")
        rows.append({"delta": d, "impacts_to_lock": n + 1, "lock_phase": float(first.phase.iloc[-1]),
                     "resolved_rises_um": rises})
    out["sensitivity"] = rows


def section_next_contact(sc, out):
    p = sc.plate
    P = params_vector(sc)
    th_fall = release_phases(sc)[0]
    print("\n== 4. bullet._next_contact from the plate surface with the plate velocity, N < 0")
    res = {}
    for dt in (1e-5, 1e-6):
        roots = []
        for j in range(40):
            th = th_fall + (j + 0.59) * p.omega * dt
            tn = (1000 * 2 * math.pi + th) / p.omega
            thr = (p.omega * tn + p.phase) % (2 * math.pi)
            s = _next_contact(P, tn, p.ay * math.sin(thr), p.ay * p.omega * math.cos(thr), p.omega, p.phase, dt)
            roots.append(s)
        roots = np.array(roots)
        spur = np.isfinite(roots)
        print(f"dt = {dt:g}: steps 0.59..39.59 after theta_r: a 'contact' within dt at {int(spur.sum())}/40 "
              f"starts, at s = {np.nanmin(np.where(spur, roots, np.nan)):.1e} .. "
              f"{np.nanmax(np.where(spur, roots, np.nan)):.1e} s (true next contact ~1.2e-2 s)")
        res[str(dt)] = {"spurious": int(spur.sum()), "of": 40}
    out["next_contact"] = res


def long_runs(sc, modes, n_part, n_events, skip):
    starts = random_starts(sc, n_part, 7)
    tabs = {"ref": run(sc, "ref", starts, n_events, skip)}
    for m in modes:
        t0 = time.perf_counter()
        tabs[m] = run(sc, m, starts, n_events, skip)
        print(f"  ran {m}: {time.perf_counter() - t0:.1f} s", flush=True)
    return tabs


def section_release(sc, tabs, out):
    th_fall = release_phases(sc)[0]
    w = sc.plate.omega
    print("\n== 5. release phases over the long runs (phase - theta_r, in steps of dt)")
    res = {}
    for m, df in tabs.items():
        rel = df[df.kind == "release"]
        dt = 1e-5 if m == "ref" else float(m.split(":")[1])
        d = ((rel.phase.to_numpy() - th_fall + math.pi) % (2 * math.pi) - math.pi) / (w * dt)
        nxt_short = rel.flight_time.to_numpy() < dt
        q = np.quantile(d, [0, 0.05, 0.5, 0.95, 1]) if len(d) else [math.nan] * 5
        print(f"{m:14s} n={len(d):4d}  min/5%/median/95%/max = " + " / ".join(f"{v:+.2f}" for v in q)
              + f"  releases followed by a flight < dt: {int(nxt_short.sum())}")
        res[m] = {"n": int(len(d)), "quantiles_steps": [float(v) for v in q], "short_next": int(nxt_short.sum())}
    out["release"] = res


def coulomb_vx(sc, t0, vx0, t1, h=1e-8):
    """Independent Coulomb integration of v_x on the plate from t0 to t1 (explicit, step h)."""
    p = sc.plate
    g, k, mu, w = sc.gravity, sc.kdrag, sc.particle.friction, p.omega
    n = max(1, int(math.ceil((t1 - t0) / h)))
    h = (t1 - t0) / n
    t, v = t0, vx0
    for _ in range(n):
        th = w * t + p.phase
        nm = g - p.ay * w * w * math.sin(th) + k * p.ay * w * math.cos(th)
        vsx = p.ax * w * math.cos(th)
        asx = -p.ax * w * w * math.sin(th)
        u = v - vsx
        f = mu * max(nm, 0.0)
        if u == 0.0 and abs(asx + k * vsx) <= f:
            v_new = p.ax * w * math.cos(w * (t + h) + p.phase)
        else:
            s = 1.0 if u > 0 or (u == 0 and asx + k * vsx < 0) else -1.0
            v_new = v + h * (-k * v - s * f)
            th2 = w * (t + h) + p.phase
            if (v_new - p.ax * w * math.cos(th2)) * s < 0:      # slip changed sign: stick or reverse
                v_new = p.ax * w * math.cos(th2)
        t, v = t + h, v_new
    return v


def exact_release_flight(sc, P, t, y, vy):
    """Exact flight time from a release at t (on the plate, velocity vy) to the next contact;
    None if N > 0 at t (the exact particle would stay on the plate)."""
    from bullet_salt.backends.reference import GAP, _first_root
    p = sc.plate
    th = (p.omega * t + p.phase) % (2 * math.pi)
    nm = sc.gravity - p.ay * p.omega ** 2 * math.sin(th) + sc.kdrag * p.ay * p.omega * math.cos(th)
    if nm > 1e-9 * sc.gravity:
        return None
    s0 = ((release_phases(sc)[1] - th) % (2 * math.pi)) / p.omega if nm < 0 else (
        ((release_phases(sc)[1] - release_phases(sc)[0]) % (2 * math.pi)) / p.omega)
    s, status = _first_root(GAP, P, th, y, vy, 0.0, 0.0, 0.0, 0.0, s0, 1.0)
    return float(s) if status == 0 else math.inf


def section_coulomb(sc, tabs, out):
    P = params_vector(sc)
    p = sc.plate
    aw = p.speed_amplitude
    print("\n== 6. contact intervals: Bullet v_x at release vs independent Coulomb integration; "
          "flight after a release vs the exact flight from the plate surface")
    res = {}
    for m, df in tabs.items():
        if m == "ref":
            continue
        errs, dflight, lens, n_pos = [], [], [], 0
        for _, g in df.groupby("particle"):
            g = g.reset_index(drop=True)
            for i in range(len(g) - 1):
                if g.contact[i] and g.kind[i + 1] == "release" and len(errs) < 25:
                    vb = coulomb_vx(sc, g.t[i], g.vx_out[i], g.t[i + 1])
                    errs.append((g.vx_in[i + 1] - vb) / aw)
                    lens.append(g.t[i + 1] - g.t[i])
                if g.kind[i] == "release" and np.isfinite(g.flight_time[i]):
                    s = exact_release_flight(sc, P, g.t[i], g.y[i], g.vy_out[i])
                    if s is None:
                        n_pos += 1
                    elif math.isfinite(s):
                        dflight.append(s - g.flight_time[i])
        errs, dflight = np.abs(np.array(errs)), np.abs(np.array(dflight))

        def q(a, f):
            return float(f(a)) if len(a) else math.nan
        print(f"{m:14s} contact intervals checked {len(errs)} (length {min(lens, default=0):.2e} .. "
              f"{max(lens, default=0):.2e} s): |vx_bullet - vx_coulomb| / A w median {q(errs, np.median):.1e}, "
              f"max {q(errs, np.max):.1e};  flight after release: |t_next - exact| median "
              f"{q(dflight, np.median):.1e} s, max {q(dflight, np.max):.1e} s over {len(dflight)}; "
              f"releases at N > 0: {n_pos}")
        res[m] = {"coulomb_dvx_median": q(errs, np.median), "coulomb_dvx_max": q(errs, np.max),
                  "release_flight_dt_median": q(dflight, np.median), "release_flight_dt_max": q(dflight, np.max),
                  "release_with_N_positive": n_pos}
    out["coulomb"] = res


def per_seed(df):
    rows = []
    for _, g in df.groupby("particle"):
        fm = flight_mask(g)
        rm = resolved_mask(g, Resolution())
        dtot = g.t.iloc[-1] - g.t.iloc[0]
        rows.append({"mean_flight_ms": 1e3 * g.flight_time[fm].mean(),
                     "transport_mm_s": 1e3 * (g.x.iloc[-1] - g.x.iloc[0]) / dtot,
                     "releases_per_s": (g.kind == "release").sum() / dtot,
                     "resolved_per_s": rm.sum() / dtot,
                     "median_res_height_um": 1e6 * g.height[rm].median()})
    return pd.DataFrame(rows)


def sig(v, digits=3):
    """Values rounded to ``digits`` significant digits (KS on atoms that differ only at round-off)."""
    v = np.asarray(v, dtype=float)
    with np.errstate(divide="ignore"):
        e = np.floor(np.log10(np.abs(np.where(v == 0, 1.0, v))))
    return np.round(v / 10 ** e, digits - 1) * 10 ** e


def section_seeds(sc, tabs, out):
    print("\n== 7. per-seed statistics (8 random starts, 100 events skipped)")
    res = {}
    for m, df in tabs.items():
        ps = per_seed(df)
        print(f"{m:14s} " + "  ".join(f"{c} {ps[c].min():.3g}..{ps[c].max():.3g}" for c in ps.columns))
        res[m] = {c: [float(ps[c].min()), float(ps[c].max())] for c in ps.columns}
    out["seeds"] = res
    print("\n   KS distance vs the reference (pooled), per Resolution; 'refhalf' = reference particles 0-3 vs 4-7")
    qs = ("height", "distance", "rebound_vx", "incident_vy", "mean_vx", "flight_time")
    ks = {}
    ref = tabs["ref"]
    half_a, half_b = ref[ref.particle < 4], ref[ref.particle >= 4]
    for rname, resol in (("all flights (0,0)", Resolution(0.0, 0.0)), ("default", Resolution()),
                         ("1 ms / 20 um", Resolution(1e-3, 2e-5))):
        vr = quantity_values(ref, resol)
        line = {}
        cmp = {"refhalf": (quantity_values(half_a, resol), quantity_values(half_b, resol))}
        for m, df in tabs.items():
            if m != "ref":
                cmp[m] = (quantity_values(df, resol), vr)
        for m, (va, vb) in cmp.items():
            d = {q: float(ks_2samp(va[q], vb[q]).statistic) for q in qs if len(va[q]) and len(vb[q])}
            d4 = {q: float(ks_2samp(sig(va[q]), sig(vb[q])).statistic) for q in qs if len(va[q]) and len(vb[q])}
            wn = {q: float(wasserstein_distance(va[q], vb[q]) / np.std(vb[q])) for q in qs
                  if len(va[q]) and len(vb[q])}
            line[m] = {"ks": d, "ks_3sig": d4, "w1_over_std": wn}
            print(f"   {rname:18s} {m:14s} n={len(va['height']):5d}  KS " +
                  " ".join(f"{q} {v:.2f}" for q, v in d.items()) + f"  | max KS {max(d.values()):.2f}"
                  f"  max KS(3 sig. digits) {max(d4.values()):.2f}  max W1/std {max(wn.values()):.3f}")
        ks[rname] = line
    out["ks"] = ks


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer events in the long runs")
    ap.add_argument("--json", help="write the measured numbers here")
    a = ap.parse_args(argv)
    sc = bs.load_scene(SCENE, "C")
    out = {}
    t0 = time.perf_counter()
    ref_long = section_attractor(sc, out)
    section_trajectory(sc, ref_long, out, ["fixed:1e-05", "fixed:1e-06", "event:1e-05", "event:1e-06",
                                           "patched:1e-05", "patched:0.0001", "pfixed:1e-05", "pfixed:1e-06"])
    section_sensitivity(sc, out)
    section_next_contact(sc, out)
    n_events = 150 if a.quick else 400
    print(f"\nlong runs: 8 random starts (seed 7), skip 100, {n_events} events each")
    modes = ["fixed:1e-05", "fixed:1e-06", "event:1e-05", "event:1e-06", "patched:1e-05",
             "patched:0.0001", "pfixed:1e-05", "pfixed:1e-06"]
    tabs = long_runs(sc, modes, 8, n_events, 100)
    section_release(sc, tabs, out)
    section_coulomb(sc, tabs, out)
    section_seeds(sc, tabs, out)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1, default=float)


if __name__ == "__main__":
    main()
