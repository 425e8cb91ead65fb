"""Closed-form pieces of the paper's mass-point model (and the rotating sphere), shared by every
backend and analysis module. SI units.

- plate kinematics x_s = ax sin(θ + φ_x), y_s = ay sin θ with θ = ωt + phase
  (:func:`plate_state`; φ_x = ``phase_x``, 0 for the paper's stroke), and the phases where
  the normal force on a particle riding the plate falls / rises through zero
  (:func:`release_phases`);
- gravity in plate coordinates on an inclined plate, (g_x, -g_n) = (-g sin α, -g cos α)
  (:func:`gravity_components`), and the forces on a particle riding the plate: the normal
  force (:func:`normal_coeffs`), the friction that keeps it sticking (:func:`stick_coeffs`),
  the sliding acceleration (:func:`slide_coeffs`), all of the form c + a sin θ + b cos θ;
- free flight under gravity and Stokes drag (rate k = 1/τ, k = 0 without drag), exact, for
  either sign of the time s (:func:`flight`, :func:`flight_velocity`, :func:`apex_time`;
  :func:`flight_tilted`, :func:`flight_velocity_tilted` with a tangential gravity g_x);
- the Schiller-Naumann drag factor f(|v|) = 1 + 0.15 (c|v|)^0.687 (:func:`drag_factor`) and
  the terminal speed it gives (:func:`terminal_speed`); its flight has no closed form
  (:mod:`bullet_salt.nonlinear_flight` integrates it);
- the impact law, Eqs. (6) and (10)-(12) of the paper (:func:`impact_law`), and its rotating
  sphere version (:func:`impact_law_spin`, :func:`rotation_rates`; docs/rotation.md).

The scalar functions are numba-compiled (callable from Python and from the reference kernel,
where the small ones are inlined); the rest is plain Python.
"""
from __future__ import annotations

import math
from typing import Any

from numba import njit

__all__ = ["SPIN_CONVENTION", "drag_integrals", "flight_axis", "flight", "flight_tilted",
           "flight_velocity_tilted", "flight_velocity", "apex_time", "impact_law", "impact_law_spin", "capped_slip_change",
           "gravity_components", "plate_state", "normal_coeffs", "stick_coeffs", "slide_coeffs",
           "drag_factor", "terminal_speed", "rotation_rates", "release_phases"]

TWO_PI = 2.0 * math.pi

#: Sign of the spin columns (every backend).
SPIN_CONVENTION = ("omega > 0 clockwise seen with x right and y up (about -z): forward rolling "
                   "for v_x > 0; contact-point slip u = v_x - omega r - v_sx")


@njit(cache=True, inline="always")
def drag_integrals(s, k):
    """E1 = (1 - e^{-ks})/k and E2 = (s - E1)/k, stable for every k >= 0 and either sign of s
    (k = 0 gives s, s²/2)."""
    x = k * s
    if abs(x) < 0.5:
        # Horner series: E1 = s Σ (-x)^n/(n+1)!, E2 = s² Σ (-x)^n/(n+2)!; terms to x^13.
        e1 = 0.0
        e2 = 0.0
        # c1[n] = 1/(n+1)!, so E1 uses c1[n] and E2 uses c1[n+1]
        c1 = (1.0, 1 / 2, 1 / 6, 1 / 24, 1 / 120, 1 / 720, 1 / 5040, 1 / 40320, 1 / 362880,
              1 / 3628800, 1 / 39916800, 1 / 479001600, 1 / 6227020800, 1 / 87178291200,
              1 / 1307674368000, 1 / 20922789888000)
        for n in range(13, -1, -1):
            e1 = e1 * (-x) + c1[n]
            e2 = e2 * (-x) + c1[n + 1]
        return s * e1, s * s * e2
    em = -math.expm1(-x)
    e1 = em / k
    return e1, (s - e1) / k


@njit(cache=True, inline="always")
def flight_axis(s, y0, v0, acc, k):
    """Position and velocity after time s (either sign) of dv/dt = acc - k v (exact). Returns (y, v)."""
    e1, e2 = drag_integrals(s, k)
    return y0 + v0 * e1 + acc * e2, v0 * math.exp(-k * s) + acc * e1


@njit(cache=True)
def flight(s, x0, y0, vx0, vy0, g, k):
    """Free flight of a mass point for time s (either sign): gravity -g in y, drag rate k.
    Returns (x, y, vx, vy)."""
    x, vx = flight_axis(s, x0, vx0, 0.0, k)
    y, vy = flight_axis(s, y0, vy0, -g, k)
    return x, y, vx, vy


