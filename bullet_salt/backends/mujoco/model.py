"""The MuJoCo model of a :class:`~.world.MujocoWorld` as MJCF text: one driven plate per sphere
(a box on two slide joints, gravity compensated), the spheres (slide joints, a hinge when
rotating), one explicit contact pair per sphere and its plate (docs/mujoco.md, "Scene"). The
pieces (:func:`header_xml`, :func:`plate_xml`, :func:`pair_xml`) are shared with the grains'
model (:mod:`.shapes`)."""
from __future__ import annotations

import math

__all__ = ["header_xml", "model_xml", "pair_xml", "plate_xml"]


def _xml_float(v: float) -> str:
    return repr(float(v))


def header_xml(world, viscosity: float) -> list[str]:
    """The model's opening lines up to ``<worldbody>``: compiler, options (step, scaled gravity,
    solver) and flags of ``world``'s settings; ``viscosity``: MuJoCo's fluid viscosity."""
    s, h = world.settings, world.dt
    flags = (f'<flag warmstart="{"enable" if s.warmstart else "disable"}" '
             f'eulerdamp="{"enable" if s.eulerdamp else "disable"}" contact="enable" '
             'gravity="enable" damper="enable" constraint="enable" island="enable"/>')
    return [
        '<mujoco model="bullet_salt">',
        '<compiler angle="radian" autolimits="true" inertiafromgeom="false"/>',
        f'<option timestep="{_xml_float(h)}" gravity="0 0 {_xml_float(-world.g_model)}" '
        f'integrator="{s.integrator}" cone="{s.cone}" solver="{s.solver}" '
        f'iterations="{s.iterations}" tolerance="{_xml_float(s.tolerance)}" '
        f'ls_iterations="{s.ls_iterations}" ls_tolerance="{_xml_float(s.ls_tolerance)}" '
        f'noslip_iterations="{s.noslip_iterations}" impratio="{_xml_float(s.impratio)}" '
        f'viscosity="{_xml_float(viscosity)}" density="0" wind="0 0 0" magnetic="0 0 0">',
        flags, '</option>']


def plate_xml(world, i: int) -> str:
    """Plate i: a box body on slide joints x, z, gravity compensated, top face at its origin."""
    s = world.settings
    hx, hz = s.plate_half_extent, s.plate_half_thickness
    return (f'<body name="plate{i}" gravcomp="1">'
            f'<joint name="px{i}" type="slide" axis="1 0 0" damping="0" armature="0"/>'
            f'<joint name="pz{i}" type="slide" axis="0 0 1" damping="0" armature="0"/>'
            f'<inertial pos="0 0 0" mass="{_xml_float(world.plate_mass)}" diaginertia="1 1 1"/>'
            f'<geom name="p{i}" type="box" size="{_xml_float(hx)} {_xml_float(hx)} {_xml_float(hz)}" '
            f'pos="0 0 {_xml_float(-hz)}" contype="0" conaffinity="0"/></body>')


def pair_xml(world, geom: str, i: int) -> str:
    """The explicit contact pair of ``geom`` with plate i (restitution through the normal
    row's reference, friction stopping the slip within ``friction_timescale`` steps)."""
    s, h = world.settings, world.dt
    e, mu = world.restitution, world.friction
    # the normal row asks for v_post = -e_row v_pre with no drag inside the contact step, while
    # the exact model has drag over the whole step: e_row = e e^{-k dt} (k = 0: e itself, bit
    # for bit). Without it the rebound is e k dt |v_n| too fast (docs/mujoco_particle_b.md)
    e_row = e * math.exp(-world.k * h) if world.k > 0.0 else e
    si = " ".join(_xml_float(x) for x in s.solimp)
    return (f'<pair geom1="{geom}" geom2="p{i}" condim="3" friction="{_xml_float(mu)} {_xml_float(mu)} 0 0 0" '
            f'solref="0 {_xml_float(-(1.0 + e_row) / h)}" '
            f'solreffriction="0 {_xml_float(-1.0 / (s.friction_timescale * h))}" '
            f'solimp="{si}" margin="{_xml_float(s.margin)}" gap="0"/>')


def model_xml(world, viscosity: float) -> str:
    """The MJCF of ``world``'s model (:class:`~.world.MujocoWorld`: its plates, spheres and
    contact pairs in internal units; ``viscosity``: MuJoCo's fluid viscosity, 0 but for the
    "viscosity" drag coupling)."""
    n, r, m = world.n, world.radius, world.mass
    out = header_xml(world, viscosity) + ['<worldbody>']
    for i in range(n):
        out.append(plate_xml(world, i))
    I = _xml_float(world.inertia)
    b = _xml_float(world.damping)
    for i in range(n):
        hinge = (f'<joint name="sw{i}" type="hinge" axis="0 1 0" damping="{_xml_float(world.angular_damping)}" '
                 'armature="0"/>' if world.rotating else '')
        out.append(
            f'<body name="sphere{i}">'
            f'<inertial pos="0 0 0" mass="{_xml_float(m)}" diaginertia="{I} {I} {I}"/>'
            f'<joint name="sx{i}" type="slide" axis="1 0 0" damping="{b}" armature="0"/>'
            f'<joint name="sy{i}" type="slide" axis="0 1 0" damping="{b}" armature="0"/>'
            f'<joint name="sz{i}" type="slide" axis="0 0 1" damping="{b}" armature="0"/>{hinge}'
            f'<geom name="s{i}" type="sphere" size="{_xml_float(r)}" contype="0" conaffinity="0"/></body>')
    out.append('</worldbody><contact>')
    for i in range(n):
        out.append(pair_xml(world, f"s{i}", i))
    out.append('</contact></mujoco>')
    return "\n".join(out)
