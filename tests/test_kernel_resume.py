"""The reference kernel is resumable: run_particle returns END_CHUNK with its loop state saved
when its buffer is full, and the resumed rows equal one call's bit for bit (issue 12)."""
import math

import numpy as np
import pytest

from bullet_salt.backends import reference as R
from bullet_salt.backends.base import inertia_of
from bullet_salt.backends.reference import params_vector, records
from bullet_salt.scatter import stream_key
from bullet_salt.simulate import random_starts

from conftest import PAPER


def _run(scene, rows_per_call, n_rows, t_end, skip, c, seed=3):
    """Every row of particle 0 (and the end, final state, counters), the kernel called with
    ``rows_per_call`` rows at a time (None: one call with room for every row)."""
    P = params_vector(scene, None, c)
    st = random_starts(scene, 1, seed).iloc[0]
    counters, fin = np.zeros(R.N_COUNTERS, dtype=np.int64), np.zeros(R.FIN_SIZE)
    istate, fstate = np.zeros(R.I_SIZE, dtype=np.int64), np.zeros(R.F_SIZE)
    out = np.full((n_rows if rows_per_call is None else rows_per_call, R.N_OUT), np.nan)
    start = np.zeros(R.START_SIZE)
    start[[records.S_T, records.S_X, records.S_Y, records.S_VX, records.S_VY]] = st.t, st.x, st.y, st.vx, st.vy
    args = (P, start, n_rows, t_end, skip, stream_key(seed, 0), out, counters, fin, istate, fstate)
    kept, calls = [], 0
    while True:
        n, reason = R.run_particle(*args)
        calls += 1
        if reason != R.END_CHUNK:
            kept.append(out[:n].copy())
            return np.concatenate(kept), reason, fin.copy(), counters.copy(), calls
        kept.append(out[:n - 1].copy())       # the last row's flight (height) is still open
        out[0] = out[n - 1]


@pytest.mark.parametrize("case", ["mass_point", "scatter", "rotation", "t_end", "at_rest", "options",
                                  "options_t_end"])
def test_resumed_rows_equal_one_calls(case):
    from bullet_salt import load_scene
    sc = load_scene(PAPER, "A")
    n_rows, t_end, skip, c = 400, -1.0, 50, math.inf
    if case == "scatter":
        sc = sc.replace(**{"particle.restitution_spread": 0.05})
    elif case == "rotation":
        c = inertia_of(True, 0.4)
    elif case.startswith("options"):      # the scene options: the integrator's step size is state too
        sc = sc.replace(**{"plate.inclination": 0.03, "plate.phase_x": math.pi / 2,
                           "fluid.drag_law": "schiller-naumann"})
        if case == "options_t_end":
            n_rows, t_end = -1, 6.0
    elif case == "t_end":
        n_rows, t_end = -1, 6.0           # no event cap: the buffer of one call must be large enough
    elif case == "at_rest":               # Γ = 0.5: the plate always pushes once chatter collapses
        sc = sc.replace(**{"plate.ay": 0.5 * sc.gravity / sc.plate.omega ** 2})
        n_rows, skip = 5000, 0
    seed = 4 if case == "at_rest" else 3    # (particle 0 of seed 4 comes to rest within 600 events)
    one = _run(sc, None if n_rows > 0 else 10 ** 5, n_rows, t_end, skip, c, seed)
    for per_call in (2, 3, 17):
        rows, reason, fin, counters, calls = _run(sc, per_call, n_rows, t_end, skip, c, seed)
        assert calls > 1
        last = len(rows) - 1                  # the last row's height is open in both (NaN)
        assert np.array_equal(rows[:last], one[0][:last], equal_nan=True)
        assert np.array_equal(rows[last, :records.HEIGHT], one[0][last, :records.HEIGHT], equal_nan=True)
        assert reason == one[1] and np.array_equal(fin, one[2]) and np.array_equal(counters, one[3])
    if case == "at_rest":
        assert one[1] == R.END_REST
