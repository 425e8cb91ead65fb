"""The adapter contract between the fixed-step recorder and a time-stepping engine.

The recorder (:class:`~.recorder.FixedStepRecorder`) owns everything that does not depend on
the engine: the grid and the staggered starts, the plate's drive phase, the event machine
(flight -> pending -> contact -> release), the gap root inside a step, the watch schedule and
the rows. An engine supplies an :class:`Engine`: its world, built and owned by the adapter (it
is the only holder of the engine's handles), and the few operations below. A new engine is an
``Engine`` subclass plus a backend that registers it (docs/architecture.md, "Adding a
time-stepping engine").

Rules (all quantities in the adapter's internal :class:`~.units.Units`; paper axes: x along
the plate, y its normal, spin clockwise positive about the cross axis):

1. **Bodies.** The world holds ``n`` bodies, indexed 0..n-1; the recorder keeps one row list
   per body. Bodies either never touch each other (a batch of independent particles: each
   body's run is the one it has alone) or interact in one world (a bed of grains; then
   grain-grain contacts are the adapter's to count, rule 7).
2. **Clock.** One step advances every body by ``dt`` on the absolute grid t_n = n dt with a
   semi-implicit (staggered) Euler scheme: after the step that starts at t_n, positions are at
   t_n + dt and the stored velocity is that of t_n + dt/2. ``flight`` is the exact flight law
   the engine integrates between contacts (:class:`bullet_salt.nonlinear_flight.FlightLaw`),
   ``kr`` the spin decay rate [1/T] (0 for a mass point), ``rotating`` whether spin is a
   degree of freedom.
3. **State.** :meth:`Engine.body_state` returns a :class:`BodyState` as stored (positions at
   the grid time, velocities half a step earlier); :meth:`Engine.set_body` places a body so
   that :meth:`Engine.body_state` then returns that state. ``y`` is the height of the body's
   lowest point (a sphere: centre - r), ``x`` and the velocities are the centre's, ``angle``
   and ``spin`` its orientation and angular velocity in the plane (0 for a mass point).
   :meth:`Engine.shift_body` translates a body in x, velocities kept (the plate is uniform in
   x: the recorder recentres far-travelled bodies and adds the shift back to their rows).
4. **Drive and step.** :meth:`Engine.stepper` returns ``advance(xs, ys, vxs, vys)``, called
   once per step: it sets the plate's pose (its top at (xs, ys)) and the velocity its contact
   solver should see (vxs, vys) and takes one step. The recorder computes these from the
   plate's exact motion at t_n and the adapter's ``plate_velocity_lag`` and
   :meth:`Engine.plate_velocity_offsets` (the velocity is v_s(t_n - lag dt) + offsets: what
   makes the engine's solve see the plate's true relative velocity). ``advance`` returns
   something truthy when the step may have produced contacts (an engine that cannot tell
   cheaply returns True). It is the hot path: one Python call per step, engine calls bound
   in advance. ``watched`` is the recorder's live set of bodies near the plate (rule 6), for
   engines that must treat them specially during the step.
5. **Contacts.** :meth:`Engine.contact_query` returns ``contacts(t)``, called after a step
   that may have contacts: a dict {body: handle} of the bodies whose contact with the plate
   carried a positive normal force (or impulse) in that step, at most one entry per body.
   The handle is opaque to the recorder; it is passed back to :meth:`Engine.read_impact`.
   The query may count engine-specific implausible contacts into ``monitor`` (the
   plausibility monitor's in-loop counts, rule 8); ``t`` [T] is the step's start time.
6. **Watching.** ``watch`` is a :class:`WatchPolicy` when reading contacts costs (the recorder
   then queries only on steps where some body's exact flight is near the plate: within
   ``margin`` of the top of the plate stroke, ``lead_steps`` early), or None when the engine
   reports contacts for free (every step that ``advance`` flags is read).
7. **Impacts.** :meth:`Engine.read_impact` turns body i's contact handle of the step just
   taken into an :class:`ImpactReading`: the contact point at the step's start, the incoming
   (pre-solve) and outgoing (post-solve) velocities and spins, and the body's x after the step.
   The recorder does the rest (gap root, carrying both velocities to the impact instant, the
   row). An adapter of grains that are not spheres sets ``grain = True`` and fills the
   optional fields (orientation at t, contact point in the body frame; x is then the centre
   of mass's, y the lowest point's): the rows gain ``angle``, ``px_body``, ``py_body``
   (docs/grains.md). Grain-grain contacts of a bed are the adapter's to count.
8. **Restitution and monitor.** :meth:`Engine.set_restitution` sets body i's restitution
   from its next contact on (for the per-impact scatter of e; engines without it leave the
   default, which raises). Parked bodies wait ``park_clearance`` above the watch level.
   ``recenter_distance`` [L]: bodies farther out in x are shifted back by multiples of 2^13 L.
9. **Beds.** An adapter of a bed of grains (``bed`` set: the scene's :class:`bullet_salt.params.Bed`)
   has ``watch = None`` (a grain pushed by others does not fly its exact flight) and
   ``recenter_distance = inf`` (the bed's own periodic seam, :mod:`.bed`, moves grains), and adds
   ``place_grains(pos, vel)`` and ``grain_arrays()`` (every grain's centre and velocity, arrays
   [n, 3] in the engine's (x, cross, normal) axes), ``settling(on)`` (restitution 0 while the bed
   settles), ``assign_twins(grains)`` (the periodic images of the grains near the +L/2 end, copied
   before each step, their impulses added to their grains after it) and ``bed_counts()``
   (grain-grain and wall collisions so far, the largest grain overlap); its contact query counts grain-grain contacts and overlaps beyond
   ``overlap_tolerance`` (``monitor["counts"]["grain_overlap"]``) and its impact readings say
   whether the grain was ``loaded``.

Every value returned is a float in internal units; nothing here converts to SI.
"""
from __future__ import annotations

