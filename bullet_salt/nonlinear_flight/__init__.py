"""Free flight under a nonlinear drag law (Schiller-Naumann), integrated with error control, and
its rigorous contact searches: small numba functions over plain floats and a parameter vector
``F`` (:func:`flight_params`), shared by the reference kernel, the PyBullet and MuJoCo backends
and the studies.

The flight (plate coordinates; any consistent units)

    x' = v_x,  y' = v_y,  v_x' = g_x - k f(|v|) v_x,  v_y' = -g_n - k f(|v|) v_y,
    f(s) = 1 + 0.15 (c s)^0.687                            (:func:`bullet_salt.physics.drag_factor`)

has no closed form (the drag couples the two axes through |v|). One concept per module,
bottom-up (each imports only those before it; docs/architecture.md, docs/assumptions.md):

- :mod:`.dop853`: the method DOP853 (Dormand & Prince, order 8; scipy's coefficients), the
  step-size controller's constants, ``RTOL`` = 1e-13;
- :mod:`.status`: the statuses of a rigorous search (``FOUND, NONE_BEFORE, NEVER, CAP``, shared
  with the reference's Stokes search), ``XTOL`` = 1e-13, ``MAX_ITER``;
- :mod:`.parameters`: the parameter vector ``F`` (layout ``FGX ... FMU``), the speed scale and
  the tolerances (atol = RTOL V_ref, RTOL V_ref²/g);
- :mod:`.integrator`: the flight's ODE, one DOP853 step with Hairer's 5th/3rd order error
  estimate, the controlled :func:`advance` that lands on the time it is given, :func:`flight`;
- :mod:`.gap`: the contact search :func:`gap_root` (bounds of a_y from the drag's bounds in the
  speed: safe advance, unique-root bracket, Halley polish to ``XTOL``), :func:`apex`,
  :func:`next_contact`;
- :mod:`.riding`: riding the plate (contact mode): the sticking and sliding segments and their
  end searches by conservative advancement;
- :mod:`.law`: :class:`FlightLaw`, one flight law (closed-form Stokes or integrated) for every
  caller.

numba caches each compiled function next to its own file and recompiles it only when that
file changes: after editing one of these modules, delete the caches of the modules that call
it (docs/architecture.md, "Compiled kernels and numba's cache").
"""
from __future__ import annotations

# the names the single module bullet_salt/nonlinear_flight.py had from physics stay importable here
from ..physics import (SN_A, SN_B, TWO_PI, apex_time, flight as stokes_flight, flight_tilted,
                       flight_velocity, flight_velocity_tilted, gravity_components, terminal_speed)
from .dop853 import (A, B, E3, E5, MAX_FACTOR, MAX_STEPS, MIN_FACTOR, N_STAGES, RTOL, SAFETY,
                     work_array)
from .gap import apex, drag_bounds, gap_root, gap_terms, next_contact
from .integrator import accel, advance, dop853_step, first_step, flight
from .law import FlightLaw, stokes_time_to_level
from .parameters import (FATV, FATX, FAX, FAY, FC, FGN, FGX, FK, FMU, FPHX, FVT, FW, flight_params,
                         scene_flight_params, speed_scale, tolerances)
from .riding import (NEWTON_FINISH, SLIDE_RELEASE, SLIDE_STOPS, SN_D, STICK_RELEASE, STICK_SLIP_BACK,
                     STICK_SLIP_FORWARD, slide_accel, slide_advance, slide_bounds, slide_search,
                     slide_step, slide_terms, stick_lipschitz, stick_search, stick_terms)
from .status import CAP, FOUND, MAX_ITER, NEVER, NONE_BEFORE, XTOL

__all__ = [
    # the flight law and the Python entry points
    "FlightLaw", "flight", "next_contact", "apex", "gap_root", "stokes_time_to_level", "work_array",
    # the parameter vector F and its tolerances
    "flight_params", "scene_flight_params", "speed_scale", "tolerances",
    "FGX", "FGN", "FK", "FC", "FVT", "FATX", "FATV", "FAY", "FW", "FAX", "FPHX", "FMU",
    # the method
    "RTOL", "SAFETY", "MIN_FACTOR", "MAX_FACTOR", "MAX_STEPS", "N_STAGES", "A", "B", "E5", "E3",
    # the searches' statuses and tolerances
    "XTOL", "MAX_ITER", "FOUND", "NONE_BEFORE", "NEVER", "CAP",
    # compiled pieces (numba)
    "accel", "dop853_step", "first_step", "advance", "drag_bounds", "gap_terms",
    # riding the plate
    "STICK_RELEASE", "STICK_SLIP_BACK", "STICK_SLIP_FORWARD", "SLIDE_STOPS", "SLIDE_RELEASE",
    "SN_D", "NEWTON_FINISH", "stick_terms", "stick_lipschitz", "stick_search", "slide_accel",
    "slide_terms", "slide_bounds", "slide_step", "slide_advance", "slide_search",
]
