"""What a rigorous event search returns and how far it goes: the statuses (shared with the
Stokes contact search of the reference, :func:`bullet_salt.backends.reference.contact.first_root`),
the event-time tolerance ``XTOL``, the iteration cap, and the bracketed Halley step with which
both searches polish a root (:func:`bracketed_step`).
"""
from __future__ import annotations

from numba import njit

__all__ = ["XTOL", "MAX_ITER", "FOUND", "NONE_BEFORE", "NEVER", "CAP", "bracketed_step"]

#: event-time tolerance of the searches [time] (the contact search's XTOL)
XTOL = 1e-13
#: iteration cap of one search (the contact search's)
MAX_ITER = 100000
#: status of a rigorous event search (this package's and the reference's contact search,
#: :func:`bullet_salt.backends.reference.contact.first_root`): a root found, none before the
#: search's end s_max, none ever, the iteration cap reached (counted, never seen)
FOUND, NONE_BEFORE, NEVER, CAP = 0, 1, 2, 3


@njit(cache=True, inline="always")
def bracketed_step(x, q, qd, q2, lo, hi):
    """The next iterate of a root polish on the bracket [lo, hi] (one root; lo, hi already
    moved to x by the sign of q): the Halley step from x (q, q', q'' there) if it stays inside
    the bracket, else the bisection midpoint.

    Returns (x_next, done): ``done`` once the step or the bracket is below ``XTOL``.
    """
    xn = 0.5 * (lo + hi)
    if qd != 0.0:
        dx = q / qd
        den = 1.0 - 0.5 * dx * q2 / qd
        if den > 0.5:
            dx = dx / den
        xh = x - dx
        if lo <= xh <= hi:
            xn = xh
    return xn, abs(xn - x) <= XTOL or hi - lo <= XTOL
