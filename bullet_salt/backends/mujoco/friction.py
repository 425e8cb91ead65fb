"""MuJoCo's friction correction (``friction_correction=True``): Coulomb sliding through the
friction rows' reference acceleration, between ``mj_step1`` and ``mj_step2`` (docs/mujoco.md,
"Friction correction"). In a sliding contact MuJoCo's friction reference (stop the slip in one
step) lies outside the friction cone and the convex solver's projection raises the normal force;
this replaces the reference by the slip change the cone allows with MuJoCo's own normal impulse."""
from __future__ import annotations

import math

import mujoco
import numpy as np

__all__ = ["correct_friction"]


def correct_friction(world, ja0: np.ndarray) -> int:
    """The friction-row correction of ``world`` (:class:`~.world.MujocoWorld`), between
    ``mj_step1`` and ``mj_step2``; returns the number of contacts corrected.

    For each contact, MuJoCo's normal reference asks for a normal velocity change
    P = dt·imp·(aref_n - (J a0)_n) (restitution plus cancelling the step's gravity and drag;
    a0 = M⁻¹ qfrc_smooth, imp the row's impedance), a normal impulse P / A_n. Coulomb allows
    a tangential impulse up to μ P / A_n. If stopping the slip needs more, the friction rows'
    reference becomes the sliding one: (J a0)_t plus the velocity change of the Coulomb
    impulse opposing the slip, divided by imp. Else MuJoCo's own reference is kept.
    """
    m, d = world.model, world.data
    ncon = d.ncon
    if ncon == 0:
        return 0
    mujoco.mj_fwdActuation(m, d)
    mujoco.mj_fwdAcceleration(m, d)
    nefc = d.nefc
    if ja0.shape[0] < nefc:
        ja0 = np.empty(nefc)
    out = ja0[:nefc]
    mujoco.mj_mulJacVec(m, d, out, d.qacc_smooth)
    h, mu = world.dt, world.friction
    aref, vel, kbip = d.efc_aref, d.efc_vel, d.efc_KBIP
    con = d.contact
    adrs, dims, frames = con.efc_address, con.dim, con.frame
    an, atx, aty = world.inv_mass_normal, world.inv_mass_tangent_x, world.inv_mass_tangent_y
    # a bed's contacts are of several kinds: (inverse masses, μ) per contact (MujocoBed)
    per_contact = getattr(world, "contact_masses", None)
    n_corr = 0
    for j in range(ncon):
        a = int(adrs[j])
        if a < 0 or dims[j] != 3:
            continue
        if per_contact is not None:
            an, atx, aty, mu = per_contact(j)
        imp = kbip[a, 2]
        pn = h * imp * (aref[a] - out[a]) / an          # normal impulse MuJoCo's reference asks
        if pn <= 0.0:
            continue
        fr = frames[j]
        # inverse masses along the two tangents (rotation couples the x direction)
        a1 = aty + (atx - aty) * fr[3] * fr[3]
        a2 = aty + (atx - aty) * fr[6] * fr[6]
        u1 = vel[a + 1] + h * out[a + 1]               # slip at the end of the step without friction
        u2 = vel[a + 2] + h * out[a + 2]
        p1, p2 = u1 / a1, u2 / a2                       # impulse that stops it
        p = math.hypot(p1, p2)
        lim = mu * pn
        if p <= lim:
            continue                                    # sticks: MuJoCo's own reference
        sc = lim / (p * h * imp)
        aref[a + 1] = out[a + 1] - sc * a1 * p1
        aref[a + 2] = out[a + 2] - sc * a2 * p2
        n_corr += 1
    return n_corr
