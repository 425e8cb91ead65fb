"""Engine limits that touch the saltation scene, as pure functions over plain data.

No engine is imported here: every limit is a constant read from the engine's source (the
audit with file:line is docs/engine_limits.md) and every check takes the scene and the
backend's own option values. Each ``*_limits`` function returns the list of
:class:`LimitHit` (value name, value, the engine's limit, the way out) that the scene would
hit; an empty list means the engine represents the scene's values as given. :func:`refuse`
turns a non-empty list into one :class:`~bullet_salt.errors.RefusedSetting` so that a
backend's pre-run check is one call::

    from .engine_limits import refuse
    refuse("bullet", bullet_limits(scene, dt))

(docs/engine_limits.md, "Wiring", says where in each backend.)

The transport step rule (issue 23, part 5) is here too: :func:`transport_error` is the
expected relative error of a fixed-step engine's conveying velocity at a step dt, and
:func:`transport_step` the largest dt that meets a target (docs/engine_limits.md,
"Transport error at a fixed step").
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple, Sequence

from ..errors import InputError, RefusedSetting
from ..params import Scene

__all__ = ["LimitHit", "BULLET_MAX_FRICTION", "MUJOCO_MIN_FRICTION",
           "MUJOCO_MIN_IMPEDANCE", "MUJOCO_MAX_IMPEDANCE", "MUJOCO_MAX_VALUE", "ENGINES",
           "bullet_limits", "mujoco_limits", "limits", "refuse", "refusal_message",
           "TRANSPORT_TARGET", "INELASTIC", "BOUNCING", "CONTACT", "period_one_window", "transport_class",
           "releases_per_period",
           "transport_sensitivity", "transport_error", "transport_step", "transport_rule_bounds",
           "transport_record", "transport_warning"]

#: engines with a limits function here (backend registry names)
ENGINES = ("bullet", "mujoco")

# --- constants from the engines' sources (docs/engine_limits.md gives file:line) --------------

#: Bullet clamps the combined friction coefficient μ_a μ_b to [-10, 10]
#: (btManifoldResult::calculateCombinedFriction, MAX_FRICTION).
BULLET_MAX_FRICTION = 10.0
#: MuJoCo raises every contact friction coefficient to at least mjMINMU = 1e-5
#: (mj_assignFriction).
MUJOCO_MIN_FRICTION = 1e-5
#: MuJoCo clamps solimp d0, d_width and the midpoint to [mjMINIMP, mjMAXIMP] = [1e-4, 0.9999]
#: (getsolparam).
MUJOCO_MIN_IMPEDANCE = 1e-4
MUJOCO_MAX_IMPEDANCE = 0.9999
#: MuJoCo resets the state when |qpos|, |qvel| or |qacc| exceeds mjMAXVAL = 1e10 (mj_checkPos /
#: mj_checkVel / mj_checkAcc, mjWARN_BADQ*): not a pre-run limit; the backend must read
#: ``d.warning`` after the run.
MUJOCO_MAX_VALUE = 1e10


class LimitHit(NamedTuple):
    """One scene value an engine cannot represent as given.

    ``name``: the value (a scene parameter or backend option, as the user spells it);
    ``value``: its value; ``limit``: what the engine does with it and where (source file);
    ``way_out``: what the user can do instead.
    """
    engine: str
    name: str
    value: float
    limit: str
    way_out: str


def bullet_limits(scene: Scene, dt: float, plate_friction: float = 1.0,
                  plate_restitution: float = 1.0) -> list[LimitHit]:
    """The scene values PyBullet would clamp (every other Bullet threshold that touches the
    scene is set explicitly by the backend: docs/engine_limits.md).

    Parameters
    ----------
    scene : Scene
    dt : float
        The backend's step [s] (no Bullet clamp that touches the scene depends on it; kept for
        the uniform signature).
    plate_friction, plate_restitution : float
        What the backend gives the plate body (1, 1: Bullet combines by product).

    Returns
    -------
    list of LimitHit
        - ``Particle.friction`` when μ · plate_friction > 10: Bullet runs μ = 10 (the issue's
          finding: μ = 1000 gives exactly the table of μ = 10). Refused, not emulated: the cap
          is on the coefficient the solver uses in every contact (no unit choice or
          combination rule reaches past it), and a mass point's conveying still depends on μ
          far above 10 (docs/conveyor_theory.md: error C(Γ)/μ, C = 2.5 at Γ = 1.05).

        Bullet's angular-velocity clamp (|ω| dt <= π/2, ``btRigidBody::integrateVelocities``) is
        not here: only ``btSimpleDynamicsWorld`` calls it, not the discrete world pybullet steps
        (a spin of 2 rad per step is kept to 1e-13: hard case ``spin_clamp``).
    """
    out: list[LimitHit] = []
    mu = float(scene.particle.friction) * float(plate_friction)
    if mu > BULLET_MAX_FRICTION:
        out.append(LimitHit(
            "bullet", "Particle.friction", float(scene.particle.friction),
            f"Bullet clamps the combined friction μ_sphere·μ_plate = {mu:.6g} to {BULLET_MAX_FRICTION:g} "
            "(btManifoldResult::calculateCombinedFriction, MAX_FRICTION): it would run μ = 10",
            "use friction <= 10 in PyBullet, or the reference (μ up to 1e3) or mujoco backend"))
    e = float(scene.particle.restitution) * float(plate_restitution)
    if e > 1.0:   # not reachable through params (e <= 1, plate 1): a guard for the wiring
        out.append(LimitHit("bullet", "Particle.restitution", float(scene.particle.restitution),
                            f"combined restitution {e:.6g} > 1 (Bullet multiplies the bodies' e)",
                            "keep the plate's restitution at 1"))
    return out


def mujoco_limits(scene: Scene, dt: float, friction_correction: bool = True,
                  solimp: Sequence[float] | None = None, impratio: float = 1.0) -> list[LimitHit]:
    """The scene and settings values MuJoCo would clamp (docs/engine_limits.md).

    Parameters
    ----------
    scene : Scene
    dt : float
        The backend's step [s] (no MuJoCo clamp depends on it in the direct solref form the
        backend uses; kept for the uniform signature).
    friction_correction : bool
        The backend's option: with it the friction rows follow Coulomb's law with the scene's
        μ, so μ < mjMINMU runs as given; without it MuJoCo's own rows use max(μ, 1e-5).
    solimp : sequence of 5 floats or None
        ``MujocoSettings.solimp`` (None: the backend's default, at MuJoCo's maximum 0.9999).
    impratio : float
        ``MujocoSettings.impratio`` (MuJoCo divides by max(impratio, 1e-15)).

    Returns
    -------
    list of LimitHit
        - ``Particle.friction`` < 1e-5 with ``friction_correction=False``: MuJoCo runs 1e-5.
        - ``MujocoSettings.solimp`` entries outside MuJoCo's ranges (d0, d_width, midpoint in
          [1e-4, 0.9999], width >= 0, power >= 1): MuJoCo clamps them silently.
        - ``MujocoSettings.impratio`` <= 1e-15.
    """
    out: list[LimitHit] = []
    mu = float(scene.particle.friction)
    if mu < MUJOCO_MIN_FRICTION and not friction_correction:
        out.append(LimitHit(
            "mujoco", "Particle.friction", mu,
            f"MuJoCo raises every contact friction to mjMINMU = {MUJOCO_MIN_FRICTION:g} (mj_assignFriction): "
            f"it would run μ = {MUJOCO_MIN_FRICTION:g}",
            "use friction_correction=True (Coulomb rows with the scene's μ), or μ >= 1e-5"))
    if solimp is not None:
        if len(solimp) != 5:
            raise InputError(f"solimp must have 5 entries, got {solimp!r}")
        names = ("d0", "d_width", "width", "midpoint", "power")
        for i in (0, 1, 3):
            v = float(solimp[i])
            if not (MUJOCO_MIN_IMPEDANCE <= v <= MUJOCO_MAX_IMPEDANCE):
                out.append(LimitHit(
                    "mujoco", f"MujocoSettings.solimp[{i}] ({names[i]})", v,
                    f"MuJoCo clamps it to [mjMINIMP, mjMAXIMP] = [{MUJOCO_MIN_IMPEDANCE:g}, "
                    f"{MUJOCO_MAX_IMPEDANCE:g}] (getsolparam)",
                    f"use a value in [{MUJOCO_MIN_IMPEDANCE:g}, {MUJOCO_MAX_IMPEDANCE:g}] "
                    "(the backend's default 0.9999 is the most rigid MuJoCo allows)"))
        if float(solimp[2]) < 0.0:
            out.append(LimitHit("mujoco", "MujocoSettings.solimp[2] (width)", float(solimp[2]),
                                "MuJoCo clamps it to >= 0 (getsolparam)", "use width >= 0"))
        if float(solimp[4]) < 1.0:
            out.append(LimitHit("mujoco", "MujocoSettings.solimp[4] (power)", float(solimp[4]),
                                "MuJoCo clamps it to >= 1 (getsolparam)", "use power >= 1"))
    if not float(impratio) > 1e-15:
        out.append(LimitHit("mujoco", "MujocoSettings.impratio", float(impratio),
                            "MuJoCo divides by max(impratio, mjMINVAL = 1e-15) (mj_makeImpedance)",
                            "use impratio > 0 (the backend's default 1)"))
    return out


def limits(engine: str, scene: Scene, **options: Any) -> list[LimitHit]:
    """:func:`bullet_limits` or :func:`mujoco_limits` by backend name."""
    if engine == "bullet":
        return bullet_limits(scene, **options)
    if engine == "mujoco":
        return mujoco_limits(scene, **options)
    raise InputError(f"no engine limits known for backend {engine!r} (known: {', '.join(ENGINES)})")


def refusal_message(hits: Sequence[LimitHit]) -> str:
    """One line per hit: 'name = value: limit; way out'."""
    return "; ".join(f"{h.name} = {h.value:.6g}: {h.limit}; {h.way_out}" for h in hits)


def refuse(engine: str, hits: Sequence[LimitHit]) -> None:
    """Raise :class:`~bullet_salt.errors.RefusedSetting` naming every hit (nothing if none)."""
    if hits:
        raise RefusedSetting(f"backend {engine!r} cannot run this scene as given: {refusal_message(hits)}")


# --- transport error at a fixed step (issue 23, part 5) ---------------------------------------

#: the transport-error target of the step rule: |v_engine / v_reference − 1| <= 0.5 %
TRANSPORT_TARGET = 0.005
#: transport classes of :func:`transport_class`, and the coefficient K of each: the expected
#: relative transport error is K ω dt (docs/engine_limits.md, "Transport error at a fixed step":
#: the envelope of the errors measured with scripts/transport_step_error.py, both engines; they
#: share the stepping rules and agree to 1e-4 of the velocity)
INELASTIC, BOUNCING, CONTACT = "inelastic", "bouncing", "contact"
#: K of a bouncing orbit that never rests on the trough (measured: sugar crystal at Γ = 1.5,
#: period-1 bouncing, |K| <= ...; paper A, B, C at Γ = 11 within their sampling noise)
K_BOUNCING = 1.0
#: K of contact-dominated transport (chatter, inelastic collapse, sliding rides, releases):
#: measured |K| up to 9.9 (industrial trough, sugar crystal: -3.1 % at dt = 1e-5), 4.0 (μ = 1).
#: Not a bound: such orbits switch (the same trough at Γ = 2.5: a 15-cycle orbit the engines
#: miss, +5.5 % at dt = 1e-5, +12.5 % at 5e-6); :func:`transport_rule_bounds` is False there
K_CONTACT = 12.0
#: e = 0: K(Γ) = K_INELASTIC_12 (0.2 / (Γ - 1))^1.3, at least K_INELASTIC_MIN (measured 0.34 at
#: Γ = 1.2, 0.035 at 2, 0.004 at 3, 0.005 at 2.5 with β = 30°; the slip before take-off)
K_INELASTIC_12 = 0.40
K_INELASTIC_MIN = 0.005


def period_one_window(restitution: float) -> tuple[float, float]:
    """Γ range where the bouncing ball's period-1 orbit (one flight per drive period, no rest)
    exists and is stable, for restitution e (drag-free mass point, level plate):
    Γ_min = π (1 - e)/(1 + e) and Γ_max² = Γ_min² + 4 (1 + e²)/(1 + e)² (the classical
    bouncing-ball result; e = 0 gives sqrt(4 + π²) = :data:`theory.PERIOD_ONE_LIMIT`)."""
    e = float(restitution)
    lo = math.pi * (1.0 - e) / (1.0 + e)
    return lo, math.sqrt(lo * lo + 4.0 * (1.0 + e * e) / (1.0 + e) ** 2)


#: e at or above which a particle outside the period-1 window counts as bouncing (chaotic hops
#: that rarely rest: paper A, B) when no measured release rate is given
E_BOUNCING = 0.7


def transport_class(scene: Scene, releases_per_period: float | None = None) -> str:
    """How the scene conveys, for the step rule: ``inelastic`` (e = 0: rides and throws),
    ``bouncing`` (never rests on the trough) or ``contact`` (chatter, collapse, sliding rides).

    ``releases_per_period``: measured on the reference's table (releases / drive periods, e.g.
    from a short pilot run of the reference, :func:`releases_per_period`); 0 means a bouncing
    orbit. Without it, e > 0 counts as bouncing inside the period-1 window
    (:func:`period_one_window`) or for e >= :data:`E_BOUNCING`, else as contact (the larger K)."""
    e = float(scene.particle.restitution)
    if e == 0.0:
        return INELASTIC
    if releases_per_period is not None:
        return BOUNCING if releases_per_period == 0.0 else CONTACT
    g = scene.plate.gamma(scene.gravity) / math.cos(scene.plate.inclination)
    lo, hi = period_one_window(e)
    return BOUNCING if lo < g < hi or e >= E_BOUNCING else CONTACT


def releases_per_period(df: Any, frequency: float) -> float:
    """Releases per drive period of an event table (the reference's, for
    :func:`transport_class`): release rows over Σ (t_last - t_first) f of its particles."""
    g = df.groupby("particle")["t"]
    span = float((g.max() - g.min()).sum()) * float(frequency)
    return float((df["kind"] == "release").sum()) / span if span > 0 else 0.0


def transport_sensitivity(scene: Scene, releases_per_period: float | None = None) -> float:
    """K: the expected relative transport error of a fixed-step engine per unit ω dt."""
    kind = transport_class(scene, releases_per_period)
    if kind == INELASTIC:
        g = scene.plate.gamma(scene.gravity) / math.cos(scene.plate.inclination)
        if g <= 1.0:
            return 0.0
        return max(K_INELASTIC_MIN, K_INELASTIC_12 * (0.2 / (g - 1.0)) ** 1.3)
    return K_BOUNCING if kind == BOUNCING else K_CONTACT


def transport_rule_bounds(scene: Scene, releases_per_period: float | None = None) -> bool:
    """Whether :func:`transport_error` bounds the engines' error for this scene (the inelastic
    and bouncing classes), or only estimates it (contact-dominated transport, whose periodic
    orbits an engine can swap for a neighbouring one at any tested dt: compare with the
    reference; docs/engine_limits.md)."""
    return transport_class(scene, releases_per_period) != CONTACT


def transport_error(scene: Scene, dt: float, releases_per_period: float | None = None) -> float:
    """Expected |relative error| of a fixed-step engine's transport velocity at step dt [s]:
    K ω dt (:func:`transport_sensitivity`). Both engines (the backends share the stepping
    rules); the measured errors are not monotonic in dt, this is their envelope, a bound for
    the inelastic and bouncing classes and an estimate for contact-dominated transport
    (:func:`transport_rule_bounds`)."""
    return transport_sensitivity(scene, releases_per_period) * scene.plate.omega * float(dt)


def transport_step(scene: Scene, target: float = TRANSPORT_TARGET,
                   releases_per_period: float | None = None) -> float:
    """The largest step [s] whose expected transport error (:func:`transport_error`) is at most
    ``target`` (default :data:`TRANSPORT_TARGET`, 0.5 %); inf when the scene conveys nothing."""
    if not target > 0.0:
        raise InputError(f"target must be > 0, got {target!r}")
    k = transport_sensitivity(scene, releases_per_period)
    return math.inf if k == 0.0 else float(target) / (k * scene.plate.omega)


def transport_record(scene: Scene, dt: float) -> dict:
    """What the step rule says about a fixed-step run of ``scene`` at ``dt`` [s]: the engines
    record it in ``attrs["transport_error"]``.

    Returns
    -------
    dict
        ``expected`` (:func:`transport_error`, relative), ``class`` (:func:`transport_class`),
        ``target`` (:data:`TRANSPORT_TARGET`), ``dt_for_target`` [s] (:func:`transport_step`),
        ``bounded`` (:func:`transport_rule_bounds`: False where the rule is an estimate because
        contact-dominated transport can switch orbits at any step).
    """
    return {"expected": transport_error(scene, dt), "class": transport_class(scene),
            "target": TRANSPORT_TARGET, "dt_for_target": transport_step(scene),
            "bounded": transport_rule_bounds(scene), "rule": "docs/engine_limits.md, the step rule"}


def transport_warning(record: dict | None, dt: float | None = None) -> str | None:
    """One warning line for a run whose expected transport error (a :func:`transport_record`)
    is above its target or not bounded by the rule; None otherwise."""
    if not record or (record["expected"] <= record["target"] and record["bounded"]):
        return None
    at = "" if dt is None else f" at dt = {dt:g} s"
    line = (f"warning: expected transport-velocity error up to {record['expected']:.2%}{at} "
            f"({record['class']} transport, {record['rule']}); dt <= {record['dt_for_target']:.3g} s "
            f"meets {record['target']:.1%}")
    if not record["bounded"]:
        line += ("; contact-dominated transport can switch orbits at any dt: compare with the "
                 "reference backend")
    return line
