"""A run's verdict: its check results (:func:`evaluate`), or, for a plan that expects a
refusal, what the refusal message must name (:func:`check_refusal`).
"""
from __future__ import annotations

import math

from .checks import CHECKS
from .records import CaseRun, CheckFailed, CheckResult

__all__ = ["REFUSAL_PARTS", "REFUSAL_PARTS_BY_BACKEND", "ENGINE_LIMIT_PARTS", "check_refusal", "evaluate"]

#: what a refusal message must name (issue 11): dt, τ, dt/τ, the largest accurate dt, the way out
REFUSAL_PARTS = ("dt = ", "tau = ", "dt/tau = ", "largest accurate dt", 'stepping="event"')
#: the same per backend (MuJoCo: dt, τ, the limit on k dt, the largest dt and the way out)
REFUSAL_PARTS_BY_BACKEND = {"bullet": REFUSAL_PARTS,
                            "mujoco": ("dt = ", "of the drag time (τ = ", "k dt = ", "use dt <= ",
                                       "or the reference backend")}


#: what an engine-limit refusal must name (backends/engine_limits.py: the value, its limit, the
#: way out); plans whose expect_refusal starts with "engine limit"
ENGINE_LIMIT_PARTS = ("cannot run this scene as given", " = ", "; use ")


def check_refusal(run: CaseRun) -> list[str]:
    """Problems with a run whose plan expects a refusal.

    Parameters
    ----------
    run : CaseRun
        A run of a plan with ``expect_refusal``.

    Returns
    -------
    list of str
        Empty if the backend refused and its message names every part it must
        (:data:`ENGINE_LIMIT_PARTS` for an engine limit, else :data:`REFUSAL_PARTS_BY_BACKEND`);
        otherwise one line per problem.
    """
    if run.refusal is None:
        return [f"expected a refusal ({run.plan.expect_refusal}) but the backend ran"]
    parts = (ENGINE_LIMIT_PARTS if run.plan.expect_refusal.startswith("engine limit")
             else REFUSAL_PARTS_BY_BACKEND.get(run.backend, ("dt = ",)))
    return [f"refusal message lacks {p!r}: {run.refusal}" for p in parts if p not in run.refusal]


def evaluate(run: CaseRun) -> list[CheckResult]:
    """Apply every check of the run's case; never raises for a failing check.

    Parameters
    ----------
    run : CaseRun
        A run (:func:`bullet_salt.studies.cases.run_case`); a refused run has no table and no
        check results (see :func:`check_refusal`).

    Returns
    -------
    list of CheckResult
        One per check of the case, in the case's order: measured, limit, pass/fail, detail (a
        :class:`CheckFailed` gives measured NaN, the tolerance as limit, and its message).
    """
    out = []
    if run.df is None:
        return out
    for name in run.case.checks:
        chk = CHECKS[name]
        tol = run.plan.tol.get(name)
        try:
            measured, limit, detail = chk.fn(run, tol)
            ok = bool(measured <= limit)
        except CheckFailed as exc:
            measured, limit, detail, ok = math.nan, math.nan if tol is None else tol, str(exc), False
        out.append(CheckResult(run.case.name, run.backend, name, ok, float(measured), float(limit),
                               chk.unit, detail))
    return out
