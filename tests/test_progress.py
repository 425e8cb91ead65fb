"""The progress line of the long commands (bullet_salt.progress): what it prints and how its
estimate of the time left behaves."""
from __future__ import annotations

import io
import re

import pytest

from bullet_salt.progress import Progress, format_duration


@pytest.mark.parametrize("s, text", [(0, "0 s"), (0.2, "1 s"), (59, "59 s"), (61, "1 min 01 s"),
                                     (3599, "59 min 59 s"), (3720, "1 h 02 min")])
def test_format_duration(s, text):
    assert format_duration(s) == text


def test_a_line_per_step_with_the_time_left_when_not_a_terminal():
    out = io.StringIO()
    p = Progress("validate", total=4.0, unit="tasks", count=4, seconds_per_unit=25.0, stream=out)
    p.advance(1.0, "done bullet A")
    p.advance(1.0, "done bullet B")
    p.close()
    lines = out.getvalue().splitlines()
    assert len(lines) == 2                   # no redraws, no carriage returns in a log
    assert "\r" not in out.getvalue()
    assert re.search(r"validate: 1/4 tasks \(25 %\), about .* left; done bullet A", lines[0])
    assert "2/4 tasks (50 %)" in lines[1]


def test_time_left_counts_down_and_follows_the_measured_rate(monkeypatch):
    clock = {"t": 0.0}
    monkeypatch.setattr("bullet_salt.progress.time.perf_counter", lambda: clock["t"])
    p = Progress("x", total=10.0, seconds_per_unit=5.0, tail_s=2.0, stream=io.StringIO(), heartbeat=1e9)
    assert p.time_left() == pytest.approx(52.0)
    clock["t"] = 20.0
    assert p.time_left() == pytest.approx(32.0)          # nothing done yet: the estimate counts down
    p.advance(5.0)                 # half done in 20 s, 25 s predicted: 0.8 of the rate, trusted half
    assert p.time_left() == pytest.approx(25.0 * (0.5 + 0.5 * 0.8) + 2.0)
    clock["t"] = 30.0
    assert p.time_left() == pytest.approx(25.0 * 0.9 - 10.0 + 2.0)   # counts down between steps
    clock["t"] = 60.0                                  # past the estimate: the measured rate alone
    assert p.time_left() == pytest.approx(60.0 + 2.0)
    clock["t"] = 60.0
    p.advance(5.0)
    assert p.time_left() == pytest.approx(2.0)           # only the tail is left ...
    clock["t"] = 61.0
    assert p.time_left() == pytest.approx(1.0)           # ... and it counts down too
    clock["t"] = 70.0
    assert p.time_left() == 0.0 and "finishing" in p.line()
    p._stop.set()
    w = Progress("w", total=10.0, seconds_per_unit=5.0, stream=io.StringIO(), enabled=False)
    clock["t"] = 100.0
    w.start_work()                  # e.g. after a compile: the rate is learnt from here on
    clock["t"] = 120.0
    w.enabled = True
    w.advance(5.0)                  # 20 s for 25 s predicted
    assert w.time_left() == pytest.approx(25.0 * (0.5 + 0.5 * 0.8))
    w._stop.set()
    q = Progress("y", total=4.0, stream=io.StringIO(), enabled=False)
    assert q.time_left() is None                         # no estimate, nothing done: unknown
    assert "time left unknown" in q.line()
    r = Progress("z", total=1.0, seconds_per_unit=1.0, stream=io.StringIO(), enabled=False)
    clock["t"] += 5.0
    assert r.time_left() is None and "running longer than estimated" in r.line()
    q.extend(4.0, 2)
    assert q.total == 8.0


def test_heartbeat_between_steps(monkeypatch):
    out = io.StringIO()
    p = Progress("rotation", total=1.0, stream=out, heartbeat=0.0)
    import time
    time.sleep(1.3)
    p.close()
    assert "rotation: 0 %" in out.getvalue()


def test_disabled_prints_nothing():
    out = io.StringIO()
    p = Progress("x", total=1.0, stream=out, enabled=False)
    p.advance(1.0, "done")
    p.message("hello")
    p.close("end")
    assert out.getvalue() == ""
