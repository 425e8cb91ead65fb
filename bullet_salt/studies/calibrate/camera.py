"""Camera data: a CSV of observed bounces -> quantile targets (:func:`measured_targets`), and
what a camera records from a simulated event table (:func:`camera_table`)."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from ... import stats
from ...errors import InputError
from .targets import Target

__all__ = ["CSV_COLUMNS", "CSV_QUANTILES", "MIN_MEASURED", "read_measured", "measured_targets",
           "camera_table"]

#: Camera CSV columns -> statistic quantity (SI; incident_vy is the downward speed -v_py1 > 0).
CSV_COLUMNS = {"height_m": "height", "distance_m": "distance", "rebound_vx_m_s": "rebound_vx",
               "incident_vy_m_s": "incident_vy", "mean_vx_m_s": "mean_vx"}
#: Quantiles compared in camera mode.
CSV_QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)
#: Fewest finite values a camera CSV column needs.
MIN_MEASURED = 20


def read_measured(path: str | Path) -> pd.DataFrame:
    """Read a camera CSV (one row per observed bounce; columns: any subset of :data:`CSV_COLUMNS`).

    Blank cells are allowed (each column is used on its own). Raises InputError naming the problem.
    """
    path = Path(path)
    try:
        df = pd.read_csv(path, comment="#")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read CSV ({str(exc).splitlines()[0] if str(exc) else exc})") from None
    known = [c for c in df.columns if c in CSV_COLUMNS]
    if not known:
        raise InputError(f"{path}: no known column (expected any of {', '.join(CSV_COLUMNS)})")
    out = {}
    for c in known:
        v = pd.to_numeric(df[c], errors="coerce")
        bad = v.isna() & df[c].notna() & (df[c].astype(str).str.strip() != "")
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise InputError(f"{path}: column {c} row {i + 1}: not a number ({df[c].iloc[i]!r})")
        if np.isinf(v).any():
            raise InputError(f"{path}: column {c} has infinite values")
        if int(v.notna().sum()) < MIN_MEASURED:
            raise InputError(f"{path}: column {c} has {int(v.notna().sum())} values, need >= {MIN_MEASURED}")
        out[c] = v
    return pd.DataFrame(out)


def measured_targets(measured: pd.DataFrame, particle: str,
                     quantiles: Sequence[float] = CSV_QUANTILES) -> list[Target]:
    """Quantile targets from a camera table (:func:`read_measured`): one per column and quantile.

    Each target's sample size is the column's number of values, so σ is the noise of a sample as
    large as the measurement.
    """
    out = []
    for col, q in CSV_COLUMNS.items():
        if col not in measured.columns:
            continue
        v = measured[col].dropna().to_numpy(dtype=float)
        for lev in quantiles:
            out.append(Target(particle, f"{particle}.{q}.q{int(round(lev * 100)):02d}", f"measured {col}", q,
                              "quantile", "quantile", float(np.quantile(v, lev)), n_bounces=len(v), q=float(lev)))
    return out


def camera_table(df: pd.DataFrame, resolution: stats.Resolution = stats.Resolution(),
                 definition: str = "flight") -> pd.DataFrame:
    """What a camera records from an event table: one row per resolved bounce, CSV_COLUMNS names.

    incident_vy_m_s is the downward speed at the impact that launched the bounce when that impact
    itself ended a resolved bounce (else blank): a camera sees the landing only of bounces it sees.
    ``definition="landing"``: one row per landing-to-landing bounce (:func:`stats.landing_values`);
    incident_vy_m_s is that of the visible landing opening it (blank for a particle's first bounce
    when it opens with a take-off rather than a landing).
    """
    if stats.check_definition(definition) == "landing":
        b = stats.landing_bounces(df, resolution, True)
        v = stats.landing_values(df, resolution, True)
        opens_landing = b["landing"][b["start"]]
        return pd.DataFrame({
            "height_m": v["height"], "distance_m": v["distance"], "rebound_vx_m_s": v["rebound_vx"],
            "incident_vy_m_s": np.where(opens_landing, -df["vy_in"].to_numpy(dtype=float)[b["start"]], np.nan),
            "mean_vx_m_s": v["mean_vx"]})
    rm = stats.resolved_mask(df, resolution)
    im = stats.impact_mask(df, resolution, True)
    sel = df[rm]
    return pd.DataFrame({
        "height_m": sel["height"].to_numpy(), "distance_m": sel["distance"].to_numpy(),
        "rebound_vx_m_s": sel["vx_out"].to_numpy(),
        "incident_vy_m_s": np.where(im[rm], -sel["vy_in"].to_numpy(), np.nan),
        "mean_vx_m_s": sel["mean_vx"].to_numpy()})
