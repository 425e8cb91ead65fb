"""The backend contract (:class:`Backend`), its option declarations and the registry's lazy entry.

A backend turns a scene and start states into the impact-event table of
:mod:`bullet_salt.events`; everything downstream (statistics, theory, figures, reports,
sweeps) reads only that table. This module holds no engine: importing it imports neither
numba nor pybullet.
"""
from __future__ import annotations

import importlib
import inspect
import math
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Callable, Mapping

import numpy as np

from .. import errors
from ..errors import InputError
from ..errors import RefusedSetting
from ..params import SCHILLER_NAUMANN_MAX_RE

__all__ = ["Option", "Capabilities", "Backend", "ModuleBackend", "LazyBackend", "DEPARTURES",
           "refuse_departures", "check_reynolds_range", "reynolds_record", "check_flag",
           "check_choice", "check_inertia_factor", "check_initial_spin", "ROTATION_OPTIONS",
           "inertia_of", "initial_spins"]


@dataclass(frozen=True)
class Option:
    """One keyword option of a backend's ``run``.

    name: the keyword; default: the value used when the option is not given; check: ``value ->
    value`` in canonical form, raising :class:`bullet_salt.errors.InputError` naming the option
    for a bad value (None: any value is passed on unchecked); doc: unit and meaning.
    """
    name: str
    default: Any = None
    check: Callable[[Any], Any] | None = None
    doc: str = ""


@dataclass(frozen=True)
class Capabilities:
    """What a backend can do, so that tools can choose and refuse settings before a run.

    rotation: accepts ``rotation=True`` (a rotating sphere; tables gain ``spin_in``,
    ``spin_out`` [rad/s]); time_step: has a physical time step option ``dt`` [s] (the
    command line's ``--dt``); restitution_scatter: models ``Particle.restitution_spread`` > 0
    (impact j of particle i uses e_j from :mod:`bullet_salt.scatter`'s stream keyed by (seed,
    i, j)), and its ``run`` takes the keyword ``seed``: the run's seed, which ``simulate``
    passes (it is not an option: there is one seed per run). ``simulate`` refuses a scene
    with a spread on a backend without it, which would run the constant e silently; streams:
    :meth:`Backend.run_chunks` hands out rows while it runs, in fixed-size chunks (memory
    O(chunk)); otherwise it builds the whole table first. beds: runs a scene with a
    ``Scene.bed`` (a bed of colliding grains; its ``run`` then also receives ``seed``, which
    draws the packing); ``simulate`` refuses a bed on a backend without it. shapes: runs grains
    that are not spheres (``Particle.shape``; docs/grains.md), ``simulate`` refuses them elsewhere.
    """
    rotation: bool = False
    time_step: bool = False
    restitution_scatter: bool = False
    streams: bool = False
    beds: bool = False
    shapes: bool = False


