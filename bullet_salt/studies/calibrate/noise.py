"""The noise model: σ of every target and χ² of the whitened residuals.

A target's simulated value is the mean of its statistic over the samples, and its noise is

    σ² = s² (1 + 1/n_samples) + (step/√12)² + (RANGE_SIGMA_FRACTION · span)²   (range ends only)

with s the std of the statistic over samples (the noise of the paper's own single sample plus
our Monte Carlo error), ``step`` the last reported digit (rounding), and ``span`` the reported
range. residual = (sim − target)/σ, χ² = |W (sim − target)|² over the fitted targets, W the
whitening matrix of their covariance (correlations between targets from the same bounces
removed, :func:`noise_model`).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from .targets import Target

__all__ = ["sample_sigmas", "sigmas", "sample_correlation", "shrunk_correlation", "noise_model", "residual_vector",
           "whitened_residuals", "chi2_of", "residual_rows"]

def sample_sigmas(targets: Sequence[Target], ev: dict[str, np.ndarray]) -> np.ndarray:
    """Per-sample std of every target; a ratio gets at least the binomial √(p̂(1-p̂)/n), p̂ in [1/n, 1-1/n].

    (n = the target's bounce count), so an observed 0 is not infinitely precise.
    """
    s = np.nan_to_num(ev["std"], nan=0.0).copy()
    for j, t in enumerate(targets):
        if t.kind == "ratio":
            p = min(max(float(np.nan_to_num(ev["mean"][j])), 1.0 / t.n_bounces), 1.0 - 1.0 / t.n_bounces)
            s[j] = max(s[j], math.sqrt(p * (1 - p) / t.n_bounces))
    return s


def sigmas(targets: Sequence[Target], ev: dict[str, np.ndarray], n_samples: int) -> np.ndarray:
    """σ of every target (module docstring): sample noise of one paper sample + MC error + floors."""
    s = sample_sigmas(targets, ev)
    floor = np.array([t.floor_sigma for t in targets])
    return np.maximum(np.sqrt(s * s * (1.0 + 1.0 / n_samples) + floor * floor), 1e-300)


def sample_correlation(values: np.ndarray) -> np.ndarray:
    """Correlation of target statistics over samples (rows), unshrunk.

    NaN entries are replaced by the column mean; columns without spread are uncorrelated.
    """
    v = np.array(values, dtype=float)
    p = v.shape[1]
    for j in range(p):
        col = v[:, j]
        fin = np.isfinite(col)
        col[~fin] = col[fin].mean() if fin.any() else 0.0
    sd = v.std(axis=0)
    live = sd > 0
    r = np.eye(p)
    if live.sum() > 1 and len(v) > 2:
        r[np.ix_(live, live)] = np.corrcoef(v[:, live], rowvar=False)
    return r


def shrunk_correlation(values: np.ndarray, n_samples: int) -> np.ndarray:
    """:func:`sample_correlation` shrunk to the identity by λ = p/(p + n_samples) (p targets), so
    that the whitening matrix exists and is stable when p is not small against n_samples."""
    r = sample_correlation(values)
    lam = r.shape[0] / (r.shape[0] + n_samples)
    return (1.0 - lam) * r + lam * np.eye(r.shape[0])


def noise_model(targets: Sequence[Target], ev: dict[str, np.ndarray], n_samples: int) -> dict[str, np.ndarray]:
    """σ of every target, the whitening matrix W = L⁻¹ of the fitted targets' covariance, and
    that covariance unshrunk (what the sandwich σ of :func:`bullet_salt.studies.calibrate.fit`
    propagates).

    Covariance = S R S (1 + 1/n_samples) + diag(floor²): S the per-sample stds, R their shrunk
    correlation over samples (targets from the same bounces are correlated, e.g. median rebound
    and median mean v_x), floor the rounding / range-reading noise (independent).
    ``covariance``: the same with R the unshrunk :func:`sample_correlation`.
    """
    fitm = np.array([t.fit for t in targets])
    s = sample_sigmas(targets, ev)[fitm]
    floor = np.array([t.floor_sigma for t in targets])[fitm]
    r = shrunk_correlation(ev["values"][:, fitm], n_samples)
    cov = np.outer(s, s) * r * (1.0 + 1.0 / n_samples) + np.diag(floor * floor)
    cov += np.eye(len(s)) * 1e-30
    chol = np.linalg.cholesky(cov)
    r_raw = sample_correlation(ev["values"][:, fitm])
    cov_raw = np.outer(s, s) * r_raw * (1.0 + 1.0 / n_samples) + np.diag(floor * floor)
    return {"sigma": sigmas(targets, ev, n_samples), "whiten": np.linalg.inv(chol), "fit": fitm,
            "covariance": cov_raw}


def residual_vector(targets: Sequence[Target], ev: dict[str, np.ndarray], sig: np.ndarray) -> np.ndarray:
    """(sim − target)/σ of every target; a target the simulation cannot compute (no bounce) gives 10."""
    val = np.array([t.value for t in targets])
    r = (ev["mean"] - val) / sig
    return np.where(np.isfinite(r), r, 10.0)


def whitened_residuals(targets: Sequence[Target], ev: dict[str, np.ndarray], noise: dict[str, np.ndarray]) -> np.ndarray:
    """W (sim − target) over the fitted targets (correlations removed); χ² is its squared norm."""
    r = residual_vector(targets, ev, noise["sigma"])[noise["fit"]] * noise["sigma"][noise["fit"]]
    return noise["whiten"] @ r


def chi2_of(targets: Sequence[Target], ev: dict[str, np.ndarray], noise: dict[str, np.ndarray]) -> float:
    """χ² = |W (sim − target)|² over the fitted targets."""
    return float(np.sum(whitened_residuals(targets, ev, noise) ** 2))


def residual_rows(targets: Sequence[Target], ev: dict[str, np.ndarray], sig: np.ndarray,
                  r: np.ndarray) -> list[dict[str, Any]]:
    """One plain dict per target: reported value, simulated mean ± σ, residual, flags."""
    rows = []
    for j, t in enumerate(targets):
        rows.append({"particle": t.particle, "target": t.name, "source": t.source, "kind": t.kind,
                     "statistic": t.statistic, "n_bounces": t.n_bounces, "fitted": t.fit,
                     "paper": t.value, "simulated": float(ev["mean"][j]), "sample_std": float(ev["std"][j]),
                     "sigma": float(sig[j]), "residual": float(r[j]),
                     "off_3sigma": bool(abs(r[j]) > 3.0), "note": t.note})
    return rows
