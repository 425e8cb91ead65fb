"""One validation study (:func:`run_study`) and its record (:class:`Study`).

For every particle of a scene file:

1. a short *pilot* reference run measures the share of events that are resolved bounces and
   the mean time per event, so that each *sample* (one particle from a random drop, after
   ``skip`` transient events) holds about ``target_bounces`` resolved bounces;
2. each engine (a registered backend compared with the exact reference; PyBullet by default):
   ``engine_particles`` samples in one batched run per particle kind;
3. the reference: ``ref_groups x engine_particles`` samples of the same length, i.e.
   ``ref_groups`` disjoint groups shaped exactly like an engine's batch (the KS noise floor);
4. (validate only) the single-impact fidelity grid of each engine
   (:mod:`bullet_salt.studies.fidelity`), and optional sections from providers
   (:data:`bullet_salt.report.sections.SECTION_PROVIDERS`).

Independent runs go to a process pool (``workers``).
"""
from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

from ..params import Scene, load_scene, scene_particles
from ..progress import Progress
from ..simulate import simulate
from ..studies.plans import check_size
from ..stats import Resolution, check_definition
from .compare import ks_table, reported_by_definition, reported_numbers
from .plan import PLANS, RunPlan
from .providers import section_providers
from .record import REFERENCE, ParticleResults, Pilot, Study  # noqa: F401 (public here too)
from .tasks import (FidelityTask, RecurrenceTask, SectionTask, SimulationTask, TaskPool,
                    events_per_sample, log, release_memory, task_cost)

__all__ = ["run_study", "load_particles", "Study"]

def load_particles(scene_path: str | Path) -> dict[str, Scene]:
    """Every particle's Scene of a scene file (raises InputError naming the file if it is bad)."""
    return {name: load_scene(scene_path, name) for name in scene_particles(scene_path)}


