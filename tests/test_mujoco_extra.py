"""Without the optional extra, asking for the MuJoCo backend is one input error that names the
extra to install (runs whether or not ``mujoco`` is installed: the import is hidden and the
registry entry made lazy again)."""
from __future__ import annotations

import sys

import pytest

from bullet_salt import backends, simulate
from bullet_salt.backends import LazyBackend
from bullet_salt.errors import InputError
from conftest import still_scene


def _hide_mujoco(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "mujoco", None)          # import mujoco -> ImportError
    monkeypatch.delitem(sys.modules, "bullet_salt.backends.mujoco", raising=False)
    monkeypatch.setattr(backends, "_REGISTRY", {**backends._REGISTRY,
                                                "mujoco": LazyBackend("bullet_salt.backends.mujoco", "mujoco")})


def test_missing_mujoco_names_the_extra(monkeypatch):
    _hide_mujoco(monkeypatch)
    with pytest.raises(InputError) as exc:
        simulate(still_scene(), backend="mujoco", n_bounces=1)
    msg = str(exc.value)
    assert "pip install 'bullet-salt[mujoco]'" in msg and "\n" not in msg


def test_without_the_extra_studies_drop_mujoco_with_a_note(monkeypatch, capsys):
    """validate / reproduce, rotation and bench leave MuJoCo out (two columns: reference and
    PyBullet) and the report, summary.json and terminal say which extra adds it."""
    from bullet_salt import report
    from bullet_salt.report.study import Study
    from bullet_salt.report.summary import headline_lines
    from bullet_salt.studies import bench, rotation
    _hide_mujoco(monkeypatch)
    engines, notes = report.default_engines()
    assert engines == ("bullet",) and len(notes) == 1
    assert "mujoco" in notes[0] and "pip install 'bullet-salt[mujoco]'" in notes[0]
    r_engines, r_notes = rotation.available_engines()
    assert r_engines == ("bullet",) and "bullet-salt[mujoco]" in r_notes[0]
    assert bench.available_engines() == ("bullet",)
    assert {s.backend for s in bench.default_grid()} == {"bullet", "reference"}
    # the note reaches the terminal lines of a study
    study = Study(scene_path="x", quick=True, seed=0, workers=1, plan=report.PLANS.quick, resolution=None,
                  pilots={}, scenes={}, particles={}, sections=[], walls={}, notes=list(notes))
    assert headline_lines(study) == [f"note: {notes[0]}"]
