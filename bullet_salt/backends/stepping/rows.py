"""The stepping engines' event rows: named columns, the two kinds, each body's row book, and
the conversion of the rows to the SI data of :func:`bullet_salt.events.build_table`.

A row is a plain list of floats in internal units (one per impact or release of one body),
indexed by the named column constants below; lists are what the hot loops append cheaply and
what the contact flag is set on later (``row[CONTACT] = 1.0`` when the next step is in contact
too). Rotating bodies append ``SPIN_IN``, ``SPIN_OUT``; grains that are not spheres (always
rotating) then ``ANGLE``, ``PX_BODY``, ``PY_BODY`` (docs/grains.md).
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import pandas as pd

from ...events import build_table
from ...params import Scene
from ...physics import SPIN_CONVENTION
from .units import Units

__all__ = ["ANGLE", "CONTACT", "IMPACT", "KIND", "PX_BODY", "PY_BODY", "RELEASE", "ROW_FIELDS",
           "RowBook", "SPIN_IN", "SPIN_OUT",
           "T", "THETA", "VSX", "VSY", "VX_IN", "VX_OUT", "VY_IN", "VY_OUT", "X", "Y",
           "impact_row", "release_row", "rotation_attrs", "rows_to_si", "stepping_table"]

#: column names of a row (internal units): kind, t, θ = ω t + φ, x, y, vx_in, vy_in, vx_out,
#: vy_out, plate velocity vsx, vsy, contact flag; rotating bodies add spin_in, spin_out [1/T];
#: grains then their angle [rad] at the event and the contact point in the grain frame [L]
ROW_FIELDS = ("kind", "t", "theta", "x", "y", "vx_in", "vy_in", "vx_out", "vy_out", "vsx", "vsy",
              "contact", "spin_in", "spin_out", "angle", "px_body", "py_body")
#: the column index of each field
(KIND, T, THETA, X, Y, VX_IN, VY_IN, VX_OUT, VY_OUT, VSX, VSY, CONTACT, SPIN_IN,
 SPIN_OUT, ANGLE, PX_BODY, PY_BODY) = range(len(ROW_FIELDS))
#: the ``kind`` codes (``bullet_salt.events.KINDS`` order)
IMPACT, RELEASE = 0.0, 1.0


def impact_row(t: float, theta: float, x: float, y: float, vx_in: float, vy_in: float,
               vx_out: float, vy_out: float, vsx: float, vsy: float) -> list[float]:
    """An impact row (contact flag 0 until the next step says otherwise)."""
    return [IMPACT, t, theta, x, y, vx_in, vy_in, vx_out, vy_out, vsx, vsy, 0.0]


def release_row(t: float, theta: float, x: float, vx: float, sn: float, cs: float, csx: float,
                ax: float, ay: float, w: float) -> list[float]:
    """A release row at phase θ (sn, cs = sin θ, cos θ; csx = cos(θ + phase_x)): the body
    leaves the plate with the plate's normal velocity and its own tangential one ``vx``, at
    x and y = y_s(t) (plate amplitudes ax, ay, angular frequency w)."""
    vsy = ay * w * cs
    return [RELEASE, t, theta, x, ay * sn, vx, vsy, vx, vsy, ax * w * csx, vsy, 0.0]


class RowBook:
    """Each body's recorded rows: the first ``skip`` events are the transient and not kept;
    a body is complete once it has ``n_bounces`` rows (its (n_bounces + 1)-th row only closed
    the previous row's flight and is dropped again)."""

    def __init__(self, n: int, n_bounces: float, skip: int):
        self.n_bounces, self.skip = n_bounces, skip
        self.rows: list[list[list[float]]] = [[] for _ in range(n)]
        self.nev = [0] * n              # events seen per body, kept or not
        self.done = [False] * n
        self.n_done = 0

    def record(self, i: int, row: list[float]) -> bool:
        """Count body i's event and keep ``row`` unless skipped or complete; True if this row
        completed body i."""
        completed = False
        if self.nev[i] >= self.skip and not self.done[i]:
            rr = self.rows[i]
            rr.append(row)
            if len(rr) >= self.n_bounces + 1:
                rr.pop()
                self.done[i] = completed = True
                self.n_done += 1
        self.nev[i] += 1
        return completed


def rows_to_si(rows: Sequence[Sequence[Sequence[float]]], scene: Scene, units: Units, law: Any,
               rotating: bool, grain: bool = False, loaded: bool = False) -> dict[str, np.ndarray]:
    """Rows per body (internal units, layout :data:`ROW_FIELDS`) -> the data dict of
    :func:`bullet_salt.events.build_table` (SI), with the ``height`` column: the highest y
    until the next row, from the exact flight after the row (its apex, if reached before the
    next row) or, for a contact interval, the plate's top if the plate passes it. ``law``: the
    flight in internal units (:class:`bullet_salt.nonlinear_flight.FlightLaw`); ``grain``: the
    rows carry ``angle``, ``px_body``, ``py_body`` (a grain's ``height`` is then the contact
    height plus the rise of its centre of mass, the same formula). ``loaded``: the rows of a
    bed's grains end with the impact's loaded flag (``data["loaded"]``, bool); a bed is of
    spheres, so the two never meet."""
    Tu, L, V = units.time, units.length, units.velocity
    ay = scene.plate.ay / L
    cols = {c: [] for c in ("particle", "kind_code", "t", "phase", "x", "y", "vx_in", "vy_in",
                            "vx_out", "vy_out", "vsx", "vsy", "contact", "height")}
    for i, rr in enumerate(rows):
        for j, row in enumerate(rr):
            nxt = rr[j + 1] if j + 1 < len(rr) else None
            y0 = row[Y]
            hmax = y0
            if nxt is not None:
                hmax = max(hmax, nxt[Y])
                if row[CONTACT] > 0.5:
                    # contact interval: the particle rides on the plate: max of y_s over it
                    th_a, th_b = row[THETA], nxt[THETA]
                    if ((0.5 * math.pi - th_a) % (2 * math.pi)) <= th_b - th_a:
                        hmax = max(hmax, ay)
                elif row[VY_OUT] > 0.0:
                    ua, y_apex = law.apex(y0, row[VX_OUT], row[VY_OUT])
                    if ua < nxt[T] - row[T]:
                        hmax = max(hmax, y_apex)
            cols["particle"].append(i)
            cols["kind_code"].append(int(row[KIND]))
            cols["t"].append(row[T] * Tu)
            cols["phase"].append(row[THETA] % (2 * math.pi))
            cols["x"].append(row[X] * L)
            cols["y"].append(row[Y] * L)
            cols["vx_in"].append(row[VX_IN] * V)
            cols["vy_in"].append(row[VY_IN] * V)
            cols["vx_out"].append(row[VX_OUT] * V)
            cols["vy_out"].append(row[VY_OUT] * V)
            cols["vsx"].append(row[VSX] * V)
            cols["vsy"].append(row[VSY] * V)
            cols["contact"].append(row[CONTACT] > 0.5)
            cols["height"].append(hmax * L)
    if rotating:
        cols["spin_in"] = [row[SPIN_IN] / Tu for rr in rows for row in rr]
        cols["spin_out"] = [row[SPIN_OUT] / Tu for rr in rows for row in rr]
    if grain:
        cols["angle"] = [row[ANGLE] for rr in rows for row in rr]
        cols["px_body"] = [row[PX_BODY] * L for rr in rows for row in rr]
        cols["py_body"] = [row[PY_BODY] * L for rr in rows for row in rr]
    if loaded:
        cols["loaded"] = [row[-1] > 0.5 for rr in rows for row in rr]
    data = {kname: np.asarray(v) for kname, v in cols.items()}
    data["particle"] = data["particle"].astype(np.int64)
    data["kind_code"] = data["kind_code"].astype(np.int64)
    data["contact"] = data["contact"].astype(bool)
    for kname in data:
        if kname not in ("particle", "kind_code", "contact", "loaded"):
            data[kname] = data[kname].astype(np.float64)
    return data


def rotation_attrs(rotation: bool, inertia_factor: float) -> dict[str, Any]:
    """``attrs["rotation"]`` of a stepping backend's table."""
    return {"enabled": bool(rotation), "inertia_factor": inertia_factor if rotation else None,
            "spin_convention": SPIN_CONVENTION}


def stepping_table(data: dict[str, np.ndarray], attrs: dict[str, Any], rotating: bool) -> pd.DataFrame:
    """The event table of :func:`rows_to_si`'s ``data`` (:func:`bullet_salt.events.build_table`),
    with the rotating body's ``spin_in``, ``spin_out`` columns [rad/s], a grain's ``angle``,
    ``px_body``, ``py_body`` (:data:`bullet_salt.events.OPTIONAL_SCHEMA`) and a bed's ``grain``,
    ``loaded`` columns (:data:`bullet_salt.events.BED_SCHEMA`)."""
    bed = "loaded" in data
    df = build_table(data, {} if bed else attrs)   # (a bed's attrs are large: set after its columns)
    if rotating:
        df["spin_in"] = data["spin_in"]
        df["spin_out"] = data["spin_out"]
    for c in ("angle", "px_body", "py_body"):
        if c in data:
            df[c] = data[c]
    if bed:
        df["grain"] = df["particle"].to_numpy(dtype=np.int64)
        df["loaded"] = np.asarray(data["loaded"], dtype=bool)
        df.attrs.update(attrs)
    return df