@njit(cache=True)
def flight_tilted(s, x0, y0, vx0, vy0, gx, gn, k):
    """Free flight for time s (either sign) under gravity (gx, -gn) in plate coordinates
    (:func:`gravity_components`) and drag rate k. Returns (x, y, vx, vy); gx = 0 is
    :func:`flight` with g = gn, bit for bit."""
    x, vx = flight_axis(s, x0, vx0, gx, k)
    y, vy = flight_axis(s, y0, vy0, -gn, k)
    return x, y, vx, vy


@njit(cache=True)
def flight_velocity_tilted(s, vx, vy, gx, gn, k):
    """Velocity (vx, vy) after a free flight of time s (either sign) under gravity (gx, -gn)."""
    e1 = drag_integrals(s, k)[0]
    ek = math.exp(-k * s)
    return vx * ek + gx * e1, vy * ek - gn * e1


@njit(cache=True)
def flight_velocity(s, vx, vy, g, k):
    """Velocity (vx, vy) after a free flight of time s (either sign)."""
    e1 = drag_integrals(s, k)[0]
    ek = math.exp(-k * s)
    return vx * ek, vy * ek - g * e1


@njit(cache=True, inline="always")
def apex_time(vy, g, k):
    """Time from a rising flight's state (vertical velocity vy > 0) to its apex:
    log(1 + k vy/g)/k (vy/g without drag)."""
    return math.log1p(k * vy / g) / k if k > 0.0 else vy / g


@njit(cache=True)
def impact_law(vx1, vy1, vsx, vsy, e, mu):
    """Rebound velocity (vx2, vy2) of a mass point hitting the plate, Eqs. (6), (10)-(12).

    Normal: vy2 - vsy = -e (vy1 - vsy). Tangential: the Coulomb impulse |Jx| = μ Jy opposes the
    slip u = vx1 - vsx and may stop it (Eq. 12: vx2 = vsx) but never reverse it.
    """
    vy2 = vsy - e * (vy1 - vsy)
    dv = mu * (1.0 + e) * (vsy - vy1)  # = μ Jy / m >= 0 for an approaching particle
    u = vx1 - vsx
    if u > 0.0:
        vx2 = vx1 - dv
        if vx2 < vsx:
            vx2 = vsx
    elif u < 0.0:
        vx2 = vx1 + dv
        if vx2 > vsx:
            vx2 = vsx
    else:
        vx2 = vx1
    return vx2, vy2


@njit(cache=True)
def impact_law_spin(vx1, vy1, wr1, vsx, vsy, e, mu, q):
    """Rebound (vx2, vy2, wr2) of a rotating sphere; wr = ω r (ω > 0 clockwise), q = m r²/I.

    Normal as Eq. (6). The slip of the contact point u = vx1 - wr1 - vsx changes by
    (1 + q) Δvx for a tangential velocity change Δvx = Jx/m, and ω r by -q Δvx; |Δvx| is
    μ (1 + e)(vsy - vy1) (Coulomb, μ Jy/m) capped at |u|/(1 + q) so the slip stops, never reverses.
    """
    vy2 = vsy - e * (vy1 - vsy)
    d = capped_slip_change(mu * (1.0 + e) * (vsy - vy1), vx1 - wr1 - vsx, q)
    return vx1 + d, vy2, wr1 - q * d


@njit(cache=True, inline="always")
def capped_slip_change(dv, u, q):
    """The change of v_x of a rotating sphere whose contact point slips at u, from a Coulomb
    impulse of size dv = μ J_y/m (Eqs. 10-12 with rotation): |Δv_x| = min(dv, |u|/(1 + q)),
    opposite to u, so the slip stops but never reverses (0 if u = 0); ω r changes by -q Δv_x."""
    cap = abs(u) / (1.0 + q)
    d = dv if dv < cap else cap
    if u > 0.0:
        d = -d
    elif u == 0.0:
        d = 0.0
    return d


# --- inclined plate, elliptical drive, forces on a particle riding the plate ------------------

def gravity_components(g: float, inclination: float) -> tuple[float, float]:
    """(g_x, g_n) [m/s²]: gravity in plate coordinates is (g_x, -g_n) = (-g sin α, -g cos α)
    for a plate inclined by α [rad] with +x uphill (α > 0); (0.0, g) exactly for α = 0."""
    if inclination == 0.0:
        return 0.0, g
    return -g * math.sin(inclination), g * math.cos(inclination)


@njit(cache=True)
def plate_state(th, ax, ay, w, phx):
    """Plate at phase θ = ωt + phase: (x_s, y_s, v_sx, v_sy, a_sx, a_sy) [m, m/s, m/s²] with
    x_s = ax sin(θ + φ_x), y_s = ay sin θ (φ_x = ``phase_x``)."""
    tx = th + phx
    sx, cx = math.sin(tx), math.cos(tx)
    sn, cs = math.sin(th), math.cos(th)
    return ax * sx, ay * sn, ax * w * cx, ay * w * cs, -ax * w * w * sx, -ay * w * w * sn


