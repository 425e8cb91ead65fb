"""The exact limit of a chatter sequence: the reference kernel's inelastic collapse.

A particle that rebounds from the plate with a small relative normal speed u while the plate
pushes it (N > 0) hops ever lower: hop j lasts about 2 u e^j / (N/m) and the hops accumulate at
a finite time T ≈ 2u / ((1 - e) N/m). The reference records the impacts of the sequence down to
its ``lock_velocity``; below that it does not stop the sequence (that would drop its friction
impulse, ≈ μ u per collapse, a systematic error that moves the long-run attractor with the
tolerance) but applies the limit of all the remaining hops (:func:`collapse`):

- the time to the accumulation point and the plate's state there;
- the tangential slip there, after the friction impulse of every remaining impact (each one
  the paper's Coulomb impulse μ J_j, capped where the slip stops, never reversing it: Eqs.
  10-12) and the plate's tangential forcing between impacts;
- the displacement relative to the plate, and (rotating sphere) the spin.

How. Each hop is solved to round-off in the coordinates *relative to the plate*, where every
quantity is of the hop's own size (no cancellation against the plate's position or speed): the
gap obeys h'' = -k h' - n(t) with n(t) = g_n + a_sy(t) + k v_sy(t) (N/m of a particle moving
with the plate), the slip w = v_x - v_sx obeys w' = -k w - f(t) with f(t) = a_sx + k v_sx - g_x.
With n and f expanded in Taylor series at the hop's start (exact sinusoids there), both solve in
closed form as power series in t (:data:`ORDER` terms; the first dropped term is below 1e-16
of the kept ones inside the validity bounds), the hop's duration is a Newton root of the gap,
and the impact law is applied exactly. Hops are summed one by one until the rebound speed falls
below ``STOP_RATIO`` of the first; the geometric tail after that is added at leading order
(its effect is below round-off). docs/reference.md derives it and states the bounds.

When the sequence cannot be summed this way (the normal force changes by more than
:data:`N_CHANGE` of itself before the accumulation point, or the sequence lasts longer than
:data:`SEQ_SMALL` / ω or 1/k: near a release the "chatter" is a real hop), :func:`collapse`
returns ``NOT_SUMMABLE`` and the kernel simulates the next hop explicitly, as any flight.

Schiller-Naumann drag: the drag factor f(|v|) is frozen at the sequence's start (k_eff = k f);
its change over T moves the result by far less than that law's own integration tolerances.
"""
from __future__ import annotations

import math

from numba import njit

from ...physics import capped_slip_change
from ...scatter import restitution_draw
from .parameters import AX, AY, E, G, GX, KR, MU, PHX, Q, SPREAD, W

__all__ = ["SUMMED", "NOT_SUMMABLE", "PAST_END", "SEQ_SMALL", "N_CHANGE", "STOP_RATIO", "TAIL_EPS", "ORDER",
           "MAX_HOPS", "collapse", "summable"]

#: :func:`collapse` status: the sequence was summed to its accumulation point
SUMMED = 0
#: the sequence is not a chatter sequence that can be summed (see the module docstring)
NOT_SUMMABLE = 1
#: the run's t_end falls before the accumulation point
PAST_END = 2

#: the whole sequence must last at most SEQ_SMALL / ω and SEQ_SMALL / k
SEQ_SMALL = 1e-3
#: the normal force may change by at most this fraction of itself over the sequence
N_CHANGE = 1e-2
#: hops are summed until the rebound speed is below STOP_RATIO × the first one
STOP_RATIO = 2.0 ** -53
#: the closed-form rest of a sequence (first order in its duration) is used once its
#: second-order terms are below TAIL_EPS of the whole sequence
TAIL_EPS = 2.0 ** -54
#: Taylor terms of the forcing per hop (powers t^0 .. t^(ORDER-1) of n and f)
ORDER = 6
#: safety cap on the hops of one sequence (e <= 0.999 needs at most ~37 000)
MAX_HOPS = 1 << 20

