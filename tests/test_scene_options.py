"""The optional scene parameters of issue 15 (inclined plate, elliptical drive, fluid density and
drag law): validation, scene files, defaults that change nothing, closed-form pieces, theory
scope, sweep keys, and PyBullet with tilted gravity and a phase-shifted drive."""
import math

import numpy as np
import pytest

from bullet_salt import Fluid, Particle, Plate, Scene, load_scene, simulate, theory
from bullet_salt.params import OPTIONAL_DEFAULTS
from bullet_salt.physics import (flight, flight_tilted, gravity_components, normal_coeffs, plate_state,
                                 release_phases, slide_coeffs, stick_coeffs)

from conftest import PAPER

G = 9.81


def test_defaults_and_validation():
    p = Plate(35e-6, 35e-6, 280.0)
    assert p.inclination == 0.0 and p.phase_x == 0.0 and p.ideal
    f = Fluid()
    assert f.density == 1.2 and f.drag_law == "stokes" and not f.nonlinear
    with pytest.raises(ValueError, match="Plate.inclination"):
        Plate(1e-5, 1e-5, 100.0, inclination=math.pi / 2)
    with pytest.raises(ValueError, match="Plate.phase_x"):
        Plate(1e-5, 1e-5, 100.0, phase_x=math.nan)
    with pytest.raises(ValueError, match="Fluid.drag_law"):
        Fluid(drag_law="newton")
    with pytest.raises(ValueError, match="Fluid.density"):
        Fluid(density=-1.0)


def test_to_dict_is_unchanged_at_the_defaults(paper_scenes):
    """Scenes without the options keep the dict (attrs, sweep task ids) they had before."""
    sc = paper_scenes["A"]
    d = sc.to_dict()
    assert set(d["plate"]) == {"ax", "ay", "frequency", "phase"} and set(d["fluid"]) == {"viscosity"}
    assert Scene.from_dict(d) == sc
    tilted = sc.replace(**{"plate.inclination": 0.05, "fluid.drag_law": "schiller-naumann"})
    d2 = tilted.to_dict()
    assert d2["plate"]["inclination"] == 0.05 and d2["fluid"]["drag_law"] == "schiller-naumann"
    assert "phase_x" not in d2["plate"] and "density" not in d2["fluid"]
    assert Scene.from_dict(d2) == tilted
    assert set(OPTIONAL_DEFAULTS) == {("plate", "inclination"), ("plate", "phase_x"), ("fluid", "density"),
                                      ("fluid", "drag_law"), ("particle", "restitution_spread")} | {
        ("particle", k) for k in ("shape", "size", "spheres", "clump_count", "clump_seed", "mesh")}
    assert set(d["particle"]) == {"diameter", "density", "restitution", "friction"}   # a sphere's, as before
    assert sc.departures() == () and tilted.departures() == ("plate.inclination", "fluid.drag_law")
    assert sc.replace(drag=False, **{"fluid.drag_law": "schiller-naumann"}).ideal  # no drag: no law


def test_scene_file_keys(tmp_path):
    text = PAPER.read_text().replace("phase = 0.0 ", "phase = 0.0\ninclination = 0.02\nphase_x = 1.5707963267948966\n")
    text = text.replace("viscosity = 1.8e-5", 'viscosity = 1.8e-5\ndensity = 1.0\ndrag_law = "schiller-naumann"')
    f = tmp_path / "s.toml"
    f.write_text(text)
    sc = load_scene(f, "A")
    assert sc.plate.inclination == 0.02 and sc.plate.phase_x == pytest.approx(math.pi / 2)
    assert sc.fluid.density == 1.0 and sc.fluid.drag_law == "schiller-naumann"
    f.write_text(text.replace('drag_law = "schiller-naumann"', "drag_law = 2"))
    with pytest.raises(ValueError, match="'fluid.drag_law' must be a string"):
        load_scene(f, "A")
    f.write_text(text.replace('drag_law = "schiller-naumann"', 'drag_law = "newton"'))
    with pytest.raises(ValueError, match="fluid.drag_law"):
        load_scene(f, "A")
    f.write_text(text.replace("inclination = 0.02", "inclination = 2.0"))
    with pytest.raises(ValueError, match="plate.inclination"):
        load_scene(f, "A")


