"""What MuJoCo can run accurately: the refusals before a run (:func:`check_setting`: the drag
step's k dt, the cone the friction correction needs, the viscosity coupling with rotation) and
the rebound tolerance it states for the plausibility monitor (:func:`rebound_tolerance`)."""
from __future__ import annotations

import math

from ... import errors
from ...errors import RefusedSetting
from ...params import Scene, max_restitution
from ...physics import rotation_rates
from ..stepping import impact_error_bound
from .settings import DRAG_COUPLINGS, MujocoSettings

__all__ = ["check_setting", "rebound_tolerance"]


def check_setting(scene: Scene, dt: float, drag_coupling: str, settings: MujocoSettings,
                  friction_correction: bool = False, inertia_factor: float = math.inf,
                  impacts: bool = True) -> None:
    """Refuse, before any run, settings this backend cannot handle accurately
    (:class:`bullet_salt.errors.RefusedSetting`, an InputError: exit code 2).

    ``inertia_factor``: c of the rotating sphere (inf: mass point); ``impacts=False`` for a pure
    flight (the exact coupling's flight is exact for any dt/τ)."""
    if friction_correction and settings.cone != "elliptic":
        raise RefusedSetting("friction_correction=True corrects the elliptic cone's friction rows: it "
                             "needs MujocoSettings(cone='elliptic'); use friction_correction=False to "
                             "see the pyramidal cone uncorrected")
    errors.choice("drag_coupling", drag_coupling, DRAG_COUPLINGS)
    rotating = math.isfinite(inertia_factor)
    if drag_coupling == "viscosity" and scene.drag and rotating:
        raise RefusedSetting(
            "drag_coupling='viscosity' with rotation=True: MuJoCo's inertia-box fluid model "
            "takes the drag diameter from the inertia (I = c m r² gives a box of side "
            "D·sqrt(1.5 c), 0.775 D for a solid sphere: 0.775× the Stokes drag); use "
            "drag_coupling='exact'")
    if scene.drag and (impacts or drag_coupling == "viscosity"):
        k = scene.kdrag
        kr = rotation_rates(scene, inertia_factor)[1] if rotating else 0.0
        rate = max(k, kr)
        lim = settings.max_kdt
        if rate * dt > lim:
            which = (f"τ = {scene.tau:.4g} s" if rate == k else
                     f"rotational τ_r = {1.0 / kr:.4g} s, τ = {scene.tau:.4g} s")
            why = ("MuJoCo's contact step cancels the drag over the whole step (a rebound error "
                   "of about k dt of the impact speeds)")
            if drag_coupling == "viscosity":
                why += "; drag_coupling='viscosity' also integrates the flight explicitly (velocity error up to k dt/2)"
            raise RefusedSetting(
                f"dt = {dt!r} s is more than {lim!r} of the drag time ({which}): {why}; the "
                f"single-impact targets hold up to k dt = {lim!r}; use dt <= {lim / rate:.4g} s, "
                f"or the reference backend")


def rebound_tolerance(scene: Scene, dt: float, settings: MujocoSettings) -> float:
    """The rebound tolerance [m/s] this backend states for the plausibility monitor: twice the
    fixed-step bound :func:`~bullet_salt.backends.stepping.impact_error_bound` (the contact is
    solved once per step on the staggered state, as in PyBullet), plus the drag the contact
    step cancels, (1 + e) k dt (≤ ``max_kdt``, refused beyond) of the larger of Aω and the
    terminal speed g τ."""
    k = scene.kdrag
    scale = max(scene.plate.speed_amplitude, scene.gravity * scene.tau if k > 0 else 0.0)
    return (2.0 * impact_error_bound(scene, dt)
            + (1.0 + max_restitution(scene)) * min(k * dt, settings.max_kdt) * scale)
