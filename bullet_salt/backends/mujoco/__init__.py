"""MuJoCo backend: the paper's mass-point scene in MuJoCo's soft-constraint solver (CPU, headless).

One concept per module: :mod:`.settings` (``MujocoSettings``, units), :mod:`.model` (the MJCF),
:mod:`.world` (``MujocoWorld``: the engine wrapper), :mod:`.adapter` (the fixed-step
recorder's adapter ``MujocoStepping``: plate drive, step, penetration recovery, contacts,
impact readings), :mod:`.friction` (the friction correction), :mod:`.limits` (refusals,
stated tolerance), :mod:`.probes` (free flight, still-plate stepping), :mod:`.backend`
(``MujocoBackend``: options, checks, attrs), :mod:`.bed` (a bed of colliding grains,
``MujocoBed``; docs/beds.md). Every public name is importable from here.

Scene. Each sphere has its own plate: a ``box`` geom on a body with two slide joints (x, z) and
``gravcomp="1"``, ``plate_mass_ratio`` times the sphere's mass. Before every step the plate's
joint positions are set to the exact x_s(t_n), y_s(t_n) and its joint velocities to the value
the contact solver should see (:attr:`MujocoSettings.plate_velocity_lag`,
:attr:`MujocoSettings.gravity_offset`). A mocap or static plate cannot do this: it has no
velocity in the contact Jacobian. The sphere is a point mass on three slide joints (x, y, z;
MuJoCo z is the paper's normal y, MuJoCo x the paper's x), with a hinge about MuJoCo y added for
``rotation=True``. Only explicit ``<pair>`` contacts exist (every geom has contype = conaffinity
= 0), one per sphere and its plate: spheres never touch each other, and a sphere with its plate
is its own constraint island, so one ``mj_step`` advances the whole batch and each sphere's run
is the one it has alone.

Contact. Elliptic cone, condim 3, margin 0, flat ``solimp`` at MuJoCo's maximum impedance 0.9999,
``solref = (0, -(1 + e e^{-k dt})/dt)`` (direct form, zero stiffness: the normal row's reference
acceleration is -(1 + e e^{-k dt}) v_n/dt, a velocity-level restitution applied to the pre-step
relative velocity; e^{-k dt} is the drag the contact step does not apply, docs/mujoco_particle_b.md) and ``solreffriction = (0, -1/dt)`` (stop the slip within the step). Newton solver run
to its exact minimum (tolerance 0), no warm start, Euler integrator.

Friction correction (``friction_correction=True``, the default). In a sliding contact
MuJoCo's friction reference (stop the slip in one step) lies outside the friction cone; the
convex solver then projects onto the cone, which raises the normal force: the sphere leaves
with an extra normal velocity μ|u_after|/(1+μ²) and loses μ times more slip than Coulomb's law
allows (MuJoCo documents this: complementarity is violated, "the only way to initiate slip is
to generate some motion in the normal direction"). The correction runs between ``mj_step1``
and ``mj_step2``: for a contact whose slip MuJoCo's own normal impulse cannot stop under the
cone, the friction rows' reference acceleration ``efc_aref`` is replaced by the slip change the
cone allows with that normal impulse (Coulomb sliding); sticking contacts keep MuJoCo's
reference. MuJoCo's solver still computes every force; ``friction_correction=False`` is the
uncorrected engine.

Penetration recovery. The contact is found at the first step start where the sphere
penetrates (up to |v| dt deep) and zero stiffness never pushes it out, so the backend lifts a
penetrating sphere to the surface, velocities untouched (as Bullet's split impulse): the
rotating sphere before the solve (MuJoCo puts the contact point in the middle of the
penetration, which would shorten the spin's lever), the mass point after the step.

Units. Inside MuJoCo lengths are in units of L (default the sphere diameter D), time in units
of T (default dt, so MuJoCo's step is 1), mass in units of the particle mass. In SI a 60 µm
sphere does not compile (its inertia is below mjMINVAL = 1e-15). Users see SI only.

Time grid and reading (as the PyBullet backend). Steps sit on the absolute grid t_n = n dt.
MuJoCo's Euler step is semi-implicit (v += dt a; x += dt v): positions are states at t_n, the
stored velocity is the velocity at t_n - dt/2, and the contact solve at step n works on that
pre-step velocity. With the exact drag coupling the velocity recursion is the exact flight map.

Drag. ``drag_coupling="exact"``: explicit joint damping b = m (1 - e^{-k dt})/dt on the slide
joints (``eulerdamp`` disabled, so MuJoCo applies -b v explicitly) and gravity scaled by
(1 - e^{-k dt})/(k dt): one step is then v <- e^{-k dt} v - g (1 - e^{-k dt})/k, the exact
solution of dv/dt = -g - k v, for any dt/τ; the hinge gets I (1 - e^{-k_r dt})/dt (exact spin
decay). ``"viscosity"``: MuJoCo's own inertia-box fluid model (``<option viscosity>``) with
diaginertia m D²/6 on every axis, so that the equivalent box has side D and the force is
exactly -3πηD v; MuJoCo integrates it explicitly (v <- (1 - k dt) v - g dt), whose velocity
error is up to k dt/2 relative. Either coupling is refused for k dt (k_r dt rotating) above
``MujocoSettings.max_kdt``: the contact step cancels the drag over the whole step, a rebound
error of about k dt of the impact speeds (single-impact targets measured to hold up to 2e-3);
the refusal is a :class:`bullet_salt.errors.RefusedSetting` naming dt, τ, the limit and the way
out.

Events (read from ``d.contact`` and ``d.efc_force`` after each step that has contacts). A
sphere whose contact carries a positive normal force is "in contact" during that step.
- impact: a sphere in flight gets a contact at step n. Its position at t_n and its pre-solve
  velocity (post-solve velocity minus dt·qacc, the velocity at t_n - dt/2 of the incoming
  flight) define the incoming exact flight; the impact time is the root of the exact gap
  y(t) - y_s(t) in [t_n - dt, t_n]. vx_in, vy_in are that flight at the root; vx_out, vy_out
  are the post-solve velocity carried back from t_n + dt/2 to the root with the exact flight
  law; x, y, plate state at the root.
- contact: if the sphere is in contact again at the next step, the impact row gets
  ``contact=True`` and the sphere stays on the plate until a step without normal force.
- release: the first step without normal force after a contact interval, placed at that
  step's start t_n, velocity carried from t_n + dt/2 to t_n, y = y_s(t_n).

The step loop and the reading shared with the PyBullet backend (grid entry, event machine, gap
root, rows -> SI table, the first-order rebound error bound) are
:mod:`bullet_salt.backends.stepping`. Plausibility
(``attrs["monitor"]``): the stated rebound tolerance is twice
:func:`~bullet_salt.backends.stepping.impact_error_bound` plus the drag step's k dt of the
approach speed scale (refused above ``max_kdt``), the depth allowance the plate half thickness.
"""
from __future__ import annotations

