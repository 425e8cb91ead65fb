"""The fit and its uncertainty (docs/calibrate_uncertainty.md).

1. A coarse grid, then Nelder-Mead from the best ``n_starts`` grid points (default 1) with the
   noise model frozen at each start (a σ that moves with the parameters would reward noisy
   regions), optionally one restart from the winner.
2. A response surface around that point (``FitSettings.surface``, :mod:`.surface`): the target
   means of a full factorial design, regressed on a quadratic; the fit is the minimum of its
   smooth χ². A chaotic model's χ² is rugged between neighbouring parameter values (its mean
   response has fine structure, and common random numbers do not survive hundreds of bounces),
   so Nelder-Mead alone stops in a dip that can lie several σ from the minimum.
3. σ: the sandwich G C Gᵀ, G = (JᵀJ)⁻¹JᵀW the fit's linear response (J of the surface),
   C the noise of (target − simulated mean) measured on validation samples the noise model
   never saw, plus the fine structure of the mean response (the surface residuals beyond MC
   noise), plus in quadrature the scatter of refits under other seed sets (``n_replicates``).
   The curvature (JᵀJ)⁻¹ is kept for comparison.
4. Optionally (``FitSettings.n_bootstrap`` = K > 0) a parametric bootstrap: K synthetic target
   sets made by the fitted model (one particle's successive bounces each, as a measured table
   is, so the bounce-to-bounce correlation is in them), each refitted from the fitted point
   with the same settings under fresh simulation seeds; σ_boot = the std of the refits.
"""
from __future__ import annotations

import itertools
import math
import time
from dataclasses import asdict, replace
from typing import Any, Callable, Sequence

import numpy as np
from scipy.optimize import minimize

from ... import stats
from ...errors import InputError
from ...params import Scene
from .noise import (chi2_of, noise_model, residual_rows, residual_vector, sample_sigmas, sigmas,
                    whitened_residuals)
from .parameters import (FIT_PARAMETERS, PARAMETERS, param_bounds, scene_params, tau_of_density,
                         with_params)
from .samples import evaluate
from .settings import BOOTSTRAP_SEED_OFFSET, VALIDATION_SEED_OFFSET, FitSettings
from .surface import design, fit_surface, leverage, minimise_surface, surface_jacobian, surface_mean
from .targets import HEIGHT_REFERENCES, Target

__all__ = ["fit", "surface_fit", "bootstrap_targets", "chi2_p_value", "roughness_covariance", "linear_response", "sandwich_covariance", "resolution_check", "score", "definition_check"]

#: the response surface's minimum is rejected (the Nelder-Mead point kept) when its χ² exceeds
#: SURFACE_REJECT_FACTOR x that of the Nelder-Mead point + SURFACE_REJECT_MARGIN (same noise model)
SURFACE_REJECT_FACTOR, SURFACE_REJECT_MARGIN = 2.0, 10.0


