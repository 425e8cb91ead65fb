"""An independent explicit simulation of a chatter sequence in 60-digit arithmetic (mpmath).

Hop by hop from the exact flight (gravity, Stokes drag) and the exact sinusoidal plate, each
impact root found by mpmath.findroot on the absolute gap y_p - y_s, the paper's impact law
applied exactly: what :func:`bullet_salt.backends.reference.chatter.collapse` must equal in the limit.
"""
from __future__ import annotations

import mpmath as mp

mp.mp.dps = 120


def explicit_chatter(*, g, k, ax, ay, omega, e, mu, th0, u0, w0, phx=0.0, gx=0.0,
                     q=0.0, kr=0.0, wr0=0.0, stops=(1e-4, 1e-8, 1e-12, 1e-16), max_hops=100000):
    """Explicit hops from the impact at phase th0 (rebound relative normal speed u0, slip w0,
    spin surface speed wr0) until the rebound speed falls below each u0 × stops[i].

    Returns a list of (stop, s, xr, w, wr, hops): the elapsed time, the displacement relative
    to the plate, the slip v_x - v_sx and ω r after the last hop above that stop.
    """
    g, k, ax, ay, w_, e, mu = map(mp.mpf, (g, k, ax, ay, omega, e, mu))
    th0, u, w, phx, gx, q, kr, wr = map(mp.mpf, (th0, u0, w0, phx, gx, q, kr, wr0))
    u0 = mp.mpf(u0)

    def e1(s):
        return s if k == 0 else -mp.expm1(-k * s) / k

    def e2(s):
        return s * s / 2 if k == 0 else (s - e1(s)) / k

    s = mp.mpf(0)
    xr = mp.mpf(0)
    out = []
    todo = list(stops)
    hops = 0
    while todo and hops < max_hops:
        th = th0 + w_ * s
        ys0 = ay * mp.sin(th)
        vsy0 = ay * w_ * mp.cos(th)
        vsx0 = ax * w_ * mp.cos(th + phx)
        xs0 = ax * mp.sin(th + phx)
        vy0 = vsy0 + u
        vx0 = vsx0 + w

        def gap(t):
            return (ys0 + vy0 * e1(t) - g * e2(t)) - ay * mp.sin(th + w_ * t)

        n0 = g - ay * w_ ** 2 * mp.sin(th) + k * vsy0
        guess = 2 * u / (n0 + k * u)
        def gap_rate(t):
            return (vy0 * mp.exp(-k * t) - g * e1(t)) - ay * w_ * mp.cos(th + w_ * t)

        # Newton on the simple root near the guess (the gap is concave there)
        t = guess
        for _ in range(100):
            dt = gap(t) / gap_rate(t)
            t -= dt
            if abs(dt) < mp.mpf(10) ** -40 * t:
                break
        else:
            raise RuntimeError(f"no convergence at hop {hops}: u={float(u):.3e} t={float(t):.3e} guess={float(guess):.3e} n0={float(n0):.3e}")
        vy1 = vy0 * mp.exp(-k * t) - g * e1(t)
        vx1 = vx0 * mp.exp(-k * t) + gx * e1(t)
        xp = vx0 * e1(t) + gx * e2(t)
        vsy = ay * w_ * mp.cos(th + w_ * t)
        vsx = ax * w_ * mp.cos(th + phx + w_ * t)
        xr += xp - (ax * mp.sin(th + phx + w_ * t) - xs0)
        wr = wr * mp.exp(-kr * t)
        s += t
        vin = vsy - vy1
        assert vin > 0
        dv = mu * (1 + e) * vin
        slip = vx1 - vsx
        if q == 0:
            if slip > 0:
                slip = max(slip - dv, mp.mpf(0))
            elif slip < 0:
                slip = min(slip + dv, mp.mpf(0))
        else:
            uc = slip - wr
            d = min(dv, abs(uc) / (1 + q))
            d = -d if uc > 0 else (mp.mpf(0) if uc == 0 else d)
            slip += d
            wr -= q * d
        w = slip
        u = e * vin
        hops += 1
        while todo and u <= u0 * todo[0]:
            out.append((todo.pop(0), s, xr, w, wr, hops))
    return out
