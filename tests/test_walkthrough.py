"""docs/my_particle.md cannot rot: every code block of the walkthrough runs here, in order, in
one temporary folder.

- ``toml`` blocks whose first line is ``# NAME.toml`` are written to that file;
- every line of a ``sh`` block is a ``bullet-salt`` command, run in-process through
  ``bullet_salt.cli.main`` (exit code 0 required), with the reduced sizes of :data:`REDUCE`;
- ``python`` blocks run with ``exec`` in the same folder.

Reduced sizes (the page shows the real ones): ``validate`` and ``calibrate`` get their
documented ``--quick`` (and ``validate`` one worker), ``sweep`` runs in this process
(``--workers 0``); the PyBullet ``simulate`` records 20 events per sphere instead of 200; the
streamed statistics run 60 s instead of 600 s.
"""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from bullet_salt.cli import main

ROOT = Path(__file__).resolve().parent.parent
PAGE = ROOT / "docs" / "my_particle.md"
#: options added per command
ADD = {"validate": ["--quick", "--workers", "1"], "calibrate": ["--quick"], "sweep": ["--workers", "0", "--quiet"]}
#: values replaced in the PyBullet run and in the streamed statistics
SIM_BULLET = {"--bounces": "20"}
SIM_STATISTICS = {"--t-end": "60"}


def blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of every fenced code block, in page order."""
    return [(m.group(1), m.group(2)) for m in re.finditer(r"```(\w+)\n(.*?)```", text, re.S)]


def reduced(argv: list[str]) -> list[str]:
    """The command with the test's reduced sizes (module docstring)."""
    cmd = argv[0]
    swap: dict[str, str] = {}
    if cmd == "simulate" and "bullet" in argv:
        swap = SIM_BULLET
    if cmd == "simulate" and "--statistics" in argv:
        swap = SIM_STATISTICS
    out = list(argv)
    for i, a in enumerate(out[:-1]):
        if a in swap:
            out[i + 1] = swap[a]
    return out + ADD.get(cmd, [])


def test_the_page_has_every_step():
    langs = [lang for lang, _ in blocks(PAGE.read_text(encoding="utf-8"))]
    assert langs.count("toml") == 2 and "python" in langs
    commands = [ln.split()[1] for lang, body in blocks(PAGE.read_text(encoding="utf-8")) if lang == "sh"
                for ln in body.splitlines() if ln.strip()]
    assert commands == ["simulate", "simulate", "simulate", "validate", "calibrate", "sweep"]


def test_every_block_of_the_walkthrough_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "models").symlink_to(ROOT / "models")        # the page's models/example_camera.csv
    for lang, body in blocks(PAGE.read_text(encoding="utf-8")):
        if lang == "toml":
            name = body.splitlines()[0].lstrip("# ").strip()
            assert name.endswith(".toml"), body.splitlines()[0]
            (tmp_path / name).write_text(body, encoding="utf-8")
        elif lang == "sh":
            for line in (ln for ln in body.splitlines() if ln.strip()):
                argv = shlex.split(line)
                assert argv[0] == "bullet-salt", line
                rc = main(reduced(argv[1:]))
                out = capsys.readouterr()
                assert rc == 0, f"{line}\n{out.err[-2000:]}"
        elif lang == "python":
            exec(compile(body, str(PAGE), "exec"), {"__name__": "__walkthrough__"})
        else:
            pytest.fail(f"unexpected code block language {lang!r}")
    # what the page says each step writes
    for f in ("bead.parquet", "bead_bullet.parquet", "bead_statistics.json", "bead_heights.png",
              "bead_report/report.html", "bead_report/summary.json", "bead_fit/table1.csv",
              "bead_fit/calibration.md", "bead_sweep/summary.csv"):
        assert (tmp_path / f).is_file(), f
    page = (tmp_path / "bead_report" / "report.html").read_text(encoding="utf-8")
    assert "<h2>Verdict</h2>" in page and "Not run: this study compares the paper's particles" in page