def fit(scene: Scene, targets: Sequence[Target], names: Sequence[str] = PARAMETERS,
        settings: FitSettings = FitSettings(), log: Callable[[str], None] = lambda s: None) -> dict[str, Any]:
    """Fit ``names`` (subset of :data:`FIT_PARAMETERS`) of ``scene`` to ``targets``; see the module docstring.

    Returns plain data: params; sigma_sandwich (validation sandwich with the roughness term, of
    which sigma_roughness), sigma_curvature ((JᵀJ)⁻¹) and sigma_seeds (refit scatter); with
    ``settings.n_bootstrap`` > 0 also sigma_bootstrap (std of the bootstrap refits) and the
    bootstrap record (refits, seeds, evaluations; absent when off); chi2
    (evaluated at the fit), dof, n_evals, the surface record, n_locked_targets (fitted targets
    without sampling spread), residual table rows, the fitted scene as dict, and timings [s].
    """
    names = list(names)
    for n in names:
        if n not in FIT_PARAMETERS:
            raise InputError(f"cannot fit {n!r} (choose from {', '.join(FIT_PARAMETERS)})")
    if not any(t.fit for t in targets):
        raise InputError("no fitted targets")
    t0 = time.perf_counter()
    bounds = param_bounds(scene)
    base = scene_params(scene)
    n_evals = 0

    def ev_at(vec: np.ndarray, seed: int | None = None) -> tuple[Scene, dict[str, np.ndarray]]:
        nonlocal n_evals
        n_evals += 1
        sc = with_params(scene, {**base, **dict(zip(names, vec))})
        return sc, evaluate(sc, targets, settings, seed)

    # 1. grid (σ evaluated at each grid point)
    axes = {"e": settings.grid_e, "mu": settings.grid_mu,
            "log10_tau": tuple(math.log10(tau_of_density(scene, r)) for r in settings.grid_density),
            "spread": settings.grid_spread}
    scored = []
    for combo in itertools.product(*(axes[n] for n in names)):
        vec = np.array(combo, dtype=float)
        _, ev = ev_at(vec)
        scored.append((chi2_of(targets, ev, noise_model(targets, ev, settings.n_samples)), len(scored), vec))
    scored.sort(key=lambda c: (c[0], c[1]))
    best = (scored[0][0], scored[0][2])
    log(f"grid: {n_evals} points, best chi2 {best[0]:.1f} at {_show(names, best[1])}")
    t_grid = time.perf_counter() - t0

    # 2. Nelder-Mead with σ frozen at the best grid point
    lo = np.array([bounds[n][0] for n in names])
    hi = np.array([bounds[n][1] for n in names])

    def refine(start: np.ndarray, seed: int | None,
               tg: Sequence[Target] = targets) -> tuple[np.ndarray, float]:
        _, ev0 = ev_at(start, seed)
        noise0 = noise_model(tg, ev0, settings.n_samples)

        def obj(vec: np.ndarray) -> float:
            if np.any(vec < lo) or np.any(vec > hi):
                return 1e12
            return chi2_of(tg, ev_at(vec, seed)[1], noise0)

        steps = [_grid_step(axes[n]) / 2 for n in names]
        simplex = np.vstack([start] + [start + np.eye(len(names))[i] * steps[i] *
                                       (1 if start[i] + steps[i] <= hi[i] else -1) for i in range(len(names))])
        res = minimize(obj, start, method="Nelder-Mead",
                       options={"initial_simplex": simplex, "maxfev": settings.max_evals,
                                "xatol": 1e-3, "fatol": 0.05})
        return np.clip(res.x, lo, hi), float(res.fun)

    # Nelder-Mead from the best n_starts grid points, then one restart from the winner (NM stalls
    # on the rugged χ² of a chaotic model); each run has its own frozen noise model, so the runs
    # are compared by χ² under one noise model, that of the best grid point.
    cand = [refine(c[2], None)[0] for c in scored[:settings.n_starts]]
    _, ev_b = ev_at(best[1])
    noise_b = noise_model(targets, ev_b, settings.n_samples)
    x = min(cand, key=lambda v: chi2_of(targets, ev_at(v)[1], noise_b)) if len(cand) > 1 else cand[0]
    if settings.restart:
        x, _ = refine(x, None)
    t_nm = time.perf_counter() - t0 - t_grid
    log(f"refined: {_show(names, x)} after {n_evals} evaluations")

    # 3. the response surface around the Nelder-Mead point (surface.py): the minimum of a
    # smooth χ², its Jacobian and the leverage of its mean; off: the Nelder-Mead point and
    # central differences there
    fitm = np.array([t.fit for t in targets])
    surf_info: dict[str, Any] = {}
    if settings.surface:
        ev_c = ev_at(x)[1]
        noise_c = noise_model(targets, ev_c, settings.n_samples)
        pre = linear_response(lambda v: ev_at(v)[1], x, names, targets, settings, noise_c, (lo, hi))
        hstep = np.array([dict(zip(FIT_PARAMETERS, settings.jacobian_step))[n] for n in names])
        width = np.clip(settings.surface_width * np.sqrt(np.clip(np.diag(pre["cov_curvature"]), 0, None)),
                        hstep / 4, 2 * hstep)
        surf_info = surface_fit(ev_at, x, width, targets, settings, (lo, hi), None)
        # guard against a gross failure of the quadratic (a locked or nearly locked regime whose
        # statistics jump): both points scored under the design centre's noise model; the
        # Nelder-Mead point is a selected dip (its χ² biased low), hence the wide margin
        chi2_nm = chi2_of(targets, ev_c, noise_c)
        chi2_sf = chi2_of(targets, ev_at(surf_info["x"])[1], noise_c)
        surf_info["rejected"] = bool(chi2_sf > SURFACE_REJECT_FACTOR * chi2_nm + SURFACE_REJECT_MARGIN)
        log(f"surface: {_show(names, surf_info['x'])} from {surf_info['n_points']} design points "
            f"({surf_info['n_dropped']} dropped), leverage {surf_info['leverage']:.3f}, chi2 {chi2_sf:.1f} "
            f"(Nelder-Mead point {chi2_nm:.1f})")
        if surf_info["rejected"]:
            log("WARNING the response surface failed here (its minimum scores far worse than the Nelder-Mead "
                "point): keeping the Nelder-Mead point; its σ is the surface's and is not to be trusted")
        else:
            x = surf_info["x"]
    sc_fit, ev = ev_at(x)
    noise = noise_model(targets, ev, settings.n_samples)
    sig = noise["sigma"]
    r = residual_vector(targets, ev, sig)
    chi2 = chi2_of(targets, ev, noise)
    with np.errstate(over="ignore"):
        chi2_diag = float(np.sum(r[noise["fit"]] ** 2))
    # targets without sampling spread: every sample on one periodic orbit (mode locking), where
    # the statistics jump between plateaus and no local σ applies (docs/calibrate_uncertainty.md)
    std = np.nan_to_num(ev["std"], nan=0.0)
    locked = fitm & (std <= 1e-9 * np.maximum(np.abs(np.nan_to_num(ev["mean"])), 1e-300))
    locked &= np.array([t.kind != "ratio" or ev["mean"][j] not in (0.0, 1.0) for j, t in enumerate(targets)])
    if settings.surface:
        whiten = surf_info["noise"]["whiten"]
        jac = whiten @ surf_info["jacobian"]
        cov = np.linalg.pinv(jac.T @ jac)
        gain = cov @ jac.T @ whiten
        mc = surf_info["leverage"] / settings.n_samples
    else:
        lin = linear_response(lambda v: ev_at(v)[1], x, names, targets, settings, noise, (lo, hi))
        cov, gain, mc = lin["cov_curvature"], lin["gain"], 1.0 / settings.n_samples
    sd_curv = np.sqrt(np.clip(np.diag(cov), 0, None))
    # sandwich σ on samples the noise model never saw (docs/calibrate_uncertainty.md)
    n_val = settings.n_validation or settings.n_samples
    ev_val = evaluate(sc_fit, targets, replace(settings, n_samples=n_val),
                      settings.seed + VALIDATION_SEED_OFFSET)
    n_evals += 1
    cov_sw = sandwich_covariance(gain, targets, ev_val, settings.n_samples, mc)
    cov_rough = np.zeros_like(cov_sw)
    if settings.surface:
        # the fine structure of the mean response: where the truth sits on it, relative to the
        # smooth surface, shifts the fit like extra target noise (surface residuals beyond MC)
        cov_rough = roughness_covariance(gain, surf_info["residuals"], surf_info["dof_residual"],
                                         targets, ev_val, settings.n_samples)
    sd_sw = np.sqrt(np.clip(np.diag(cov_sw + cov_rough), 0, None))
    p_value = chi2_p_value(chi2, targets, ev, ev_val, noise)
    if p_value <= 1.0 / (n_val + 1) + 1e-12:
        log(f"WARNING chi2 = {chi2:.1f} exceeds the chi2 of all {n_val} model samples at the fit (p = "
            f"{p_value:.3f}, the floor): the targets may be no sample of the fitted model (a missed basin "
            f"or a model that cannot reach them); try a finer --grid-* or FitSettings.n_starts")

    # 4. refits under other seeds (the surface over the same design, or Nelder-Mead)
    reps = []
    for k in range(settings.n_replicates):
        seed_k = settings.seed + 7919 * (k + 1)
        if settings.surface:
            reps.append(surface_fit(ev_at, surf_info["centre"], surf_info["width"], targets, settings, (lo, hi),
                                    seed_k, rounds=1)["x"])
        else:
            reps.append(refine(x, seed_k)[0])
    sd_seed = np.std(np.array(reps + [x]), axis=0, ddof=1) if reps else np.full(len(names), np.nan)

    # 5. parametric bootstrap (off by default): K tables of the fitted model, each refitted from
    # the fitted point as the fit itself ended (the response surface over a design of the same
    # width, or Nelder-Mead), under fresh seeds, so the refits scatter by the target noise with
    # its serial correlation, the MC error of the simulated means and the fit's nonlinearity
    boot_extra: dict[str, Any] = {}
    if settings.n_bootstrap:
        t_b, e_b = time.perf_counter(), n_evals
        sets = bootstrap_targets(sc_fit, targets, settings, settings.n_bootstrap,
                                 settings.seed + BOOTSTRAP_SEED_OFFSET, ev["mean"])
        refits = []
        for k, tk in enumerate(sets):
            seed_k = settings.seed + BOOTSTRAP_SEED_OFFSET + 7907 * (k + 1)
            if settings.surface:
                refits.append(surface_fit(ev_at, x, surf_info["width"], tk, settings, (lo, hi), seed_k)["x"])
            else:
                refits.append(refine(x, seed_k, tk)[0])
        refits_a = np.array(refits)
        sd_boot = np.std(refits_a, axis=0, ddof=1)
        n_evals += 1                                # the synthetic tables: one evaluation of K particles
        boot_extra = {"sigma_bootstrap": dict(zip(names, sd_boot.tolist())),
                      "bootstrap": {"n": settings.n_bootstrap, "refits": refits_a.tolist(),
                                    "mean": dict(zip(names, refits_a.mean(axis=0).tolist())),
                                    "table_seed": settings.seed + BOOTSTRAP_SEED_OFFSET,
                                    "n_evals": n_evals - e_b, "time_s": time.perf_counter() - t_b}}
        log(f"bootstrap: sigma {_show(names, sd_boot)} from {settings.n_bootstrap} refits "
            f"(sandwich {_show(names, sd_sw)})")
    dof = int(fitm.sum()) - len(names)
    rows = residual_rows(targets, ev, sig, r)
    surface_record = ({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in surf_info.items()
                       if k in ("centre", "width", "u", "leverage", "n_points", "n_dropped", "chi2", "rejected")}
                      if surf_info else {})
    return {
        "names": names, "params": dict(zip(names, x.tolist())),
        "sigma_curvature": dict(zip(names, sd_curv.tolist())),
        "sigma_seeds": dict(zip(names, sd_seed.tolist())),
        "sigma_sandwich": dict(zip(names, sd_sw.tolist())), "n_validation": n_val,
        "correlation_sandwich": _correlation(cov_sw + cov_rough).tolist(),
        "sigma_roughness": dict(zip(names, np.sqrt(np.clip(np.diag(cov_rough), 0, None)).tolist())),
        "replicates": [dict(zip(names, v.tolist())) for v in reps],
        "correlation": _correlation(cov).tolist(), "surface": surface_record,
        "n_locked_targets": int(locked.sum()),
        "chi2": chi2, "chi2_p_value": p_value, "chi2_uncorrelated": chi2_diag, "dof": dof, "n_fitted_targets": int(fitm.sum()), "n_evals": n_evals,
        "grid_chi2": best[0], "scene": sc_fit.to_dict(), "residuals": rows,
        "timings": {"grid_s": t_grid, "refine_s": t_nm, "total_s": time.perf_counter() - t0},
        "settings": _settings_record(settings), **boot_extra,
    }