def normal_coeffs(gn: float, k: float, ay: float, w: float) -> tuple[float, float, float]:
    """(c, a, b) of N/m = c + a sin θ + b cos θ = g_n + a_sy + k v_sy, the normal force per
    mass on a particle moving with the plate normally (Stokes drag, rate k)."""
    return gn, -ay * w * w, k * ay * w


def stick_coeffs(gx: float, k: float, ax: float, w: float, phx: float) -> tuple[float, float, float]:
    """(c, a, b) of F/m = c + a sin θ + b cos θ = a_sx + k v_sx - g_x: the tangential force per
    mass friction must supply to keep a particle sticking to the plate (Stokes drag). With
    x_s = ax sin(θ + φ_x) the φ_x terms are folded into a and b."""
    cp, sp = math.cos(phx), math.sin(phx)
    a1, b1 = -ax * w * w, k * ax * w          # F = a1 sin(θ+φ) + b1 cos(θ+φ) - g_x
    return -gx, a1 * cp - b1 * sp, a1 * sp + b1 * cp


def slide_coeffs(sigma: float, mu: float, gx: float, gn: float, k: float, ay: float,
                 w: float) -> tuple[float, float, float]:
    """(c0, c1, c2) of dv_x/dt = -k v_x + c0 + c1 sin θ + c2 cos θ for a particle sliding on
    the plate with slip sign σ: kinetic friction -σ μ N plus the tangential gravity g_x."""
    c, a, b = normal_coeffs(gn, k, ay, w)
    return gx - sigma * mu * c, -sigma * mu * a, -sigma * mu * b


# --- Schiller-Naumann drag ---------------------------------------------------------------------

#: Schiller-Naumann correlation F = 3πηD v (1 + SN_A Re^SN_B).
SN_A, SN_B = 0.15, 0.687


@njit(cache=True, inline="always")
def drag_factor(speed, c):
    """Schiller-Naumann factor f = 1 + 0.15 Re^0.687 with Re = c |v| (c = ρ_f D/η [s/m]): the
    drag is f times the Stokes drag 3πηD v."""
    return 1.0 + SN_A * (c * speed) ** SN_B


def terminal_speed(g: float, k: float, c: float = 0.0) -> float:
    """Terminal speed v_t [m/s]: the root of k v f(v) = g (f = :func:`drag_factor`; c = 0 is
    Stokes, v_t = g/k); inf without drag (k = 0). Bisection to adjacent floats (the force
    balance is strictly increasing in v)."""
    if k <= 0.0:
        return math.inf
    if c == 0.0:
        return g / k
    lo, hi = 0.0, g / k                 # f >= 1: v_t <= the Stokes terminal speed
    while True:
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            return hi
        if k * mid * (1.0 + SN_A * (c * mid) ** SN_B) < g:
            lo = mid
        else:
            hi = mid


def rotation_rates(scene: Any, inertia_factor: float) -> tuple[float, float, float]:
    """(Q, k_r, λ) of a sphere with I = c m r² (c = ``inertia_factor``; inf: mass point).

    Q = m r²/I = 1/c; rotational Stokes drag I dω/dt = -πηD³ω gives k_r = πηD³/I = (4/3) Q k
    [1/s] (τ_r = 1/k_r = (3c/4) τ, 0.3 τ for a solid sphere); while rolling on the plate v_x
    relaxes at λ = (Q k + k_r)/(1 + Q) [1/s].
    """
    qq = 0.0 if math.isinf(inertia_factor) else 1.0 / inertia_factor
    kr = 4.0 / 3.0 * qq * scene.kdrag
    return qq, kr, (qq * scene.kdrag + kr) / (1.0 + qq)


def release_phases(g: float, k: float, ay: float, omega: float) -> tuple[float, float] | None:
    """Plate phases θ in [0, 2π) where N/m = g - ay ω² sin θ + k ay ω cos θ, the normal force
    on a particle moving with the plate, falls / rises through 0: (θ_fall, θ_rise), or None if
    N never vanishes (ay ω sqrt(ω² + k²) <= g). On an inclined plate pass g_n = g cos α; the
    drive's φ_x does not enter (N depends on the normal motion only; Stokes drag)."""
    r = ay * omega * math.hypot(omega, k)
    if r <= g:
        return None
    a, alpha = math.acos(-g / r), math.atan2(omega, k)
    return (a - alpha) % TWO_PI, (-a - alpha) % TWO_PI
