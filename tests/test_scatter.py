"""Per-impact scatter of e (Particle.restitution_spread, bullet_salt.scatter): validation, the
bit-identical default, the seeded counter-based stream, and the realised law in both backends."""
import math

import numpy as np
import pytest
from scipy import stats as sps

import bullet_baseline
from bullet_salt import Particle
from bullet_salt.errors import RefusedSetting
from bullet_salt.params import load_scene
from bullet_salt.scatter import restitutions, standard_normal, stream_key
from bullet_salt.simulate import simulate

from conftest import PAPER

COLS = bullet_baseline.COLS


def scattered(paper_scenes, name="B", e=0.5, spread=0.1):
    return paper_scenes[name].replace(**{"particle.restitution": e, "particle.restitution_spread": spread})


def realised_e(df, min_approach):
    """-(vy_out - vsy)/(vy_in - vsy) of free impacts approaching faster than ``min_approach``."""
    im = df[(df["kind"] == "impact") & ~df["contact"]]
    approach = im["vsy"] - im["vy_in"]
    im = im[approach > min_approach]
    return im, ((im["vy_out"] - im["vsy"]) / (im["vsy"] - im["vy_in"])).to_numpy()


@pytest.mark.parametrize("bad", [-0.1, 1.0, 2.0, math.nan, "0.1", True])
def test_spread_is_validated(bad):
    with pytest.raises(ValueError, match="restitution_spread"):
        Particle(1e-4, 2500.0, 0.5, 0.1, restitution_spread=bad)
    assert Particle(1e-4, 2500.0, 0.5, 0.1).restitution_spread == 0.0


def test_scene_file_key_and_unchanged_default_dict(tmp_path, paper_scenes):
    text = PAPER.read_text().replace("friction = 0.125", "friction = 0.125\nrestitution_spread = 1e-3")
    path = tmp_path / "scene.toml"
    path.write_text(text)
    assert load_scene(path, "C").particle.restitution_spread == 1e-3
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("restitution_spread = 1e-3", "restitution_spread = 1.5"))
    with pytest.raises(ValueError, match=r"particles\.C\.restitution_spread"):
        load_scene(bad, "C")
    # spread 0 leaves the scene dict (attrs, sweep task ids) as it was; a spread is recorded
    assert "restitution_spread" not in paper_scenes["C"].to_dict()["particle"]
    assert load_scene(path, "C").to_dict()["particle"]["restitution_spread"] == 1e-3


def test_spread_zero_bullet_tables_are_bit_identical_to_the_landed_backend():
    """tests/data/bullet_masspoint_baseline.npz was written by the PyBullet backend just before
    the option existed (tests/bullet_baseline.py: its explicit scenes and writer): fixed
    stepping (B) and event stepping (C). (The reference's pin is
    tests/data/reference_masspoint_baseline.npz, tests/test_rotation.py.)"""
    base = np.load(bullet_baseline.PATH)
    for name, df in bullet_baseline.tables().items():
        for c in COLS:
            assert np.array_equal(df[c].to_numpy(), base[f"{name}.{c}"], equal_nan=True), (name, c)
        assert np.array_equal(df.contact.to_numpy(), base[f"{name}.contact"])
        assert df.attrs["restitution_scatter"]["spread"] == 0.0
        assert "restitution_spread" not in df.attrs["scene"]["particle"]


def test_stream_is_standard_normal_and_keyed_by_seed_and_particle():
    z = np.array([standard_normal(stream_key(11, 0), j) for j in range(20000)])
    assert abs(z.mean()) < 4 / math.sqrt(len(z)) and abs(z.std() - 1) < 4 / math.sqrt(2 * len(z))
    assert sps.kstest(z, "norm").pvalue > 1e-3
    # (seed, particle) pairs give different streams, the same pair the same stream
    a = restitutions(11, 0, 50, 0.5, 0.1)
    assert np.array_equal(a, restitutions(11, 0, 50, 0.5, 0.1))
    for other in (restitutions(12, 0, 50, 0.5, 0.1), restitutions(11, 1, 50, 0.5, 0.1)):
        assert np.corrcoef(a, other)[0, 1] < 0.5 and not np.array_equal(a, other)
    # clipped to [0, 1]
    assert (restitutions(3, 0, 2000, 0.9, 0.5) <= 1.0).all() and (restitutions(3, 0, 2000, 0.1, 0.9) >= 0.0).all()