def _settings_record(settings: FitSettings) -> dict[str, Any]:
    """The settings as plain data; ``n_bootstrap`` only when on (the records of a fit without
    bootstrap stay as they were before the option existed)."""
    rec = {**asdict(settings), "resolution": asdict(settings.resolution)}
    if not settings.n_bootstrap:
        del rec["n_bootstrap"]
    return rec


def bootstrap_targets(scene: Scene, targets: Sequence[Target], settings: FitSettings, n: int, seed: int,
                      fallback: np.ndarray) -> list[list[Target]]:
    """``n`` synthetic target sets made by ``scene``: each the statistics of one simulated particle
    (the ``n`` particles of seed ``seed``), cut to each target's number of bounces under ``settings.definition``, the
    way a measured table is one particle's successive bounces; rounded to each target's
    reported digit (``step``) when it has one. A statistic the sample cannot give (NaN) takes
    ``fallback`` (the fitted model's mean of that target).

    Returns
    -------
    list of list of Target
        ``n`` copies of ``targets`` with synthetic values.
    """
    ev = evaluate(scene, targets, replace(settings, n_samples=n), seed)
    out = []
    for row in np.asarray(ev["values"], dtype=float):
        vals = np.where(np.isfinite(row), row, fallback)
        out.append([replace(t, value=(round(float(v) / t.step) * t.step if t.step else float(v)))
                    for t, v in zip(targets, vals)])
    return out


