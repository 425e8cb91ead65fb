"""The fixed-step recorder and its adapter contract (bullet_salt.backends.stepping), engine-free.

A toy engine written here to the contract's rules (docs/architecture.md, "Adding a
time-stepping engine"): drag-free leapfrog flight (exact for constant gravity), a Newton
impact law solved at the step's start on the post-gravity velocity against the plate velocity
the recorder hands it, the body lifted to the surface after a contact. Registered as a backend
it runs through ``simulate`` like PyBullet and MuJoCo, which shows that an engine is an adapter
plus a registration, and lets the recorder's own properties be checked without an engine.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from bullet_salt import Particle, Plate, Scene, backends, check_table, simulate
from bullet_salt.backends import Backend, Capabilities, Option
from bullet_salt.backends.stepping import (BodyState, Engine, FixedStepRecorder, ImpactReading,
                                           RowBook, Units, WatchPolicy, impact_error_bound,
                                           rows_to_si, stepping_table)
from bullet_salt.nonlinear_flight import FlightLaw
from bullet_salt.simulate import random_starts

DT = 1e-5
SCENE = Scene(Plate(35e-6, 35e-6, 280.0), Particle(500e-6, 2500.0, 0.8, 0.0), drag=False)


class ToyEngine(Engine):
    """n independent mass points over one plate (internal units: L = ay, T = dt, M = m)."""

    def __init__(self, scene: Scene, n: int, dt: float, watch: bool):
        self.units = u = Units(scene.plate.ay, dt, scene.particle.mass)
        self.n, self.dt, self.e = n, 1.0, scene.particle.restitution
        self.g = scene.gravity / u.acceleration
        self.flight = FlightLaw(0.0, self.g, 0.0)
        self.rotating, self.kr = False, 0.0
        self.watch = WatchPolicy(0.1, 3) if watch else None
        self.park_clearance, self.recenter_distance, self.plate_velocity_lag = 1.0, 1e30, 0.5
        self.x, self.y, self.vx, self.vy = ([0.0] * n for _ in range(4))
        self.touch: dict[int, tuple[float, float, float, float]] = {}
        self.queries = 0

    def set_body(self, i, s):
        self.x[i], self.y[i], self.vx[i], self.vy[i] = s.x, s.y, s.vx, s.vy

    def body_state(self, i):
        return BodyState(self.x[i], self.y[i], self.vx[i], self.vy[i])

    def shift_body(self, i, dx):
        self.x[i] -= dx

    def plate_velocity_offsets(self):
        return 0.0, 0.0

    def stepper(self, watched):
        x, y, vx, vy, g, e, h = self.x, self.y, self.vx, self.vy, self.g, self.e, self.dt
        cheap = self.watch is None          # with a watch policy: "cannot tell cheaply" (rule 4)

        def advance(xs, ys, vxs, vys):
            self.touch = {}
            v_plate = vys - g * h               # the plate falls with the body during the step (as in Bullet)
            for i in range(self.n):
                v_pre = vy[i] - g * h           # gravity first, then the contact solve
                if y[i] <= ys and v_pre < v_plate:
                    self.touch[i] = (x[i], y[i], vx[i], v_pre)
                    vy[i] = v_plate - e * (v_pre - v_plate)
                    y[i] = ys                   # penetration removed, velocity kept
                else:
                    vy[i] = v_pre
                x[i] += h * vx[i]
                y[i] += h * vy[i]
            return bool(self.touch) if cheap else True
        return advance

    def contact_query(self, monitor):
        def contacts(t):
            self.queries += 1
            return dict(self.touch)
        return contacts

    def read_impact(self, i, handle):
        x0, y0, vx_pre, vy_pre = handle
        return ImpactReading(x0, y0, vx_pre, vy_pre, 0.5 * self.dt, self.vx[i], self.vy[i], self.x[i])


class ToyBackend(Backend):
    name = "toy"
    capabilities = Capabilities(time_step=True)
    options = (Option("dt", DT, float, "time step [s]"), Option("watch", False, bool, "watch policy"))

    def run(self, scene, starts, n_bounces, t_end, skip, *, dt, watch):
        eng = ToyEngine(scene, len(starts), dt, watch)
        rec = FixedStepRecorder(eng, scene, math.inf if n_bounces is None else n_bounces, skip)
        rows, ends, counters = rec.run(starts, t_end, dt, None, None)
        data = rows_to_si(rows, scene, eng.units, eng.flight, False)
        attrs = {"ended_by": ends, "steps": counters["steps"], "queries": eng.queries,
                 "monitor": {"rebound_tolerance": 2.0 * impact_error_bound(scene, dt)}}
        return stepping_table(data, attrs, False)


@pytest.fixture(scope="module", autouse=True)
def toy_backend():
    backends.register("toy", ToyBackend())
    yield
    backends._REGISTRY.pop("toy", None)


def _run(**kw):
    return simulate(SCENE, backend="toy", **{"n_bounces": 30, "n_particles": 3, "seed": 2, "skip": 2, **kw})


def test_a_new_engine_is_an_adapter_and_a_registration():
    """simulate runs the toy through the shared recorder: a valid table whose impacts lie on
    the plate at the gap root and obey the toy's Newton law to within the fixed-step bound
    (the contact is solved at the step's start, up to one step late)."""
    df = _run()
    check_table(df)
    assert "toy" in backends.names() and len(df) == 90 and set(df.attrs["ended_by"]) == {"n_bounces"}
    assert sum(df.attrs["plausibility"].values()) == 0
    p = SCENE.plate
    imp = df[df["kind"] == "impact"]
    ys = p.ay * np.sin(p.omega * imp["t"].to_numpy() + p.phase)
    assert np.max(np.abs(imp["y"].to_numpy() - ys)) < 1e-12 * p.ay          # on the plate at t_c
    e = SCENE.particle.restitution
    want = imp["vsy"] - e * (imp["vy_in"] - imp["vsy"])
    err = np.abs(imp["vy_out"] - want).to_numpy()
    bound = impact_error_bound(SCENE, DT)
    assert 0.0 < err.max() <= bound
    np.testing.assert_allclose(imp["vx_out"], imp["vx_in"], rtol=0, atol=1e-15)   # no friction


def test_each_body_runs_as_if_alone():
    """Staggered starts: each body enters at its own grid step, so a batch gives every body
    the rows it has alone, bit for bit."""
    batch = _run()
    starts = random_starts(SCENE, 3, 2)
    assert starts["t"].nunique() == 3
    for i in range(3):
        alone = _run(n_particles=1, initial_state=starts.iloc[[i]].reset_index(drop=True))
        got = batch[batch["particle"] == i].drop(columns=["particle", "kind"])
        np.testing.assert_array_equal(got.to_numpy(float),
                                      alone.drop(columns=["particle", "kind"]).to_numpy(float))


def test_the_watch_schedule_misses_no_contact():
    """With a watch policy the recorder queries contacts only near the plate: far fewer
    queries, the same table."""
    free, watched = _run(), _run(watch=True)
    assert watched.attrs["queries"] < 0.3 * watched.attrs["steps"]
    np.testing.assert_array_equal(free.drop(columns="kind").to_numpy(float),
                                  watched.drop(columns="kind").to_numpy(float))


def test_row_book_skips_the_transient_and_caps_each_body():
    book = RowBook(2, n_bounces=2, skip=1)
    done = [book.record(0, [float(j)]) for j in range(5)]
    assert done == [False, False, False, True, False]
    assert book.rows[0] == [[1.0], [2.0]] and book.done == [True, False] and book.n_done == 1
    assert book.nev == [5, 0]


def test_named_rows_read_back_to_si_with_heights():
    """Rows are named columns (kinds IMPACT / RELEASE, the contact flag at CONTACT): a flight
    row's height is its exact apex when reached before the next row, a contact interval's
    height the plate's top when the plate passes it; SI scaling by the units."""
    from bullet_salt.backends.stepping import rows as R
    u = Units(1e-3, 1e-2, 1.0)
    law = FlightLaw(0.0, 1.0, 0.0)                      # g = 1 [L/T²], no drag
    ay = SCENE.plate.ay / u.length
    fly = R.impact_row(0.0, 0.0, 0.0, 0.0, -1.0, -1.0, 0.5, 1.0, 0.0, 0.0)    # rises at 1 L/T
    sit = R.impact_row(3.0, 3.0, 1.0, 0.0, -1.0, -1.0, 0.0, 0.0, 0.0, 0.0)
    sit[R.CONTACT] = 1.0                                # rides the plate from θ = 3 ...
    off = R.release_row(3.0 + 2 * math.pi, 3.0 + 2 * math.pi, 2.0, 0.5, 0.0, 1.0, 1.0, 0.0, ay, 1.0)
    assert (fly[R.KIND], off[R.KIND], len(fly)) == (R.IMPACT, R.RELEASE, 12)
    assert R.ROW_FIELDS[R.CONTACT] == "contact" and R.ROW_FIELDS[R.SPIN_OUT] == "spin_out"
    assert off[R.VY_OUT] == off[R.VSY] == ay and off[R.Y] == 0.0
    data = rows_to_si([[fly, sit, off]], SCENE, u, law, False)
    np.testing.assert_array_equal(data["kind_code"], [0, 0, 1])
    np.testing.assert_array_equal(data["contact"], [False, True, False])
    np.testing.assert_allclose(data["height"][:2], [0.5 * u.length, ay * u.length], rtol=1e-15)
    np.testing.assert_allclose(data["t"], [0.0, 3.0 * u.time, (3.0 + 2 * math.pi) * u.time],
                               rtol=1e-15)
    np.testing.assert_allclose(data["vy_out"][0], u.velocity, rtol=1e-15)


def test_both_engines_tables_are_bit_identical_to_their_own_loops():
    """tests/data/stepping_baseline.npz was written by 6ceb2d0, where PyBullet and MuJoCo each
    had their own step loop (tests/stepping_baseline.py: scenes and writer): on the shared
    recorder every column is the same to the bit, spins and contact flags included."""
    import stepping_baseline as sb
    base = np.load(sb.PATH)
    for name, df in sb.tables().items():
        cols = sb.COLS + tuple(c for c in ("spin_in", "spin_out") if c in df)
        assert {k.split(".")[1] for k in base.files if k.startswith(name + ".")} == set(cols) | {"contact"}
        for c in cols:
            assert np.array_equal(df[c].to_numpy(), base[f"{name}.{c}"], equal_nan=True), (name, c)
        assert np.array_equal(df["contact"].to_numpy(), base[f"{name}.contact"]), name
        assert len(df) == len(base[f"{name}.t"]) > 0
