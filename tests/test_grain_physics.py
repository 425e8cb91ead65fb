"""The grains' physics checks in both engines against closed forms (docs/grains.md, "Physics
checks"; the cases are bullet_salt.studies.grain_checks).

Tolerances. The fixed-step floor of one impact at dt = 1e-5 s: gravity acting over the part of
the step before the gap root, (1 + e) g dt / |u_n| = 7e-4 of the 0.2 m/s impacts below, and
the contact found after up to |u| dt of penetration (1e-3 of a 2 µm/0.5 mm lever): 2e-3 |u_n|
is stated for one impact, ~3x the largest error measured (docs/grains.md lists them). MuJoCo's
own cone slides wrongly (5-12 % of |u_n|, the sphere's known flaw); its default friction
correction for grains (a Coulomb solve of the grain's planar contacts) brings it to the floor,
and 3-D motion, where it does not apply, is refused unless ``friction_correction=False``.
"""
from __future__ import annotations

import math

import pytest

from bullet_salt import Particle
from bullet_salt.errors import RefusedSetting
from bullet_salt.grains import lowest_point, planar_impact, planar_offset
from bullet_salt.studies import grain_checks as gc

FLOOR = 2e-3
ENGINES = [("bullet", {}), ("mujoco", {})]


@pytest.mark.parametrize("backend, opts", ENGINES)
@pytest.mark.parametrize("vx, mu", [(0.0, 0.3), (0.1, 0.3), (0.02, 0.3), (0.1, 0.8)],
                         ids=["straight", "sliding", "stopped", "stopped-high-mu"])
def test_face_down_drop_rebounds_by_e_without_spin(backend, opts, vx, mu):
    """A face down: rebound by e, the mass point's friction impulse (sliding, or stopping the
    slip), no spin: the face's contacts carry the friction moment."""
    r = gc.face_drop(backend, v0=0.1, e=0.5, mu=mu, vx=vx, **opts)
    assert r["rebound_ratio"] == pytest.approx(0.5, abs=FLOOR)
    assert r["err_vx"] < FLOOR and r["err_spin"] < FLOOR


STICK_SLIDE = [c for c in gc.corner_cases()]


@pytest.mark.parametrize("case", STICK_SLIDE, ids=lambda c: f"{c['size'][0]*1e3:.0f}mm-{c['angle']}-mu{c['mu']}")
def test_bullet_corner_impacts_follow_the_rigid_body_law(case):
    r = gc.corner_impact("bullet", case["angle"], case["vx"], case["vy"], case["spin"], mu=case["mu"],
                         size=case["size"])
    assert r["max_err"] < FLOOR, r


def test_the_corner_cases_cover_every_branch():
    """The closed form on each case's start state (the impact comes 2 µm of flight later)."""
    branches = set()
    for c in STICK_SLIDE:
        g = gc.box_scene(c["size"], 0.5, c["mu"]).particle.grain
        _, px, py = lowest_point(g, c["angle"])
        rx, ry = planar_offset(px, py, c["angle"])
        branches.add(planar_impact(c["vx"], c["vy"], c["spin"], rx, ry, g.planar_gyration, 0.5, c["mu"]).branch)
    assert branches == {"stick", "slide", "reverse"}


@pytest.mark.parametrize("case", STICK_SLIDE, ids=lambda c: f"{c['size'][0]*1e3:.0f}mm-{c['angle']}-mu{c['mu']}")
def test_mujoco_corner_impacts_follow_the_law_with_the_grain_friction_correction(case):
    r = gc.corner_impact("mujoco", case["angle"], case["vx"], case["vy"], case["spin"], mu=case["mu"],
                         size=case["size"])
    assert r["max_err"] < FLOOR, r


def test_mujocos_own_cone_slides_beyond_the_floor_and_3d_refuses_the_correction():
    """Measured, not hidden: without the correction MuJoCo's cone slides wrongly; the
    correction is planar, so 3-D motion with it is refused."""
    c = STICK_SLIDE[2]
    r = gc.corner_impact("mujoco", c["angle"], c["vx"], c["vy"], c["spin"], mu=c["mu"], size=c["size"],
                         friction_correction=False)
    assert r["branch"] == "slide" and r["max_err"] > 10 * FLOOR
    with pytest.raises(RefusedSetting, match="motion='planar'"):
        gc.corner_impact("mujoco", c["angle"], c["vx"], c["vy"], c["spin"], mu=c["mu"], size=c["size"],
                         motion="3d")


@pytest.mark.parametrize("alpha_deg, mu", [(30.0, 0.5), (20.0, 0.5), (10.0, 0.1), (5.0, 0.1)])
def test_box_on_a_tilted_plate_slides_iff_tan_alpha_exceeds_mu(alpha_deg, mu):
    r = gc.tilted_rest("bullet", math.radians(alpha_deg), mu, duration=0.05)
    assert r["slides"] == (math.tan(math.radians(alpha_deg)) > mu)
    # sliding: the closed-form displacement; sticking: no creep (both within 1e-3 of ½ g sin α t²)
    assert r["err"] < 1e-3 * r["scale"], r
    assert abs(r["angle"]) < 1e-6 and abs(r["y"]) < 1e-8        # it neither tips nor sinks