def surface_fit(ev_at: Callable[..., tuple[Scene, dict[str, np.ndarray]]], centre: np.ndarray, width: np.ndarray,
                targets: Sequence[Target], settings: FitSettings, bounds: tuple[np.ndarray, np.ndarray],
                seed: int | None, rounds: int = 2) -> dict[str, Any]:
    """Minimum of the response-surface χ² around ``centre`` (half-widths ``width``, parameter
    ``bounds``), under the noise model at ``centre``; recentred once (``rounds`` = 2) when the
    minimum lies on the design's edge. ``ev_at(vec, seed)`` evaluates every target's samples.

    Returns
    -------
    dict
        ``x`` the fitted parameters, ``u`` their design coordinates, ``centre``, ``width``,
        ``jacobian`` (n_fitted_targets, n_params) of the surface means in parameter units,
        ``leverage`` of the surface mean there, ``noise`` (the model the χ² used),
        ``n_points``, ``n_dropped``, ``chi2`` (of the surface, at ``x``).
    """
    lo, hi = bounds
    n = len(centre)
    levels = settings.surface_levels or (5 if n <= 2 else 3)
    fitm = np.array([t.fit for t in targets])
    target = np.array([t.value for t in targets])
    for r in range(rounds):
        ev_c = ev_at(centre, seed)[1]
        noise = noise_model(targets, ev_c, settings.n_samples)
        theta = np.clip(centre + design(n, levels) * width, lo, hi)
        u = (theta - centre) / width
        means = np.array([ev_at(t, seed)[1]["mean"] for t in theta])
        mc_sd = np.nan_to_num(ev_c["std"], nan=0.0) / np.sqrt(settings.n_samples)
        surf = fit_surface(u, means, np.where(mc_sd > 0, mc_sd, np.inf))
        box = (u.min(axis=0), u.max(axis=0))
        start_best = u[int(np.argmin([np.sum((noise["whiten"] @ np.nan_to_num(m[fitm] - target[fitm], nan=1e3)) ** 2)
                                      for m in means]))]
        u_star = minimise_surface(surf, target, noise["whiten"], fitm, [np.zeros(n), start_best], box)
        x = np.clip(centre + u_star * width, lo, hi)
        if not np.any(np.abs(u_star) > 0.98) or r == rounds - 1:   # not on the design's edge
            break
        centre = x
    wr = noise["whiten"] @ (surface_mean(surf, u_star)[fitm] - target[fitm])
    return {"x": x, "u": u_star, "centre": centre, "width": width,
            "jacobian": surface_jacobian(surf, u_star)[fitm] / width, "leverage": leverage(surf, u_star),
            "noise": noise, "n_points": int(len(theta)), "n_dropped": surf["n_dropped"],
            "residuals": surf["residuals"][:, fitm], "dof_residual": surf["dof_residual"],
            "chi2": float(wr @ wr)}


