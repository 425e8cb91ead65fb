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


def test_missing_mujoco_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)          # import mujoco -> ImportError
    monkeypatch.delitem(sys.modules, "bullet_salt.backends.mujoco", raising=False)
    monkeypatch.setattr(backends, "_REGISTRY", {**backends._REGISTRY,
                                                "mujoco": LazyBackend("bullet_salt.backends.mujoco", "mujoco")})
    with pytest.raises(InputError) as exc:
        simulate(still_scene(), backend="mujoco", n_bounces=1)
    msg = str(exc.value)
    assert "pip install 'bullet-salt[mujoco]'" in msg and "\n" not in msg
