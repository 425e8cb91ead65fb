"""The fitted parameters and the scene: (e, μ, log10 τ) <-> :class:`~bullet_salt.params.Scene`
(τ through ρ = 18ητ/D² at fixed D), their bounds, and when τ counts as unconstrained."""
from __future__ import annotations

import math

from ...params import Scene

__all__ = ["PARAMETERS", "FIT_PARAMETERS", "SPREAD_BOUNDS", "E_BOUNDS", "MU_BOUNDS", "DENSITY_BOUNDS",
           "PAPER_MATERIAL_DENSITY", "TAU_SIGMA_LIMIT", "tau_of_density", "density_of_tau", "scene_params", "with_params",
           "param_bounds"]

#: Fitted parameter names, in order; τ is fitted as log10 τ [log10 s].
PARAMETERS = ("e", "mu", "log10_tau")
#: Every parameter a fit may free: :data:`PARAMETERS` (the default set) and ``spread``, the
#: relative per-impact scatter s of e (``Particle.restitution_spread``; off unless asked for).
FIT_PARAMETERS = PARAMETERS + ("spread",)
#: Bounds: e in [0, 1], μ >= 0, and ρ = 18ητ/D² in [10, 20000] kg/m³.
E_BOUNDS, MU_BOUNDS, DENSITY_BOUNDS = (0.02, 0.99), (0.005, 1.0), (10.0, 20000.0)
#: Bounds of the relative spread s of e (``Particle.restitution_spread`` takes [0, 1)).
SPREAD_BOUNDS = (0.0, 0.8)
#: Material density [kg/m³] kept for a paper particle whose τ the data do not constrain. The
#: paper names no material; for the 500 and 50 µm size classes we assume soda-lime glass beads
#: (2500 kg/m³, the provisional reconstruction's value). C is an agglomerate of 0.5 µm primaries
#: of unknown porosity: no material value, its fitted τ is reported as it is.
PAPER_MATERIAL_DENSITY = {"A": 2500.0, "B": 2500.0}
#: τ counts as unconstrained when σ(log10 τ) exceeds this [decades]: a density known only to a
#: factor 10^0.15 = 1.41 at 1σ (2 at 2σ) cannot tell glass from a polymer, so it is no material
#: property. Then a bound is reported (τ >= 10^(log10 τ - 2σ)) and e, μ are refitted at the
#: material density (docs/table1.md).
TAU_SIGMA_LIMIT = 0.15


def tau_of_density(scene: Scene, density: float) -> float:
    """τ = ρD²/(18η) [s] at the scene's diameter and viscosity."""
    return density * scene.particle.diameter ** 2 / (18.0 * scene.fluid.viscosity)


def density_of_tau(scene: Scene, tau: float) -> float:
    """ρ = 18ητ/D² [kg/m³] at the scene's diameter and viscosity."""
    return 18.0 * scene.fluid.viscosity * tau / scene.particle.diameter ** 2


def scene_params(scene: Scene) -> dict[str, float]:
    """(e, μ, log10 τ, spread) of a scene."""
    p = scene.particle
    return {"e": p.restitution, "mu": p.friction, "log10_tau": math.log10(scene.tau),
            "spread": p.restitution_spread}


def with_params(scene: Scene, params: dict[str, float]) -> Scene:
    """Scene with e, μ, τ (as log10_tau, via ρ at fixed D) and/or the spread of e replaced."""
    ch: dict[str, float] = {}
    if "e" in params:
        ch["particle.restitution"] = float(params["e"])
    if "mu" in params:
        ch["particle.friction"] = float(params["mu"])
    if "log10_tau" in params:
        ch["particle.density"] = density_of_tau(scene, 10.0 ** float(params["log10_tau"]))
    if "spread" in params:
        ch["particle.restitution_spread"] = float(params["spread"])
    return scene.replace(**ch)


def param_bounds(scene: Scene) -> dict[str, tuple[float, float]]:
    """Bounds of every fitted parameter (log10 τ from :data:`DENSITY_BOUNDS` at the scene's D)."""
    lt = tuple(math.log10(tau_of_density(scene, r)) for r in DENSITY_BOUNDS)
    return {"e": E_BOUNDS, "mu": MU_BOUNDS, "log10_tau": lt, "spread": SPREAD_BOUNDS}
