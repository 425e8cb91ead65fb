"""The reference kernel's records: the layouts of the arrays :func:`.kernel.run_particle`
fills and the codes it returns, as named constants (numba freezes them).

- the output row (``out``, float64 [rows, N_OUT]): the table's row layout
  :data:`bullet_salt.events.ROW_COLUMNS` (``KIND`` .. ``HEIGHT``) and the spin's surface speed
  ω r before and after the event (``WR_IN``, ``WR_OUT``; 0 for the mass point);
- the start (``start``, float64 [START_SIZE]): t, x, y, v_x, v_y and ω r of the particle;
- the end reasons the kernel returns (``END_*``);
- the counters (``counters``, int64 [N_COUNTERS]);
- the final state (``fin``, float64 [FIN_SIZE]);
- the saved loop state of a chunked run (``istate`` int64 [I_SIZE], ``fstate`` float64 [F_SIZE]).
"""
from __future__ import annotations

from ...events import KINDS, ROW_COLUMNS

__all__ = ["KIND", "T", "PHASE", "X", "Y", "VX_IN", "VY_IN", "VX_OUT", "VY_OUT", "VSX", "VSY",
           "CONTACT", "HEIGHT", "WR_IN", "WR_OUT", "N_OUT", "OUT_COLUMNS", "IMPACT", "RELEASE",
           "S_T", "S_X", "S_Y", "S_VX", "S_VY", "S_WR", "START_SIZE",
           "END_EVENTS", "END_TIME", "END_REST", "END_CHUNK", "END_NAMES", "GO_ON",
           "CAPPED_ROOTS", "FORCED_STEPS", "CHATTER_SUMMED", "CHATTER_EXPLICIT", "N_COUNTERS",
           "FIN_T", "FIN_X", "FIN_Y", "FIN_VX", "FIN_VY", "FIN_CONTACT", "FIN_WR", "FIN_SIZE",
           "I_RESUME", "I_CYC", "I_NEV", "I_NREC", "I_NZERO", "I_NIMP", "I_FLAGS", "I_SIZE",
           "FLAG_CONTACT", "FLAG_FREE", "FLAG_STICK",
           "F_TH", "F_X", "F_Y", "F_VX", "F_VY", "F_WR", "F_SIGMA", "F_CMAX", "F_HSN", "F_SIZE"]

#: the kernel's output columns: the table's row layout, then ω r before / after the event
OUT_COLUMNS = ROW_COLUMNS + ("wr_in", "wr_out")
(KIND, T, PHASE, X, Y, VX_IN, VY_IN, VX_OUT, VY_OUT, VSX, VSY, CONTACT, HEIGHT, WR_IN,
 WR_OUT) = range(len(OUT_COLUMNS))
N_OUT = len(OUT_COLUMNS)
#: the KIND codes (:data:`bullet_salt.events.KINDS` order)
IMPACT, RELEASE = float(KINDS.index("impact")), float(KINDS.index("release"))

#: the start vector: time [s], position [m], velocity [m/s], spin surface speed ω r [m/s]
S_T, S_X, S_Y, S_VX, S_VY, S_WR, START_SIZE = range(7)

#: end reasons: the events asked for are recorded, t_end is reached, the particle is at rest
#: (on a plate that always pushes it: no event can follow), the buffer is full (the loop
#: state saved: call again to resume)
END_EVENTS, END_TIME, END_REST, END_CHUNK = range(4)
#: a segment helper's end code when the run goes on (:mod:`.segments`)
GO_ON = -1
#: attrs["ended_by"] of the first three
END_NAMES = ("n_bounces", "t_end", "at_rest")

#: counters: root searches at the iteration cap, forced steps out of degenerate contact-mode
#: transitions, chatter sequences summed, lock impacts whose sequence could not be summed
#: (simulated on)
CAPPED_ROOTS, FORCED_STEPS, CHATTER_SUMMED, CHATTER_EXPLICIT, N_COUNTERS = range(5)

#: final state (at the last event, t_end or rest): t, x, y, v_x, v_y, in contact (1.0 / 0.0), ω r
FIN_T, FIN_X, FIN_Y, FIN_VX, FIN_VY, FIN_CONTACT, FIN_WR, FIN_SIZE = range(8)

#: saved loop state, int64 part: resume flag (0: a fresh start), plate cycles, events seen,
#: rows recorded, consecutive zero-length contact segments, impacts drawn (the scatter
#: counter), flags (FLAG_*)
I_RESUME, I_CYC, I_NEV, I_NREC, I_NZERO, I_NIMP, I_FLAGS, I_SIZE = 0, 1, 2, 3, 4, 5, 6, 8
#: bits of istate[I_FLAGS]: in contact, a free start (h = h' = 0 with N <= 0), sticking
FLAG_CONTACT, FLAG_FREE, FLAG_STICK = 1, 2, 4
#: saved loop state, float64 part: phase θ, x, y, v_x, v_y, ω r, slip sign σ, the open row's
#: running highest y, and the step size the nonlinear flight's integrator tries next (carried
#: from search to search; 0 for Stokes drag)
F_TH, F_X, F_Y, F_VX, F_VY, F_WR, F_SIGMA, F_CMAX, F_HSN, F_SIZE = range(10)