def linear_response(evaluate_at: Callable[[np.ndarray], dict[str, np.ndarray]], x: np.ndarray,
                    names: Sequence[str], targets: Sequence[Target], settings: FitSettings,
                    noise: dict[str, np.ndarray], bounds: tuple[np.ndarray, np.ndarray]) -> dict[str, np.ndarray]:
    """The fit linearised at ``x``: J of the whitened residuals, (JᵀJ)⁻¹ and the gain G.

    J by central differences of ``evaluate_at(vec)`` (every target's samples at parameters
    ``vec``, common random numbers) with steps ``settings.jacobian_step``, clipped to ``bounds``
    (lo, hi arrays). A least-squares fit of W (sim − target) moves by δθ = G (target − sim),
    G = (JᵀJ)⁻¹ Jᵀ W, for a small change of the targets: the map the sandwich σ propagates.

    Returns
    -------
    dict
        ``jacobian`` (n_fitted_targets, n_params), ``cov_curvature`` (JᵀJ)⁻¹ and ``gain`` G
        (n_params, n_fitted_targets).
    """
    lo, hi = bounds
    jac = np.zeros((int(noise["fit"].sum()), len(names)))
    hstep = dict(zip(FIT_PARAMETERS, settings.jacobian_step))
    for i, n in enumerate(names):
        h = hstep[n]
        xp, xm = x.copy(), x.copy()
        xp[i] = min(x[i] + h, hi[i])
        xm[i] = max(x[i] - h, lo[i])
        rp = whitened_residuals(targets, evaluate_at(xp), noise)
        rm = whitened_residuals(targets, evaluate_at(xm), noise)
        jac[:, i] = (rp - rm) / (xp[i] - xm[i])
    cov = np.linalg.pinv(jac.T @ jac)
    return {"jacobian": jac, "cov_curvature": cov, "gain": cov @ jac.T @ noise["whiten"]}


