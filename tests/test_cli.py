"""Command line contract: bad input gives one line on stderr, exit code 2, no traceback and no
output left behind; the same seed gives identical tables in-process and across processes.

Subcommands are discovered from ``cli.build_parser()`` (other subcommands are added by other
modules), so every subcommand that exists when the tests run is covered."""
from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from bullet_salt import load_scene, simulate
from bullet_salt.cli import build_parser, main
from bullet_salt.io import read_table

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "models" / "paper.toml"
EXE = Path(sys.executable).with_name("bullet-salt")
TIMING_ATTRS = {"wall_time_s", "loop_time_s", "kernel_time_s"}


def subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def options(p: argparse.ArgumentParser) -> set[str]:
    return {o for a in p._actions for o in a.option_strings}


SCENE_COMMANDS = sorted(n for n, p in subcommands().items() if "--scene" in options(p))

GOOD_SCENE = """
[plate]
ax = 35e-6
ay = 35e-6
frequency = 280.0
[particles.A]
diameter = 5e-4
density = 2500.0
restitution = 0.5
friction = 0.1
"""

#: name -> (scene text or None for a nonexistent file, fragment(s) the message must contain: any one)
BAD_SCENES = {
    "missing_key": (GOOD_SCENE.replace("ay = 35e-6\n", ""), "missing key 'plate.ay'"),
    "unknown_key": (GOOD_SCENE.replace("ay = 35e-6", "ay = 35e-6\nazimuth = 1.0"), "unknown key 'plate.azimuth'"),
    "wrong_type": (GOOD_SCENE.replace("ay = 35e-6", 'ay = "35 um"'), "plate.ay' must be a number"),
    "out_of_range": (GOOD_SCENE.replace("restitution = 0.5", "restitution = 1.5"), "particles.A.restitution"),
    "nan": (GOOD_SCENE.replace("ay = 35e-6", "ay = nan"), "plate.ay' = nan"),
    "inf": (GOOD_SCENE.replace("frequency = 280.0", "frequency = inf"), "plate.frequency' = inf"),
    "not_toml": ("[plate\nax = ", "not valid TOML"),
    "no_particles": (GOOD_SCENE.split("[particles.A]")[0], "missing table [particles"),
    "nonexistent": (None, ("cannot read", "not found", "No such file")),
}