class Backend:
    """Base class of simulation backends: the contract every backend keeps (stated as numbered
    rules, in the manner of scipy's ``OdeSolver``).

    A backend is a subclass that sets the class attributes and implements :meth:`run`; an
    instance registered with :func:`bullet_salt.backends.register` works everywhere a built-in
    does (``simulate(backend=name)``, the CLI's ``--backend``, hard cases, sweeps, reports).

    1. **Options.** ``options`` declares every keyword option ``run`` accepts (:class:`Option`:
       name, default, check). :meth:`check_options` refuses undeclared names, checks the values
       and fills in the defaults before the run; ``run`` receives exactly that dict. Every
       engine setting that changes physics is an option or fixed, never hidden.
    2. **Capabilities.** ``capabilities`` (:class:`Capabilities`) says what the backend models:
       rotation, whether ``dt`` applies, the per-impact scatter of e
       (``restitution_scatter``: then ``run`` also receives ``seed``, an int >= 0, the run's
       seed; a scene with a spread on a backend without it is refused), streaming
       (``streams``, rule 8), beds of grains (``beds``: a scene with a ``bed`` is refused
       elsewhere).
    3. **Inputs.** ``run(scene, starts, n_bounces, t_end, skip, **options)``: ``scene`` a
       :class:`bullet_salt.Scene` (SI); ``starts`` a DataFrame, one row per particle, columns
       ``t, x, y, vx, vy`` [s, m, m/s] (and ``spin`` [rad/s] if given), each on or above the
       plate at its start time (checked by ``simulate``); ``n_bounces`` the events to record
       per particle (>= 1) or None (no cap; ``t_end`` is then given); ``t_end`` the absolute
       stop time [s] or None; ``skip`` the events per particle discarded before recording.
    4. **Memory.** Rows are allocated as they come (growing lists or chunks), never
       ``n_bounces`` of them up front: a huge cap with a short ``t_end`` costs nothing.
    5. **The table.** ``run`` returns the event table made by
       :func:`bullet_salt.events.build_table`: the ``EVENT_SCHEMA`` columns sorted by
       (particle, t), particle ids 0..n-1 in the order of ``starts``, one row per impact or
       release, SI.
    6. **The record.** Its ``attrs`` hold at least ``"solver"`` (every engine setting that
       changes physics), ``"ended_by"`` (one reason per particle: ``"n_bounces"``, ``"t_end"``
       or ``"at_rest"``) and ``"wall_time_s"``; optionally ``"monitor"`` (what the
       plausibility monitor cannot see in the table: ``counts`` / ``first`` of the backend's
       own finds, its stated ``rebound_tolerance`` [m/s] and ``depth_allowance`` [m];
       :mod:`bullet_salt.plausibility`). ``simulate`` adds the run record (scene, backend,
       seed, ...) and ``attrs["plausibility"]``.
    7. **Refusals.** A setting the backend cannot run accurately, or that its engine would
       clamp or ignore, raises :class:`bullet_salt.errors.RefusedSetting` (an ``InputError``)
       before the run, naming the limit and the way out; any other exception is a bug.
    8. **Streaming.** With ``Capabilities(streams=True)`` the backend also has
       ``run_chunks(scene, starts, n_bounces, t_end, skip, sink, chunk_rows, **options)``: the
       same run, handing its rows to ``sink(particle, rows, final)`` in chunks of at most
       ``chunk_rows`` rows instead of building a table (memory O(chunk);
       :func:`bullet_salt.run_statistics` reads them this way). ``rows``: float64
       ``[m, >= len(events.ROW_COLUMNS)]``, the :func:`bullet_salt.events.build_table` inputs
       of one particle in time order (extra columns may follow: the reference's ω r
       before/after). All but the last row are final; the last row is final only when
       ``final`` is True (the particle's run has ended), otherwise it comes again as
       ``rows[0]`` of the particle's next chunk (its ``height`` is known only at its next
       event). ``particle``: the index in ``starts``. The sink must copy what it keeps;
       chunks of different particles may arrive from different threads (never two of one
       particle at once). ``run_chunks`` returns the attrs ``run`` would give the table.
       Other backends build their table and :func:`bullet_salt.run_statistics` reads it
       (:func:`bullet_salt.events.table_rows`).

    Attributes
    ----------
    name : str
        Registry name (set by ``register`` if empty).
    options : tuple of Option
        Every keyword option ``run`` accepts (rule 1).
    capabilities : Capabilities
        What the backend models (rule 2).
    extra : str or None
        The optional pip extra the backend needs (``pip install 'bullet-salt[EXTRA]'``).

    Methods
    -------
    run(scene, starts, n_bounces, t_end, skip, **options) -> pandas.DataFrame
        The run (rules 3-7).
    run_chunks(scene, starts, n_bounces, t_end, skip, sink, chunk_rows, **options) -> dict
        The streamed run (rule 8).
    check_options(options) -> dict
        The checked options with defaults filled in (rule 1).
    """
    name: str = ""
    options: tuple[Option, ...] = ()
    capabilities: Capabilities = Capabilities()
    extra: str | None = None

    def option_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.options)

    def check_options(self, options: Mapping[str, Any]) -> dict[str, Any]:
        """Every declared option, from ``options`` (checked) or its default; an undeclared
        name is an :class:`InputError` listing the declared ones."""
        known = {o.name: o for o in self.options}
        for key in options:
            if key not in known:
                raise InputError(f"backend {self.name!r} has no option {key!r} "
                                 f"(options: {', '.join(known) or 'none'})")
        out = {}
        for o in self.options:
            if o.name in options:
                v = options[o.name]
                out[o.name] = o.check(v) if o.check is not None else v
            else:
                out[o.name] = o.default
        return out

    def run(self, scene, starts, n_bounces: int | None, t_end: float | None, skip: int, **options):
        """Simulate every particle of ``starts`` and return the event table (rules 3-7).

        Parameters
        ----------
        scene : bullet_salt.Scene
            The plate, particle and fluid (SI).
        starts : pandas.DataFrame
            One row per particle: ``t, x, y, vx, vy`` [s, m, m/s], optionally ``spin``
            [rad/s]; each on or above the plate at its start time.
        n_bounces : int or None
            Events to record per particle (>= 1); None: no cap (``t_end`` is given).
        t_end : float or None
            Absolute stop time [s].
        skip : int
            Events per particle discarded before recording.
        **options
            Every declared option, checked (:meth:`check_options`); ``seed`` too with
            ``capabilities.restitution_scatter``.

        Returns
        -------
        pandas.DataFrame
            The :func:`bullet_salt.events.build_table` table with its ``attrs`` record (rules
            5 and 6).

        Raises
        ------
        bullet_salt.errors.RefusedSetting
            A setting the backend cannot run accurately (rule 7).
        """
        raise NotImplementedError

    def run_chunks(self, scene, starts, n_bounces: int | None, t_end: float | None, skip: int,
                   sink: Callable[[int, np.ndarray, bool], None], chunk_rows: int, **options) -> dict:
        raise NotImplementedError(f"backend {self.name!r} does not stream its rows (capabilities.streams)")

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r}>"


