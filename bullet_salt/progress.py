"""One progress line on stderr for the long commands: what runs, how much is done, the time
since the start and an estimate of the time left.

On a terminal the line is redrawn in place every second; when stderr is a file or a pipe (a
batch job, a log) a line is printed at every step and, between steps, every ``heartbeat``
seconds, so a log shows the command is alive. The time left is the caller's a-priori estimate
(``seconds_per_unit`` of work, e.g. from the plan's sizes and the machine's measured speed,
counting down between steps) until work is done, then blended with the rate measured so far
(weight: the share done), so that it converges to the measured rate as the run goes on;
``tail_s`` is work after the last unit (figures, the report page).
"""
from __future__ import annotations

import sys
import threading
import time
from typing import TextIO

__all__ = ["Progress", "format_duration"]


def format_duration(seconds: float) -> str:
    """``"45 s"``, ``"3 min 05 s"``, ``"1 h 02 min"`` (rounded up to whole seconds)."""
    s = max(int(seconds + 0.999), 0)
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {(s % 3600) // 60:02d} min"


class Progress:
    """A progress line: ``what``, ``done``/``total`` work (in the caller's units: tasks, CPU
    seconds of estimated work, simulated seconds), the elapsed time and the time left.

    Parameters
    ----------
    what : str
        The command or stage, e.g. ``"validate"``.
    total : float
        The whole work, > 0.
    unit : str
        How ``count`` is shown next to the share (``"tasks"``; empty: the share only).
    count : int, optional
        The number of items (e.g. tasks) shown as ``i/count``; advanced by :meth:`advance`'s
        ``items``.
    seconds_per_unit : float, optional
        The a-priori wall time [s] per unit of work (None: the measured rate only).
    tail_s : float
        Seconds of work after the last unit (added to the time left).
    enabled : bool
        False: a no-op (``--quiet``).
    stream : text stream
        Default ``sys.stderr``.
    heartbeat : float
        Seconds between lines when nothing advances and the stream is not a terminal.
    t0 : float, optional
        ``time.perf_counter()`` of the command's start (default: now).
    """

    def __init__(self, what: str, total: float, unit: str = "", count: int | None = None,
                 seconds_per_unit: float | None = None, tail_s: float = 0.0, enabled: bool = True,
                 stream: TextIO | None = None, heartbeat: float = 30.0, t0: float | None = None):
        self.what, self.total, self.unit, self.count = what, float(total), unit, count
        self.seconds_per_unit, self.tail_s = seconds_per_unit, float(tail_s)
        self.enabled = bool(enabled)
        self.stream = stream if stream is not None else sys.stderr
        self.heartbeat = float(heartbeat)
        self.t0 = time.perf_counter() if t0 is None else t0
        self.done = 0.0
        self.items = 0
        self.last = ""
        #: shown instead of the share and the estimate while set (e.g. while the work is sized)
        self.status: str | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._printed = self._advanced = self._work0 = time.perf_counter()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._thread = None
        if self.enabled:
            self._thread = threading.Thread(target=self._tick, daemon=True)
            self._thread.start()

    # --- the estimate ---------------------------------------------------------------------------

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def time_left(self) -> float | None:
        """Seconds left. With an a-priori rate: the remaining work at that rate, scaled by how
        much slower or faster the finished work went than predicted (trusted in proportion to
        the share done), counting down between steps; once that is used up with work left, the
        measured rate alone (None before any step). Without an a-priori rate: the measured rate."""
        now = time.perf_counter()
        f = min(self.done / self.total, 1.0) if self.total > 0 else 0.0
        if self.seconds_per_unit is None:
            return None if f <= 0.0 else (now - self.t0) * (1.0 - f) / f + self.tail_s
        predicted = self.done * self.seconds_per_unit
        ratio = (self._advanced - self._work0) / predicted if f > 0.0 and predicted > 0.0 else 1.0
        ratio = (1.0 - f) + f * ratio
        left = (self.total - self.done) * self.seconds_per_unit * ratio + self.tail_s - (now - self._advanced)
        if left <= 0.0 and self.done < self.total:        # running longer than estimated
            return None if f <= 0.0 else (now - self.t0) * (1.0 - f) / f + self.tail_s
        return max(left, 0.0)

    def line(self) -> str:
        """The progress line as printed (without the terminal's carriage return)."""
        el = self.elapsed()
        if self.status:
            return f"[{el:7.1f} s] {self.what}: {self.status}"
        share = f"{100.0 * min(self.done / self.total, 1.0) if self.total > 0 else 0.0:.0f} %"
        part = f"{self.items}/{self.count} {self.unit} ({share})" if self.count else share
        left = self.time_left()
        if left is None:
            eta = "running longer than estimated" if self.seconds_per_unit is not None else "time left unknown"
        elif self.total > 0 and self.done >= self.total and left <= 0.0:
            eta = "finishing"
        else:
            eta = f"about {format_duration(left)} left"
        tail = f"; {self.last}" if self.last else ""
        return f"[{el:7.1f} s] {self.what}: {part}, {eta}{tail}"

    # --- output -----------------------------------------------------------------------------------

    def _write(self, text: str, final: bool = False) -> None:
        with self._lock:
            if self._tty:
                self.stream.write("\r" + text + "\x1b[K" + ("\n" if final else ""))
            else:
                self.stream.write(text + "\n")
            self.stream.flush()
            self._printed = time.perf_counter()

    def _tick(self) -> None:
        while not self._stop.wait(1.0):
            if self._tty or time.perf_counter() - self._printed >= self.heartbeat:
                self._write(self.line())

    def start_work(self) -> None:
        """The counted work starts now (what went before, e.g. a compile, is not part of the
        rate the estimate learns from)."""
        self._work0 = time.perf_counter()

    def extend(self, amount: float, items: int = 0) -> None:
        """More work became known (e.g. after a pilot run sized it): add ``amount`` to the total
        and ``items`` to the count."""
        self.total += float(amount)
        if self.count is not None:
            self.count += int(items)

    def show(self) -> None:
        """Print the line now (e.g. once the work is sized)."""
        if self.enabled:
            self._write(self.line())

    def advance(self, amount: float = 1.0, note: str = "", items: int = 1) -> None:
        """Add ``amount`` of work done (and ``items`` items); ``note`` says what finished."""
        if not self.enabled:
            return
        self.done += float(amount)
        self.items += int(items)
        self.last = note
        self._advanced = time.perf_counter()
        self._write(self.line())

    def message(self, text: str) -> None:
        """A line of its own (kept in the scroll-back), then the progress line again."""
        if not self.enabled:
            return
        el = self.elapsed()
        with self._lock:
            pre = "\r\x1b[K" if self._tty else ""
            self.stream.write(f"{pre}[{el:7.1f} s] {text}\n")
            self.stream.flush()
        if self._tty:
            self._write(self.line())

    def close(self, text: str | None = None) -> None:
        """Stop redrawing; on a terminal end the line (or replace it by ``text``)."""
        if not self.enabled:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        if text is not None:
            self._write(f"[{self.elapsed():7.1f} s] {text}", final=True)
        elif self._tty:
            self._write(self.line(), final=True)

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