def sandwich_covariance(gain: np.ndarray, targets: Sequence[Target], ev_val: dict[str, np.ndarray],
                        n_samples: int, mc_weight: float | None = None) -> np.ndarray:
    """Covariance of the fitted parameters, G C Gᵀ, with C the noise of (target − simulated mean)
    measured on validation samples (``ev_val``, independent of the noise model that built G).

    C = (1 + m) (Cov_val + diag(extra)) + diag(floor²) over the fitted targets, m =
    ``mc_weight`` (default 1/n_samples; a response-surface mean: its leverage / n_samples):
    Cov_val the covariance of the statistics over the validation samples (a target is one such
    sample, the simulated mean has m times its variance), ``extra`` what the binomial floor of a ratio
    (:func:`~bullet_salt.studies.calibrate.noise.sample_sigmas`) adds above its spread, floor the
    rounding / range-reading noise of the reported number. Estimating C on the samples that
    also built W = L⁻¹ would be optimistic: W weights most the directions in which those very
    samples happen to vary least (issue 26: σ(e) 0.0056 in-sample against 0.0080 measured).
    """
    fitm = np.array([t.fit for t in targets])
    v = np.array(ev_val["values"][:, fitm], dtype=float)
    col_mean = np.nanmean(np.where(np.isfinite(v), v, np.nan), axis=0)
    v = np.where(np.isfinite(v), v, np.nan_to_num(col_mean))
    d = v - v.mean(axis=0)
    cov_val = d.T @ d / max(len(v) - 1, 1)
    floored = sample_sigmas(targets, ev_val)[fitm]
    extra = np.clip(floored ** 2 - np.diag(cov_val), 0.0, None)
    floor = np.array([t.floor_sigma for t in targets])[fitm]
    m = 1.0 / n_samples if mc_weight is None else mc_weight
    c = (1.0 + m) * (cov_val + np.diag(extra)) + np.diag(floor * floor)
    return gain @ c @ gain.T


def chi2_p_value(chi2: float, targets: Sequence[Target], ev: dict[str, np.ndarray], ev_val: dict[str, np.ndarray],
                 noise: dict[str, np.ndarray]) -> float:
    """Goodness of fit calibrated by simulation: the share of validation samples that, taken as
    the targets, give a χ² (same simulated mean, same noise model) at least ``chi2``;
    (count + 1)/(n + 1). The χ² of a chaotic model's statistics is not χ²-distributed
    (heavy tails, a whitening estimated from n_samples), so its own samples are the reference."""
    fitm = noise["fit"]
    v = np.array(ev_val["values"], dtype=float)
    mean = np.asarray(ev["mean"], dtype=float)
    chis = []
    for row in v:
        r = np.where(np.isfinite(row), mean - row, 0.0)[fitm]
        r = np.where(np.isfinite(r), r, 0.0)
        w = noise["whiten"] @ r
        chis.append(float(w @ w))
    chis = np.array(chis)
    return float((np.sum(chis >= chi2) + 1) / (len(chis) + 1))