class ModuleBackend(Backend):
    """A backend from a module that only defines ``run(scene, starts, n_bounces, t_end, skip,
    **options)``: the options are its keyword parameters (defaults from the signature; values
    checked by ``run`` itself), capabilities from their names (``rotation``, ``dt``; a
    ``seed`` parameter means ``restitution_scatter`` and is not an option)."""

    def __init__(self, module: ModuleType, name: str, extra: str | None = None):
        self._run = module.run
        params = list(inspect.signature(module.run).parameters.values())[5:]
        self._any = any(p.kind is p.VAR_KEYWORD for p in params)
        self.name, self.extra = name, extra
        keywords = [p for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
        self.options = tuple(Option(p.name, None if p.default is p.empty else p.default)
                             for p in keywords if p.name != "seed")
        names = self.option_names()
        self.capabilities = Capabilities(rotation="rotation" in names, time_step="dt" in names,
                                         restitution_scatter=any(p.name == "seed" for p in keywords))

    def check_options(self, options: Mapping[str, Any]) -> dict[str, Any]:
        if self._any:
            return {**{o.name: o.default for o in self.options}, **options}
        return super().check_options(options)

    def run(self, scene, starts, n_bounces, t_end, skip, **options):
        return self._run(scene, starts, n_bounces, t_end, skip, **options)


@dataclass(frozen=True)
class LazyBackend:
    """A registry entry resolved on first :func:`bullet_salt.backends.get`: the module's
    ``BACKEND`` object, or a :class:`ModuleBackend` around its ``run``. With an ``extra``, an
    ImportError of the module (it is missing, or so is the engine it imports) is a one-line
    :class:`InputError` naming ``pip install 'bullet-salt[extra]'``."""
    module: str
    extra: str | None = None

    def resolve(self, name: str) -> Backend:
        try:
            mod = importlib.import_module(self.module)
        except ImportError as exc:        # the module, or the engine it needs, is not installed
            if self.extra is None:
                raise
            hint = f"pip install 'bullet-salt[{self.extra}]'"
            text = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            if hint in text:
                raise InputError(text) from None
            raise InputError(f"backend {name!r} is not available: it needs the optional extra, {hint} "
                             f"({f'no module {exc.name!r}' if exc.name else text})") from None
        backend = getattr(mod, "BACKEND", None)
        if backend is None:
            backend = ModuleBackend(mod, name, self.extra)
        if not backend.name:
            backend.name = name
        return backend


# --- scene checks shared by the built-in backends ------------------------------------------

#: what each optional departure from the paper's model is, for the refusal messages
DEPARTURES = {"plate.inclination": "an inclined plate (plate.inclination != 0)",
              "plate.phase_x": "an elliptical drive (plate.phase_x != 0)",
              "fluid.drag_law": "Schiller-Naumann drag (fluid.drag_law = 'schiller-naumann')"}


def refuse_departures(scene, backend: str, supported: tuple[str, ...], why: str = "",
                      way_out: str = "") -> None:
    """:class:`bullet_salt.errors.RefusedSetting` (an InputError: exit code 2) before the run if
    ``scene`` makes a departure from the paper's model (:meth:`bullet_salt.Scene.departures`)
    that ``backend`` does not support (``supported``: the dotted names it handles); the
    message names it, ``why`` and the ``way_out``."""
    bad = [d for d in scene.departures() if d not in supported]
    if bad:
        what = " and ".join(DEPARTURES[d] for d in bad)
        raise RefusedSetting(f"backend {backend!r} cannot run {what}{': ' + why if why else ''}; "
                         f"{way_out or 'use the parameter at its default (the paper model)'}")


def check_reynolds_range(scene) -> None:
    """Schiller-Naumann drag is valid to Re ≈ 800: refuse a scene whose plate alone drives the
    particle beyond it (Re at twice the plate's peak speed ω sqrt(ax² + ay²)). Speeds met in the
    run are recorded and flagged after it (``attrs["reynolds"]``, :func:`reynolds_record`)."""
    if not (scene.drag and scene.fluid.nonlinear):
        return
    p = scene.plate
    re = scene.reynolds(2.0 * p.omega * math.hypot(p.ax, p.ay))
    if re > SCHILLER_NAUMANN_MAX_RE:
        raise InputError(f"Schiller-Naumann drag is valid to Re ≈ {SCHILLER_NAUMANN_MAX_RE:g}, and twice "
                         f"the plate's peak speed already gives Re = {re:.3g}; reduce the particle size "
                         f"or the plate speed (no drag law beyond Re ≈ 800 is implemented)")


def reynolds_record(scene, df) -> dict[str, Any]:
    """``attrs["reynolds"]``: the largest particle Reynolds number Re = ρ_f |v| D/η over the
    speeds just before and just after every event of the table ``df`` (a flight is fastest at
    one of its ends), with the drag law and the flags a user needs: ``stokes_questionable``
    (Stokes drag and max Re > 1), ``beyond_validity`` (Schiller-Naumann and max Re > 800)."""
    if len(df):
        sp = np.maximum(np.hypot(df["vx_in"].to_numpy(), df["vy_in"].to_numpy()),
                        np.hypot(df["vx_out"].to_numpy(), df["vy_out"].to_numpy()))
        vmax = float(np.nanmax(sp))
    else:
        vmax = math.nan
    law = scene.fluid.drag_law if scene.drag else "none"
    re = scene.reynolds(vmax) if math.isfinite(vmax) else math.nan
    return {"max": re, "speed_at_max": vmax, "drag_law": law, "fluid_density": scene.fluid.density,
            "definition": "Re = rho_f |v| D / eta over the speeds just before and after every event",
            "stokes_questionable": bool(law == "stokes" and re > 1.0),
            "beyond_validity": bool(law == "schiller-naumann" and re > SCHILLER_NAUMANN_MAX_RE)}


# --- option checks shared by the built-in backends -----------------------------------------

def check_flag(name: str) -> Callable[[Any], bool]:
    return lambda v: errors.flag(name, v)


def check_choice(name: str, choices: tuple) -> Callable[[Any], Any]:
    return lambda v: errors.choice(name, v, choices)


def check_inertia_factor(v: Any) -> float:
    """c of I = c m r²: a number > 0 (inf: the mass point)."""
    try:
        return errors.number("inertia_factor", v, 0.0, lo_open=True, finite=False)
    except InputError:
        raise InputError(f"inertia_factor must be a number > 0 (I = c m r², inf: mass point), "
                         f"got {v!r}") from None


def check_initial_spin(v: Any) -> Any:
    """None, or a finite spin [rad/s] (scalar or one per particle)."""
    if v is None:
        return None
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"initial_spin must be a number or one number per particle [rad/s], got {v!r}") from None
    if not np.isfinite(a).all():
        raise InputError("initial spin must be finite (rad/s)")
    return v


