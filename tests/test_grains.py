"""Grains that are not spheres (issue 24, docs/grains.md): the scene keys and their checks, the
geometry and mass properties against closed forms, the rigid-body impact law, the event table's
grain columns, the plausibility monitor's energy check, and the refusals."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from bullet_salt import Fluid, Particle, Plate, Scene, check_table, simulate
from bullet_salt import stats
from bullet_salt.errors import InputError, RefusedSetting
from bullet_salt.grains import (generated_clump, geometry, lowest_point, planar_impact, planar_offset,
                                support_depth)
from bullet_salt.params import load_scene
from bullet_salt.physics import impact_law_spin
from bullet_salt import plausibility

PLATE = Plate(35e-6, 35e-6, 280.0)
CUBE = Particle(shape="box", size=(500e-6,) * 3, density=2500.0, restitution=0.5, friction=0.3)


def grain(**kw):
    return Particle(**{"density": 2500.0, "restitution": 0.5, "friction": 0.3, **kw})


# --- scene keys -------------------------------------------------------------------------------

def test_sphere_default_keeps_the_scene_dict():
    p = Particle(5e-5, 4161.9, 0.8, 0.09)
    assert p.shape == "sphere" and p.is_sphere
    d = Scene(PLATE, p).to_dict()["particle"]
    assert d == {"diameter": 5e-5, "density": 4161.9, "restitution": 0.8, "friction": 0.09}


def test_grain_diameter_is_the_volume_equivalent_one_and_round_trips():
    a = 500e-6
    assert CUBE.diameter == pytest.approx((6 * a ** 3 / math.pi) ** (1 / 3), rel=1e-15)
    assert CUBE.mass == pytest.approx(2500.0 * a ** 3, rel=1e-14)
    sc = Scene(PLATE, CUBE)
    assert Scene.from_dict(sc.to_dict()).particle == CUBE
    bigger = sc.replace(**{"particle.size": (2 * a, a, a)}).particle
    assert bigger.diameter == pytest.approx((12 * a ** 3 / math.pi) ** (1 / 3), rel=1e-14)
    with pytest.raises(InputError, match="volume-equivalent"):
        grain(shape="box", size=(a, a, a), diameter=a)


@pytest.mark.parametrize("kw, match", [
    ({"shape": "cube", "size": (1e-3,) * 3}, "Particle.shape"),
    ({"shape": "box", "size": (1e-3, 1e-3)}, "Particle.size"),
    ({"shape": "box", "size": (1e-3, -1e-3, 1e-3)}, r"Particle.size \[m\]\[1\]"),
    ({"shape": "box", "size": (1e-3, 1e-3, 1e-6)}, "aspect ratio"),
    ({"shape": "capsule", "size": (1e-4, 2e-4)}, "length >= diameter"),
    ({"shape": "clump"}, "either spheres"),
    ({"shape": "clump", "size": (1e-4,), "clump_count": 1}, "clump_count"),
    ({"shape": "clump", "spheres": ((0, 0, 0, -1e-4),)}, r"spheres\[0\] radius"),
    ({"shape": "mesh"}, "Particle.mesh"),
    ({"shape": "sphere", "size": (1e-3,)}, "does not apply"),
])
def test_bad_grain_fields_name_the_field(kw, match):
    with pytest.raises(InputError, match=match):
        grain(**kw)


def test_missing_fields_are_input_errors():
    with pytest.raises(InputError, match="Particle.diameter is required"):
        Particle(density=1.0, restitution=0.5, friction=0.1)
    with pytest.raises(InputError, match="Particle.density is required"):
        Particle(1e-4)


def test_scene_file_with_grain_keys(tmp_path):
    (tmp_path / "cube.obj").write_text("".join(f"v {x} {y} {z}\n" for x in (0, 1e-3) for y in (0, 1e-3)
                                               for z in (0, 1e-3)))
    (tmp_path / "s.toml").write_text(
        '[plate]\nax = 35e-6\nay = 35e-6\nfrequency = 280.0\n'
        '[particles.cube]\nshape = "box"\nsize = [5e-4, 5e-4, 5e-4]\ndensity = 2500.0\nrestitution = 0.5\nfriction = 0.3\n'
        '[particles.m]\nshape = "mesh"\nmesh = "cube.obj"\ndensity = 2500.0\nrestitution = 0.5\nfriction = 0.3\n'
        '[particles.c]\nshape = "clump"\nspheres = [[0, 0, 0, 1e-4], [2e-4, 0, 0, 1e-4]]\ndensity = 2500.0\n'
        'restitution = 0.5\nfriction = 0.3\n'
        '[particles.bad]\nshape = "box"\nsize = 5e-4\ndensity = 2500.0\nrestitution = 0.5\nfriction = 0.3\n')
    assert load_scene(tmp_path / "s.toml", "cube").particle == CUBE
    m = load_scene(tmp_path / "s.toml", "m").particle
    assert m.grain.volume == pytest.approx(1e-9, rel=1e-12)
    assert load_scene(tmp_path / "s.toml", "c").particle.grain.volume == pytest.approx(
        2 * 4 / 3 * math.pi * 1e-12, rel=1e-12)
    with pytest.raises(InputError, match="particles.bad.size' must be an array"):
        load_scene(tmp_path / "s.toml", "bad")


# --- geometry ---------------------------------------------------------------------------------

def _grid_moments(inside, lo, hi, n=120):
    """Volume and I/m about the z axis of a solid by a midpoint grid (an independent check)."""
    ax = [lo[k] + (hi[k] - lo[k]) * (np.arange(n) + 0.5) / n for k in range(3)]
    X, Y, Z = np.meshgrid(*ax, indexing="ij")
    m = inside(X, Y, Z)
    dv = np.prod([(hi[k] - lo[k]) / n for k in range(3)])
    return m.sum() * dv, ((X ** 2 + Y ** 2)[m]).mean(), ((Y ** 2 + Z ** 2)[m]).mean()


def test_capsule_and_ellipsoid_moments_against_a_grid():
    cap = geometry("capsule", (3e-3, 1e-3))
    r, h = 0.5e-3, 1e-3

    def in_cap(x, y, z):
        xc = np.clip(x, -h, h)
        return (x - xc) ** 2 + y ** 2 + z ** 2 <= r * r
    v, iz, ix = _grid_moments(in_cap, (-1.5e-3, -r, -r), (1.5e-3, r, r))
    assert cap.volume == pytest.approx(v, rel=3e-3)
    assert cap.gyration[2] == pytest.approx(iz, rel=3e-3) and cap.gyration[0] == pytest.approx(ix, rel=3e-3)
    ell = geometry("ellipsoid", (3e-3, 2e-3, 1e-3))
    v, iz, ix = _grid_moments(lambda x, y, z: (x / 1.5e-3) ** 2 + (y / 1e-3) ** 2 + (z / 0.5e-3) ** 2 <= 1,
                              (-1.5e-3, -1e-3, -0.5e-3), (1.5e-3, 1e-3, 0.5e-3))
    assert ell.volume == pytest.approx(v, rel=3e-3) and ell.gyration[2] == pytest.approx(iz, rel=3e-3)


def test_clump_overlaps_are_counted_once():
    """Two spheres of radius r at distance d: the union is two spheres less the lens
    π (4r + d)(2r - d)² / 12; the grid of the overlap keeps the error below 1e-5."""
    r, d = 1e-4, 1.2e-4
    g = geometry("clump", spheres=((0.0, 0.0, 0.0, r), (d, 0.0, 0.0, r)))
    lens = math.pi * (4 * r + d) * (2 * r - d) ** 2 / 12
    assert g.volume == pytest.approx(2 * 4 / 3 * math.pi * r ** 3 - lens, rel=1e-5)
    touching = geometry("clump", spheres=((0.0, 0.0, 0.0, r), (2 * r, 0.0, 0.0, r)))
    assert touching.volume == 2 * 4 / 3 * math.pi * r ** 3          # closed form, no grid
    # the pair lies along its smallest moment axis x_g; I_z = 2 (2/5 r² + r²) m_s about the middle
    assert touching.gyration[2] == pytest.approx(0.4 * r * r + r * r, rel=1e-12)


def test_generated_clump_touches_and_is_reproducible():
    c, rad = generated_clump(12, 1e-4, 7)
    c2, _ = generated_clump(12, 1e-4, 7)
    assert np.array_equal(c, c2)
    dist = np.linalg.norm(c[:, None] - c[None], axis=2) + np.eye(12)
    assert dist.min() >= 1e-4 * (1 - 1e-9)
    g = grain(shape="clump", size=(1e-4,), clump_count=12, clump_seed=7).grain
    assert g.volume == pytest.approx(12 * math.pi / 6 * 1e-12, rel=1e-12)
    com = np.mean([p.pos for p in g.parts], axis=0)
    assert np.allclose(com, 0.0, atol=1e-18)
    assert g.gyration[0] <= g.gyration[1] <= g.gyration[2]


def test_mesh_hull_of_a_box_is_the_box(tmp_path):
    f = tmp_path / "b.txt"
    f.write_text("# x y z\n" + "".join(f"{x}, {y}, {z}\n" for x in (0, 3e-3) for y in (0, 2e-3) for z in (0, 1e-3))
                 + "1e-3 1e-3 0.5e-3\n")          # an inner point: not on the hull
    g = grain(shape="mesh", mesh=str(f)).grain
    b = geometry("box", (3e-3, 2e-3, 1e-3))
    assert g.volume == pytest.approx(b.volume, rel=1e-12)
    assert np.allclose(g.gyration, b.gyration, rtol=1e-10)
    # principal axes sorted by growing moment: x_g the 3 mm edge
    assert support_depth(g, [1.0, 0.0, 0.0])[0] == pytest.approx(1.5e-3, rel=1e-12)
    with pytest.raises(InputError, match="Particle.mesh"):
        grain(shape="mesh", mesh=str(tmp_path / "missing.obj")).grain


def test_lowest_point_of_a_box():
    g = CUBE.grain
    a = 250e-6
    for th in (0.0, 0.3, -0.7, 2.0):
        depth, px, py = lowest_point(g, th)
        x, y = planar_offset(px, py, th)
        assert -y == pytest.approx(depth, rel=1e-12)
        assert depth == pytest.approx(a * (abs(math.cos(th)) + abs(math.sin(th))), rel=1e-12)
    assert g.bounding_radius == pytest.approx(a * math.sqrt(3), rel=1e-12)


# --- the impact law -------------------------------------------------------------------------

def test_planar_impact_of_a_sphere_is_the_rotating_sphere_law():
    rng = np.random.default_rng(3)
    r, c = 1e-3, 0.4
    for _ in range(200):
        vx, vy, w = rng.normal(), -abs(rng.normal()), rng.normal() * 1e3
        e, mu = rng.random(), rng.random()
        out = planar_impact(vx, vy, w, 0.0, -r, c * r * r, e, mu)
        ref = impact_law_spin(vx, vy, w * r, 0.0, 0.0, e, mu, 1.0 / c)
        assert out.branch in ("stick", "slide")
        assert (out.vx, out.vy, out.spin * r) == pytest.approx(ref, abs=1e-12)


def test_planar_impact_branches_and_energy():
    """The contact point rebounds by e in every branch; sliding (friction opposing a slip that
    keeps its sign) never adds energy in the plate frame (ΔE/m = J·(u + u')/2 with both parts
    dissipative). Sticking and the reversed slide can: their friction impulse may point along
    the incoming slip (the velocity-level law's artefact, Kane's paradox; docs/grains.md)."""
    rng = np.random.default_rng(5)
    k2 = 1e-6
    seen = set()
    gains = {"stick": 0, "slide": 0, "reverse": 0}
    for _ in range(3000):
        th = rng.uniform(-math.pi, math.pi)
        rx, ry = planar_offset(1e-3, -1e-3, th)
        if ry > 0:
            continue
        vx, vy, w = rng.normal() * 0.1, -abs(rng.normal()) * 0.1, rng.normal() * 100
        e, mu = rng.random(), rng.random() * 2
        o = planar_impact(vx, vy, w, rx, ry, k2, e, mu)
        if o.branch == "none":
            continue
        seen.add(o.branch)
        un, un2 = vy - w * rx, o.vy - o.spin * rx
        assert un2 == pytest.approx(-e * un, abs=1e-12)
        assert abs(o.jt) <= mu * o.jn * (1 + 1e-12) + 1e-15
        e0 = vx * vx + vy * vy + k2 * w * w
        e1 = o.vx ** 2 + o.vy ** 2 + k2 * o.spin ** 2
        ut = vx + w * ry
        # ΔE/m = jt (ut + ut')/2 + jn un (1 - e)/2: only a friction impulse along the slip can gain
        assert (e1 - e0) / 2 == pytest.approx(o.jt * (ut + o.vx + o.spin * ry) / 2 + o.jn * un * (1 - e) / 2,
                                              abs=1e-12)
        if o.branch == "slide":
            assert e1 <= e0 * (1 + 1e-12)
        gains[o.branch] += e1 > e0 * (1 + 1e-12)
    assert {"stick", "slide", "reverse"} <= seen
    assert gains["slide"] == 0 and gains["stick"] > 0


# --- tables and refusals -----------------------------------------------------------------------

def test_the_reference_refuses_a_grain_and_names_the_engines():
    with pytest.raises(InputError, match="runs spheres only.*bullet"):
        simulate(Scene(PLATE, CUBE), "reference", n_bounces=5)


def test_grain_tables_carry_the_optional_columns_and_read_unchanged():
    df = simulate(Scene(PLATE, CUBE), "bullet", n_bounces=25, n_particles=2, seed=2, skip=2)
    check_table(df)
    for c in ("spin_in", "spin_out", "angle", "px_body", "py_body"):
        assert df[c].dtype == np.float64
    imp = df[df.kind == "impact"]
    assert (imp[["px_body", "py_body"]].abs().to_numpy() <= 250e-6 * (1 + 1e-2)).all()   # inside the penetration
    assert ((df.angle >= -math.pi) & (df.angle < math.pi)).all()
    assert df.attrs["grain"]["shape"] == "box" and df.attrs["rotation"]["enabled"]
    assert sum(df.attrs["plausibility"].values()) == 0
    s = stats.bounce_statistics(df)
    assert s                                        # every statistic reads the table as before
    assert np.isfinite(df["height"].dropna()).all()


def test_initial_angle_and_spin_are_taken():
    st = {"t": [0.0], "x": [0.0], "y": [0.3e-3], "vx": [0.0], "vy": [0.0], "angle": [0.4], "spin": [50.0]}
    sc = Scene(Plate(0.0, 0.0, 50.0), CUBE, Fluid(), drag=False)
    for be, opt in (("bullet", {}), ("mujoco", {})):
        df = simulate(sc, be, n_bounces=1, initial_state=st, **opt)
        t = df.t.iloc[0]
        assert df.angle.iloc[0] == pytest.approx(0.4 + 50.0 * t, abs=1e-3)
        assert df.spin_in.iloc[0] == pytest.approx(50.0, rel=1e-6)


def test_a_sphere_start_with_an_angle_is_refused():
    with pytest.raises(InputError, match="angle"):
        simulate(Scene(PLATE, Particle(5e-5, 2500.0, 0.5, 0.1)), "bullet", n_bounces=1,
                 initial_state={"t": [0.0], "x": [0.0], "y": [1e-4], "vx": [0.0], "vy": [0.0], "angle": [1.0]})


def test_engine_refusals_for_grains():
    sc = Scene(PLATE, CUBE)
    with pytest.raises(RefusedSetting, match="friction_correction=False"):
        simulate(sc, "mujoco", n_bounces=1, motion="3d")
    with pytest.raises(RefusedSetting, match="stepping='event'"):
        simulate(sc, "bullet", n_bounces=1, stepping="event")
    with pytest.raises(RefusedSetting, match="no ellipsoid"):
        simulate(Scene(PLATE, grain(shape="ellipsoid", size=(1e-3, 5e-4, 5e-4))), "bullet", n_bounces=1)
    with pytest.raises(RefusedSetting, match="Schiller-Naumann"):
        simulate(Scene(PLATE, CUBE, Fluid(drag_law="schiller-naumann")), "bullet", n_bounces=1)


def test_plausibility_counts_energy_gain_of_a_grain():
    """A grain's rebound check is its energy: a rebound that only turns spin into normal speed
    passes, one that creates energy counts."""
    sc = Scene(PLATE, CUBE)
    k2 = CUBE.grain.planar_gyration
    w = 100.0
    base = {"t": [0.0, 0.0], "phase": [0.0, 0.0], "x": [0.0, 0.0], "y": [0.0, 0.0], "vx_in": [0.0, 0.0],
            "vy_in": [-0.1, -0.1], "vx_out": [0.0, 0.0], "vsx": [0.0, 0.0], "vsy": [0.0, 0.0],
            "spin_in": [w, w]}
    e_in = 0.01 + k2 * w * w
    ok_vy = math.sqrt(e_in * 0.99)                 # all energy but 1 % into the normal rebound
    a = {k: np.asarray(v, dtype=float) for k, v in base.items()}
    a["vy_out"] = np.array([ok_vy, math.sqrt(e_in * 1.2)])
    a["spin_out"] = np.zeros(2)
    bad = plausibility.row_violations(a, lambda idx: np.ones(len(idx), bool), sc, {"rebound_tolerance": 1e-4})
    assert ok_vy > 0.1                              # beyond e |vy_in|: the sphere check would count it
    assert bad["rebound_above_restitution"].tolist() == [False, True]


@pytest.mark.parametrize("backend, opts", [("bullet", {"refuse_inaccurate": False}), ("mujoco", {})])
def test_plausibility_counts_a_grain_pushed_into_or_through_the_plate(backend, opts):
    """Penetration: a 0.5 mm cube at 12 m/s with dt = 1e-4 s moves 1.2 mm per step. Started
    1.7 mm up, its contact is found 0.7 mm deep, beyond the plate's half thickness: counted in
    the loop although it leaves upwards; started 1.3 mm up it passes through, and its final
    state below the plate is counted once."""
    sc = Scene(Plate(0.0, 0.0, 50.0), Particle(shape="box", size=(5e-4,) * 3, density=2500.0,
                                               restitution=0.5, friction=0.3), Fluid(), drag=False)

    def run(y):
        return simulate(sc, backend, n_bounces=2, t_end=0.01, dt=1e-4, **opts,
                        initial_state={"t": [0.0], "x": [0.0], "y": [y], "vx": [0.0], "vy": [-12.0],
                                       "angle": [0.0], "spin": [0.0]})

    deep = run(1.7e-3)
    assert deep.attrs["monitor"]["counts"]["below_plate"] >= 1 and deep.attrs["final_state"][0]["y"] > 0.0
    assert deep.attrs["plausibility"]["below_plate"] == deep.attrs["monitor"]["counts"]["below_plate"]
    through = run(1.3e-3)
    assert through.attrs["final_state"][0]["y"] < -0.01 and len(through) == 0
    assert through.attrs["plausibility"]["below_plate"] == 1


def test_a_bed_of_grains_that_are_not_spheres_is_refused():
    from bullet_salt.params import Bed
    with pytest.raises(InputError, match="bed of equal spheres"):
        Scene(PLATE, CUBE, bed=Bed(grains=4, length=5e-3, width=2e-3))
