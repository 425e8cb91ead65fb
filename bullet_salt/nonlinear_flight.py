"""Free flight under a nonlinear drag law (Schiller-Naumann), integrated with error control, and
its rigorous contact search: small numba functions over plain floats and a parameter vector
``F`` (:func:`flight_params`), shared by the reference kernel, the PyBullet backend and the
studies.

The flight (plate coordinates; any consistent units)

    x' = v_x,  y' = v_y,  v_x' = g_x - k f(|v|) v_x,  v_y' = -g_n - k f(|v|) v_y,
    f(s) = 1 + 0.15 (c s)^0.687                            (:func:`bullet_salt.physics.drag_factor`)

has no closed form (the drag couples the two axes through |v|). It is integrated with the
explicit Runge-Kutta method DOP853 (Dormand & Prince, order 8; Hairer, Nørsett & Wanner,
*Solving ODEs I*, the coefficients scipy's ``DOP853`` uses) and Hairer's combined 5th/3rd
order error estimator: a step is accepted when its error norm (RMS over the four components
of error / scale) is <= 1, with scale_i = atol_i + RTOL max(|z_i|, |z_i new|), RTOL = 1e-13,
positions integrated as displacements from the flight's start (so the tolerance does not
depend on where the particle is), atol = RTOL V_ref (velocities) and RTOL V_ref²/g
(displacements), V_ref the scene's speed scale (:func:`speed_scale`, :func:`tolerances`). Every event search
evaluates the flight only at times it lands on exactly (no interpolation). Measured against
``solve_ivp`` (DOP853 and Radau at rtol 1e-13) the flight's error is ~1e-15 relative, below
the contact search's time tolerance ``XTOL`` = 1e-13 s by two orders of magnitude
(tests/test_nonlinear_drag.py, docs/reference.md).

Contact search (:func:`gap_root`): the gap h = y_p - y_s has h'' = a_y + ay ω² sin θ, and
a_y = -g_n - k f(|v|) v_y is bounded on [s, ∞) from the state at s, because the drag is
bounded and monotone in the speed:

- the speed never exceeds V = max(|v(s)|, v_t) (v_t: terminal speed under the full g,
  k v_t f(v_t) = g; d|v|/dt <= g - k f(|v|) |v|);
- v_y never exceeds U = max(v_y(s), 0) (v_y' < 0 wherever v_y >= 0);

so -g_n - k f(V) U <= a_y <= -g_n + k f(V) V. These replace the Stokes bounds of
:mod:`.contact` (same quadratic lower bound = safe advance, upper bound = unique-root
bracket, Halley polish to ``XTOL``); above the plate stroke the search jumps to where the
lower bound of y_p reaches the stroke's top.

Parameters: ``F`` = [g_x, g_n, k, c, v_t, atol_x, atol_v, ay, ω] (layout ``FGX ... FW``; any
consistent units), built by :func:`flight_params` / :func:`scene_flight_params`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .physics import (SN_A, SN_B, apex_time, flight as stokes_flight, flight_tilted,
                      flight_velocity, flight_velocity_tilted, gravity_components, terminal_speed)

__all__ = ["FlightLaw", "flight", "next_contact", "apex", "gap_root", "stokes_time_to_level",
           "flight_params", "scene_flight_params", "tolerances", "RTOL", "XTOL"]

TWO_PI = 2.0 * math.pi
#: relative tolerance of every integration step
RTOL = 1e-13
#: event-time tolerance of the searches [time] (the contact search's XTOL)
XTOL = 1e-13
#: iteration cap of one search (the contact search's)
MAX_ITER = 100000
#: status of a rigorous event search (this module's and the reference's contact search,
#: :func:`bullet_salt.backends.reference.contact.first_root`): a root found, none before the
#: search's end s_max, none ever, the iteration cap reached (counted, never seen)
FOUND, NONE_BEFORE, NEVER, CAP = 0, 1, 2, 3
#: what ends a sticking segment (:func:`stick_search`): release (N = 0), slip with σ = -1
#: (the plate drags the particle back), slip with σ = +1
STICK_RELEASE, STICK_SLIP_BACK, STICK_SLIP_FORWARD = 0, 1, 2
#: what ends a sliding segment (:func:`slide_search`): the slip stops, release (N = 0)
SLIDE_STOPS, SLIDE_RELEASE = 0, 1
#: layout of the parameter vector F
FGX, FGN, FK, FC, FVT, FATX, FATV, FAY, FW, FAX, FPHX, FMU = range(12)
#: step-size control (scipy's values): safety factor, smallest and largest step ratio
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0
#: steps of one :func:`advance` before it gives up (never reached in the tests)
MAX_STEPS = 100000

# DOP853 (Dormand-Prince 8(5,3)): nodes, stage matrix, weights, error estimators
_C = (0.0, 0.05260015195876773, 0.0789002279381516, 0.1183503419072274, 0.2816496580927726,
      0.3333333333333333, 0.25, 0.3076923076923077, 0.6512820512820513, 0.6, 0.8571428571428571, 1.0)
_A = (
    (),
    (0.05260015195876773,),
    (0.0197250569845379, 0.0591751709536137),
    (0.02958758547680685, 0.0, 0.08876275643042054),
    (0.2413651341592667, 0.0, -0.8845494793282861, 0.924834003261792),
    (0.037037037037037035, 0.0, 0.0, 0.17082860872947386, 0.12546768756682242),
    (0.037109375, 0.0, 0.0, 0.17025221101954405, 0.06021653898045596, -0.017578125),
    (0.03709200011850479, 0.0, 0.0, 0.17038392571223998, 0.10726203044637328, -0.015319437748624402,
     0.008273789163814023),
    (0.6241109587160757, 0.0, 0.0, -3.3608926294469414, -0.868219346841726, 27.59209969944671,
     20.154067550477894, -43.48988418106996),
    (0.47766253643826434, 0.0, 0.0, -2.4881146199716677, -0.590290826836843, 21.230051448181193,
     15.279233632882423, -33.28821096898486, -0.020331201708508627),
    (-0.9371424300859873, 0.0, 0.0, 5.186372428844064, 1.0914373489967295, -8.149787010746927,
     -18.52006565999696, 22.739487099350505, 2.4936055526796523, -3.0467644718982196),
    (2.273310147516538, 0.0, 0.0, -10.53449546673725, -2.0008720582248625, -17.9589318631188,
     27.94888452941996, -2.8589982771350235, -8.87285693353063, 12.360567175794303,
     0.6433927460157636),
)
_B = (0.054293734116568765, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003,
      -5.801203960010585, 0.3111643669578199, -0.1521609496625161, 0.20136540080403034,
      0.04471061572777259)
_E5 = (0.01312004499419488, 0.0, 0.0, 0.0, 0.0, -1.2251564463762044, -0.4957589496572502,
       1.6643771824549864, -0.35032884874997366, 0.3341791187130175, 0.08192320648511571,
       -0.022355307863886294)
_E3 = (-0.18980075407240762, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003,
       -5.801203960010585, -0.4226823213237919, -0.1521609496625161, 0.20136540080403034,
       0.02265179219836082)
N_STAGES = 12
A = np.zeros((N_STAGES, N_STAGES))
for _i, _row in enumerate(_A):
    A[_i, :len(_row)] = _row
B, E5, E3 = np.array(_B), np.array(_E5), np.array(_E3)
del _i, _row


def speed_scale(speed_amplitude: float, gravity: float, diameter: float) -> float:
    """V_ref of the tolerances: the plate speed amplitude Aω, or the speed sqrt(g D) of a fall
    over one diameter if that is larger (a still plate)."""
    return max(speed_amplitude, math.sqrt(gravity * diameter))


def tolerances(gravity: float, v_ref: float) -> tuple[float, float]:
    """(atol of displacements, atol of velocities) of flights whose speeds are of order
    ``v_ref`` under ``gravity`` (any consistent units): RTOL v_ref²/g, RTOL v_ref."""
    return RTOL * v_ref * v_ref / gravity, RTOL * v_ref


def flight_params(gx: float, gn: float, k: float, c: float, ay: float, w: float,
                  v_ref: float, g: float | None = None, ax: float = 0.0, phx: float = 0.0,
                  mu: float = 0.0) -> np.ndarray:
    """F for gravity (gx, -gn), Stokes rate k, Re per speed c, a plate of normal amplitude ay
    and angular frequency w (the contact search), speeds of order v_ref (the tolerances);
    ``g`` the full gravity (default hypot(gx, gn)) for the terminal speed; the plate's
    tangential amplitude ax, its phase lead phx and the friction μ (riding the plate)."""
    g = math.hypot(gx, gn) if g is None else g
    atx, atv = tolerances(g, v_ref)
    return np.array([gx, gn, k, c, terminal_speed(g, k, c), atx, atv, ay, w, ax, phx, mu],
                    dtype=np.float64)


def scene_flight_params(scene) -> np.ndarray:
    """F of a :class:`bullet_salt.Scene` in SI (c = 0 for a Stokes scene: the functions here
    then integrate the Stokes flight, which the tests compare with the closed form)."""
    p, q, fl = scene.plate, scene.particle, scene.fluid
    gx, gn = gravity_components(scene.gravity, p.inclination)
    c = fl.reynolds_per_speed(q.diameter) if fl.nonlinear else 0.0
    return flight_params(gx, gn, scene.kdrag, c, p.ay, p.omega,
                         speed_scale(p.speed_amplitude, scene.gravity, q.diameter), scene.gravity,
                         p.ax, p.phase_x, q.friction)

@njit(cache=True, inline="always")
def accel(vx, vy, gx, gn, k, c):
    """Acceleration (a_x, a_y) of the flight at velocity (vx, vy)."""
    kf = k * (1.0 + SN_A * (c * math.sqrt(vx * vx + vy * vy)) ** SN_B)
    return gx - kf * vx, -gn - kf * vy


@njit(cache=True)
def dop853_step(X, Y, vx, vy, h, gx, gn, k, c, atx, atv, wk):
    """One DOP853 step of size h (either sign) from displacement (X, Y), velocity (vx, vy).

    ``wk``: work array (12, 4) (stage velocities and accelerations). Returns
    (X1, Y1, vx1, vy1, err) with err the scaled error norm (the step is good when err <= 1).
    """
    for i in range(N_STAGES):
        ux, uy = vx, vy
        for j in range(i):
            a = A[i, j]
            if a != 0.0:
                ux += h * a * wk[j, 2]
                uy += h * a * wk[j, 3]
        wk[i, 0], wk[i, 1] = ux, uy
        wk[i, 2], wk[i, 3] = accel(ux, uy, gx, gn, k, c)
    dX = dY = dvx = dvy = 0.0
    e50 = e51 = e52 = e53 = e30 = e31 = e32 = e33 = 0.0
    for i in range(N_STAGES):
        b, c5, c3 = B[i], E5[i], E3[i]
        k0, k1, k2, k3 = wk[i, 0], wk[i, 1], wk[i, 2], wk[i, 3]
        dX += b * k0
        dY += b * k1
        dvx += b * k2
        dvy += b * k3
        e50 += c5 * k0
        e51 += c5 * k1
        e52 += c5 * k2
        e53 += c5 * k3
        e30 += c3 * k0
        e31 += c3 * k1
        e32 += c3 * k2
        e33 += c3 * k3
    X1, Y1, vx1, vy1 = X + h * dX, Y + h * dY, vx + h * dvx, vy + h * dvy
    sc0 = atx + RTOL * max(abs(X), abs(X1))
    sc1 = atx + RTOL * max(abs(Y), abs(Y1))
    sc2 = atv + RTOL * max(abs(vx), abs(vx1))
    sc3 = atv + RTOL * max(abs(vy), abs(vy1))
    n5 = (e50 / sc0) ** 2 + (e51 / sc1) ** 2 + (e52 / sc2) ** 2 + (e53 / sc3) ** 2
    n3 = (e30 / sc0) ** 2 + (e31 / sc1) ** 2 + (e32 / sc2) ** 2 + (e33 / sc3) ** 2
    if n5 == 0.0 and n3 == 0.0:
        return X1, Y1, vx1, vy1, 0.0
    return X1, Y1, vx1, vy1, abs(h) * n5 / math.sqrt((n5 + 0.01 * n3) * 4.0)


@njit(cache=True)
def first_step(vx, vy, gx, gn, k, c):
    """A first step size [time] for a flight from (vx, vy): a fraction of the shorter of the
    drag's relaxation time 1/(k f) and the time |v|/g over which gravity turns the velocity
    (the controller corrects it)."""
    sp = math.sqrt(vx * vx + vy * vy)
    g = math.hypot(gx, gn)
    t1 = 1.0 / (k * (1.0 + SN_A * (c * sp) ** SN_B)) if k > 0.0 else math.inf
    t2 = (sp + 1e-300) / g
    return 0.3 * min(t1, max(t2, 1e-3 * t1))


@njit(cache=True)
def advance(X, Y, vx, vy, s, h, gx, gn, k, c, atx, atv, wk):
    """Integrate the flight over time s (either sign), landing exactly on s.

    ``h``: the step size to try first (|h|; 0: :func:`first_step`). Returns (X, Y, vx, vy,
    h_next, n_steps) with h_next the controller's proposal for the next step (> 0), or
    n_steps = -1 if MAX_STEPS were not enough.
    """
    if s == 0.0:
        return X, Y, vx, vy, h, 0
    if h <= 0.0:
        h = first_step(vx, vy, gx, gn, k, c)
    sgn = 1.0 if s > 0.0 else -1.0
    done = 0.0
    rest = abs(s)
    n = 0
    while rest > 0.0:
        if n >= MAX_STEPS:
            return X, Y, vx, vy, h, -1
        last = h >= rest
        hs = rest if last else h
        X1, Y1, vx1, vy1, err = dop853_step(X, Y, vx, vy, sgn * hs, gx, gn, k, c, atx, atv, wk)
        n += 1
        if err <= 1.0:
            X, Y, vx, vy = X1, Y1, vx1, vy1
            fac = MAX_FACTOR if err == 0.0 else min(MAX_FACTOR, SAFETY * err ** (-1.0 / 8.0))
            if last:
                # the truncated last step says nothing new about the step size unless it grows
                h = max(h, hs * fac) if hs < h else hs * fac
                break
            done += hs
            rest = abs(s) - done
            h = hs * fac
        else:
            h = hs * max(MIN_FACTOR, SAFETY * err ** (-1.0 / 8.0))
    return X, Y, vx, vy, h, n


# --- the contact search -----------------------------------------------------------------------

@njit(cache=True, inline="always")
def drag_bounds(F, vx, vy):
    """(lo, hi): bounds of a_y over the rest of the flight from velocity (vx, vy) (module
    docstring)."""
    k, c, gn = F[FK], F[FC], F[FGN]
    sp = math.sqrt(vx * vx + vy * vy)
    vmax = max(sp, F[FVT])
    kf = k * (1.0 + SN_A * (c * vmax) ** SN_B)
    return -gn - kf * max(vy, 0.0), -gn + kf * vmax


@njit(cache=True)
def gap_terms(F, th0, y0, s, Y, vx, vy):
    """Gap q = h, q' and q'' at time s (state Y, vx, vy; y = y0 + Y) and the bounds
    -m_lo <= q'' <= m_up on [s, ∞). Returns (q, q', q'', m_lo, m_up)."""
    ay, w = F[FAY], F[FW]
    th = th0 + w * s
    sn, cs = math.sin(th), math.cos(th)
    ayv = accel(vx, vy, F[FGX], F[FGN], F[FK], F[FC])[1]
    lo, hi = drag_bounds(F, vx, vy)
    aw2 = ay * w * w
    return y0 + Y - ay * sn, vy - ay * w * cs, ayv + aw2 * sn, aw2 - lo, hi + aw2


@njit(cache=True)
def gap_root(F, th0, y0, vx0, vy0, s_start, s_max, h0, wk, st):
    """First root of the gap of the flight from (x = 0, y0, vx0, vy0) at s = 0 with the plate
    at phase th0 then, in (s_start, s_max], given h(s_start) >= 0.

    Returns the status (FOUND, NONE_BEFORE or CAP). ``st`` (float array, 6)
    receives [s, X, Y, vx, vy, h_next]: the time of the root (or s_max), the displacement and
    velocity there and the step size to try next. ``wk``: work array (12, 4).
    """
    gx, gn, k, c, atx, atv = F[FGX], F[FGN], F[FK], F[FC], F[FATX], F[FATV]
    ay = F[FAY]
    X, Y, vx, vy, h, nst = advance(0.0, 0.0, vx0, vy0, s_start, h0, gx, gn, k, c, atx, atv, wk)
    s = s_start
    jumps = 0
    for _ in range(MAX_ITER):
        q, qd, _q2, mlo, mup = gap_terms(F, th0, y0, s, Y, vx, vy)
        if q <= 0.0:
            if s == s_start and qd > 0.0:
                q = 0.0
            elif qd < 0.0 or q < 0.0:
                st[0], st[1], st[2], st[3], st[4], st[5] = s, X, Y, vx, vy, h
                return FOUND
        y = y0 + Y
        if y > ay and jumps < 16:
            # above the stroke: y_p(s + u) >= y + vy u + lo u²/2 stays above ay up to its root
            lo = drag_bounds(F, vx, vy)[0]
            d = y - ay
            u = (vy + math.sqrt(vy * vy - 2.0 * lo * d)) / (-lo) * (1.0 - 1e-12)
            jumps += 1
            if u > 1e-3 * (s - s_start + u):
                if s + u >= s_max:
                    X, Y, vx, vy, h, nst = advance(X, Y, vx, vy, s_max - s, h, gx, gn, k, c, atx, atv, wk)
                    st[0], st[1], st[2], st[3], st[4], st[5] = s_max, X, Y, vx, vy, h
                    return NONE_BEFORE
                X, Y, vx, vy, h, nst = advance(X, Y, vx, vy, u, h, gx, gn, k, c, atx, atv, wk)
                s = s + u
                continue
        if q < 0.0:
            q = 0.0
        # upper bound root: a bracket with a unique root (m_up > 0 always here)
        du = -1.0
        if qd < 0.0:
            disc = qd * qd - 2.0 * mup * q
            if disc >= 0.0:
                du = 2.0 * q / (-qd + math.sqrt(disc))
        # lower bound root: a safe advance (m_lo >= g_n > 0)
        rt = math.sqrt(qd * qd + 2.0 * mlo * q)
        dl = (qd + rt) / mlo if qd >= 0.0 else 2.0 * q / (rt - qd)
        if du >= 0.0:
            lo_b = s + dl if dl < du else s
            hi_b = s + du
            if lo_b > s_max:
                X, Y, vx, vy, h, nst = advance(X, Y, vx, vy, s_max - s, h, gx, gn, k, c, atx, atv, wk)
                st[0], st[1], st[2], st[3], st[4], st[5] = s_max, X, Y, vx, vy, h
                return NONE_BEFORE
            return _polish(F, th0, y0, s, X, Y, vx, vy, h, lo_b, hi_b, s_max, wk, st)
        if dl < 1e-15:
            dl = 1e-15
        if s + dl > s_max:
            X, Y, vx, vy, h, nst = advance(X, Y, vx, vy, s_max - s, h, gx, gn, k, c, atx, atv, wk)
            st[0], st[1], st[2], st[3], st[4], st[5] = s_max, X, Y, vx, vy, h
            return NONE_BEFORE
        X, Y, vx, vy, h, nst = advance(X, Y, vx, vy, dl, h, gx, gn, k, c, atx, atv, wk)
        s = s + dl
    st[0], st[1], st[2], st[3], st[4], st[5] = s, X, Y, vx, vy, h
    return CAP


@njit(cache=True)
def _polish(F, th0, y0, s0, X0, Y0, vx0, vy0, h, lo, hi, s_max, wk, st):
    """Root on the bracket [lo, hi] (one root, q(lo) >= 0 >= q(hi)) with the state known at
    s0 <= lo: Halley steps from hi kept inside the shrinking bracket (bisection otherwise),
    every evaluation integrated from the latest time with q > 0, until the step is below
    XTOL. Fills ``st`` as :func:`gap_root`; returns its status."""
    gx, gn, k, c, atx, atv = F[FGX], F[FGN], F[FK], F[FC], F[FATX], F[FATV]
    sb, Xb, Yb, vxb, vyb = s0, X0, Y0, vx0, vy0      # base state (latest time with q >= 0)
    x = hi
    for _ in range(200):
        X, Y, vx, vy, h, nst = advance(Xb, Yb, vxb, vyb, x - sb, h, gx, gn, k, c, atx, atv, wk)
        q, qd, q2, _a, _b = gap_terms(F, th0, y0, x, Y, vx, vy)
        if q == 0.0:
            break
        if q > 0.0:
            lo = x
            sb, Xb, Yb, vxb, vyb = x, X, Y, vx, vy
        else:
            hi = x
        xn = 0.5 * (lo + hi)
        if qd != 0.0:
            dx = q / qd
            den = 1.0 - 0.5 * dx * q2 / qd
            if den > 0.5:
                dx = dx / den
            xh = x - dx
            if lo <= xh <= hi:
                xn = xh
        if abs(xn - x) <= XTOL or hi - lo <= XTOL:
            x = xn
            X, Y, vx, vy, h, nst = advance(Xb, Yb, vxb, vyb, x - sb, h, gx, gn, k, c, atx, atv, wk)
            break
        x = xn
    if x > s_max:
        X, Y, vx, vy, h, nst = advance(Xb, Yb, vxb, vyb, s_max - sb, h, gx, gn, k, c, atx, atv, wk)
        st[0], st[1], st[2], st[3], st[4], st[5] = s_max, X, Y, vx, vy, h
        return NONE_BEFORE
    st[0], st[1], st[2], st[3], st[4], st[5] = x, X, Y, vx, vy, h
    return FOUND


@njit(cache=True)
def apex(F, vx0, vy0, h0, wk, st):
    """Apex of a rising flight (vy0 > 0) from displacement 0: the root of v_y, which falls
    strictly (v_y' <= -g_n while v_y >= 0), by safeguarded Newton steps on [0, vy0/g_n] to
    XTOL. Fills ``st`` = [s, X, Y, vx, vy, h_next] at the apex."""
    gx, gn, k, c, atx, atv = F[FGX], F[FGN], F[FK], F[FC], F[FATX], F[FATV]
    lo, hi = 0.0, vy0 / gn
    sb, Xb, Yb, vxb, vyb = 0.0, 0.0, 0.0, vx0, vy0
    h = h0
    x = vy0 / (gn + k * (1.0 + SN_A * (c * math.hypot(vx0, vy0)) ** SN_B) * vy0)  # below the root
    X, Y, vx, vy = Xb, Yb, vxb, vyb
    for _ in range(200):
        X, Y, vx, vy, h, nst = advance(Xb, Yb, vxb, vyb, x - sb, h, gx, gn, k, c, atx, atv, wk)
        if vy > 0.0:
            lo = x
            sb, Xb, Yb, vxb, vyb = x, X, Y, vx, vy
        elif vy < 0.0:
            hi = x
        else:
            break
        ayv = accel(vx, vy, gx, gn, k, c)[1]
        xn = x - vy / ayv
        if not (lo <= xn <= hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) <= XTOL or hi - lo <= XTOL:
            x = xn
            X, Y, vx, vy, h, nst = advance(Xb, Yb, vxb, vyb, x - sb, h, gx, gn, k, c, atx, atv, wk)
            break
        x = xn
    st[0], st[1], st[2], st[3], st[4], st[5] = x, X, Y, vx, vy, h
    return FOUND


# --- riding the plate (contact mode) under nonlinear drag -------------------------------------
#
# A particle in contact moves with the plate normally (y = y_s, v_y = v_sy) and tangentially at
# v_x; its speed is sp = sqrt(v_x² + v_sy²), its drag rate k f(sp). Per mass:
#     normal force            N  = g_n + a_sy + k f(sp) v_sy
#     force to stick (v_x = v_sx)  Fs = a_sx - g_x + k f(sp) v_sx
#     sliding, slip sign σ    dv_x/dt = g_x - k f(sp) v_x - σ μ N
# None of the events (N = 0: release; μN ∓ Fs = 0: slip; v_x = v_sx: the slide stops) has a
# closed form, and where the plate's velocity passes through 0 the drag's second derivative
# is unbounded (|v|^0.687 v). Its first derivative is bounded (|f'(s)| s <= 0.103 (c s)^0.687):
# each search steps by q/L, L a Lipschitz bound of the searched function q = min(...) over the
# rest of the segment, so no event is skipped (conservative advancement), and finishes with a
# Newton step once q/|q'| is below 1e-6 of the plate period.

SN_D = SN_A * SN_B                      # f'(s) s = SN_D (c s)^SN_B
#: Newton finish of the riding searches: the last step, in plate periods
NEWTON_FINISH = 1e-6


@njit(cache=True, inline="always")
def _plate_kin(F, th):
    """(v_sx, v_sy, a_sx, a_sy, j_sx, j_sy) of the plate at phase th (j: jerk)."""
    w, ax, ay = F[FW], F[FAX], F[FAY]
    tx = th + F[FPHX]
    sx, cx, sn, cs = math.sin(tx), math.cos(tx), math.sin(th), math.cos(th)
    w2 = w * w
    return ax * w * cx, ay * w * cs, -ax * w2 * sx, -ay * w2 * sn, -ax * w2 * w * cx, -ay * w2 * w * cs


@njit(cache=True, inline="always")
def _kf(F, sp):
    """k f(sp) and its derivative with respect to sp (0 at sp = 0)."""
    k, c = F[FK], F[FC]
    p = (c * sp) ** SN_B
    return k * (1.0 + SN_A * p), (k * SN_D * p / sp if sp > 0.0 else 0.0)


@njit(cache=True)
def stick_terms(F, th):
    """A particle sticking to the plate at phase th: (N, Fs, dN/dt, dFs/dt) per mass."""
    vsx, vsy, asx, asy, jsx, jsy = _plate_kin(F, th)
    sp = math.sqrt(vsx * vsx + vsy * vsy)
    kf, dkf = _kf(F, sp)
    dsp = (vsx * asx + vsy * asy) / sp if sp > 0.0 else 0.0
    n = F[FGN] + asy + kf * vsy
    fs = asx - F[FGX] + kf * vsx
    return n, fs, jsy + dkf * dsp * vsy + kf * asy, jsx + dkf * dsp * vsx + kf * asx


@njit(cache=True)
def stick_lipschitz(F):
    """Bound L on |d/dt| of N, μN - Fs and μN + Fs for a sticking particle (any phase)."""
    w, ax, ay, k, c, mu = F[FW], F[FAX], F[FAY], F[FK], F[FC], F[FMU]
    amp = math.hypot(ax, ay)
    smax, amax = w * amp, w * w * amp
    fmax = 1.0 + SN_A * (c * smax) ** SN_B
    g1 = k * SN_D * (c * smax) ** SN_B * amax          # |f'(S) S' v| <= SN_D (c S)^B |a_s|
    ln = ay * w ** 3 + g1 + k * fmax * ay * w * w
    lf = ax * w ** 3 + g1 + k * fmax * ax * w * w
    return max(ln, mu * ln + lf)


@njit(cache=True)
def stick_search(F, th0, s_max):
    """End of a sticking segment from phase th0: the first root in (0, s_max] of
    q = min(N, μN - Fs, μN + Fs). Returns (s, code, status): code STICK_RELEASE (N),
    STICK_SLIP_BACK (μN - Fs: the plate drags it back, σ = -1) or STICK_SLIP_FORWARD
    (σ = +1); status FOUND, NONE_BEFORE or CAP (s where it stopped)."""
    mu, w = F[FMU], F[FW]
    lip = stick_lipschitz(F)
    finish = NEWTON_FINISH * TWO_PI / w
    s = 0.0
    for _ in range(MAX_ITER):
        n, fs, dn, dfs = stick_terms(F, th0 + w * s)
        q, dq, code = n, dn, STICK_RELEASE
        if mu * n - fs < q:
            q, dq, code = mu * n - fs, mu * dn - dfs, STICK_SLIP_BACK
        if mu * n + fs < q:
            q, dq, code = mu * n + fs, mu * dn + dfs, STICK_SLIP_FORWARD
        if s == 0.0 and q == 0.0 and abs(dq) <= lip * XTOL:
            dq = 0.0                           # a margin that starts at 0, flat to round-off
        if q < 0.0 or (q == 0.0 and dq < 0.0):   # (as the Stokes search: q = 0 with q' >= 0 goes on)
            return s, code, FOUND
        if dq < 0.0 and q < -dq * finish:
            s += q / -dq
            if s > s_max:
                return s_max, code, NONE_BEFORE
            return s, code, FOUND
        if lip == 0.0:                       # a still plate: every margin is constant, q > 0
            return s_max, code, NONE_BEFORE
        s += max(q / lip, XTOL)              # safe; an XTOL step may overshoot by < XTOL
        if s > s_max:
            return s_max, code, NONE_BEFORE
    return s, STICK_RELEASE, CAP


@njit(cache=True, inline="always")
def slide_accel(F, th, vx, sigma):
    """dv_x/dt of a particle sliding at v_x with slip sign σ, and N, at phase th."""
    vsx, vsy, asx, asy, jsx, jsy = _plate_kin(F, th)
    sp = math.sqrt(vx * vx + vsy * vsy)
    kf = F[FK] * (1.0 + SN_A * (F[FC] * sp) ** SN_B)
    n = F[FGN] + asy + kf * vsy
    return F[FGX] - kf * vx - sigma * F[FMU] * n, n


@njit(cache=True)
def slide_terms(F, th, vx, sigma):
    """Sliding at phase th: (q1, q2, dq1, dq2) with q1 = σ (v_x - v_sx) ω (the slip, scaled to
    an acceleration) and q2 = N."""
    w = F[FW]
    vsx, vsy, asx, asy, jsx, jsy = _plate_kin(F, th)
    sp = math.sqrt(vx * vx + vsy * vsy)
    kf, dkf = _kf(F, sp)
    n = F[FGN] + asy + kf * vsy
    a = F[FGX] - kf * vx - sigma * F[FMU] * n
    dsp = (vx * a + vsy * asy) / sp if sp > 0.0 else 0.0
    return sigma * (vx - vsx) * w, n, sigma * (a - asx) * w, jsy + dkf * dsp * vsy + kf * asy


@njit(cache=True)
def slide_bounds(F, vx0):
    """Bounds over a slide from v_x = vx0: (M1, L2) with |q1''| <= M1 and |q2'| <= L2
    (:func:`slide_terms`; inf if no bound exists).

    |v_x| never exceeds max(|vx0|, (|g_x| + μ N_max)/k) (d|v_x|/dt <= |g_x| + μN - k|v_x|),
    with f(V) <= 1.15 + 0.15 c V bounding N_max linearly in that speed. The slip's second
    derivative is bounded (the drag's first derivative is: |f'(sp) sp' v_x| <= 0.103 (c sp)^0.687
    |a_p|), so the slip search uses the quadratic lower bound like the Stokes SLIP search; N's
    second derivative is not (where the plate's velocity vanishes), so N uses L2."""
    w, ax, ay, k, c, mu, gx, gn = F[FW], F[FAX], F[FAY], F[FK], F[FC], F[FMU], F[FGX], F[FGN]
    beta = 0.15 * mu * c * ay * w
    if beta >= 1.0 or k <= 0.0:
        return math.inf, math.inf
    alpha = (abs(gx) + mu * (gn + ay * w * w + k * ay * w * (1.15 + 0.15 * c * ay * w))) / k
    vxm = max(abs(vx0), alpha / (1.0 - beta))
    v = vxm + ay * w
    fv = 1.0 + SN_A * (c * v) ** SN_B
    nmax = gn + ay * w * w + k * fv * ay * w
    amax = abs(gx) + k * fv * v + mu * nmax                 # |dv_x/dt|
    ap = amax + ay * w * w                                  # |d(v_x, v_sy)/dt|
    dfv = SN_D * (c * v) ** SN_B * ap                       # |f'(sp) sp' v| for |v| <= sp
    l2 = ay * w ** 3 + k * (dfv + fv * ay * w * w)
    m1 = w * (k * (dfv + fv * amax) + mu * l2 + ax * w ** 3)
    return m1, l2


@njit(cache=True)
def slide_step(F, th0, s, X, vx, h, sigma, wk):
    """One DOP853 step of size h of the slide (displacement X, velocity v_x) from time s after
    phase th0. Returns (X1, vx1, err) with err the scaled error norm."""
    w, atx, atv = F[FW], F[FATX], F[FATV]
    for i in range(N_STAGES):
        u = vx
        for j in range(i):
            a = A[i, j]
            if a != 0.0:
                u += h * a * wk[j, 1]
        wk[i, 0] = u
        wk[i, 1] = slide_accel(F, th0 + w * (s + _C[i] * h), u, sigma)[0]
    dX = dv = 0.0
    e5x = e5v = e3x = e3v = 0.0
    for i in range(N_STAGES):
        dX += B[i] * wk[i, 0]
        dv += B[i] * wk[i, 1]
        e5x += E5[i] * wk[i, 0]
        e5v += E5[i] * wk[i, 1]
        e3x += E3[i] * wk[i, 0]
        e3v += E3[i] * wk[i, 1]
    X1, vx1 = X + h * dX, vx + h * dv
    sc0 = atx + RTOL * max(abs(X), abs(X1))
    sc1 = atv + RTOL * max(abs(vx), abs(vx1))
    n5 = (e5x / sc0) ** 2 + (e5v / sc1) ** 2
    n3 = (e3x / sc0) ** 2 + (e3v / sc1) ** 2
    if n5 == 0.0 and n3 == 0.0:
        return X1, vx1, 0.0
    return X1, vx1, abs(h) * n5 / math.sqrt((n5 + 0.01 * n3) * 2.0)


@njit(cache=True)
def slide_advance(F, th0, s, X, vx, ds, h, sigma, wk):
    """Integrate the slide from time s over ds > 0 (landing on s + ds). Returns (X, vx, h_next,
    n_steps), n_steps = -1 if MAX_STEPS were not enough."""
    if ds <= 0.0:
        return X, vx, h, 0
    if h <= 0.0:
        h = 0.1 * TWO_PI / F[FW]
    done = 0.0
    n = 0
    while done < ds:
        if n >= MAX_STEPS:
            return X, vx, h, -1
        rest = ds - done
        last = h >= rest
        hs = rest if last else h
        X1, v1, err = slide_step(F, th0, s + done, X, vx, hs, sigma, wk)
        n += 1
        if err <= 1.0:
            X, vx = X1, v1
            fac = MAX_FACTOR if err == 0.0 else min(MAX_FACTOR, SAFETY * err ** (-1.0 / 8.0))
            if last:
                h = max(h, hs * fac) if hs < h else hs * fac
                break
            done += hs
            h = hs * fac
        else:
            h = hs * max(MIN_FACTOR, SAFETY * err ** (-1.0 / 8.0))
    return X, vx, h, n


@njit(cache=True)
def slide_search(F, th0, vx0, sigma, s_max, h0, wk, st):
    """End of a sliding segment from phase th0, velocity vx0, slip sign σ: the first root in
    (0, s_max] of q1 (the slip stops) or q2 (release, N = 0) (:func:`slide_terms`), each
    advanced safely by its own bound (:func:`slide_bounds`: the quadratic lower bound of q1,
    q2/L2). Returns the status (FOUND, NONE_BEFORE or CAP); ``st`` = [s, X, v_x, h_next,
    code] with code SLIDE_STOPS (v_x = v_sx) or SLIDE_RELEASE (N = 0)."""
    w = F[FW]
    m1, l2 = slide_bounds(F, vx0)
    finish = NEWTON_FINISH * TWO_PI / w
    s, X, vx, h = 0.0, 0.0, vx0, h0
    for _ in range(MAX_ITER):
        q1, q2, d1, d2 = slide_terms(F, th0 + w * s, vx, sigma)
        # a root: q < 0, or q = 0 falling (q = 0 with q' >= 0 goes on, as in the Stokes search).
        # A slide that starts where sticking ended has q1 = 0 and q1' = 0 (to round-off: the
        # slip grows at second order): a start slope within what q1'' <= M1 changes in XTOL is 0
        if s == 0.0 and q1 == 0.0 and abs(d1) <= m1 * XTOL:
            d1 = 0.0
        if q1 < 0.0 or (q1 == 0.0 and d1 < 0.0):
            st[0], st[1], st[2], st[3], st[4] = s, X, vx, h, SLIDE_STOPS
            return FOUND
        if q2 < 0.0 or (q2 == 0.0 and d2 < 0.0):
            st[0], st[1], st[2], st[3], st[4] = s, X, vx, h, SLIDE_RELEASE
            return FOUND
        q1 = max(q1, 0.0)
        q2 = max(q2, 0.0)
        rt = math.sqrt(d1 * d1 + 2.0 * m1 * q1)
        dl1 = (d1 + rt) / m1 if d1 >= 0.0 else 2.0 * q1 / (rt - d1)
        dl2 = q2 / l2 if l2 > 0.0 else math.inf     # l2 = 0: a still plate, N constant
        code = SLIDE_STOPS if dl1 <= dl2 else SLIDE_RELEASE
        q, dq = (q1, d1) if code == SLIDE_STOPS else (q2, d2)
        found = dq < 0.0 and q < -dq * finish
        step = q / -dq if found else max(min(dl1, dl2), XTOL)
        if s + step > s_max:
            X, vx, h, nst = slide_advance(F, th0, s, X, vx, s_max - s, h, sigma, wk)
            st[0], st[1], st[2], st[3], st[4] = s_max, X, vx, h, code
            return NONE_BEFORE
        X, vx, h, nst = slide_advance(F, th0, s, X, vx, step, h, sigma, wk)
        s += step
        if found:
            st[0], st[1], st[2], st[3], st[4] = s, X, vx, h, code
            return FOUND
    st[0], st[1], st[2], st[3], st[4] = s, X, vx, h, SLIDE_STOPS
    return CAP


# --- Python entry points (the PyBullet backend, tests) --------------------------------------

def work_array() -> np.ndarray:
    """A work array for the functions above."""
    return np.zeros((N_STAGES, 4))


def flight(F: np.ndarray, s: float, x: float, y: float, vx: float, vy: float,
           wk: np.ndarray | None = None) -> tuple[float, float, float, float]:
    """State (x, y, vx, vy) after a flight of time s (either sign) from (x, y, vx, vy)."""
    X, Y, vx1, vy1, _h, n = advance(0.0, 0.0, float(vx), float(vy), float(s), 0.0, F[FGX], F[FGN],
                                    F[FK], F[FC], F[FATX], F[FATV], work_array() if wk is None else wk)
    if n < 0:
        raise RuntimeError("nonlinear flight: step limit reached")
    return x + X, y + Y, vx1, vy1


def next_contact(F: np.ndarray, t: float, y: float, vx: float, vy: float, omega: float,
                 phase: float, s_max: float, s_start: float = 0.0) -> tuple[float, tuple[float, ...]]:
    """Time [s] from t until the flight (y, vx, vy) [m, m/s] first touches the plate (inf if not
    before ``s_max``) and the flight's (X, Y, vx, vy) displacement and velocity then (SI;
    :func:`gap_root` started ``s_start`` after t)."""
    th0 = (omega * t + phase) % TWO_PI
    st = np.zeros(6)
    status = gap_root(F, th0, float(y), float(vx), float(vy), float(s_start), float(s_max), 0.0,
                      work_array(), st)
    return (float(st[0]) if status == FOUND else math.inf), tuple(map(float, st[1:5]))


# --- one flight law for every caller -----------------------------------------------------------

class FlightLaw:
    """The free flight between contacts, in any consistent units (SI, or a backend's internal
    ones): gravity (gx, -gn), Stokes rate k and, for Schiller-Naumann drag, Re per unit speed
    c > 0. Stokes flights are closed form (:func:`bullet_salt.physics.flight`, the tilted
    version only when gx != 0, so the paper's scenes run the code they always ran); nonlinear
    ones are integrated (:func:`flight`). ay, w: the plate's normal amplitude and angular
    frequency; v_ref, g: the speed scale and the full gravity of the tolerances."""

    def __init__(self, gx: float, gn: float, k: float, c: float = 0.0, ay: float = 0.0,
                 w: float = 0.0, v_ref: float = 1.0, g: float | None = None):
        self.gx, self.gn, self.k, self.c = gx, gn, k, c
        self.nonlinear = c > 0.0 and k > 0.0
        self.tilted = gx != 0.0
        self.F = flight_params(gx, gn, k, c, ay, w, v_ref, g) if self.nonlinear else None
        self.wk = work_array()

    @classmethod
    def of_scene(cls, scene) -> "FlightLaw":
        """The flight of a :class:`bullet_salt.Scene` in SI (its drag law)."""
        p, q = scene.plate, scene.particle
        gx, gn = gravity_components(scene.gravity, p.inclination)
        c = scene.fluid.reynolds_per_speed(q.diameter) if scene.drag and scene.fluid.nonlinear else 0.0
        return cls(gx, gn, scene.kdrag, c, p.ay, p.omega,
                   speed_scale(p.speed_amplitude, scene.gravity, q.diameter), scene.gravity)

    def state(self, s: float, x: float, y: float, vx: float, vy: float) -> tuple[float, float, float, float]:
        """(x, y, vx, vy) after time s (either sign)."""
        if self.nonlinear:
            return flight(self.F, s, x, y, vx, vy, self.wk)
        if self.tilted:
            return flight_tilted(s, x, y, vx, vy, self.gx, self.gn, self.k)
        return stokes_flight(s, x, y, vx, vy, self.gn, self.k)

    def velocity(self, s: float, vx: float, vy: float) -> tuple[float, float]:
        """(vx, vy) after time s (either sign)."""
        if self.nonlinear:
            return flight(self.F, s, 0.0, 0.0, vx, vy, self.wk)[2:]
        if self.tilted:
            return flight_velocity_tilted(s, vx, vy, self.gx, self.gn, self.k)
        return flight_velocity(s, vx, vy, self.gn, self.k)

    def apex(self, y: float, vx: float, vy: float) -> tuple[float, float]:
        """(time to the apex, its height) of a rising flight (vy > 0) from height y."""
        if self.nonlinear:
            st = np.zeros(6)
            apex(self.F, vx, vy, 0.0, self.wk, st)
            return float(st[0]), y + float(st[2])
        ua = apex_time(vy, self.gn, self.k)
        return ua, stokes_flight(ua, 0.0, y, 0.0, vy, self.gn, self.k)[1]

    def time_to_level(self, y: float, vx: float, vy: float, level: float) -> float:
        """A lower bound on the time until the flight from (y, vx, vy) descends to ``level``
        (0 if y <= level), for schedules that must err early."""
        if not self.nonlinear:
            return stokes_time_to_level(y, vy, level, self.gn, self.k)
        if y <= level:
            return 0.0
        # a_y >= lo for the rest of the flight (drag_bounds): y(u) >= y + vy u + lo u²/2
        lo = drag_bounds(self.F, vx, vy)[0]
        d = y - level
        return (vy + math.sqrt(vy * vy - 2.0 * lo * d)) / (-lo)

    def next_contact(self, t: float, y: float, vx: float, vy: float, phase: float, s_max: float,
                     s_start: float = 0.0) -> float:
        """Nonlinear flights only: :func:`next_contact` (time to the first contact, inf if none
        before ``s_max``)."""
        return next_contact(self.F, t, y, vx, vy, self.F[FW], phase, s_max, s_start)[0]


def stokes_time_to_level(y: float, vy: float, level: float, g: float, k: float) -> float:
    """A lower bound on the time until a Stokes flight from (y, vy) descends to ``level``.

    From the exact apex (or from now when falling), the drag-free fall time is shorter than
    the true one (drag only slows a fall). Returns 0 if y <= level."""
    if y <= level:
        return 0.0
    s, v0 = 0.0, -vy
    if vy > 0.0:
        s = apex_time(vy, g, k)
        y = stokes_flight(s, 0.0, y, 0.0, vy, g, k)[1]
        v0 = 0.0
    f = y - level
    if f <= 0.0:
        return s
    return s + 2.0 * f / (v0 + math.sqrt(v0 * v0 + 2.0 * g * f))
