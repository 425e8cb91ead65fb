"""What a rigorous event search returns and how far it goes: the statuses (shared with the
Stokes contact search of the reference, :func:`bullet_salt.backends.reference.contact.first_root`),
the event-time tolerance ``XTOL`` and the iteration cap. Pure constants.
"""
from __future__ import annotations

__all__ = ["XTOL", "MAX_ITER", "FOUND", "NONE_BEFORE", "NEVER", "CAP"]

#: event-time tolerance of the searches [time] (the contact search's XTOL)
XTOL = 1e-13
#: iteration cap of one search (the contact search's)
MAX_ITER = 100000
#: status of a rigorous event search (this package's and the reference's contact search,
#: :func:`bullet_salt.backends.reference.contact.first_root`): a root found, none before the
#: search's end s_max, none ever, the iteration cap reached (counted, never seen)
FOUND, NONE_BEFORE, NEVER, CAP = 0, 1, 2, 3
