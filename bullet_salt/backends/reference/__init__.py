"""The exact event-driven reference backend: the paper's mass-point model (and a rotating sphere).

No time stepping: flight, resting contact and sliding are advanced in closed form between
events, and every event time is a root of a closed-form function found with a rigorous search
that never misses a grazing contact.

Inelastic collapse. An impact whose rebound relative speed is below ``lock_velocity`` while
the plate pushes (N = m(g + a_sy + k v_sy) > 0) starts a chatter sequence that is summed
exactly to its accumulation point (its duration, the plate's state there, every remaining
Coulomb impulse; a sequence that cannot be summed, near a release, is simulated on
explicitly). Then the particle is in contact mode: it moves with the plate normally;
tangentially it sticks while |m(a_sx + k v_sx)| <= μN and slides under kinetic friction μN
otherwise (closed form for the linear ODE with sinusoidal forcing). It leaves when N falls to
zero: a "release" event. After a release, or a rebound below the lock speed while N <= 0, the
gap provably stays positive until N returns to zero (h'' + k h' = -N/m >= 0 with
h(0) = h'(0) = 0), so the search starts there.

Rotating sphere (``rotation=True``, I = c m r², Q = m r²/I = 1/c; docs/rotation.md). The state
gains ω r (ω > 0 clockwise with x right, y up). Flight: ω r decays at k_r = (4/3) Q k
(torque -πηD³ω). Impact: :func:`impact_law_spin` (slip u = v_x - ω r - v_sx; the friction
impulse moves u (1 + Q) times as fast as v_x; capped so u stops). Contact mode: rolling
(contact point moves with the plate) needs friction F/m = (a_sx + (k - k_r) v_x + k_r v_sx)/(1 + Q)
and lasts while |F| <= μN, a root search (kind ROLL) on the closed-form v_x(s) (rate λ);
sliding integrates v_x and ω r in closed form and ends at the root of u (kind SLIPR). Both
bound the searched function's second derivative from the linear ODE as SLIP does. Q = 0 runs
the mass-point code unchanged (bit-identical tables, tests/test_rotation.py).

One concept per module (bottom-up; each imports only those before it):

- :mod:`.parameters`: the parameter vector ``P`` (layout ``G, K, AX, ...``, :func:`params_vector`);
- :mod:`.records`: the kernel's arrays and codes (output row columns, start, end reasons,
  counters, final and saved state);
- :mod:`.contact`: the rigorous root search (``first_root``; statuses ``FOUND, NONE_BEFORE,
  NEVER, CAP``) and ``next_contact``, the one part of the reference other engines use
  (PyBullet's event stepping);
- :mod:`.chatter`: the exact sum of a chatter sequence;
- :mod:`.plate`: phase bookkeeping and the plate's state;
- :mod:`.nonlinear`: the Schiller-Naumann segments (out of line);
- :mod:`.segments`: the closed-form segments (flight, impact and chatter, stick, slide, roll,
  sliding sphere);
- :mod:`.kernel`: :func:`run_particle`, the event loop;
- :mod:`.driver`: particles through the kernel in chunks and threads, the table's collector,
  the attrs;
- :mod:`.backend`: :class:`ReferenceBackend`, :data:`BACKEND`, :func:`run`.
"""
from __future__ import annotations

from ...physics import impact_law_spin, rotation_rates
from .backend import BACKEND, SUPPORTED_DEPARTURES, ReferenceBackend, run
from .contact import (CAP, FOUND, GAP, NEVER, NONE_BEFORE, ROLL, SLIP, SLIPR, first_root,
                      next_contact, next_down)
from .driver import CHUNK_ROWS, cpu_count
from .kernel import run_particle
from .parameters import (ATOLV, ATOLX, AX, AY, CRE, E, G, GX, K, KR, LAM, LAW, LOCK_FRACTION, MU,
                         P_SIZE, PHASE0, PHX, Q, R, SCHILLER_NAUMANN, SPREAD, STOKES, ULOCK, VT, W,
                         params_vector)
from .records import (END_CHUNK, END_EVENTS, END_NAMES, END_REST, END_TIME, F_CMAX, F_HSN, F_SIGMA,
                      F_SIZE, F_TH, F_VX, F_VY, F_WR, F_X, F_Y, FIN_SIZE, I_CYC, I_FLAGS, I_NEV,
                      I_NIMP, I_NREC, I_NZERO, I_RESUME, I_SIZE, N_COUNTERS, N_OUT, OUT_COLUMNS,
                      START_SIZE)

__all__ = [
    # the backend
    "BACKEND", "ReferenceBackend", "run", "SUPPORTED_DEPARTURES", "CHUNK_ROWS", "cpu_count",
    # the kernel and its records
    "run_particle", "N_OUT", "OUT_COLUMNS", "N_COUNTERS", "START_SIZE", "FIN_SIZE",
    "END_EVENTS", "END_TIME", "END_REST", "END_CHUNK", "END_NAMES",
    "I_RESUME", "I_CYC", "I_NEV", "I_NREC", "I_NZERO", "I_NIMP", "I_FLAGS", "I_SIZE",
    "F_TH", "F_X", "F_Y", "F_VX", "F_VY", "F_WR", "F_SIGMA", "F_CMAX", "F_HSN", "F_SIZE",
    # the parameter vector
    "params_vector", "P_SIZE", "G", "K", "AX", "AY", "W", "E", "MU", "ULOCK", "Q", "R", "KR",
    "LAM", "SPREAD", "GX", "PHX", "LAW", "CRE", "VT", "ATOLX", "ATOLV", "PHASE0", "STOKES",
    "SCHILLER_NAUMANN", "LOCK_FRACTION",
    # the contact search
    "first_root", "next_contact", "next_down", "GAP", "SLIP", "SLIPR", "ROLL", "FOUND",
    "NONE_BEFORE", "NEVER", "CAP",
    # the physics it runs (public here since rotation was added)
    "impact_law_spin", "rotation_rates",
]
