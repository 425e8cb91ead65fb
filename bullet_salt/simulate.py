"""``simulate``: one entry point, every backend, one impact-event table.

Backends come from the registry :mod:`bullet_salt.backends` (objects with the
:class:`bullet_salt.backends.Backend` contract); ``simulate`` checks the arguments and the
backend's options, builds the initial states, runs the backend and records the run in
``DataFrame.attrs``. Every table then passes the plausibility monitor
(:mod:`bullet_salt.plausibility`), whatever the backend.
"""
from __future__ import annotations

import sys
import threading
import warnings
from typing import Any, Mapping

import numpy as np
import pandas as pd

from . import backends, plausibility
from .errors import ImplausibleResult, InputError, RefusedSetting, flag, integer, memory, number
from .events import TABLE_BYTES_PER_EVENT
from .params import Scene

__all__ = ["simulate", "random_starts", "check_starts", "DEFAULT_SKIP", "DROP_HEIGHT_RANGE",
           "START_COLUMNS", "OPTIONAL_START_COLUMNS"]

#: Events discarded per particle before recording when starting from a random state.
DEFAULT_SKIP = 100
#: Random start: height of the drop above the top of the plate stroke, uniform in this range [m].
DROP_HEIGHT_RANGE = (0.1e-3, 1.0e-3)

START_COLUMNS = ("t", "x", "y", "vx", "vy")
#: kept when present: ``spin`` [rad/s, clockwise positive] for the rotating sphere and grains,
#: ``angle`` [rad, clockwise positive] for grains that are not spheres (docs/grains.md)
OPTIONAL_START_COLUMNS = ("spin", "angle")


def random_starts(scene: Scene, n_particles: int, seed: int) -> pd.DataFrame:
    """Seeded random initial states, one row per particle (columns t, x, y, vx, vy).

    Particle i draws from ``SeedSequence(seed, spawn_key=(i,))``, so its start does not depend on
    the batch size: the plate phase at release is uniform over one period (t in [0, 1/f)),
    the particle is dropped from rest at x = 0 from a height uniform in
    ``DROP_HEIGHT_RANGE`` above the top of the plate stroke (y = ay + drop). A grain that is not
    a sphere also draws its orientation, uniform in [0, 2π) (column ``angle``; y is then its
    lowest point's height).
    """
    rows = []
    grain = not scene.particle.is_sphere
    for i in range(n_particles):
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(i,)))
        u_t, u_h = rng.random(2)
        lo, hi = DROP_HEIGHT_RANGE
        rows.append((u_t * scene.plate.period, 0.0, scene.plate.ay + lo + (hi - lo) * u_h, 0.0, 0.0)
                    + ((2.0 * np.pi * rng.random(),) if grain else ()))
    return pd.DataFrame(rows, columns=list(START_COLUMNS) + (["angle"] if grain else []))