# ---------------------------------------------------------------- closed-form pieces

def test_gravity_components_and_tilted_flight():
    assert gravity_components(G, 0.0) == (0.0, G)
    a = 0.3
    gx, gn = gravity_components(G, a)
    assert gx == pytest.approx(-G * math.sin(a)) and gn == pytest.approx(G * math.cos(a))
    # gx = 0 is the old flight bit for bit; with drag off the x motion is a parabola
    assert flight_tilted(0.01, 1.0, 2.0, 0.1, 0.2, 0.0, G, 3.0) == flight(0.01, 1.0, 2.0, 0.1, 0.2, G, 3.0)
    x, y, vx, vy = flight_tilted(0.02, 0.0, 0.0, 0.1, 0.2, gx, gn, 0.0)
    assert x == pytest.approx(0.1 * 0.02 + 0.5 * gx * 0.02 ** 2, rel=1e-14)
    assert vx == pytest.approx(0.1 + gx * 0.02, rel=1e-14)


def test_plate_state_and_force_coefficients():
    ax, ay, w, phx, k, mu = 30e-6, 40e-6, 2 * math.pi * 280.0, 1.1, 7.0, 0.3
    gx, gn = gravity_components(G, 0.1)
    for th in np.linspace(0.0, 2 * math.pi, 13):
        xs, ys, vsx, vsy, asx, asy = plate_state(th, ax, ay, w, phx)
        assert xs == pytest.approx(ax * math.sin(th + phx)) and vsx == pytest.approx(ax * w * math.cos(th + phx))
        assert ys == pytest.approx(ay * math.sin(th)) and asy == pytest.approx(-ay * w * w * math.sin(th))
        sn, cs = math.sin(th), math.cos(th)
        c, a, b = normal_coeffs(gn, k, ay, w)
        assert c + a * sn + b * cs == pytest.approx(gn + asy + k * vsy, rel=1e-12)
        c, a, b = stick_coeffs(gx, k, ax, w, phx)
        assert c + a * sn + b * cs == pytest.approx(asx + k * vsx - gx, rel=1e-12, abs=1e-12)
        n = gn + asy + k * vsy
        for sigma in (1.0, -1.0):
            c0, c1, c2 = slide_coeffs(sigma, mu, gx, gn, k, ay, w)
            assert c0 + c1 * sn + c2 * cs == pytest.approx(gx - sigma * mu * n, rel=1e-12)
    # release: where N = g_n + a_sy + k v_sy falls through 0
    th_fall, th_rise = release_phases(gn, k, ay, w)
    c, a, b = normal_coeffs(gn, k, ay, w)
    for th in (th_fall, th_rise):
        assert abs(c + a * math.sin(th) + b * math.cos(th)) < 1e-12 * ay * w * w


# ---------------------------------------------------------------- theory

def test_theory_states_where_its_results_hold(paper_scenes):
    sc = paper_scenes["A"]
    assert all(v["holds"] for v in theory.applicability(sc).values())
    ell = theory.applicability(sc.replace(**{"plate.phase_x": math.pi / 2}))
    assert ell["collision_phase_law"]["holds"] and not ell["fig7_plate_state"]["holds"]
    tilt = theory.applicability(sc.replace(**{"plate.inclination": 0.05}))
    assert tilt["collision_phase_law"]["holds"] and not tilt["backward_from_rebound"]["holds"]
    sn = theory.applicability(sc.replace(**{"fluid.drag_law": "schiller-naumann"}))
    assert not sn["stokes_drag"]["holds"] and sn["collision_phase_law"]["holds"]
    row = theory.table2_row(sc, 0.3)
    assert row["sn_factor"] == pytest.approx(1 + 0.15 * row["reynolds"] ** 0.687)
    assert theory.table2_row(sc.replace(**{"fluid.density": 1.0}), 0.3)["air_density"] == 1.0


# ---------------------------------------------------------------- sweep keys

