"""Simulation backends: a registry of objects that share one contract.

    from bullet_salt import backends
    backends.names()              # ('reference', 'bullet', 'mujoco'): registered, not imported
    be = backends.get("bullet")   # the Backend (imports its module on first use)
    backends.register("mine", MyBackend())   # now simulate(scene, backend="mine") works

The contract is :class:`Backend` (:mod:`bullet_salt.backends.base`): ``run(scene, starts,
n_bounces, t_end, skip, **options)`` returns the impact-event table of
:mod:`bullet_salt.events`; each backend declares its options (names, defaults, checks), its
capabilities and the pip extra it needs. ``simulate``, the command line's ``--backend``
choices, the hard cases, sweeps, figures and the validation report all read this registry.

Built-in backends are registered lazily (a :class:`LazyBackend` names their module), so that
importing bullet_salt imports neither numba nor pybullet:

- ``reference``: the exact event-driven mass point (and rotating sphere), numba;
- ``bullet``: PyBullet (a core dependency);
- ``mujoco``: MuJoCo, optional extra ``bullet-salt[mujoco]``; without it (or without its
  module), asking for it is a one-line :class:`bullet_salt.errors.InputError` naming the extra.

Modules shared by the backends: :mod:`.contact` (the rigorous contact search), :mod:`.stepping`
(the fixed-step recorder that PyBullet and MuJoCo share, and the adapter contract an engine
implements to use it: docs/architecture.md, "Adding a time-stepping engine"). The engines
``bullet`` and ``mujoco`` are subpackages, one concept per module.
"""
from __future__ import annotations

from types import ModuleType

from ..errors import InputError
from .base import Backend, Capabilities, LazyBackend, ModuleBackend, Option, reynolds_record

__all__ = ["Backend", "Capabilities", "LazyBackend", "Option", "get", "names", "register",
           "reynolds_record"]

_REGISTRY: dict[str, Backend | LazyBackend] = {}


def register(name: str, backend: Backend | LazyBackend | ModuleType) -> None:
    """Register ``backend`` under ``name`` (replacing an entry of that name).

    ``backend``: a :class:`Backend` instance, a :class:`LazyBackend` (module path resolved on
    first use), or a module that defines ``run`` (wrapped in a :class:`ModuleBackend`)."""
    if not isinstance(name, str) or not name.isidentifier():
        raise InputError(f"a backend name must be an identifier, got {name!r}")
    if isinstance(backend, ModuleType):
        backend = ModuleBackend(backend, name)
    if not isinstance(backend, (Backend, LazyBackend)):
        raise TypeError(f"backend {name!r} must be a Backend, a LazyBackend or a module with run(), "
                        f"got {type(backend).__name__}")
    if isinstance(backend, Backend) and not backend.name:
        backend.name = name
    _REGISTRY[name] = backend


def get(name: str) -> Backend:
    """The backend registered as ``name``; an unknown name, or a backend whose optional extra
    is missing, is an :class:`InputError`."""
    entry = _REGISTRY.get(name)
    if entry is None:
        raise InputError(f"backend must be one of {list(_REGISTRY)}, got {name!r}")
    if isinstance(entry, LazyBackend):
        entry = entry.resolve(name)
        _REGISTRY[name] = entry
    return entry


def names() -> tuple[str, ...]:
    """Names of every registered backend, in registration order (nothing is imported)."""
    return tuple(_REGISTRY)


register("reference", LazyBackend("bullet_salt.backends.reference"))
register("bullet", LazyBackend("bullet_salt.backends.bullet"))
register("mujoco", LazyBackend("bullet_salt.backends.mujoco", extra="mujoco"))