ROD = Particle(shape="capsule", size=(3e-3, 1e-3), density=2500.0, restitution=0.5, friction=0.3)
DUMBBELL = Particle(shape="clump", spheres=((-1e-3, 0, 0, 5e-4), (0, 0, 0, 5e-4), (1e-3, 0, 0, 5e-4)),
                    density=2500.0, restitution=0.5, friction=0.3)


ELLIPSOID = Particle(shape="ellipsoid", size=(3e-3, 1e-3, 1e-3), density=2500.0, restitution=0.5,
                     friction=0.3)


@pytest.mark.parametrize("motion", ["planar", "3d"])
@pytest.mark.parametrize("particle", [ROD, DUMBBELL], ids=["capsule", "clump"])
@pytest.mark.parametrize("angle", [0.4, -0.7])
def test_bullet_rod_and_clump_impacts_follow_the_law(particle, angle, motion):
    """PyBullet's compound shapes (whose manifolds pybullet reports grain-first) and 3-D motion
    (impulse-based readings) against the law: sliding (0.4) and reversed (-0.7) end impacts."""
    r = gc.corner_impact("bullet", angle, 0.05, -0.2, 0.0, particle=particle, motion=motion)
    assert r["branch"] == ("slide" if angle > 0 else "reverse")
    assert r["max_err"] < FLOOR, r


@pytest.mark.parametrize("particle", [ROD, DUMBBELL, ELLIPSOID], ids=["capsule", "clump", "ellipsoid"])
@pytest.mark.parametrize("angle", [0.4, -0.7])
def test_mujoco_rod_clump_and_ellipsoid_impacts_follow_the_law(particle, angle):
    r = gc.corner_impact("mujoco", angle, 0.05, -0.2, 0.0, particle=particle)
    assert r["max_err"] < FLOOR, r


def test_mujoco_refuses_the_tilted_plate():
    with pytest.raises(RefusedSetting, match="inclined plate"):
        gc.tilted_rest("mujoco", math.radians(30.0), 0.5)


def test_a_polyhedral_mesh_collides_as_its_box(tmp_path):
    """A mesh file of a box's 8 corners: both engines' hull impacts are the box's law."""
    f = tmp_path / "box.txt"
    f.write_text("".join(f"{x} {y} {z}\n" for x in (0, 3e-3) for y in (0, 1e-3) for z in (0, 1e-3)))
    mesh = Particle(shape="mesh", mesh=str(f), density=2500.0, restitution=0.5, friction=0.3)
    for backend in ("bullet", "mujoco"):
        for angle in (0.4, -0.7):
            r = gc.corner_impact(backend, angle, 0.05, -0.2, 0.0, particle=mesh)
            assert r["max_err"] < FLOOR, (backend, r)


@pytest.mark.parametrize("backend", ["bullet", "mujoco"])
@pytest.mark.parametrize("name", ["cube", "rod 3:1"])
def test_every_impact_on_the_papers_plate_follows_the_law_in_the_plate_frame(backend, name):
    """Real runs on the paper's driven plate (particle A's volume, e and μ): every impact row
    (a single corner or cap contact here) against :func:`planar_impact` on the row's own incoming
    state relative to the plate, at the row's angle and contact point. Tolerance: the plate's
    velocity changes by Aω² dt within the engine's step and gravity adds g dt; the normal error
    is multiplied by (1 + e): 2 (1 + e) (Aω² + g) dt (measured: up to 1.9 (Aω² + g) dt)."""
    from bullet_salt.io import default_scene
    from bullet_salt.params import load_scene
    from bullet_salt.simulate import simulate
    from bullet_salt.studies.shapes import grain_particle
    base = load_scene(default_scene(), "A")
    sc = base.replace(particle=grain_particle(base.particle, name))
    q, dt = sc.particle, 1e-5
    df = simulate(sc, backend, n_bounces=None, t_end=0.1, n_particles=2, seed=11, skip=0, dt=dt)
    imp = df[df.kind == "impact"]
    assert len(imp) >= 8
    tol = 2.0 * (1.0 + q.restitution) * (sc.plate.ay * sc.plate.omega ** 2 + sc.gravity) * dt
    kappa = math.sqrt(q.grain.planar_gyration)
    branches = set()
    for r in imp.itertuples():
        rx, ry = planar_offset(r.px_body, r.py_body, r.angle)
        p = planar_impact(r.vx_in - r.vsx, r.vy_in - r.vsy, r.spin_in, rx, ry, q.grain.planar_gyration,
                          q.restitution, q.friction)
        branches.add(p.branch)
        err = max(abs(r.vx_out - r.vsx - p.vx), abs(r.vy_out - r.vsy - p.vy), kappa * abs(r.spin_out - p.spin))
        assert err < tol, (r, p, err / tol)
    assert len(branches) >= 2