try:
    import mujoco  # noqa: F401  (the optional extra: a one-line hint when it is missing)
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ImportError("backend 'mujoco' needs the optional extra: pip install 'bullet-salt[mujoco]'"
                      ) from exc

from ..stepping import END_NAMES, Units
from .adapter import MujocoStepping, run_fixed
from .backend import BACKEND, MujocoBackend, run
from .bed import WALL_HEIGHT, MujocoBed, bed_model_xml, check_bed, run_bed_fixed
from .friction import correct_friction
from .limits import check_setting, rebound_tolerance
from .model import model_xml
from .probes import free_flight, still_plate_steps
from .settings import (DEFAULT_DT, DRAG_COUPLINGS, SPIN_AXIS, SUPPORTED_DEPARTURES, MujocoSettings,
                       choose_units)
from .shapes import MujocoGrainWorld, grain_model_xml
from .world import MujocoWorld

__all__ = ["BACKEND", "DEFAULT_DT", "DRAG_COUPLINGS", "END_NAMES", "SPIN_AXIS",
           "SUPPORTED_DEPARTURES", "WALL_HEIGHT", "MujocoBackend", "MujocoBed", "MujocoSettings", "MujocoStepping",
           "MujocoGrainWorld", "MujocoWorld", "Units", "bed_model_xml", "check_bed", "check_setting", "choose_units",
           "correct_friction", "free_flight", "grain_model_xml", "model_xml", "rebound_tolerance", "run",
           "run_bed_fixed", "run_fixed", "still_plate_steps"]
