"""The reference as a backend: :class:`ReferenceBackend` (options, capabilities, refusals),
the registry's object :data:`BACKEND` and the module-level :func:`run`."""
from __future__ import annotations

from ... import errors
from ...errors import InputError
from ...params import Scene
from ..base import (ROTATION_OPTIONS, Backend, Capabilities, Option, check_reynolds_range,
                    inertia_of, initial_spins, refuse_departures)
from . import driver
from .parameters import params_vector

__all__ = ["SUPPORTED_DEPARTURES", "ReferenceBackend", "BACKEND", "run"]

#: optional departures from the paper's model the kernel runs (Scene.departures names), for
#: the mass point; the rotating sphere runs none of them (refused before the run)
SUPPORTED_DEPARTURES: tuple[str, ...] = ("plate.inclination", "plate.phase_x", "fluid.drag_law")


def _check_lock_velocity(v):
    if v is None:
        return None
    return errors.number("lock_velocity [m/s]", v, 0.0)


def _check_threads(v):
    return None if v is None else errors.integer("threads", v, 1)


def _check_progress(v):
    if v is not None and not callable(v):
        raise InputError(f"progress must be None or a callable (events, seconds), got {v!r}")
    return v


class ReferenceBackend(Backend):
    """The exact event-driven reference (:mod:`bullet_salt.backends.reference`): no time
    step, every event time a rigorous root, mass point or rotating sphere.

    Options: ``lock_velocity`` [m/s], rebound relative normal speed below which the rest of a
    chatter sequence is summed exactly instead of recorded impact by impact (default 1e-6 Aω,
    floor 1e-9 m/s; the run does not depend on it beyond round-off, docs/reference.md);
    ``rotation``: a rotating sphere with I = c m r², c = ``inertia_factor`` (0.4: solid sphere) instead of the mass point, adding columns ``spin_in``, ``spin_out`` [rad/s]
    (ω > 0 clockwise with x right and y up, i.e. forward rolling for v_x > 0; docs/rotation.md);
    ``initial_spin`` [rad/s]: scalar or per particle (a ``spin`` column of the starts wins).
    Not physics: ``threads``, particles run at once in threads (None: every CPU this process
    may use; each particle's rows are the same whatever the number); ``progress``, a callable
    ``(events, seconds)`` told after every chunk of a particle how many events it recorded and
    how much simulated time it advanced.
    Models ``Particle.restitution_spread`` (``Capabilities.restitution_scatter``): ``seed``, the
    run's seed, keys the stream of e_i of the particle whose id is its row label in ``starts``
    (0..n-1 from ``simulate``; a subset of a run keeps the run's ids, :mod:`bullet_salt.scatter`).
    attrs: ``solver``, ``chatter`` (sequences summed, lock impacts simulated on),
    ``ended_by``, ``final_state`` (per particle, at its last event, t_end or rest), ``forced_roots``, ``forced_transition_steps``, ``rotation``,
    ``restitution_scatter``, ``wall_time_s``, ``kernel_time_s`` (time inside the kernel,
    summed over threads).

    Rows are made in chunks of at most :data:`.driver.CHUNK_ROWS` (read at each run;
    :func:`.kernel.run_particle` returns when its buffer is full and resumes from its saved
    state), so memory grows with the rows recorded, and :meth:`run_chunks` streams them in
    O(chunk) memory.
    """
    name = "reference"
    capabilities = Capabilities(rotation=True, time_step=False, restitution_scatter=True, streams=True)
    options = (Option("lock_velocity", None, _check_lock_velocity,
                      "[m/s] rebound speed below which a chatter sequence is summed (None: 1e-6 Aω, floor 1e-9 m/s)"),
               *ROTATION_OPTIONS,
               Option("threads", None, _check_threads,
                      "particles run in parallel threads (None: every CPU; results identical)"),
               Option("progress", None, _check_progress,
                      "callable(events, seconds) told after every chunk (None: no reports)"))

    def run(self, scene: Scene, starts, n_bounces: int | None, t_end: float | None, skip: int,
            **options):
        """Run the exact reference for every start row (the contract: :class:`Backend`)."""
        collect = driver.Collector(len(starts))
        attrs = self.run_chunks(scene, starts, n_bounces, t_end, skip, collect, driver.CHUNK_ROWS,
                                **options)
        return collect.table(attrs, 0.5 * scene.particle.diameter)

    def run_chunks(self, scene: Scene, starts, n_bounces: int | None, t_end: float | None,
                   skip: int, sink, chunk_rows: int, *, lock_velocity: float | None,
                   rotation: bool, inertia_factor: float, initial_spin, threads: int | None,
                   progress, seed: int = 0) -> dict:
        """The run's rows through ``sink`` in chunks of at most ``chunk_rows`` (>= 2) rows
        (the contract: :class:`Backend`); returns the table's attrs."""
        refuse_departures(scene, "reference", SUPPORTED_DEPARTURES if not rotation else (),
                          "the rotating sphere's contact modes (rolling, sliding with spin) are "
                          "not derived with tangential gravity, a phase-shifted stroke or a "
                          "nonlinear drag",
                          "use rotation=False (the mass point runs all three), or the bullet "
                          "backend (a rotating sphere with inclination and phase_x)")
        check_reynolds_range(scene)
        c = inertia_of(rotation, inertia_factor)
        P = params_vector(scene, lock_velocity, c)
        radius = 0.5 * scene.particle.diameter
        spins = initial_spins(starts, len(starts), initial_spin, rotation)
        return driver.drive(scene, starts, n_bounces, t_end, skip, P, c, radius, spins, rotation, sink,
                            max(int(chunk_rows), 2), threads, progress, seed)


#: the registry's object (``bullet_salt.backends.get("reference")``)
BACKEND = ReferenceBackend()


def run(scene: Scene, starts, n_bounces: int | None, t_end: float | None, skip: int, seed: int = 0,
        **options):
    """:meth:`ReferenceBackend.run` with ``options`` checked (the module-level contract)."""
    return BACKEND.run(scene, starts, n_bounces, t_end, skip, seed=seed,
                       **BACKEND.check_options(options))
