"""Running one hard case on one backend: the case's start and plan through
:func:`bullet_salt.simulate`, timed; an expected refusal caught and kept as the result.
"""
from __future__ import annotations

import time

from ...errors import InputError, RefusedSetting
from ...simulate import simulate
from .records import CaseRun, HardCase
from .start import initial_state

__all__ = ["run_case"]


def run_case(case: HardCase, backend: str) -> CaseRun:
    """Run ``case`` on ``backend`` with its plan.

    A plan with ``expect_refusal`` catches the backend's :class:`RefusedSetting` and returns
    its message as ``refusal`` (no table); any other plan lets it propagate.

    Parameters
    ----------
    case : HardCase
        The case (:func:`bullet_salt.studies.cases.load_cases`).
    backend : str
        A registered backend with a plan in the case.

    Returns
    -------
    CaseRun
        The table (None if refused), the wall time [s] of the run and the refusal message.

    Raises
    ------
    InputError
        If the case has no plan for the backend or it is disabled.
    RefusedSetting
        If the backend refuses a setting the plan does not expect it to refuse.
    """
    if backend not in case.plans:
        raise InputError(f"case {case.name}: no plan for backend {backend!r} "
                         f"(plans: {', '.join(case.plans)})")
    plan = case.plans[backend]
    if not plan.enabled:
        raise InputError(f"case {case.name}: backend {backend} disabled ({plan.reason})")
    state, seed = initial_state(case)
    t0 = time.perf_counter()
    try:
        df = simulate(case.scene, backend=backend, n_bounces=plan.n_bounces, t_end=plan.t_end,
                      seed=seed, skip=plan.skip, initial_state=state, **plan.options)
    except RefusedSetting as exc:
        if not plan.expect_refusal:
            raise
        return CaseRun(case, backend, None, time.perf_counter() - t0, refusal=str(exc))
    return CaseRun(case, backend, df, time.perf_counter() - t0)
