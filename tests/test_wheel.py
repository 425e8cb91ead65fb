"""A regular (non-editable) install works from any folder: build the wheel, install it with
``--no-deps`` into a fresh virtual environment whose dependencies come from this test
environment, and run the default commands from an empty folder (the bundled scene must be
package data, not a path next to the source tree)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _run(args: list, cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run a command; in the fresh environment numba's kernels run as plain Python (compiling
    them there takes a minute on a loaded 2-core machine, and the compiled path is what every
    other test runs)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["NUMBA_DISABLE_JIT"] = "1"
    return subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env=env)


def test_wheel_installs_and_runs_the_default_commands_from_an_empty_folder(tmp_path):
    # 1. the wheel, built from a copy of the tree (setuptools builds in place: a stale build/
    #    folder must not leak into it, nor the build into the checkout)
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", ".venv*", "build", "*.egg-info", "__pycache__", ".pytest_cache", ".hypothesis",
        "out", "runs", "tests", "docs", "scripts"))
    dist = tmp_path / "dist"
    p = _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "--wheel-dir", dist, src],
             tmp_path)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    wheel = next(dist.glob("bullet_salt-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    for f in ("paper.toml", "hard_cases.toml", "sweep_smoke.toml", "sweep_example.toml",
              "example_camera.csv"):
        assert f"bullet_salt/models/{f}" in names, f
    assert not [n for n in names if "__pycache__" in n or n.endswith((".nbi", ".nbc"))]

    # 2. a fresh environment: the wheel only; then this environment's packages behind it
    #    (added after the install, so that pip sees an empty environment)
    env_dir = tmp_path / "env"
    venv.create(env_dir, with_pip=False, symlinks=True)
    py, exe = env_dir / "bin" / "python", env_dir / "bin" / "bullet-salt"
    p = _run([sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--no-index",
              "--quiet", wheel], tmp_path)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    site = _run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp_path).stdout.strip()
    deps = [q for q in sys.path if q.endswith("site-packages") and Path(q).is_dir()]
    Path(site, "test_environment_packages.pth").write_text("\n".join(deps) + "\n")

    # 3. the default commands, from an empty folder
    work = tmp_path / "empty"
    work.mkdir()
    p = _run([py, "-c", "import bullet_salt, bullet_salt.io as io; print(bullet_salt.__file__); "
                        "print(io.default_scene())"], work)
    where, scene = p.stdout.split()
    assert where.startswith(str(env_dir)) and scene.startswith(str(env_dir)), p.stdout + p.stderr
    p = _run([exe, "simulate", "--bounces", "50", "--out", "e.parquet"], work)
    assert p.returncode == 0, p.stderr[-3000:]
    assert (work / "e.parquet").stat().st_size > 1000 and "wrote e.parquet" in p.stdout
    p = _run([exe, "simulate", "--backend", "bullet", "--bounces", "3", "--skip", "1", "--out", "b.csv"], work)
    assert p.returncode == 0 and len((work / "b.csv").read_text().splitlines()) == 4, p.stderr[-3000:]
    helps = ("import argparse; from bullet_salt.cli import build_parser, main\n"
             "sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))\n"
             "for name in sub.choices:\n"
             "    try:\n        main([name, '--help'])\n"
             "    except SystemExit as exc:\n        assert exc.code == 0, name\n"
             "print('SUBCOMMANDS', sorted(sub.choices))\n"
             "from bullet_salt.studies.cases import load_cases\n"
             "print('CASES', len(load_cases()))\n")
    p = _run([py, "-c", helps], work)
    assert p.returncode == 0, p.stderr[-3000:]
    assert ("SUBCOMMANDS ['assumptions', 'bed', 'bench', 'calibrate', 'conveyor', 'reproduce', 'rotation', "
            "'shapes', 'simulate', 'sweep', 'validate']") in p.stdout
    assert int(p.stdout.split("CASES")[1]) >= 16        # the bundled hard cases load
    # a bundled sweep file reads (its base scene is found next to it, inside the package)
    p = _run([exe, "sweep", Path(scene).with_name("sweep_example.toml"), "--dry-run"], work)
    assert p.returncode == 0 and "144 tasks" in p.stdout, p.stdout + p.stderr[-3000:]
    assert sorted(q.name for q in work.iterdir()) == ["b.csv", "e.parquet"]