def run_study(scene_path: str | Path, quick: bool = False, workers: int = 2, seed: int = 0,
              fidelity: bool = True, sections: bool = True, out_dir: str | Path | None = None,
              res: Resolution = Resolution(), plan: RunPlan | None = None,
              definition: str = "flight", size: str | None = None, progress: Progress | None = None) -> Study:
    """Pilot, engines, reference, fidelity and optional sections for every particle of a scene.

    ``size``: the plan size (``studies.plans.SIZES``: ``quick``, ``default``, ``full``; None:
    ``quick`` if ``quick`` else ``full``); ``plan`` (default :data:`PLANS` ``.size(size)``)
    overrides the sample sizes, and the optional sections run at ``size``. ``progress``: a
    :class:`bullet_salt.progress.Progress` advanced by each task's estimated cost (its total
    is extended here). Seeds: pilot ``seed + 2``, reference ``seed``, engines ``seed + 1``, the
    long recurrence run ``seed + 3`` (independent drops). Every statistic uses the bounce
    ``definition`` (:data:`bullet_salt.stats.DEFINITIONS`; the command line's default is
    ``stats.PAPER_DEFINITION``); the reference is also summarised under the other one
    (``Study.reported_by_definition``). The pool's workers start at once (importing the
    engines) and get the optional sections as soon as the first pilot has compiled the numba
    kernels, so they work while this process sizes the other samples.
    """
    check_definition(definition)
    t0 = time.perf_counter()
    size = check_size(size) if size is not None else ("quick" if quick else "full")
    quick = size == "quick"
    plan = plan or PLANS.size(size)
    scenes = load_particles(scene_path)
    walls: dict[str, Any] = {}
    say = progress.message if progress is not None else (lambda m: log(m, t0))
    with TaskPool(workers, progress) as pool:
        pool.warm_up()          # the workers import the engines while the first pilot compiles the kernels
        # the longest tasks first: the optional sections (the rotation study runs the reference
        # and every engine in one task), submitted once the first pilot has compiled the numba
        # kernels (so that the workers load them from the cache instead of compiling them
        # again), then the engines' samples
        prov = section_providers() if sections else []
        early = [(f"section {mod}", SectionTask(mod, str(scene_path), quick, str(out_dir), size)) for mod in prov]
        if progress is not None:
            progress.extend(sum(task_cost(t) for _, t in early), len(early))
        pilots = {}
        if progress is not None:
            progress.status = ("sizing the samples (pilot runs of the reference; the first run after an install "
                               "also compiles its numba kernels, up to a minute)")
            progress.show()
        for name, sc in scenes.items():
            pilot = simulate(sc, n_bounces=plan.pilot_events, n_particles=plan.pilot_particles,
                             seed=seed + 2, skip=plan.skip)
            n_ev, share, per_event = events_per_sample(pilot, res, plan.target_bounces, plan.event_margin,
                                                       definition)
            del pilot
            t_end = plan.t_end_factor * (plan.skip + n_ev) * per_event + 20 * sc.plate.period
            n_ref = int(math.ceil(n_ev * plan.ref_event_margin / plan.event_margin))
            pilots[name] = Pilot(n_ev, n_ref, share, per_event, t_end, t_end * n_ref / n_ev)
            say(f"pilot {name}: {share:.3f} of events are resolved bounces -> {n_ev} events per sample, "
                f"t_end {t_end:.3g} s")
            if early and progress is not None:
                progress.start_work()       # the first pilot's compile is not part of the tasks' rate
            for key, task in early:
                pool.submit(key, task, task_cost(task))
            early = []
        walls["pilot_s"] = time.perf_counter() - t0
        release_memory()        # the pilot tables and the compiler's scratch memory
        nb, ng = plan.engine_particles, plan.ref_groups
        tasks: list[tuple[str, Any, float]] = []
        order = sorted(scenes, key=lambda n: -pilots[n].t_end_s)
        for engine in plan.engines:
            for name in order:
                p = pilots[name]
                task = SimulationTask(scenes[name].to_dict(), engine, nb, p.n_events, plan.skip, p.t_end_s,
                                      seed + 1, res, nb, nb, plan.options(engine), plan.target_bounces, definition)
                tasks.append((f"{engine} {name}", task,
                              task_cost(task, (plan.skip + p.n_events) * p.time_per_event_s)))
        for name in order:
            p = pilots[name]
            task = SimulationTask(scenes[name].to_dict(), REFERENCE, nb * ng, p.n_events_reference, plan.skip,
                                  p.t_end_reference_s, seed, res, nb, plan.spread_samples, {},
                                  plan.target_bounces, definition, True)
            tasks.append((f"{REFERENCE} {name}", task, task_cost(task)))
        if fidelity:
            for engine in plan.engines:
                for name in order:
                    task = FidelityTask(scenes[name].to_dict(), engine, plan.options(engine), plan.fidelity)
                    tasks.append((f"fidelity {engine} {name}", task, task_cost(task)))
        for name in order:
            task = RecurrenceTask(scenes[name].to_dict(), plan.recurrence_events, seed + 3)
            tasks.append((f"recurrence {name}", task, task_cost(task)))
        if progress is not None:
            progress.extend(sum(c for _, _, c in tasks), len(tasks))
            if not prov:
                progress.start_work()
            progress.status = None
            progress.show()
        for key, task, cost in tasks:
            pool.submit(key, task, cost)
        t1 = time.perf_counter()
        load0 = os.getloadavg()[0]
        results = pool.collect()
    walls["tasks_s"] = time.perf_counter() - t1
    walls["task_cpu_s"] = {k: v.get("cpu_s") if isinstance(v, dict) else getattr(v, "cpu_s", None)
                           for k, v in results.items()}
    walls["load_average_1min"] = {"before_tasks": load0, "after_tasks": os.getloadavg()[0]}
    particles = {n: ParticleResults(
        backends={b: results[f"{b} {n}"] for b in (REFERENCE,) + plan.engines},
        fidelity={e: results[f"fidelity {e} {n}"] for e in plan.engines if f"fidelity {e} {n}" in results},
        recurrence_long=results[f"recurrence {n}"])
        for n in scenes}
    study = Study(scene_path=str(scene_path), quick=quick, seed=seed, workers=workers, plan=plan,
                  resolution=res, pilots=pilots, scenes=scenes, particles=particles,
                  sections=[results[f"section {m}"] for m in prov], walls=walls, definition=definition,
                  size=size)
    t2 = time.perf_counter()
    study.ks = ks_table(study)
    study.reported = reported_numbers(study)
    study.reported_by_definition = reported_by_definition(study)
    walls["compare_s"] = time.perf_counter() - t2
    return study