#: 1/n! for n = 0..9
_INV_FACT = (1.0, 1.0, 1 / 2, 1 / 6, 1 / 24, 1 / 120, 1 / 720, 1 / 5040, 1 / 40320, 1 / 362880)


@njit(cache=True, inline="always")
def summable(P, k, th, u, nval):
    """True if the chatter sequence starting at plate phase ``th`` with rebound relative normal
    speed ``u`` > 0 under normal force per mass ``nval`` can be summed: N > 0, e < 1, and its
    estimated duration T0 = 2u / ((1 - e) N/m) within the bounds (module docstring)."""
    e = P[E]
    if nval <= 0.0 or e >= 1.0:
        return False
    w = P[W]
    t0 = 2.0 * u / ((1.0 - e) * nval)
    amp = P[AY] * w * math.hypot(w, k)          # |dn/dt| <= ω · amplitude of n's sinusoid
    return w * t0 <= SEQ_SMALL and k * t0 <= SEQ_SMALL and amp * t0 <= N_CHANGE * nval


@njit(cache=True, inline="always")
def _taylor(c0, amp_s, amp_c, sn, cs, w, k, out, terms):
    """Coefficients of the forcing's drag-convolution: out[p] = Σ_{m<=p} F_m (-k)^(p-m), where
    F_m = d^m/dt^m [c0 + amp_s sin(θ + ωt) + amp_c cos(θ + ωt)] at t = 0 (sn, cs = sin θ, cos θ),
    for p < ``terms``. Then ∫_0^t e^{-k(t-r)} F(r) dr = Σ_p out[p] t^(p+1)/(p+1)!."""
    p1 = amp_s * sn + amp_c * cs          # the sinusoid
    p2 = amp_s * cs - amp_c * sn          # its derivative / ω
    wm = 1.0
    prev = 0.0
    for m in range(terms):
        r = m & 3
        if r == 0:
            fm = p1 * wm
        elif r == 1:
            fm = p2 * wm
        elif r == 2:
            fm = -p1 * wm
        else:
            fm = -p2 * wm
        if m == 0:
            fm += c0
        prev = fm - k * prev
        out[m] = prev
        wm *= w