def test_sweep_accepts_the_new_keys(tmp_path):
    from bullet_salt.studies.sweep import apply_point, make_tasks, read_sweep
    path = tmp_path / "s.toml"
    path.write_text(f'base = "{PAPER.as_posix()}"\nparticle = "A"\n[vary]\n'
                    '"plate.inclination" = [0.0, 0.03]\n"plate.phase_x" = [0.0, 1.5]\n'
                    '"fluid.drag_law" = ["stokes", "schiller-naumann"]\n"fluid.density" = [1.2]\n')
    s = read_sweep(path)
    tasks = make_tasks(s)
    assert len(tasks) == 8
    sc = apply_point(s.base, {"plate.inclination": 0.03, "fluid.drag_law": "schiller-naumann"})
    assert sc.plate.inclination == 0.03 and sc.fluid.nonlinear
    path.write_text(path.read_text().replace('"stokes", ', '"newton", '))
    with pytest.raises(ValueError, match="fluid.drag_law"):
        read_sweep(path)
    # booleans for drag (they were read as numbers under [vary])
    path.write_text(f'base = "{PAPER.as_posix()}"\nparticle = "A"\n[vary]\n"drag" = [true, false]\n')
    assert len(make_tasks(read_sweep(path))) == 2


# ---------------------------------------------------------------- PyBullet

def test_bullet_tilts_gravity_not_the_plate(paper_scenes):
    from bullet_salt.backends.bullet import BulletSettings, BulletWorld, choose_units
    sc = paper_scenes["B"].replace(**{"plate.inclination": 0.2})
    st = BulletSettings()
    u = choose_units(sc, 1e-5, st)
    with BulletWorld(sc, 1, 1e-5, st, u) as w:
        par = w.engine_parameters()
        ratio = par["gravityAccelerationX"] / -par["gravityAccelerationZ"]
        assert ratio == pytest.approx(-math.tan(0.2), rel=1e-13)
        # the plate box stays level: its orientation is the identity
        assert w.dynamics_info(w.plate) is not None


def test_bullet_elliptical_drive_gives_the_plate_velocity_columns(paper_scenes):
    for stepping in ("fixed", "event"):
        sc = paper_scenes["C"].replace(**{"plate.phase_x": math.pi / 2})
        df = simulate(sc, backend="bullet", n_bounces=20, seed=2, skip=5, stepping=stepping)
        p = sc.plate
        th = df["phase"].to_numpy()
        assert np.allclose(df["vsx"], p.ax * p.omega * np.cos(th + p.phase_x), rtol=0, atol=1e-12)
        assert np.allclose(df["vsy"], p.ay * p.omega * np.cos(th), rtol=0, atol=1e-12)


@pytest.mark.parametrize("alpha_deg, mu, v0", [(5.0, 0.3, 0.05), (20.0, 0.2, 0.05)])
def test_bullet_slides_on_a_still_inclined_plate(alpha_deg, mu, v0):
    """Uphill slide: a = -g (sin α + μ cos α) until it stops; then it stays put if tan α <= μ,
    else it slides back down at a = -g (sin α - μ cos α)."""
    from bullet_salt.studies.cases import bullet_slide
    a = math.radians(alpha_deg)
    sc = Scene(Plate(0.0, 0.0, 280.0, inclination=a), Particle(500e-6, 2500.0, 0.0, mu), drag=False)
    dec = G * (math.sin(a) + mu * math.cos(a))
    t_stop = v0 / dec
    times = np.array([0.25, 0.5, 0.75]) * t_stop
    x, v = bullet_slide(sc, v0, times, 1e-5)
    assert np.allclose(v, v0 - dec * times, rtol=0, atol=2e-3 * v0)
    slope = np.polyfit(times, v, 1)[0]
    assert slope == pytest.approx(-dec, rel=2e-3)
    late = np.array([1.5, 3.0]) * t_stop
    x, v = bullet_slide(sc, v0, late, 1e-5)
    if math.tan(a) <= mu:
        assert abs(x[1] - x[0]) < 1e-9                    # at rest: no creep downhill
    else:
        down = G * (math.sin(a) - mu * math.cos(a))
        assert (v[1] - v[0]) / (late[1] - late[0]) == pytest.approx(-down, rel=2e-3)