def check_starts(scene: Scene, initial_state: Any, n_particles: int | None) -> pd.DataFrame:
    """Normalise a user's initial state (mapping or DataFrame with t, x, y, vx, vy, optional spin).

    Each particle must start on or above the plate surface at its start time.
    """
    if isinstance(initial_state, pd.DataFrame):
        df = initial_state.copy()
    elif isinstance(initial_state, Mapping):
        df = pd.DataFrame({k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in initial_state.items()})
    else:
        raise InputError("initial_state must be a mapping or DataFrame with columns t, x, y, vx, vy")
    missing = [c for c in START_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(f"initial_state lacks {missing} (needs t, x, y, vx, vy per particle)")
    extra = [c for c in OPTIONAL_START_COLUMNS if c in df.columns]
    if "angle" in extra and scene.particle.is_sphere:
        raise InputError("initial_state column 'angle' applies to grains that are not spheres "
                         "(Particle.shape; a sphere's orientation carries no physics)")
    df = df[list(START_COLUMNS) + extra].astype(float).reset_index(drop=True)
    if n_particles is not None and n_particles != 1 and len(df) != n_particles:
        raise InputError(f"initial_state has {len(df)} rows but n_particles = {n_particles}")
    if not np.isfinite(df.to_numpy()).all():
        raise InputError("initial_state has NaN or infinite values")
    p = scene.plate
    ys = p.ay * np.sin(p.omega * df["t"].to_numpy() + p.phase)
    below = df["y"].to_numpy() < ys - 1e-12 * max(p.ay, 1e-6)
    if below.any():
        i = int(np.flatnonzero(below)[0])
        raise InputError(f"initial_state row {i}: y = {df['y'][i]!r} m is below the plate surface "
                         f"{ys[i]!r} m at t = {df['t'][i]!r} s")
    return df


def check_table_memory(n_events: int, what: str) -> None:
    """Refuse (:class:`InputError`) a table of ``n_events`` rows that cannot fit in the
    available memory at :data:`TABLE_BYTES_PER_EVENT`; ``what`` names the request."""
    memory(f"{what}: an event table of {n_events:.3g} rows", n_events * TABLE_BYTES_PER_EVENT,
           "record fewer events, stop at a t_end, or stream the statistics (bullet_salt.run_statistics)")


def _scatter_backends(capability: str = "restitution_scatter") -> list[str]:
    """Registered backends (loadable here) that have ``capability`` (default: they model the
    restitution scatter)."""
    out = []
    for name in backends.names():
        try:
            if getattr(backends.get(name).capabilities, capability):
                out.append(name)
        except InputError:           # its optional extra is missing
            pass
    return out


def check_bed_run(scene: Scene, engine: Any, backend: str, n_particles: int, initial_state: Any) -> None:
    """Refuse a bed (``Scene.bed``) before the run where it cannot run: on a backend without
    ``Capabilities.beds`` (the exact reference: one mass point, no grain-grain contacts;
    :class:`RefusedSetting` naming the engines that run beds), with several particles (one
    bed is one world; independent beds are seeds) or a given initial state (the packing is
    drawn from the seed and settled)."""
    if not engine.capabilities.beds:
        raise RefusedSetting(f"backend {backend!r} cannot run a bed of grains (Scene.bed: grain-grain "
                             f"contacts); use an engine that has them ("
                             f"{', '.join(_scatter_backends('beds')) or 'none registered'}), or "
                             f"Scene.bed = None for the single particle")
    if n_particles != 1:
        raise InputError(f"a bed is one world of grains: n_particles must be 1, got {n_particles} "
                         f"(run independent beds as seeds)")
    if initial_state is not None:
        raise InputError("a bed's grains start from a packing drawn from the seed and settled: "
                         "initial_state must be None")


def prepare_run(scene: Scene, backend: str, n_bounces: int | None, t_end: float | None,
                n_particles: int, seed: int, skip: int | None, initial_state: Any,
                backend_options: Mapping[str, Any]):
    """Check the arguments shared by :func:`simulate` and :func:`bullet_salt.run_statistics`.

    Returns (engine, options, starts, n_bounces, t_end, skip): the backend object, its
    checked options (with ``seed`` for a backend that models the restitution scatter), the
    start states (random or given), the event cap (None: none), t_end [s] or None, and the
    events skipped per particle. A scene with a restitution spread on a backend that does not
    model it is refused (:class:`bullet_salt.errors.RefusedSetting`).
    """
    if not isinstance(scene, Scene):
        raise InputError(f"scene must be a Scene, got {type(scene).__name__}")
    engine = backends.get(backend)
    if not scene.particle.is_sphere and not engine.capabilities.shapes:
        raise InputError(f"backend {backend!r} runs spheres only, not a {scene.particle.shape!r} grain "
                         f"(Particle.shape; docs/grains.md); run it in a rigid-body engine: "
                         f"{', '.join(_scatter_backends('shapes')) or 'none registered'}")
    options = engine.check_options(backend_options)
    if n_bounces is not None:
        n_bounces = integer("n_bounces", n_bounces, 1)
    if t_end is not None:
        t_end = number("t_end [s]", t_end, 0.0, lo_open=True)
    elif n_bounces is None:
        raise InputError("n_bounces=None (no event cap) needs t_end [s], the time to stop at")
    n_particles = integer("n_particles", n_particles, 1)
    seed = integer("seed", seed, 0)
    if getattr(scene, "bed", None) is not None:
        check_bed_run(scene, engine, backend, n_particles, initial_state)
    if initial_state is None:
        starts = random_starts(scene, int(n_particles), int(seed))
        skip = DEFAULT_SKIP if skip is None else skip
    else:
        starts = check_starts(scene, initial_state, int(n_particles))
        skip = 0 if skip is None else skip
    skip = integer("skip", skip, 0)
    if engine.capabilities.restitution_scatter or getattr(scene, "bed", None) is not None:
        options["seed"] = int(seed)          # keys the per-impact scatter of e, draws a bed's packing
    if not engine.capabilities.restitution_scatter and scene.particle.restitution_spread > 0.0:
        raise RefusedSetting(f"backend {backend!r} does not model Particle.restitution_spread (the "
                             f"per-impact scatter of e): it would run the constant e; use restitution_spread "
                             f"= 0 or a backend that has it ("
                             f"{', '.join(_scatter_backends()) or 'none registered'})")
    return engine, options, starts, n_bounces, t_end, skip


class progress_bar:
    """A progress bar (tqdm, on stderr, shown once a run has taken 1 s) that several threads
    may advance; a no-op when not ``enabled``. ``total`` in ``unit`` (simulated "s" or
    "events")."""

    def __init__(self, total: float, unit: str, enabled: bool):
        self.enabled = bool(enabled)
        self._lock = threading.Lock()
        if self.enabled:
            # lazy: tqdm costs a third of `import bullet_salt` (docs/architecture.md, Imports)
            from tqdm import tqdm
            self._bar = tqdm(total=total, unit=unit, delay=1.0, leave=False, dynamic_ncols=True,
                             file=sys.stderr, desc="simulating")

    def update(self, amount: float) -> None:
        if self.enabled:
            with self._lock:
                self._bar.update(amount)

    def close(self) -> None:
        if self.enabled:
            self._bar.close()


def simulate(scene: Scene, backend: str = "reference", n_bounces: int | None = 200,
             t_end: float | None = None, n_particles: int = 1, seed: int = 0,
             skip: int | None = None, initial_state: Any = None, strict: bool = False,
             progress: bool = False, **backend_options: Any) -> pd.DataFrame:
    """Simulate ``n_particles`` independent particles and return their impact-event table.

    Every table is checked by the plausibility monitor (:mod:`bullet_salt.plausibility`):
    ``attrs["plausibility"]`` maps each check name to its count of violations (zeros
    included). Backends allocate their rows as they come, so a large ``n_bounces`` costs
    nothing up front; without ``t_end`` a cap whose table cannot fit in the available memory
    is refused before the run (:func:`check_table_memory`).

    Parameters
    ----------
    scene : Scene
        The plate, particle and fluid (SI, validated on construction).
    backend : str, optional
        A registered backend (:func:`bullet_salt.backends.names`): ``"reference"`` (exact
        event-driven mass point, default), ``"bullet"``, ``"mujoco"`` (optional extra), ...
    n_bounces : int or None, optional
        Stop after this many recorded events per particle; None: no event cap (then ``t_end``
        is required).
    t_end : float, optional
        Stop at this simulated time [s] (whichever of the two limits comes first).
    n_particles : int, optional
        Independent particles (with ``initial_state``: 1, or its number of rows).
    seed : int, optional
        Seeds the random drops (:func:`random_starts`) and keys the per-impact scatter of e
        (``Particle.restitution_spread``) of backends that model it.
    skip : int, optional
        Leading events discarded per particle as transient; default ``DEFAULT_SKIP`` for random
        drops, 0 with ``initial_state``.
    initial_state : pandas.DataFrame or mapping, optional
        Exact starts, one row per particle (:data:`START_COLUMNS`, optionally
        :data:`OPTIONAL_START_COLUMNS`; checked by :func:`check_starts`).
    strict : bool, optional
        Raise :class:`~bullet_salt.errors.ImplausibleResult` naming the first violation of the
        plausibility monitor instead of returning the table.
    progress : bool, optional
        A progress bar on stderr for runs longer than a second (backends with a ``progress``
        option report as they go).
    **backend_options
        The backend's declared options (e.g. PyBullet's ``dt`` [s]), checked before the run.

    Returns
    -------
    pandas.DataFrame
        The event table (:data:`bullet_salt.events.EVENT_SCHEMA`, one row per impact or
        release, SI); ``attrs`` records the scene, backend, seed, sizes, every setting that
        changes physics, ``plausibility`` and ``reynolds``.

    Raises
    ------
    bullet_salt.errors.InputError
        A bad argument or backend option (a ``ValueError``); its subclass
        :class:`~bullet_salt.errors.RefusedSetting` when the backend refuses, before the run, a
        setting it cannot run accurately (the message names the limit and the way out).
    bullet_salt.errors.ImplausibleResult
        ``strict=True`` and the table holds a result the physics cannot produce.

    Warns
    -----
    RuntimeWarning
        Schiller-Naumann drag met a Reynolds number beyond its range (``attrs["reynolds"]``).
    """
    engine, options, starts, n_bounces, t_end, skip = prepare_run(
        scene, backend, n_bounces, t_end, n_particles, seed, skip, initial_state, backend_options)
    strict = flag("strict", strict)
    if t_end is None:
        check_table_memory(n_bounces * len(starts), f"n_bounces = {n_bounces} for {len(starts)} particle(s)")
    by_time = t_end is not None
    bar = progress_bar(sum(t_end - float(t) for t in starts["t"]) if by_time else n_bounces * len(starts),
                       "s" if by_time else "events", progress and "progress" in options)
    if bar.enabled:
        options["progress"] = lambda events, seconds: bar.update(seconds if by_time else events)
    try:
        df = engine.run(scene, starts, n_bounces, t_end, int(skip), **options)
    finally:
        bar.close()
    counts, first = plausibility.evaluate(df, scene)
    df.attrs["plausibility"] = counts
    if strict and first is not None:
        raise ImplausibleResult(f"{backend} backend: {first}")
    re = backends.reynolds_record(scene, df)
    if re["beyond_validity"]:
        warnings.warn(f"Schiller-Naumann drag used beyond its range: the run met Re = {re['max']:.3g} "
                      f"(valid to about 800); attrs['reynolds'] flags it", RuntimeWarning, stacklevel=2)
    df.attrs.update({
        "scene": scene.to_dict(),
        "backend": backend,
        "seed": int(seed),
        "n_particles": int(len(starts)),
        "n_bounces": None if n_bounces is None else int(n_bounces),
        "t_end": t_end,
        "skip": int(skip),
        "initial_state": "given" if initial_state is not None else "random",
        "reynolds": re,
    })
    return df