import abc
from typing import Any, Callable, NamedTuple

from .units import Units

__all__ = ["BodyState", "Engine", "ImpactReading", "WatchPolicy"]


class BodyState(NamedTuple):
    """One body's stored state (rule 3): lowest point's height ``y`` [L], centre ``x`` [L],
    centre velocity (vx, vy) [L/T] half a step before the positions, orientation ``angle``
    [rad] and ``spin`` [1/T] (clockwise positive; 0 for a mass point)."""
    x: float
    y: float
    vx: float
    vy: float
    angle: float = 0.0
    spin: float = 0.0


class ImpactReading(NamedTuple):
    """What an engine says about one impact of the step that started at t (rule 7).

    (x, y): the contact point at t (a sphere's lowest point) [L]; (vx_pre, vy_pre): the
    body's velocity before the contact solve, that of time t + s_pre [L/T]; (vx_post,
    vy_post): after the solve, at t + dt/2; ``x_now``: the body's x after the step (for
    recentring); spin_pre / spin_post [1/T] at t + s_pre / t + dt/2 (rotating bodies).
    Optional (non-spherical grains): ``angle`` [rad] at the impact, the contact point in the
    body frame (px_body, py_body) [L]; NaN when not given. A bed's grain (rule 9): ``loaded``
    1.0 when other grains or a wall also pushed it in that step, else 0.0."""
    x: float
    y: float
    vx_pre: float
    vy_pre: float
    s_pre: float
    vx_post: float
    vy_post: float
    x_now: float
    spin_pre: float = 0.0
    spin_post: float = 0.0
    angle: float = float("nan")
    px_body: float = float("nan")
    py_body: float = float("nan")
    loaded: float = 0.0


class WatchPolicy(NamedTuple):
    """When contact queries cost (rule 6): bodies are watched from ``lead_steps`` steps before
    their exact flight descends to ``margin`` [L] above the top of the plate stroke."""
    margin: float
    lead_steps: int


class Engine(abc.ABC):
    """A time-stepping engine as the fixed-step recorder sees it (the numbered rules above).

    Attributes every adapter sets: ``n`` bodies, ``units``, ``dt`` [T], ``flight`` (exact
    flight law, internal units), ``rotating``, ``kr`` [1/T], ``watch`` (:class:`WatchPolicy`
    or None), ``park_clearance`` [L], ``recenter_distance`` [L], ``plate_velocity_lag``
    [steps]; ``grain`` (class default False): bodies are grains that are not spheres (rule 7)."""
    grain: bool = False
    n: int
    units: Units
    dt: float
    flight: Any
    rotating: bool
    kr: float
    watch: WatchPolicy | None
    park_clearance: float
    recenter_distance: float
    plate_velocity_lag: float

    @abc.abstractmethod
    def set_body(self, i: int, state: BodyState) -> None:
        """Place body i in ``state`` (rule 3)."""

    @abc.abstractmethod
    def body_state(self, i: int) -> BodyState:
        """Body i's stored state now (rule 3)."""

    @abc.abstractmethod
    def shift_body(self, i: int, dx: float) -> None:
        """Translate body i by -dx in x, velocities kept (rule 3)."""

    @abc.abstractmethod
    def plate_velocity_offsets(self) -> tuple[float, float]:
        """(x, normal) offsets [L/T] added to the plate velocity v_s(t_n - lag dt) (rule 4)."""

    @abc.abstractmethod
    def stepper(self, watched: set[int]) -> Callable[[float, float, float, float], Any]:
        """``advance(xs, ys, vxs, vys)``: drive the plate and take one step (rule 4)."""

    @abc.abstractmethod
    def contact_query(self, monitor: dict[str, Any]) -> Callable[[float], dict[int, Any]]:
        """``contacts(t)``: {body: handle} of the plate contacts of the last step (rule 5)."""

    @abc.abstractmethod
    def read_impact(self, i: int, handle: Any) -> ImpactReading:
        """Body i's impact in the last step, from its contact ``handle`` (rule 7)."""

    def set_restitution(self, i: int, e: float) -> None:
        """Restitution of body i from its next contact on (rule 8)."""
        raise NotImplementedError(f"{type(self).__name__} has no per-body restitution")
