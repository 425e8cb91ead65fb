"""Sample sizes and search settings of a calibration (:class:`FitSettings`), full and quick."""
from __future__ import annotations

from dataclasses import dataclass, field

from ... import stats
from ...errors import InputError
from ..plans import QuickFull
from .parameters import FIT_PARAMETERS
from .targets import check_height_reference

__all__ = ["FitSettings", "QUICK", "SETTINGS", "VALIDATION_SEED_OFFSET", "BOOTSTRAP_SEED_OFFSET"]

#: The validation samples of the sandwich σ start at seed ``settings.seed + VALIDATION_SEED_OFFSET``
#: (a prime far from the seed replicates' ``seed + 7919 k``): particles independent of the fit's.
VALIDATION_SEED_OFFSET = 104729
#: the bootstrap's synthetic tables start at seed ``settings.seed + BOOTSTRAP_SEED_OFFSET`` and its
#: k-th refit simulates at ``settings.seed + BOOTSTRAP_SEED_OFFSET + 7907 (k + 1)``: particles
#: independent of the fit's, the validation's and the seed replicates' (another prime)
BOOTSTRAP_SEED_OFFSET = 224737


@dataclass(frozen=True)
class FitSettings:
    """Sample sizes and search settings of a calibration (defaults: the full paper fit)."""
    n_samples: int = 40
    seed: int = 1000
    grid_e: tuple[float, ...] = (0.1, 0.3, 0.5, 0.65, 0.8, 0.9, 0.97)
    grid_mu: tuple[float, ...] = (0.03, 0.06, 0.1, 0.17, 0.3, 0.5)
    grid_density: tuple[float, ...] = (30.0, 100.0, 300.0, 1000.0, 3000.0, 10000.0)
    #: the grid's relative spreads of e (used only when ``spread`` is fitted)
    grid_spread: tuple[float, ...] = (0.0, 0.1, 0.2, 0.35)
    max_evals: int = 120
    n_starts: int = 1
    restart: bool = False
    n_replicates: int = 2
    #: validation samples of the sandwich σ (0: as many as ``n_samples``)
    n_validation: int = 0
    #: parametric-bootstrap refits (0: off, no cost): ``n_bootstrap`` synthetic tables of the
    #: fitted model, each refitted from the fitted point (docs/calibrate_uncertainty.md)
    n_bootstrap: int = 0
    #: refine the Nelder-Mead point on a response surface (surface.py): a quadratic of the
    #: target means over a full factorial design of ``surface_levels`` per axis (0: 5 for one or
    #: two fitted parameters, 3 for more) and half-width ``surface_width`` curvature σ (clipped
    #: to [1/4, 2] Jacobian steps); False: the Nelder-Mead point and central differences
    surface: bool = True
    surface_levels: int = 0
    surface_width: float = 3.0
    #: central-difference steps of e, μ, log10 τ and spread (:data:`FIT_PARAMETERS` order)
    jacobian_step: tuple[float, ...] = (0.03, 0.02, 0.1, 0.05)
    resolution: stats.Resolution = field(default_factory=stats.Resolution)
    #: what counts as a bounce (:data:`bullet_salt.stats.DEFINITIONS`) and which quantity a
    #: height target is compared with (:data:`HEIGHT_REFERENCES`)
    definition: str = "flight"
    height_reference: str = "height"

    def __post_init__(self) -> None:
        stats.check_definition(self.definition)
        check_height_reference(self.height_reference, "FitSettings.height_reference")
        if len(self.jacobian_step) != len(FIT_PARAMETERS):
            raise InputError(f"FitSettings.jacobian_step needs {len(FIT_PARAMETERS)} steps "
                             f"({', '.join(FIT_PARAMETERS)}), got {len(self.jacobian_step)}")
        if self.n_bootstrap < 0 or self.n_bootstrap == 1:
            raise InputError(f"FitSettings.n_bootstrap must be 0 (off) or >= 2 (a std needs two refits), "
                             f"got {self.n_bootstrap}")


QUICK = FitSettings(n_samples=8, grid_e=(0.3, 0.7, 0.9), grid_mu=(0.05, 0.15), grid_density=(300.0, 3000.0),
                    max_evals=30, n_starts=1, n_replicates=0)
#: --quick and the full fit
SETTINGS = QuickFull(full=FitSettings(), quick=QUICK)
