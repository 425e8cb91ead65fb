"""The reference's driver: every particle through :func:`.kernel.run_particle` chunk after
chunk, in threads, each chunk handed to a sink (:class:`Collector` builds the event table), and
the run's attrs.

Rows are made in chunks of at most :data:`CHUNK_ROWS` (the kernel returns END_CHUNK when its
buffer is full and resumes from its saved state), so memory grows with the rows recorded, and
a streaming sink keeps O(chunk) memory. The kernel releases the GIL (``nogil``): particles run
in parallel threads, and each particle's rows are the same whatever the number of threads.
"""
from __future__ import annotations

import os
import threading
import time as _time
from concurrent.futures import ThreadPoolExecutor, wait

import numpy as np

from ... import errors
from ...events import TABLE_BYTES_PER_EVENT, build_table
from ...params import Scene
from ...physics import SPIN_CONVENTION
from ...scatter import scatter_attrs, stream_key
from .contact import MAX_ITER, XTOL
from .kernel import run_particle
from .parameters import ULOCK
from .records import (CAPPED_ROOTS, CHATTER_EXPLICIT, CHATTER_SUMMED, CONTACT, END_CHUNK,
                      END_NAMES, FIN_CONTACT, FIN_SIZE, FIN_T, FIN_WR, FORCED_STEPS, F_SIZE,
                      HEIGHT, I_SIZE, KIND, N_COUNTERS, N_OUT, OUT_COLUMNS, START_SIZE, S_T,
                      S_VX, S_VY, S_WR, S_X, S_Y, WR_IN, WR_OUT)

__all__ = ["CHUNK_ROWS", "Collector", "cpu_count", "drive"]

#: rows per kernel call of the chunked driver (8 MB of float64 rows per running particle)
CHUNK_ROWS = 1 << 16


def cpu_count() -> int:
    """CPUs this process may use (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _particle(P, start, n_bounces, te, skip, chunk_rows, sink, i, progress, stop, rkey):
    """One particle through :func:`run_particle`, chunk after chunk, each handed to ``sink``
    (the pending last row of a full chunk becomes row 0 of the next).

    Returns (end reason, counters, final state, seconds inside the kernel)."""
    counters = np.zeros(N_COUNTERS, dtype=np.int64)
    fin = np.zeros(FIN_SIZE)
    istate, fstate = np.zeros(I_SIZE, dtype=np.int64), np.zeros(F_SIZE)
    cap = -1 if n_bounces is None else int(n_bounces)
    buf = _buffer(chunk_rows if n_bounces is None else min(chunk_rows, cap))
    args = (P, start, cap, te, skip, rkey, buf, counters, fin, istate, fstate)
    kernel_s, t_prev = 0.0, float(start[S_T])
    while True:
        t0 = _time.perf_counter()
        n, reason = run_particle(*args)
        kernel_s += _time.perf_counter() - t0
        final = reason != END_CHUNK
        sink(i, buf[:n], final)
        if progress is not None:
            progress(n if final else n - 1, float(fin[FIN_T]) - t_prev)
            t_prev = float(fin[FIN_T])
        if final:
            return reason, counters, fin, kernel_s
        if stop.is_set():   # another particle failed, or the caller was interrupted
            raise _Stopped()
        buf[0] = buf[n - 1]


_LOCAL = threading.local()


def _buffer(rows: int) -> np.ndarray:
    """This thread's chunk buffer, ``rows`` × N_OUT (kept between runs: a fresh 8 MB buffer
    costs some 2000 page faults per particle, a few ms, as much as 5 % of a 1e5-event task)."""
    buf = getattr(_LOCAL, "buf", None)
    if buf is None or len(buf) < rows:
        buf = _LOCAL.buf = np.empty((rows, N_OUT))
    return buf[:rows]


class _Stopped(Exception):
    """A particle's run cut short because the whole run is being abandoned."""


def _start(row, wr0: float) -> np.ndarray:
    """The kernel's start vector of a start row (t, x, y, vx, vy) and ω r."""
    s = np.empty(START_SIZE)
    s[S_T], s[S_X], s[S_Y] = float(row.t), float(row.x), float(row.y)
    s[S_VX], s[S_VY], s[S_WR] = float(row.vx), float(row.vy), wr0
    return s


