"""Wall time, first output and peak memory of one command, as a new user meets them.

    python scripts/measure_command.py [--json out.json] [--log run.log] -- bullet-salt validate --out out/validate

Runs the command, passes its stdout and stderr through (and into ``--log``), and reports:

- ``wall_s``: wall time of the whole command;
- ``first_output_s``: seconds until its first line on either stream, and
  ``first_own_output_s`` until its first line that is not the ``pybullet build time`` banner
  (the first thing the tool itself says);
- ``peak_rss_tree_mb``: the largest sum of resident memory over the process and all its
  descendants (worker pools included), sampled every 0.1 s from ``/proc`` (Linux);
  ``peak_rss_single_mb``: the largest resident memory of any one of them (what
  ``/usr/bin/time -v`` reports as its maximum resident set size), ``peak_rss_main_mb`` that of
  the command's own process;
- ``cpu_s``: user + system CPU time of the command and its waited-for children;
- ``load_average_1min`` before and after.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import threading
import time
from pathlib import Path

BANNER = "pybullet build time"


def _children() -> dict[int, list[int]]:
    """ppid -> pids of every process readable in /proc."""
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                rest = f.read().rsplit(")", 1)[1].split()
            kids.setdefault(int(rest[1]), []).append(int(d))
        except (OSError, IndexError, ValueError):
            continue
    return kids


def _rss_kb(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def tree_rss_kb(root: int) -> tuple[int, int]:
    """(sum, max) of VmRSS [kB] over ``root`` and its descendants."""
    kids = _children()
    todo, seen, total, top = [root], set(), 0, 0
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        r = _rss_kb(p)
        total += r
        top = max(top, r)
        todo.extend(kids.get(p, []))
    return total, top


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--log", type=Path, default=None, help="copy of the command's output")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="the command (after --)")
    args = ap.parse_args(argv)
    cmd = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not cmd:
        ap.error("no command given")
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
    first: dict[str, float] = {}
    log = open(args.log, "w", encoding="utf-8") if args.log else None
    lock = threading.Lock()

    def pump(stream, out):
        buf = b""
        while True:
            chunk = stream.read1(65536) if hasattr(stream, "read1") else stream.read(65536)
            if not chunk:
                break
            now = time.perf_counter() - t0
            out.buffer.write(chunk)
            out.flush()
            buf += chunk
            with lock:
                first.setdefault("any", now)
                # a progress bar redraws with \r: any visible text counts as on screen
                for line in buf.replace(b"\r", b"\n").split(b"\n"):
                    text = line.decode("utf-8", "replace").strip()
                    if text and not text.startswith(BANNER):
                        first.setdefault("own", now)
                if log:
                    log.write(chunk.decode("utf-8", "replace"))
                    log.flush()
            buf = buf.rsplit(b"\n", 1)[-1][-4096:]

    threads = [threading.Thread(target=pump, args=(proc.stdout, sys.stdout), daemon=True),
               threading.Thread(target=pump, args=(proc.stderr, sys.stderr), daemon=True)]
    for t in threads:
        t.start()
    peak_sum = peak_one = peak_root = 0
    while proc.poll() is None:
        s, m = tree_rss_kb(proc.pid)
        peak_sum, peak_one = max(peak_sum, s), max(peak_one, m)
        peak_root = max(peak_root, _rss_kb(proc.pid))
        time.sleep(0.1)
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    if log:
        log.close()
    res = {"command": cmd, "returncode": proc.returncode, "wall_s": wall,
           "first_output_s": first.get("any"), "first_own_output_s": first.get("own"),
           "peak_rss_tree_mb": peak_sum / 1024, "peak_rss_single_mb": peak_one / 1024,
           "peak_rss_main_mb": peak_root / 1024,
           "cpu_s": ru.ru_utime + ru.ru_stime,
           "load_average_1min": {"before": load0, "after": os.getloadavg()[0]}}
    print(json.dumps(res, indent=1), file=sys.stderr)
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main())