#: the rotating-sphere options (every backend with ``Capabilities(rotation=True)``)
ROTATION_OPTIONS = (
    Option("rotation", False, check_flag("rotation"),
           "a rotating sphere (I = c m r²) instead of the paper's mass point"),
    Option("inertia_factor", 0.4, check_inertia_factor, "c in I = c m r² (0.4: solid sphere)"),
    Option("initial_spin", None, check_initial_spin,
           "initial spin [rad/s], scalar or per particle (a 'spin' column of the starts wins)"),
)


def inertia_of(rotation: bool, inertia_factor: float) -> float:
    """The inertia factor c to simulate: ``inertia_factor`` when rotating, inf (mass point) not."""
    return float(inertia_factor) if rotation else math.inf


def initial_spins(starts, n: int, initial_spin, rotation: bool) -> np.ndarray:
    """Initial spin ω [rad/s] per particle: ``starts['spin']`` if present, else ``initial_spin``
    (scalar or one value per particle), else 0. A non-zero spin needs ``rotation``."""
    if "spin" in getattr(starts, "columns", ()):
        spin = starts["spin"].to_numpy(dtype=float)
    elif initial_spin is None:
        spin = np.zeros(n)
    else:
        try:
            spin = np.broadcast_to(np.asarray(initial_spin, dtype=float), (n,)).copy()
        except ValueError:
            raise InputError(f"initial_spin must be one value or {n} values (one per particle), "
                             f"got {initial_spin!r}") from None
    if not np.isfinite(spin).all():
        raise InputError("initial spin must be finite (rad/s)")
    if not rotation and np.any(spin != 0.0):
        raise InputError("an initial spin needs rotation=True (the mass point never rotates)")
    return spin