@njit(cache=True)
def collapse(P, k, th0, u0, w0, wr0, ckey, s_max, cn, cf, b):
    """Sum the chatter sequence that starts right after an impact at plate phase ``th0``.

    Parameters
    ----------
    P : float64 array
        The kernel's parameter vector (:func:`.parameters.params_vector`).
    k : float
        Drag rate [1/s] acting on the particle (P[K]; k f(|v|) under Schiller-Naumann).
    th0 : float
        Plate phase θ [rad] at the impact that starts the sequence.
    u0 : float
        That impact's rebound relative normal speed [m/s], > 0.
    w0, wr0 : float
        Tangential slip v_x - v_sx [m/s] and spin surface speed ω r [m/s] after that impact.
    ckey : uint64
        Key of the sequence's scatter sub-stream (:func:`bullet_salt.scatter.chatter_key`):
        with P[SPREAD] > 0 the impact that ends hop h draws its own e from it.
    s_max : float
        Time left to t_end [s] (inf: none).
    cn, cf, b : float64 arrays of length ORDER + 1
        Work arrays.

    Returns
    -------
    (status, s, xr, w, wr, hops)
        ``status`` SUMMED, NOT_SUMMABLE or PAST_END; then the duration s [s] to the
        accumulation point, the displacement relative to the plate xr [m], the slip w and ω r
        there (valid for SUMMED), and the hops summed one by one.
    """
    gn, ay, ax, wv, mu, e, qq = P[G], P[AY], P[AX], P[W], P[MU], P[E], P[Q]
    kr, phx, spread, gx = P[KR], P[PHX], P[SPREAD], P[GX]
    an_s, an_c = -ay * wv * wv, k * ay * wv         # n = gn + an_s sinθ + an_c cosθ
    amp_n = abs(an_s) + abs(an_c) + P[AX] * wv * (wv + k)   # bounds n's and f's sinusoids
    af_s, af_c = -ax * wv * wv, k * ax * wv         # f = -gx + af_s sin(θ+φ) + af_c cos(θ+φ)
    v = u0
    # the slip and ω r as base + change (the changes are small: their rounding does not
    # accumulate in the base), the time as a compensated sum
    bw, dw, bwr, dwr = w0, 0.0, wr0, 0.0
    w = w0
    wr = wr0
    xr = 0.0
    s = 0.0
    s_err = 0.0
    v_stop = STOP_RATIO * u0
    n_first = 0.0
    sn0, cs0 = math.sin(th0), math.cos(th0)
    snx0, csx0 = (sn0, cs0) if phx == 0.0 else (math.sin(th0 + phx), math.cos(th0 + phx))
    for hop in range(MAX_HOPS):
        # sin, cos of θ0 + ω s by the angle sum (ω s <= SEQ_SMALL: five series terms are exact)
        d = wv * s
        d2 = d * d
        cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 / 720.0))
        sd = d * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 / 5040.0)))
        sn, cs = sn0 * cd + cs0 * sd, cs0 * cd - sn0 * sd
        n0 = gn + an_s * sn + an_c * cs
        if n0 <= 0.0:
            return NOT_SUMMABLE, s, xr, w, wr, hop
        if n_first == 0.0:
            n_first = n0
        elif abs(n0 - n_first) > N_CHANGE * n_first:
            return NOT_SUMMABLE, s, xr, w, wr, hop
        # the series terms this hop needs: the first dropped one below 2^-54 of the leading
        # one at the estimated duration (and at least the two the closed-form rest uses)
        t = 2.0 * v / (n0 + k * v)
        rho = max(wv, k) * t
        term = max(amp_n / n0, 1.0)
        m = ORDER
        for q in range(1, ORDER):
            term *= rho / q
            if term <= 2.0 ** -54:
                m = max(q, 2)
                break
        _taylor(gn, an_s, an_c, sn, cs, wv, k, cn, m)
        if phx == 0.0:
            _taylor(-gx, af_s, af_c, sn, cs, wv, k, cf, m)
        else:
            _taylor(-gx, af_s, af_c, snx0 * cd + csx0 * sd, csx0 * cd - snx0 * sd, wv, k, cf, m)
        if hop > 0 and qq == 0.0 and spread == 0.0:
            # the rest of the sequence in closed form, if its first-order expansion is exact to
            # round-off and the slip cannot stop (or stays stopped) within it
            tl = 2.0 * v / ((1.0 - e) * n0)
            a_s = (cn[1] + k * n0) * tl / n0          # (dn/dt) T / n
            big = max(abs(a_s), k * tl, wv * tl)
            if big * big * v <= TAIL_EPS * u0:
                jl = mu * (1.0 + e) * v / (1.0 - e)
                f0 = cf[0]
                stuck = w == 0.0 and abs(f0) <= 0.25 * mu * (1.0 + e) * n0
                if stuck or abs(w) > 2.0 * (jl + abs(f0) * tl):
                    tt = tl * (1.0 - a_s / 3.0 - k * tl / 6.0)
                    if stuck:
                        xr -= f0 * (2.0 * v / n0) ** 2 / (2.0 * (1.0 - e * e))
                    else:
                        sig = 1.0 if w > 0.0 else -1.0
                        # Σ J_j and Σ J_j (T - t_j) over the rest's impacts (docs/reference.md)
                        sj = jl + mu * v * (a_s - k * tl) / (3.0 * (1.0 - e))
                        sjt = mu * 2.0 * e * v * v / (n0 * (1.0 - e) ** 2)
                        e1 = tt if k == 0.0 else -math.expm1(-k * tt) / k
                        xr += w * e1 - sig * sjt - tt * tt * (0.5 * cf[0] + cf[1] * tt / 6.0)
                        dw += (w * math.expm1(-k * tt) - sig * (sj - k * sjt)
                               - tt * (cf[0] + 0.5 * cf[1] * tt))
                        w = bw + dw
                    s += tt - s_err
                    if s > s_max:
                        return PAST_END, s, xr, w, wr, hop
                    return SUMMED, s, xr, w, wr, hop
        # the gap over the hop: h(t) = Σ_q b_q t^(q+1)/(q+1)!, h'(t) = Σ_q b_q t^q/q!, with
        # b_0 = v, b_q = v (-k)^q - cn[q-1] (q = 1..m)
        b[0] = v
        mk = v
        for q in range(1, m + 1):
            mk *= -k
            b[q] = mk - cn[q - 1]
        # Newton on h(t)/t from the first-order root t (1 - n' t/(3 n) - k t/6)
        t = t * (1.0 - (cn[1] + k * n0) * t / (3.0 * n0) - k * t / 6.0)
        for _it in range(12):
            f = 0.0
            fd = 0.0
            for q in range(m, 0, -1):
                f = f * t + b[q] * _INV_FACT[q + 1]
                fd = fd * t + q * b[q] * _INV_FACT[q + 1]
            f = f * t + v
            dt = f / fd
            t -= dt
            if abs(dt) <= 4e-16 * t:
                break
        if not (t > 0.0) or wv * t > SEQ_SMALL or k * t > SEQ_SMALL:
            return NOT_SUMMABLE, s, xr, w, wr, hop
        # arrival: relative normal velocity, slip and displacement relative to the plate
        hd = 0.0
        wt = 0.0
        xt = 0.0
        for q in range(m, 0, -1):
            hd = hd * t + b[q] * _INV_FACT[q]
            wt = wt * t + cf[q - 1] * _INV_FACT[q]
            xt = xt * t + cf[q - 1] * _INV_FACT[q + 1]
        hd = hd * t + v
        em = math.expm1(-k * t)
        e1 = t if k == 0.0 else -em / k
        xr += w * e1 - xt * t * t
        dw += w * em - wt * t
        w = bw + dw
        if kr != 0.0:
            dwr += wr * math.expm1(-kr * t)
            wr = bwr + dwr
        vin = -hd
        if not (vin > 0.0):
            return NOT_SUMMABLE, s, xr, w, wr, hop
        y = t - s_err                   # Kahan summation of the hop durations
        tot = s + y
        s_err = (tot - s) - y
        s = tot
        if s > s_max:
            return PAST_END, s, xr, w, wr, hop
        # the impact that ends the hop (Eqs. 6, 10-12; the rotating sphere's law with q = Q)
        ej = e if spread == 0.0 else restitution_draw(ckey, hop, e, spread)
        dv = mu * (1.0 + ej) * vin
        if qq == 0.0:
            if (w > 0.0 and w - dv > 0.0) or (w < 0.0 and w + dv < 0.0):
                dw += -dv if w > 0.0 else dv
                w = bw + dw
            elif w != 0.0:              # the slip stops (Eq. 12): exactly 0, the new base
                bw, dw, w = 0.0, 0.0, 0.0
        else:
            d = capped_slip_change(dv, w - wr, qq)
            dw += d
            dwr -= qq * d
            w = bw + dw
            wr = bwr + dwr
        v = ej * vin
        if v <= v_stop:
            # the geometric tail, at leading order: its effect is below round-off
            tt = 2.0 * v / ((1.0 - e) * n0)
            s += tt
            xr += w * tt
            jt = mu * (1.0 + e) * v / (1.0 - e)
            if qq == 0.0:
                if w > 0.0:
                    w = w - jt if w - jt > 0.0 else 0.0
                elif w < 0.0:
                    w = w + jt if w + jt < 0.0 else 0.0
            w -= cf[0] * tt
            if s > s_max:
                return PAST_END, s, xr, w, wr, hop
            return SUMMED, s, xr, w, wr, hop + 1
    return NOT_SUMMABLE, s, xr, w, wr, hop
