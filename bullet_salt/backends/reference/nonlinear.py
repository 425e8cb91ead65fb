"""The reference kernel's segments under Schiller-Naumann drag: the flight and the riding
searches of :mod:`bullet_salt.nonlinear_flight` (integrated, with rigorous bounds), called by
:func:`.kernel.run_particle` when P[LAW] is SCHILLER_NAUMANN (the mass point only).

:func:`sn_flight` and :func:`sn_contact` are out of line (not inlined into the kernel), each
with its own work arrays, so that the Stokes kernel carries neither their code nor their
arrays (measured: inlining them slows the Stokes runs). :func:`sn_contact` returns the contact
segment's tuple of :mod:`.segments` plus the integrator's next step size.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...nonlinear_flight.dop853 import N_STAGES
from ...nonlinear_flight.gap import apex, gap_root
from ...nonlinear_flight.parameters import FATV, FATX, FAX, FAY, FC, FGN, FGX, FK, FMU, FPHX, FVT, FW
from ...nonlinear_flight.riding import (SLIDE_RELEASE, SLIDE_STOPS, STICK_RELEASE, STICK_SLIP_BACK,
                                        slide_advance, slide_search, stick_search, stick_terms)
from ...nonlinear_flight.status import CAP, FOUND, NONE_BEFORE, XTOL
from ...physics import SN_A, SN_B
from .contact import next_down
from .parameters import ATOLV, ATOLX, AX, AY, CRE, G, GX, K, MU, PHX, VT, W
from .plate import advance_phase, friction_holds, plate_max
from .records import END_REST, END_TIME, GO_ON

__all__ = ["sn_params", "sn_factor", "sn_release_wait", "sn_normal", "sn_mode",
           "sn_stick_or_slide", "sn_always_stuck", "sn_flight", "sn_contact"]


@njit(cache=True)
def sn_params(P):
    """The nonlinear flight's parameter vector F (:mod:`bullet_salt.nonlinear_flight`) from P."""
    F = np.empty(12)
    F[FGX], F[FGN], F[FK], F[FC], F[FVT] = P[GX], P[G], P[K], P[CRE], P[VT]
    F[FATX], F[FATV], F[FAY], F[FW] = P[ATOLX], P[ATOLV], P[AY], P[W]
    F[FAX], F[FPHX], F[FMU] = P[AX], P[PHX], P[MU]
    return F


@njit(cache=True, inline="always")
def sn_factor(P, sp):
    """Schiller-Naumann factor f(sp) = 1 + 0.15 (c sp)^0.687 (c = P[CRE])."""
    return 1.0 + SN_A * (P[CRE] * sp) ** SN_B


@njit(cache=True)
def sn_release_wait(P, th, vx, vy):
    """Time after a release (or a rebound below the lock speed with N <= 0) at phase th,
    velocity (vx, vy = v_sy), from which the gap search starts under nonlinear drag.

    With h(0) = h'(0) = 0 the gap obeys h'' + k f_p h' = -N*, N* = g_n + a_sy + k f_p v_sy
    (f_p the particle's drag factor): h >= 0 while N* <= 0. f_p stays in [1, f(V)] (V =
    max(|v|, v_t) bounds the flight's speed), so N* <= N0 + δN with N0 the normal force at
    the release's factor f0 and δN = k max(f(V) - f0, f0 - 1) ay ω: the search starts where
    N0 + δN rises through 0 (closed form; 0 if it never falls below 0)."""
    k, ay, w, gn = P[K], P[AY], P[W], P[G]
    sp = math.sqrt(vx * vx + vy * vy)
    f0 = sn_factor(P, sp)
    fv = sn_factor(P, max(sp, P[VT]))
    dn = k * max(fv - f0, f0 - 1.0) * ay * w
    dth = next_down(-gn - dn, ay * w * w, -k * f0 * ay * w, th, True)
    return dth / w if dth != math.inf else 0.0


@njit(cache=True)
def sn_normal(P, sn, cs, vx):
    """N/m of a particle moving with the plate normally at phase (sn, cs), tangential
    velocity vx, under nonlinear drag."""
    ay, w = P[AY], P[W]
    vsy = ay * w * cs
    sp = math.sqrt(vx * vx + vsy * vsy)
    return P[G] - ay * w * w * sn + P[K] * sn_factor(P, sp) * vsy


@njit(cache=True)
def sn_mode(F, th, sigma):
    """Contact mode at phase th of a particle at the plate's velocity under nonlinear drag
    (F: :func:`sn_params`): (True, sigma) if friction can hold it
    (:func:`bullet_salt.nonlinear_flight.riding.stick_terms`), else (False, slip sign of the
    slide that starts)."""
    n, fs, _dn, _dfs = stick_terms(F, th)
    return friction_holds(F[FMU] * n, fs, sigma)


@njit(cache=True)
def sn_stick_or_slide(P, th, sigma):
    """:func:`sn_mode` from P."""
    return sn_mode(sn_params(P), th, sigma)