def roughness_covariance(gain: np.ndarray, residuals: np.ndarray, dof: int, targets: Sequence[Target],
                         ev_val: dict[str, np.ndarray], n_samples: int) -> np.ndarray:
    """What the fine structure of the mean response adds to the parameters' covariance.

    ``residuals`` (design points, fitted targets): design means − response surface. Their
    scatter is the MC error of a mean (Cov_val / n_samples) plus the response's own structure
    on scales below the design spacing (periodic windows, crises of a chaotic map): mapped
    through G, R = Σ_k (G r_k)(G r_k)ᵀ / dof − G Cov_val Gᵀ / n_samples, clipped to be positive
    semi-definite (0 when the residuals are MC noise only, or dof < 1).
    """
    if dof < 1 or not len(residuals):
        return np.zeros((gain.shape[0], gain.shape[0]))
    r = np.nan_to_num(residuals, nan=0.0) @ gain.T
    fitm = np.array([t.fit for t in targets])
    v = np.array(ev_val["values"][:, fitm], dtype=float)
    v = np.where(np.isfinite(v), v, np.nan_to_num(np.nanmean(np.where(np.isfinite(v), v, np.nan), axis=0)))
    d = (v - v.mean(axis=0)) @ gain.T
    mc = d.T @ d / max(len(v) - 1, 1) / n_samples
    w, q = np.linalg.eigh(r.T @ r / dof - mc)
    return (q * np.clip(w, 0, None)) @ q.T


def _show(names: Sequence[str], vec: np.ndarray) -> str:
    return ", ".join(f"{n}={float(v):.4g}" for n, v in zip(names, vec))


def _grid_step(axis: Sequence[float]) -> float:
    a = np.asarray(axis, dtype=float)
    return float(np.median(np.diff(a))) if len(a) > 1 else 0.1 * max(abs(float(a[0])), 0.1)


def _correlation(cov: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    return cov / np.outer(d, d)


def resolution_check(scene: Scene, targets: Sequence[Target], settings: FitSettings,
                     other: stats.Resolution = stats.Resolution(0.0, 0.0)) -> list[dict[str, Any]]:
    """Each target's simulated value at ``scene`` under ``settings.resolution`` and under ``other``.

    Flags targets whose value moves by more than its σ when what counts as a bounce changes.
    """
    ev1 = evaluate(scene, targets, settings)
    ev2 = evaluate(scene, targets, replace(settings, resolution=other))
    sig = sigmas(targets, ev1, settings.n_samples)
    return [{"target": t.name, "default": float(ev1["mean"][j]), "other": float(ev2["mean"][j]),
             "shift_sigma": float((ev2["mean"][j] - ev1["mean"][j]) / sig[j]),
             "sensitive": bool(abs(ev2["mean"][j] - ev1["mean"][j]) > sig[j])} for j, t in enumerate(targets)]


def score(scene: Scene, targets: Sequence[Target], settings: FitSettings) -> dict[str, Any]:
    """χ² (whitened, as in :func:`fit`) and residual rows of ``targets`` at ``scene``, with the
    noise model evaluated there, under ``settings`` (its definition and height reference)."""
    ev = evaluate(scene, targets, settings)
    noise = noise_model(targets, ev, settings.n_samples)
    r = residual_vector(targets, ev, noise["sigma"])
    return {"definition": settings.definition, "height_reference": settings.height_reference,
            "chi2": chi2_of(targets, ev, noise), "n_fitted_targets": int(noise["fit"].sum()),
            "residuals": residual_rows(targets, ev, noise["sigma"], r)}


def definition_check(scene: Scene, targets: Sequence[Target], settings: FitSettings) -> list[dict[str, Any]]:
    """:func:`score` of the fitted ``scene`` under every bounce definition x height reference.

    Shows which reading of the paper's numbers the fitted parameters support without a refit
    (a refit under each variant is ``bullet-salt calibrate --definition D --height-reference H``).
    """
    return [score(scene, targets, replace(settings, definition=d, height_reference=h))
            for d in stats.DEFINITIONS for h in HEIGHT_REFERENCES]