def test_reference_seed_reproduces_and_is_batch_independent(paper_scenes):
    sc = scattered(paper_scenes)
    start = {"t": [0.0], "x": [0.0], "y": [200e-6], "vx": [0.0], "vy": [0.0]}
    one = simulate(sc, n_bounces=200, seed=4, initial_state=start)
    assert one.equals(simulate(sc, n_bounces=200, seed=4, initial_state=start))
    assert not np.array_equal(one["t"], simulate(sc, n_bounces=200, seed=5, initial_state=start)["t"])
    # without scatter the seed does not matter for a given start
    plain = paper_scenes["B"].replace(**{"particle.restitution": 0.5})
    assert simulate(plain, n_bounces=100, seed=4, initial_state=start).equals(
        simulate(plain, n_bounces=100, seed=5, initial_state=start))
    # particle 0 of a batch of 3 is particle 0 alone (its draws depend on (seed, 0, impact) only)
    batch = simulate(sc, n_bounces=150, n_particles=3, seed=9)
    alone = simulate(sc, n_bounces=150, seed=9)
    for c in COLS:
        assert np.array_equal(batch[batch.particle == 0][c].to_numpy(), alone[c].to_numpy(), equal_nan=True)
    assert simulate(sc, n_bounces=10, seed=9).attrs["restitution_scatter"]["active"]


def test_reference_realises_the_law(paper_scenes):
    """Realised e_i = -(v_out - v_s)/(v_in - v_s) are the stream's draws, impact by impact, and
    their mean and standard deviation match e and e·s within sampling error."""
    e, s = 0.5, 0.1
    sc = scattered(paper_scenes, e=e, spread=s)
    df = simulate(sc, n_bounces=3000, n_particles=4, seed=2, skip=0)
    aw = sc.plate.speed_amplitude
    for p, g in df.groupby("particle"):
        draws = restitutions(2, p, int((g["kind"] == "impact").sum()), e, s)
        idx = np.flatnonzero(g["kind"].to_numpy() == "impact")
        free = ~g["contact"].to_numpy()[idx] & ((g["vsy"] - g["vy_in"]).to_numpy()[idx] > 1e-3 * aw)
        _, er = realised_e(g.iloc[idx[free]], 0.0)
        assert np.abs(er - draws[free]).max() < 1e-9
    _, er = realised_e(df, 1e-3 * aw)
    n = len(er)
    assert n > 3000
    assert abs(er.mean() - e) < 4 * e * s / math.sqrt(n)
    assert abs(er.std() - e * s) < 4 * e * s / math.sqrt(2 * n)


@pytest.mark.parametrize("stepping", ["fixed", "event"])
def test_bullet_realises_the_law(paper_scenes, stepping):
    """Bullet gets e_i through the sphere's restitution: per impact it matches the draw to its
    rebound accuracy (fixed dt = 1e-5: median 0.002, max 0.034 measured; event stepping: to
    round-off), and the realised mean and standard deviation match the law approximately.
    Fixed stepping runs 150 events per sphere (a third of the CPU of 300: 229 fast impacts
    measured, > 200 required): the sample standard deviation's relative error is then
    1/sqrt(2 n) <= 0.05, so the 0.2 bound is 4 of it; the mean's bound scales with 1/sqrt(n)."""
    e, s = 0.5, 0.1
    sc = scattered(paper_scenes, e=e, spread=s)
    aw = sc.plate.speed_amplitude
    n_bounces, n_fast = (150, 200) if stepping == "fixed" else (300, 300)
    df = simulate(sc, backend="bullet", n_bounces=n_bounces, n_particles=2, seed=5, skip=0, dt=1e-5,
                  stepping=stepping)
    assert df.attrs["restitution_scatter"]["spread"] == s
    errs = []
    for p, g in df.groupby("particle"):
        idx = np.flatnonzero(g["kind"].to_numpy() == "impact")
        draws = restitutions(5, p, len(idx), e, s)
        fast = ~g["contact"].to_numpy()[idx] & ((g["vsy"] - g["vy_in"]).to_numpy()[idx] > 0.3 * aw)
        _, er = realised_e(g.iloc[idx[fast]], 0.0)
        errs.append(np.abs(er - draws[fast]))
    errs = np.concatenate(errs)
    assert len(errs) > n_fast
    if stepping == "event":
        assert errs.max() < 1e-8
    else:
        assert np.median(errs) < 0.005 and errs.max() < 0.05
    _, er = realised_e(df, 0.3 * aw)
    assert abs(er.mean() - e) < 4 * e * s / math.sqrt(len(er)) + 0.005
    assert abs(er.std() / (e * s) - 1) < 0.2


def test_a_backend_without_the_scatter_refuses_a_spread(paper_scenes, monkeypatch):
    """A registered backend that does not declare Capabilities.restitution_scatter would run
    the constant e silently: simulate refuses the scene before the run (exit 2 in the CLI)."""
    from bullet_salt import backends
    from bullet_salt.backends import Backend, Capabilities
    monkeypatch.setattr(backends, "_REGISTRY", dict(backends._REGISTRY))
    ref = backends.get("reference")

    class Plain(Backend):
        capabilities = Capabilities()

        def run(self, scene, starts, n_bounces, t_end, skip):
            return ref.run(scene, starts, n_bounces, t_end, skip, seed=0, **ref.check_options({}))

    backends.register("plain", Plain())
    assert len(simulate(paper_scenes["B"], backend="plain", n_bounces=5)) == 5
    with pytest.raises(RefusedSetting, match="restitution_spread"):
        simulate(scattered(paper_scenes), backend="plain", n_bounces=5)