@njit(cache=True)
def sn_always_stuck(F):
    """True if a sticking particle provably never slips nor leaves the plate (nonlinear drag):
    the lower bounds of N and of the friction margin over every phase are > 0."""
    w, ax, ay, k, mu, gx, gn = F[FW], F[FAX], F[FAY], F[FK], F[FMU], F[FGX], F[FGN]
    fmax = 1.0 + SN_A * (F[FC] * w * math.hypot(ax, ay)) ** SN_B
    nmin = gn - ay * w * w - k * fmax * ay * w
    fmx = ax * w * w + abs(gx) + k * fmax * ax * w
    return nmin > 0.0 and mu * nmin - fmx > 0.0


@njit(cache=True)
def sn_flight(P, th, y, vx, vy, s0, s_max, hsn, cmax):
    """A flight under nonlinear drag from phase th, height y, velocity (vx, vy): the gap
    search (:func:`bullet_salt.nonlinear_flight.gap.gap_root`, from s0) and the running
    maximum of y with the flight's apex if it comes first. Out of line, with its own work
    arrays, so the Stokes kernel does not carry them. Returns (status, s, X, Y, vx, vy, h_next, cmax) at the root
    (or s_max): the displacement (X, Y) and velocity there."""
    F = sn_params(P)
    wk = np.zeros((N_STAGES, 4))
    st = np.zeros(6)
    status = gap_root(F, th, y, vx, vy, s0, s_max, hsn, wk, st)
    s_hit, hsn = st[0], st[5]
    if vy > 0.0:
        sta = np.zeros(6)
        apex(F, vx, vy, hsn, wk, sta)
        if sta[0] < s_hit and y + sta[2] > cmax:
            cmax = y + sta[2]
    return status, s_hit, st[1], st[2], st[3], st[4], hsn, cmax


@njit(cache=True)
def sn_contact(P, cyc, th, x, vx, wr, cmax, stick, sigma, nzero, hsn, s_max):
    """One contact segment under nonlinear drag (sticking or sliding, the searches of
    :mod:`bullet_salt.nonlinear_flight`), out of line like :func:`sn_flight`.

    Returns the contact segment's tuple of :mod:`.segments` (end GO_ON, END_TIME or END_REST,
    the state, the mode that follows, released, nzero, capped, forced) and the integrator's
    next step size."""
    F = sn_params(P)
    ax, ay, w, phx = P[AX], P[AY], P[W], P[PHX]
    wk = np.zeros((N_STAGES, 4))
    st = np.zeros(6)
    th_a = th
    released = False
    capped = 0
    if stick:
        if s_max == math.inf and sn_always_stuck(F):
            return END_REST, cyc, th, x, vx, wr, cmax, stick, sigma, released, nzero, capped, 0, hsn
        s_seg, code, status = stick_search(F, th, s_max)
        if status == CAP:
            capped = 1
            if s_max == math.inf:      # no end found: it stays on the plate
                return END_REST, cyc, th, x, vx, wr, cmax, stick, sigma, released, nzero, capped, 0, hsn
        cyc, th = advance_phase(cyc, th, w * s_seg)
        x = x + ax * (math.sin(th + phx) - math.sin(th_a + phx))
        vx = ax * w * math.cos(th + phx)
        cmax = plate_max(cmax, ay, th_a, w * s_seg, th, True)
        if status == NONE_BEFORE:
            return END_TIME, cyc, th, x, vx, wr, cmax, stick, sigma, released, nzero, capped, 0, hsn
        released = status == FOUND and code == STICK_RELEASE
        if status == FOUND and code != STICK_RELEASE:
            stick = False
            sigma = -1.0 if code == STICK_SLIP_BACK else 1.0
    else:
        status = slide_search(F, th, vx, sigma, s_max, hsn, wk, st)
        s_seg, hsn, code = st[0], st[3], int(st[4])
        if status == CAP:
            capped = 1
        cyc, th = advance_phase(cyc, th, w * s_seg)
        x, vx = x + st[1], st[2]
        cmax = plate_max(cmax, ay, th_a, w * s_seg, th, False)
        if status == CAP and s_max == math.inf:   # slides on without an end found
            return END_REST, cyc, th, x, vx, wr, cmax, stick, sigma, released, nzero, capped, 0, hsn
        if status == NONE_BEFORE:
            return END_TIME, cyc, th, x, vx, wr, cmax, stick, sigma, released, nzero, capped, 0, hsn
        released = status == FOUND and code == SLIDE_RELEASE
        if status == FOUND and code == SLIDE_STOPS:      # the slip stopped: stick, or slide on
            vx = ax * w * math.cos(th + phx)
            stick, sigma = sn_mode(F, th, sigma)
    forced = 0
    nzero = nzero + 1 if s_seg <= XTOL and not released else 0
    if nzero > 2:
        # degenerate transition (a margin and its slope ~0: stick and slide alternate at zero
        # length): slide 10 XTOL on with the last slip sign, then decide again
        forced = 1
        nzero = 0
        stick = False
        dX, vx, hsn, _n = slide_advance(F, th, 0.0, 0.0, vx, 10.0 * XTOL, hsn, sigma, wk)
        cyc, th = advance_phase(cyc, th, w * 10.0 * XTOL)
        x = x + dX
    return GO_ON, cyc, th, x, vx, wr, cmax, stick, sigma, released, nzero, capped, forced, hsn
