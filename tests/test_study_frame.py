"""The frame that the study commands and the study sections of the report share (issue 21: what
is shared exists once): ``cli.common.run_staged`` (the staged progress line around a study),
``cli.common.study_inputs`` (every input checked before any output exists) and
``report.markup.study_section`` (a study run at the report's plan size, its files written, its
section built). Fakes only: no simulation."""
from __future__ import annotations

import argparse
import types
from pathlib import Path

import pytest

from bullet_salt.cli import common
from bullet_salt.errors import InputError
from bullet_salt.report.markup import Section, StudyRun, study_section
from bullet_salt.studies.plans import QuickFull

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "models" / "paper.toml"


class _Bar:
    """A progress line that records what it is told."""

    def __init__(self, events: list):
        self.events = events

    def show(self):
        self.events.append("show")

    def advance(self, cost, status):
        self.events.append((cost, status))

    def close(self):
        self.events.append("close")


def test_run_staged_advances_once_per_stage_and_closes_however_the_study_ends(monkeypatch):
    events, made = [], []

    def line(what, total, enabled=True, count=None, unit=""):
        made.append((what, total, enabled, count, unit))
        return _Bar(events)

    monkeypatch.setattr(common, "progress_line", line)
    costs = {"reference": 2.0, "map": 3.0}

    def study(progress):
        for stage, cost in costs.items():
            progress(stage, cost)
        return "result"

    assert common.run_staged("rotation", costs, False, study) == "result"
    assert made == [("rotation", 5.0, True, 2, "stages")]
    assert events == ["show", (2.0, "done reference"), (3.0, "done map"), "close"]

    events.clear()

    def broken(progress):
        progress("reference", 2.0)
        raise RuntimeError("study broke")

    with pytest.raises(RuntimeError, match="study broke"):
        common.run_staged("assumptions", costs, True, broken)
    assert made[-1][2] is False                     # --quiet: the line is disabled
    assert events == ["show", (2.0, "done reference"), "close"]


def test_study_inputs_check_every_particle_before_the_output_folder_exists(tmp_path):
    out = tmp_path / "out"
    with pytest.raises(InputError, match="no particle 'Z'"):
        common.study_inputs(argparse.Namespace(scene=str(PAPER), out=str(out)), ["A", "Z"])
    assert not out.exists()
    scene, made = common.study_inputs(argparse.Namespace(scene=None, out=str(out)), "AB")
    assert made == out and out.is_dir() and scene.name == "paper.toml"


def _fake_study(calls: list) -> types.SimpleNamespace:
    """A study module: ``study`` records how it was called, ``write_outputs`` writes one file."""
    def study(scene_path, quick, plan=None):
        calls.append((quick, plan))
        return {"plan": plan, "quick": quick}

    def write_outputs(result, folder):
        path = Path(folder) / "x.png"
        path.write_bytes(b"png")
        return {"figure": path}

    return types.SimpleNamespace(study=study, write_outputs=write_outputs)


@pytest.mark.parametrize("size, quick, plan, quick_flag", [
    ("default", False, "reduced", False), ("quick", False, "small", True), ("full", True, "big", False),
    (None, True, "small", True), (None, False, "big", False)])
def test_study_section_runs_the_plan_of_its_size(tmp_path, size, quick, plan, quick_flag):
    calls, seen = [], []

    def render(run: StudyRun):
        seen.append(run)
        return f"<p>{run.result['plan']}</p><img src='{run.paths['figure'].name}'>", {"plan": run.plan}

    plans = QuickFull(full="big", quick="small", default="reduced")
    sec = study_section(_fake_study(calls), "A study", render, str(PAPER), quick, tmp_path, size, plans=plans)
    assert calls == [(quick_flag, plan)]
    assert isinstance(sec, Section) and (sec.id, sec.title) == ("", "A study")
    assert sec.html == f"<p>{plan}</p><img src='x.png'>" and sec.summary == {"plan": plan}
    assert seen[0].size == (size or ("quick" if quick else "full")) and (tmp_path / "x.png").is_file()


@pytest.mark.parametrize("size, small", [("default", True), ("quick", True), ("full", False), (None, False)])
def test_study_section_without_plans_runs_the_studys_quick_plan_below_full(tmp_path, size, small):
    calls = []
    sec = study_section(_fake_study(calls), "A study", lambda run: ("", run.plan), str(PAPER), False, tmp_path, size)
    assert calls == [(small, None)] and sec.summary is None


def test_study_section_of_the_paper_particles_says_why_it_did_not_run(tmp_path):
    scene = tmp_path / "ab.toml"
    text = PAPER.read_text()
    scene.write_text(text[:text.index("[particles.C]")])
    calls = []
    sec = study_section(_fake_study(calls), "Three particles", lambda run: ("", None), str(scene), True,
                        tmp_path / "out", "quick", plans=QuickFull(full=1, quick=0), paper_particles=True)
    assert calls == [] and not (tmp_path / "out").exists()
    assert sec.title == "Three particles" and "Not run" in sec.html and sec.summary == {"skipped": "no particle C"}
