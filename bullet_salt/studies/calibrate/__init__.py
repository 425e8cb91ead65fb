"""Table 1 as an inverse problem: fit e, μ and τ to reported bounce statistics (``bullet-salt calibrate``).

Two uses of one machinery:

- **Paper mode.** :data:`PAPER_TARGETS` lists every number Sections 3.1-3.5 report (ranges,
  medians, ratios, Fig. 7 thresholds) with the statistic that computes it from an event table.
  Each particle's (e, μ, log10 τ) is fitted to them with the reference backend; D is fixed at
  the paper's size class (:data:`PAPER_DIAMETERS`) and ρ = 18ητ/D² is reported.
- **Camera mode.** :func:`measured_targets` turns a CSV of observed bounces (columns, any subset,
  of :data:`CSV_COLUMNS`) into quantile targets; the same fit then gives e and μ (τ from the scene).

One concept per module:

- :mod:`.targets`: :class:`Target` and the paper's numbers (:data:`PAPER_TARGETS`);
- :mod:`.parameters`: (e, μ, log10 τ) <-> scene, bounds, the τ-constrained criterion;
- :mod:`.settings`: :class:`FitSettings` (sample sizes, grid, search), full and quick;
- :mod:`.samples`: seeded reference samples and every target's statistic per sample;
- :mod:`.noise`: σ of every target, whitening, χ²;
- :mod:`.surface`: the response surface (quadratic of the target means over a local design);
- :mod:`.fitter`: grid + Nelder-Mead + response surface, the sandwich σ, checks;
- :mod:`.camera`: camera CSV in, camera table out;
- :mod:`.outputs`: Table 1 rows, files, scene rewrite with provenance;
- :mod:`.pipeline`: :func:`calibrate`, the whole run behind the command line.
"""
from __future__ import annotations

from .camera import CSV_COLUMNS, CSV_QUANTILES, MIN_MEASURED, camera_table, measured_targets, read_measured
from .fitter import (bootstrap_targets, chi2_p_value, definition_check, fit, linear_response, resolution_check, roughness_covariance,
                     sandwich_covariance, score, surface_fit)
from .noise import (chi2_of, noise_model, residual_rows, residual_vector, sample_correlation, sample_sigmas,
                    shrunk_correlation, sigmas, whitened_residuals)
from .outputs import (apply_result, fitted_particles, report_markdown, scene_text_with_particles, table1_row,
                      write_outputs, write_scene)
from .parameters import (DENSITY_BOUNDS, E_BOUNDS, FIT_PARAMETERS, MU_BOUNDS, PAPER_MATERIAL_DENSITY,
                         PARAMETERS, SPREAD_BOUNDS, TAU_SIGMA_LIMIT, density_of_tau, param_bounds, scene_params, tau_of_density,
                         with_params)
from .pipeline import calibrate
from .samples import MAX_EVENTS, evaluate, first_resolved, sample_values, simulate_samples
from .settings import BOOTSTRAP_SEED_OFFSET, QUICK, SETTINGS, VALIDATION_SEED_OFFSET, FitSettings
from .targets import (FIG7_PLATE_VELOCITY, HEIGHT_REFERENCES, KINDS, PAPER_DIAMETERS, PAPER_PHASE_WINDOW_C,
                      PAPER_TARGETS, RANGE_SIGMA_FRACTION, STATISTICS, Target, check_height_reference,
                      targets_for)

__all__ = [
    # targets
    "Target", "PAPER_TARGETS", "PAPER_DIAMETERS", "targets_for", "RANGE_SIGMA_FRACTION",
    "FIG7_PLATE_VELOCITY", "PAPER_PHASE_WINDOW_C", "HEIGHT_REFERENCES", "STATISTICS", "KINDS", "check_height_reference",
    # parameters
    "PARAMETERS", "FIT_PARAMETERS", "SPREAD_BOUNDS", "E_BOUNDS", "MU_BOUNDS", "DENSITY_BOUNDS", "PAPER_MATERIAL_DENSITY", "TAU_SIGMA_LIMIT",
    "tau_of_density", "density_of_tau", "scene_params", "with_params", "param_bounds",
    # settings and samples
    "FitSettings", "QUICK", "SETTINGS", "VALIDATION_SEED_OFFSET", "BOOTSTRAP_SEED_OFFSET", "MAX_EVENTS", "first_resolved", "sample_values", "simulate_samples",
    "evaluate",
    # noise model
    "sample_sigmas", "sigmas", "sample_correlation", "shrunk_correlation", "noise_model", "residual_vector", "whitened_residuals",
    "chi2_of", "residual_rows",
    # fitter
    "fit", "surface_fit", "bootstrap_targets", "chi2_p_value", "roughness_covariance", "linear_response", "sandwich_covariance", "resolution_check", "score", "definition_check",
    # camera data
    "CSV_COLUMNS", "CSV_QUANTILES", "MIN_MEASURED", "read_measured", "measured_targets", "camera_table",
    # outputs and the whole run
    "table1_row", "report_markdown", "scene_text_with_particles", "write_scene", "write_outputs",
    "apply_result", "fitted_particles", "calibrate",
]