def drive(scene: Scene, starts, n_bounces: int | None, t_end: float | None, skip: int,
          P: np.ndarray, c: float, radius: float, spins: np.ndarray, rotation: bool, sink,
          chunk_rows: int, threads: int | None, progress, seed: int) -> dict:
    """Every start row through the kernel (in ``threads`` threads), its chunks to ``sink``;
    returns the run's attrs (:class:`.backend.ReferenceBackend`)."""
    te = -1.0 if t_end is None else float(t_end)
    rows = list(starts.itertuples(index=False))
    ids = [int(v) for v in starts.index]      # particle ids: they key the scatter streams
    n = len(rows)
    stop = threading.Event()

    def one(i):
        if stop.is_set():
            raise _Stopped()
        try:
            return _particle(P, _start(rows[i], float(spins[i]) * radius), n_bounces, te, skip,
                             chunk_rows, sink, i, progress, stop, stream_key(seed, ids[i]))
        except BaseException:
            stop.set()
            raise

    t_start = _time.perf_counter()
    workers = min(cpu_count() if threads is None else threads, n)
    if workers <= 1:
        results = [one(i) for i in range(n)]
    else:
        pool = ThreadPoolExecutor(max_workers=workers)
        try:
            futures = [pool.submit(one, i) for i in range(n)]
            wait(futures)
        except BaseException:       # interrupted: stop every particle at its next chunk
            stop.set()
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        failed = [f.exception() for f in futures if f.exception() is not None]
        first = [e for e in failed if not isinstance(e, _Stopped)]
        if failed:
            raise (first or failed)[0]
        results = [f.result() for f in futures]
    wall = _time.perf_counter() - t_start
    finals = []
    for _, _, fin, _ in results:
        final = dict(zip(("t", "x", "y", "vx", "vy"), map(float, fin[FIN_T:FIN_CONTACT])),
                     in_contact=bool(fin[FIN_CONTACT]))
        if rotation:
            final["spin"] = float(fin[FIN_WR]) / radius
        finals.append(final)
    counters = sum((r[1] for r in results), np.zeros(N_COUNTERS, dtype=np.int64))
    return {
        "solver": {"name": "reference", "method": "event-driven closed form",
                   "xtol_s": XTOL, "lock_velocity": float(P[ULOCK]), "max_iter": MAX_ITER},
        "ended_by": [END_NAMES[r[0]] for r in results],
        "final_state": finals,
        "forced_roots": int(counters[CAPPED_ROOTS]),
        "forced_transition_steps": int(counters[FORCED_STEPS]),
        "chatter": {"summed": int(counters[CHATTER_SUMMED]), "explicit": int(counters[CHATTER_EXPLICIT]),
                    "rule": "chatter below lock_velocity summed exactly to its accumulation point "
                            "(backends/chatter.py); not summable (near release): simulated on"},
        "rotation": {"enabled": bool(rotation), "inertia_factor": c if rotation else None,
                     "spin_convention": SPIN_CONVENTION},
        "restitution_scatter": scatter_attrs(scene.particle.restitution_spread, seed),
        "wall_time_s": wall,
        "kernel_time_s": float(sum(r[3] for r in results)),
    }


class Collector:
    """The sink of :meth:`.backend.ReferenceBackend.run`: keeps every final row, per particle;
    refuses (InputError) to grow a table that could no longer be built in the available
    memory."""

    #: bytes per event still needed to build the table from the kept rows
    BUILD_BYTES = TABLE_BYTES_PER_EVENT - 8 * N_OUT

    def __init__(self, n: int):
        self.parts: list[list[np.ndarray]] = [[] for _ in range(n)]
        self.rows = 0
        self.lock = threading.Lock()

    def __call__(self, i: int, rows: np.ndarray, final: bool) -> None:
        keep = rows if final else rows[:-1]
        self.parts[i].append(keep.copy())
        with self.lock:
            before = self.rows
            self.rows = total = before + len(keep)
        if total // CHUNK_ROWS != before // CHUNK_ROWS:      # every CHUNK_ROWS rows
            errors.memory(f"the event table ({total} rows so far, still growing)",
                          total * self.BUILD_BYTES,
                          "stop at an earlier t_end, record fewer events or particles, or stream "
                          "the statistics (bullet_salt.run_statistics)")

    def table(self, attrs: dict, radius: float):
        """The event table of the collected rows, with ``attrs``."""
        lens = [sum(len(c) for c in p) for p in self.parts]
        chunks = [c for p in self.parts for c in p]
        self.parts = [[] for _ in self.parts]     # one copy of the rows at a time (peak memory)
        arr = np.concatenate(chunks) if chunks else np.empty((0, N_OUT))
        del chunks
        pid = np.repeat(np.arange(len(lens), dtype=np.int64), lens)
        data = {c: arr[:, j] for j, c in enumerate(OUT_COLUMNS[:HEIGHT + 1])}
        data["particle"] = pid
        data["kind_code"] = arr[:, KIND].astype(np.int64)
        data["contact"] = arr[:, CONTACT] > 0.5
        df = build_table(data, attrs)
        if attrs["rotation"]["enabled"]:
            df["spin_in"] = arr[:, WR_IN] / radius
            df["spin_out"] = arr[:, WR_OUT] / radius
        return df
