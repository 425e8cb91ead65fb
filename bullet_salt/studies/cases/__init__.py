"""Hard-case suite: named scenes, each with the physics checks it must pass, for every backend
(the exact reference, PyBullet, MuJoCo).

The cases live in ``models/hard_cases.toml`` (bundled: :data:`bullet_salt.io.MODELS`) (one
``[cases.NAME]`` table each: the scene, the start, the run length, per-backend options and
tolerances, the checks; layout in docs/hard_cases.md). :func:`load_cases` reads and validates
the file, :func:`run_case` runs one case on one backend and :func:`evaluate` applies its
checks. Every check returns a measured number and the limit it was held to, so a report can
print what each backend achieved.

Checks are plain functions ``check(run, tol) -> (measured, limit, detail)`` in :data:`CHECKS`;
a check fails when ``measured > limit`` or when it raises :class:`CheckFailed` (a structural
violation such as "no release row at all"). Tolerances are in the unit each check states.
SI units throughout; velocities in tolerances are in units of the plate speed amplitude Aω.

One concept per module, bottom-up (each imports only the ones before it):
:mod:`.records` (case, plan, run, check and result records), :mod:`.start` (where a case
starts), :mod:`.exact` (the mass-point model's exact answers the checks compare with),
:mod:`.probes` (the engines' still-plate probes), :mod:`.checks` (:data:`CHECKS`),
:mod:`.loader` (the case file), :mod:`.run` (:func:`run_case`), :mod:`.verdict`
(:func:`evaluate`, :func:`check_refusal`). Every public name is importable from here.
"""
from __future__ import annotations

from .checks import CHECKS
from .exact import coulomb_slide, coulomb_stop_time, normal_force_zero_phase, transport_velocity
from .loader import CASES_FILE, load_cases
from .probes import PROBES, bullet_slide, bullet_still_bounces, slide_trace
from .records import BackendPlan, CaseRun, Check, CheckFailed, CheckResult, HardCase
from .run import run_case
from .start import TWO_PI, grazing_start, initial_state
from .verdict import ENGINE_LIMIT_PARTS, REFUSAL_PARTS, REFUSAL_PARTS_BY_BACKEND, check_refusal, evaluate

__all__ = ["CASES_FILE", "CheckFailed", "BackendPlan", "HardCase", "CaseRun", "CheckResult",
           "load_cases", "grazing_start", "initial_state", "run_case", "REFUSAL_PARTS",
           "REFUSAL_PARTS_BY_BACKEND", "ENGINE_LIMIT_PARTS", "check_refusal", "evaluate",
           "normal_force_zero_phase", "coulomb_stop_time", "coulomb_slide", "slide_trace", "PROBES",
           "bullet_slide", "bullet_still_bounces", "Check", "transport_velocity", "CHECKS"]