def listing(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {lines!r}"
    assert lines[0].startswith("bullet-salt: error: "), lines[0]
    assert "Traceback" not in err
    return lines[0]


def run_main(capsys, argv: list[str]) -> tuple[int, str]:
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own errors
        rc = exc.code
    return rc, capsys.readouterr().err


# ---------------------------------------------------------------- discovery

#: subcommands whose scene comes from another input file instead of --scene
SCENE_FROM_FILE = {"sweep": "the sweep file names its base scene (`base = ...`)"}


def test_every_subcommand_takes_scene_and_out():
    cmds = subcommands()
    assert "simulate" in cmds
    missing = {n: sorted({"--scene", "--out"} - options(p)) for n, p in cmds.items()
               if not {"--scene", "--out"} <= options(p) and n not in SCENE_FROM_FILE}
    assert not missing, f"subcommands lacking options: {missing}"
    for n in SCENE_FROM_FILE:
        if n in cmds:
            assert "--out" in options(cmds[n])


@pytest.mark.parametrize("cmd", SCENE_COMMANDS)
def test_help_lists_scene(capsys, cmd):
    with pytest.raises(SystemExit) as exc:
        main([cmd, "--help"])
    assert exc.value.code == 0
    assert "--scene" in capsys.readouterr().out


# ---------------------------------------------------------------- bad scene files

@pytest.mark.parametrize("cmd", SCENE_COMMANDS)
@pytest.mark.parametrize("bad", sorted(BAD_SCENES))
def test_bad_scene_file(tmp_path, capsys, cmd, bad):
    text, fragment = BAD_SCENES[bad]
    scene = tmp_path / "scene.toml"
    if text is not None:
        scene.write_text(text)
    before = listing(tmp_path)
    rc, err = run_main(capsys, [cmd, "--scene", str(scene), "--out", str(tmp_path / "result.parquet")])
    assert rc == 2
    line = one_error_line(err)
    fragments = (fragment,) if isinstance(fragment, str) else fragment
    assert any(f in line for f in fragments) and "scene.toml" in line, line
    assert listing(tmp_path) == before, f"{cmd} left output behind: {listing(tmp_path) - before}"


# ---------------------------------------------------------------- bad simulate arguments

BAD_ARGS = {
    "bounces_zero": (["--bounces", "0"], "--bounces"),
    "bounces_text": (["--bounces", "many"], "--bounces"),
    "particles_zero": (["--particles", "0"], "--particles"),
    "seed_negative": (["--seed", "-1"], "--seed"),
    "skip_negative": (["--skip", "-3"], "--skip"),
    "t_end_nan": (["--t-end", "nan"], "--t-end"),
    "t_end_inf": (["--t-end", "inf"], "--t-end"),
    "t_end_negative": (["--t-end", "-1"], "--t-end"),
    "dt_zero": (["--backend", "bullet", "--dt", "0"], "--dt"),
    "dt_for_reference": (["--dt", "1e-5"], "--dt"),
    "dt_too_large": (["--backend", "bullet", "--dt", "1e-3", "--bounces", "2"], "dt = 0.001"),
    "backend_unknown": (["--backend", "ode45"], "--backend"),
    "particle_unknown": (["--particle", "Z"], "no particle 'Z'"),
    "out_suffix": (["--out", "{tmp}/events.txt"], ".parquet or .csv"),
    "out_parent_is_file": (["--out", "{tmp}/file.txt/events.parquet"], "does not exist"),
    "out_parent_missing": (["--out", "{tmp}/no/such/dir/events.parquet"], "does not exist"),
    "out_in_proc": (["--out", "/proc/events.parquet"], "/proc"),
}


@pytest.mark.parametrize("bad", sorted(BAD_ARGS))
def test_bad_simulate_arguments(tmp_path, capsys, bad):
    """An unwritable folder: as root chmod does not stop writes, so the output's parent is a
    regular file (``file.txt/events.parquet``), a missing folder, or /proc (no regular files)."""
    extra, fragment = BAD_ARGS[bad]
    (tmp_path / "file.txt").write_text("keep me")
    extra = [a.replace("{tmp}", str(tmp_path)) for a in extra]
    argv = ["simulate", "--scene", str(PAPER), "--bounces", "5", "--out", str(tmp_path / "ev.parquet")] + extra
    before = listing(tmp_path)
    rc, err = run_main(capsys, argv)
    assert rc == 2
    assert fragment in one_error_line(err)
    assert listing(tmp_path) == before
    assert (tmp_path / "file.txt").read_text() == "keep me"


def test_unwritable_out_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    """The output folder is probed before the simulation starts: an unwritable one costs no
    run (and so no progress bar before the error line)."""
    sim = importlib.import_module("bullet_salt.simulate")

    def no_run(*args, **kwargs):
        raise AssertionError("simulate ran before the output was checked")

    monkeypatch.setattr(sim, "simulate", no_run)
    rc, err = run_main(capsys, ["simulate", "--scene", str(PAPER), "--bounces", "5",
                                "--out", "/proc/events.parquet"])
    assert rc == 2 and "/proc" in one_error_line(err)


def test_output_that_is_a_folder_is_refused_before_the_run(tmp_path, capsys, monkeypatch):
    """--out names an existing folder: one line, exit 2, before any simulation."""
    sim = importlib.import_module("bullet_salt.simulate")
    monkeypatch.setattr(sim, "simulate", lambda *a, **k: pytest.fail("simulate ran before the output was checked"))
    target = tmp_path / "events.parquet"
    target.mkdir()
    rc, err = run_main(capsys, ["simulate", "--scene", str(PAPER), "--bounces", "5", "--skip", "0",
                                "--out", str(target)])
    assert rc == 2 and "cannot write" in one_error_line(err)
    assert listing(tmp_path) == {"events.parquet"} and not any(target.iterdir())


def test_failed_rename_leaves_no_temp_file(tmp_path):
    """The table is written to a temporary name, but the final name is a folder: the rename
    fails, the message says so and the temporary file is gone."""
    from bullet_salt.errors import InputError
    from bullet_salt.io import write_table
    df = simulate(load_scene(PAPER, "A"), n_bounces=5, skip=0)
    target = tmp_path / "events.parquet"
    target.mkdir()
    with pytest.raises(InputError, match="cannot write"):
        write_table(df, target)
    assert listing(tmp_path) == {"events.parquet"} and not any(target.iterdir())


def test_good_run_writes_the_table(tmp_path, capsys):
    out = tmp_path / "ev.csv"
    rc, _ = run_main(capsys, ["simulate", "--scene", str(PAPER), "--bounces", "7", "--skip", "0", "--out", str(out)])
    assert rc == 0 and listing(tmp_path) == {"ev.csv"}
    assert len(pd.read_csv(out)) == 7


# ---------------------------------------------------------------- exit codes: input vs bug

def test_a_plain_value_error_inside_a_backend_is_a_bug_not_bad_input(tmp_path, capsys, monkeypatch):
    """Only input validation (InputError) gives exit 2; a ValueError raised while a backend
    runs is a bug: exit 1, the traceback, and a line asking to report it."""
    from bullet_salt import backends

    class Broken(backends.Backend):
        def run(self, scene, starts, n_bounces, t_end, skip, **options):
            raise ValueError("negative sqrt in the kernel (a bug)")

    monkeypatch.setattr(backends, "_REGISTRY", dict(backends._REGISTRY))
    backends.register("broken", Broken())
    out = tmp_path / "ev.parquet"
    rc, err = run_main(capsys, ["simulate", "--scene", str(PAPER), "--backend", "broken",
                                "--bounces", "5", "--out", str(out)])
    assert rc == 1
    assert "Traceback (most recent call last)" in err and "negative sqrt in the kernel" in err
    assert "please report it" in err.strip().splitlines()[-1]
    assert not out.exists()


def test_input_error_is_a_value_error_with_one_line_and_exit_2(capsys):
    from bullet_salt.errors import InputError
    assert issubclass(InputError, ValueError)
    with pytest.raises(InputError):
        load_scene(PAPER, "no-such-particle")
    rc, err = run_main(capsys, ["simulate", "--scene", str(PAPER), "--particle", "Q"])
    assert rc == 2 and "no particle 'Q'" in one_error_line(err)


# ---------------------------------------------------------------- real processes

def run_exe(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    exe = [str(EXE)] if EXE.exists() else [sys.executable, "-m", "bullet_salt"]
    return subprocess.run(exe + args, cwd=cwd, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONHASHSEED": "random"})


def test_subprocess_bad_inputs(tmp_path, capsys):
    """The installed command's exit 2 and one stderr line (one real process: ~3 s of imports
    each); the second bad input, a bad output folder, through the same ``main`` in-process."""
    (tmp_path / "scene.toml").write_text(BAD_SCENES["nan"][0])
    (tmp_path / "file.txt").write_text("x")
    before = listing(tmp_path)
    p = run_exe(["simulate", "--scene", "scene.toml", "--out", "ev.parquet"], tmp_path)
    assert p.returncode == 2, p.stderr
    one_error_line(p.stderr)
    assert listing(tmp_path) == before
    rc, err = run_main(capsys, ["simulate", "--scene", str(PAPER), "--bounces", "3",
                                "--out", str(tmp_path / "file.txt" / "ev.parquet")])
    assert rc == 2
    one_error_line(err)
    assert listing(tmp_path) == before


def _same_tables(a: pd.DataFrame, b: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    strip = lambda d: {k: v for k, v in d.items() if k not in TIMING_ATTRS}  # noqa: E731
    assert strip(a.attrs) == strip(b.attrs)


@pytest.mark.parametrize("backend,extra", [("reference", ["--bounces", "300"]),
                                           ("bullet", ["--bounces", "6", "--skip", "2"])])
def test_same_seed_same_table_across_processes(tmp_path, backend, extra):
    """The installed command (its own process, a random hash seed) writes the table this
    process computes: two processes, bit for bit (one subprocess: ~3 s of imports each)."""
    args = ["simulate", "--scene", str(PAPER), "--particle", "B", "--backend", backend,
            "--particles", "2", "--seed", "11"] + extra
    p = run_exe(args + ["--out", "a.parquet"], tmp_path)
    assert p.returncode == 0, p.stderr
    there = read_table(tmp_path / "a.parquet")
    # the same as in this process, values and attrs (timings aside) through the same writer
    from bullet_salt.io import write_table
    sc = load_scene(PAPER, "B")
    kw = dict(n_bounces=int(extra[1]), n_particles=2, seed=11)
    if backend == "bullet":
        kw["skip"] = 2
    here = simulate(sc, backend=backend, **kw)
    pd.testing.assert_frame_equal(here, there, check_exact=True)
    write_table(here, tmp_path / "b.parquet")
    _same_tables(read_table(tmp_path / "b.parquet"), there)


@pytest.mark.parametrize("backend,n", [("reference", 300), ("bullet", 6)])
def test_same_seed_same_table_in_process(backend, n):
    sc = load_scene(PAPER, "C")
    a = simulate(sc, backend=backend, n_bounces=n, n_particles=2, seed=3, skip=2)
    b = simulate(sc, backend=backend, n_bounces=n, n_particles=2, seed=3, skip=2)
    _same_tables(a, b)


@pytest.mark.parametrize("backend,kw", [("reference", dict(n_bounces=200, rotation=True)),
                                        ("bullet", dict(n_bounces=4, skip=1))])
def test_parquet_round_trip_keeps_values_dtypes_and_attrs(tmp_path, backend, kw):
    """write_table/read_table (sweep task files use the same encoder): exact values, the event
    schema's dtypes, extra columns (spin) and the attrs as JSON."""
    import json
    import pyarrow.parquet as pq
    from bullet_salt.io import dumps, write_table
    from bullet_salt.events import check_table
    df = simulate(load_scene(PAPER, "B"), backend=backend, n_particles=2, seed=5, **kw)
    path = tmp_path / "t.parquet"
    write_table(df, path)
    back = read_table(path)
    check_table(back)
    pd.testing.assert_frame_equal(back, df, check_exact=True)
    assert back.attrs == json.loads(dumps(df.attrs))          # strict JSON: NaN -> null
    assert pq.read_schema(path).metadata[b"bullet_salt"]          # what sweep.task_meta reads
