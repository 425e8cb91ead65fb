"""What PyBullet can run accurately: the issue-11 accuracy rule of fixed stepping with drag
(the rebound error bound against the bar, :func:`max_accurate_dt`, the refusal
:func:`check_accuracy`), the tolerances each stepping states for the plausibility monitor, and
the scene the rule judges for Schiller-Naumann drag (docs/bullet_stiff_drag.md)."""
from __future__ import annotations

import math

from ...errors import RefusedSetting
from ...params import Scene
from ...physics import SN_A, SN_B
from ..stepping import impact_error_bound

__all__ = ["DRAG_EXCESS", "EVENT_REBOUND_TOLERANCE", "accuracy_scene", "accuracy_target",
           "check_accuracy", "impact_error_bound", "max_accurate_dt", "rebound_tolerance"]

#: the drag may add at most this fraction to the drag-free bound where that alone exceeds the bar
DRAG_EXCESS = 0.1


def accuracy_target(scene: Scene, dt: float) -> float:
    """The issue-11 bar [m/s]: max(0.02, 1.5 ω dt) Aω (for a still plate Aω is replaced by the
    terminal speed g τ, the speed a stiff particle lands with)."""
    p = scene.plate
    v = p.speed_amplitude if p.speed_amplitude > 0 else scene.gravity * scene.tau
    return max(0.02, 1.5 * p.omega * dt) * v


def _accepted_error(scene: Scene, dt: float) -> float:
    """The largest rebound error bound [m/s] the rule accepts at ``dt``: the bar, or the
    drag-free bound plus ``DRAG_EXCESS`` where that is larger."""
    free = scene.replace(drag=False) if scene.drag else scene
    return max(accuracy_target(scene, dt), (1.0 + DRAG_EXCESS) * impact_error_bound(free, dt))


def _accurate(scene: Scene, dt: float) -> bool:
    return impact_error_bound(scene, dt) <= _accepted_error(scene, dt)


def rebound_tolerance(scene: Scene, dt: float) -> float:
    """The rebound tolerance [m/s] fixed stepping states for the plausibility monitor: twice
    :func:`impact_error_bound` (headroom over a bound the map's maxima stay below), capped at
    twice what the refusal rule accepts, so a run forced past the rule (``refuse_inaccurate=False``
    or the "force" coupling) is not excused by its own large bound."""
    return 2.0 * min(impact_error_bound(scene, dt), _accepted_error(scene, dt))


def max_accurate_dt(scene: Scene) -> float:
    """Largest time step [s] at which fixed stepping (exact drag coupling) is accurate for
    ``scene``: its rebound error bound :func:`impact_error_bound` is within the bar
    :func:`accuracy_target`, or the drag adds at most ``DRAG_EXCESS`` (10 %) to the drag-free
    bound at that dt (the first-order error the backend has always had without drag); capped at
    1/20 of the plate period. Without drag: 1/20 of the period. ``run`` refuses a larger dt
    (:func:`check_accuracy`); ``stepping="event"`` has no such limit.

    Measured (scripts/dt_tau_map.py, docs/bullet_stiff_drag.md): the map's maximum error stays
    below the bound, and every accepted setting meets the bar.
    """
    hi = 0.05 * scene.plate.period
    if _accurate(scene, hi):
        return hi
    lo = hi
    while not _accurate(scene, lo):
        lo *= 0.5
        if lo < 1e-300:
            return 0.0
    for _ in range(60):                 # bisection in log dt: the accepted set is an interval
        mid = math.sqrt(lo * hi)
        if _accurate(scene, mid):
            lo = mid
        else:
            hi = mid
    return lo


def check_accuracy(scene: Scene, dt: float) -> None:
    """Raise :class:`bullet_salt.errors.RefusedSetting` (an InputError: exit code 2) if fixed
    stepping at ``dt`` [s] is beyond :func:`max_accurate_dt`; the message names dt, τ, dt/τ,
    the largest accurate dt and the alternatives."""
    dt_max = max_accurate_dt(scene)
    if dt <= dt_max * (1.0 + 1e-9):
        return
    tau = scene.tau
    raise RefusedSetting(
        f"dt = {dt:.3g} s is too large for fixed stepping with this particle's drag: tau = {tau:.3g} s, "
        f"dt/tau = {dt / tau:.3g}; the largest accurate dt for this scene is {dt_max:.3g} s "
        f"(single-impact error bound within max(0.02, 1.5 omega dt) A omega, docs/bullet_stiff_drag.md). "
        f"Use dt <= {dt_max:.3g} s or stepping=\"event\"")


#: stated rebound tolerance of event stepping [Aω]: 1e5 × its measured single-impact maximum
#: (1e-11 Aω, docs/bullet.md); its impacts are solved at the exact instant
EVENT_REBOUND_TOLERANCE = 1e-6


def accuracy_scene(scene: Scene) -> Scene:
    """The scene :func:`check_accuracy` judges: ``scene`` itself for Stokes drag; for
    Schiller-Naumann drag the Stokes scene whose rate is the linearised drag rate
    k (1 + 1.687 · 0.15 Re^0.687) at twice the plate's peak speed (the drag's stiffness, d(drag)/dv)."""
    if not (scene.drag and scene.fluid.nonlinear):
        return scene
    p = scene.plate
    re = scene.reynolds(2.0 * p.omega * math.hypot(p.ax, p.ay))
    f = 1.0 + (1.0 + SN_B) * SN_A * re ** SN_B
    return scene.replace(**{"fluid.viscosity": scene.fluid.viscosity * f, "fluid.drag_law": "stokes"})
