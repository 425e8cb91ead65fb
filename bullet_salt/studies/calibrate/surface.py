"""The response surface: the simulated target means regressed on a quadratic in the parameters
over a local design, so that the fit minimises a smooth χ² (docs/calibrate_uncertainty.md).

Why. A chaotic particle's samples decorrelate between neighbouring parameter values (common
random numbers do not survive a few hundred bounces), so the χ² of one evaluation per point is
rugged: it jumps by ~5-10 between e and e + 0.0025 on issue 26's camera particle, far more than
its rise over one σ. Nelder-Mead then stops in a dip several σ from the minimum, and two-point
central differences are as noisy as the χ². Regressing the means of K design points averages the
Monte Carlo noise: the surface's mean at u has the MC variance lev(u) Σ/n_samples, lev(u) =
x(u)ᵀ(XᵀX)⁻¹x(u) the leverage of a quadratic design (x the quadratic features of u).

Coordinates: u = (θ − centre)/width ∈ [−1, 1]^n (n fitted parameters).
"""
from __future__ import annotations

import itertools
from typing import Any

import numpy as np
from scipy.optimize import minimize

__all__ = ["design", "quadratic_features", "fit_surface", "surface_mean", "surface_jacobian", "leverage",
           "minimise_surface"]

#: design points whose means sit further than this from the surface (rms over targets) are
#: dropped once and the surface refitted: a periodic window inside a chaotic range gives means
#: far off any smooth surface. In units of max(MC error of a mean, median rms of all points):
#: the fine structure of the mean response itself is several MC errors (docs/calibrate_uncertainty.md)
OUTLIER_RMS = 4.0


def design(n: int, levels: int) -> np.ndarray:
    """Full factorial design in [−1, 1]^n with ``levels`` equally spaced levels per axis (>= 3)."""
    axis = np.linspace(-1.0, 1.0, levels)
    return np.array(list(itertools.product(axis, repeat=n)), dtype=float)


def quadratic_features(u: np.ndarray) -> np.ndarray:
    """[1, u_i, u_i u_j (i <= j)] of each row of ``u`` (k, n) -> (k, 1 + n + n(n+1)/2)."""
    u = np.atleast_2d(u)
    cols = [np.ones(len(u))] + [u[:, i] for i in range(u.shape[1])]
    cols += [u[:, i] * u[:, j] for i in range(u.shape[1]) for j in range(i, u.shape[1])]
    return np.column_stack(cols)


def fit_surface(u: np.ndarray, means: np.ndarray, mc_sd: np.ndarray) -> dict[str, Any]:
    """Least-squares quadratic of every target's mean over the design ``u`` (k, n).

    ``means`` (k, p): the simulated mean of each target at each design point (NaN: not
    computable there, that point is left out for that target); ``mc_sd`` (p,): the MC error of one
    mean (s/√n_samples), for the one round of outlier rejection (:data:`OUTLIER_RMS`).

    Returns
    -------
    dict
        ``coef`` (n_features, p), ``xtx_inv`` (n_features, n_features) of the points kept,
        ``kept`` (k,) bool, ``n_dropped``, ``residuals`` (kept points, p: mean − surface; NaN
        where a mean was not computable) and ``dof_residual`` (kept points − n_features).
    """
    x = quadratic_features(u)
    kept = np.all(np.isfinite(means), axis=1)
    for _ in range(2):
        coef = np.linalg.lstsq(x[kept], means[kept], rcond=None)[0]
        resid = (means - x @ coef) / np.maximum(mc_sd, 1e-300)
        rms = np.sqrt(np.nanmean(resid ** 2, axis=1))
        bad = kept & (rms > OUTLIER_RMS * max(1.0, float(np.median(rms[kept]))))
        if not bad.any() or kept.sum() - bad.sum() < x.shape[1] + 2:
            break
        kept &= ~bad
    coef = np.linalg.lstsq(x[kept], means[kept], rcond=None)[0]
    return {"coef": coef, "xtx_inv": np.linalg.pinv(x[kept].T @ x[kept]), "kept": kept,
            "n_dropped": int((~kept).sum()), "residuals": means[kept] - x[kept] @ coef,
            "dof_residual": int(kept.sum()) - x.shape[1]}


def surface_mean(surf: dict[str, Any], u: np.ndarray) -> np.ndarray:
    """Every target's surface mean at ``u`` (n,) -> (p,)."""
    return (quadratic_features(u) @ surf["coef"])[0]


def surface_jacobian(surf: dict[str, Any], u: np.ndarray) -> np.ndarray:
    """d mean / du at ``u`` (n,) -> (p, n), by the exact derivative of the quadratic."""
    n, h = len(u), 1e-6
    out = np.empty((surf["coef"].shape[1], n))
    for i in range(n):   # the features are quadratic: a central difference is exact up to round-off
        up, um = u.copy(), u.copy()
        up[i] += h
        um[i] -= h
        out[:, i] = (surface_mean(surf, up) - surface_mean(surf, um)) / (2 * h)
    return out


def leverage(surf: dict[str, Any], u: np.ndarray) -> float:
    """x(u)ᵀ (XᵀX)⁻¹ x(u): the surface mean's MC variance at u in units of one point's (Σ/n)."""
    x = quadratic_features(u)[0]
    return float(x @ surf["xtx_inv"] @ x)


def minimise_surface(surf: dict[str, Any], target: np.ndarray, whiten: np.ndarray, fitm: np.ndarray,
                     starts: list[np.ndarray], box: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """u in ``box`` (lo, hi arrays within [−1, 1]) minimising |W (surface mean − target)|² over
    the fitted targets (``fitm``), from each of ``starts`` (L-BFGS-B); the best end point."""
    def chi2(u: np.ndarray) -> float:
        r = whiten @ (surface_mean(surf, u)[fitm] - target[fitm])
        return float(r @ r)

    lo, hi = box
    best = None
    for s in starts:
        res = minimize(chi2, np.clip(s, lo, hi), method="L-BFGS-B", bounds=list(zip(lo, hi)))
        if best is None or res.fun < best[1]:
            best = (np.asarray(res.x, dtype=float), float(res.fun))
    return best[0]
