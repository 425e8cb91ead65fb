"""The package's layers (docs/architecture.md) hold: each module imports only from the layers
below it, nothing imports another module's private names, and importing bullet_salt (or its
registry, the table contract and the analysis layer) loads no engine."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "bullet_salt"

GROUND = {"errors", "events", "physics", "nonlinear_flight", "params", "scatter", "lattice", "stats",
          "theory", "plausibility", "recurrence"}
#: top-level part of a module -> the top-level parts it may import (docs/architecture.md)
ALLOWED = {
    "errors": set(), "events": set(), "physics": set(), "scatter": set(), "lattice": set(),
    "nonlinear_flight": {"physics"},
    "params": {"errors"},
    "stats": {"errors", "events", "lattice", "recurrence"},
    # the kicked re-runs of stats.recurrence: the exact reference through the registry only
    "recurrence": {"errors", "events", "params", "physics", "nonlinear_flight", "backends"},
    "theory": {"errors", "events", "params", "stats"},
    "plausibility": {"errors", "params"},
    "backends": {"errors", "events", "lattice", "params", "physics", "nonlinear_flight", "scatter",
                 "backends"},
    "simulate": {"errors", "events", "params", "backends", "plausibility"},
    "stream": {"errors", "events", "lattice", "params", "stats", "simulate", "backends", "plausibility"},
    "io": {"errors"},
    "progress": set(),
    "studies": GROUND | {"backends", "simulate", "stream", "io", "progress", "studies", "__init__"},
    "report": GROUND | {"backends", "simulate", "stream", "io", "progress", "studies", "report"},
    "cli": GROUND | {"backends", "simulate", "stream", "io", "progress", "studies", "report", "cli"},
    "__init__": {"events", "params", "simulate", "stream"},
    "__main__": {"cli"},
}
#: the engine modules (one backend each; bullet and mujoco are subpackages)
ENGINES = {"backends.reference", "backends.bullet", "backends.mujoco"}
#: the modules every engine may use (never an engine itself)
SHARED_BACKEND = {"backends.base", "backends.stepping", "backends.tally"}
#: the one part of an engine that other engines may import: the exact reference's contact
#: search (PyBullet's event stepping places its impacts with it; docs/architecture.md)
ENGINE_SHARED_PARTS = {"bullet_salt.backends.reference.contact"}
#: backend modules without an engine that a study may import (the contract; the engines' limits
#: as pure checks, docs/engine_limits.md)
PURE_BACKEND_MODULES = {"backends.base", "backends.engine_limits"}
#: engine modules a study may import directly because it is about that engine
ENGINE_MODULES = {"studies.bench": {"backends.bullet"}, "studies.cases": {"backends.bullet", "backends.mujoco"}}


def _imports(path: Path) -> list[tuple[str, list[str], int]]:
    """(absolute target module, imported names, line) of every internal import, TYPE_CHECKING
    blocks left out."""
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    pkg = parts[:-1] if parts[-1] != "__init__" else parts[:-1]
    tree = ast.parse(path.read_text())
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip |= {id(n) for n in ast.walk(node)}
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[:len(pkg) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] == "bullet_salt":
                out.append((target, [a.name for a in node.names], node.lineno))
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "bullet_salt":
                    out.append((a.name, [], node.lineno))
    return out


def _part(module: str) -> str:
    parts = module.split(".")[1:]
    return parts[0] if parts else "__init__"


def test_every_module_imports_only_from_the_layers_below():
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        me = ".".join(path.relative_to(PACKAGE).with_suffix("").parts)
        mine = _part("bullet_salt." + me)
        for target, names, line in _imports(path):
            targets = [target] if target != "bullet_salt" else [f"bullet_salt.{n}" for n in names]
            for t in targets:
                part = _part(t) if t != "bullet_salt.__version__" else "__init__"
                if part not in ALLOWED[mine] | {mine}:
                    bad.append(f"{me}:{line} imports {t}")
                sub = ".".join(t.split(".")[1:3])
                if (mine == "studies" and sub.startswith("backends.") and sub not in PURE_BACKEND_MODULES
                        and sub not in ENGINE_MODULES.get(me, set())):
                    bad.append(f"{me}:{line} imports the engine module {t} (use the registry)")
                my_pkg = ".".join(me.split(".")[:2])      # backends.bullet.world -> backends.bullet
                if (mine == "backends" and sub in ENGINES and sub != my_pkg
                        and t not in ENGINE_SHARED_PARTS):
                    bad.append(f"{me}:{line} imports the engine module {t} (engines share code "
                               f"through backends.base / stepping and {sorted(ENGINE_SHARED_PARTS)} only)")
                if (my_pkg in SHARED_BACKEND and sub.startswith("backends.")
                        and sub not in SHARED_BACKEND | {"backends"}):
                    bad.append(f"{me}:{line} imports {t} (the shared backend modules import no engine)")
                if my_pkg == "backends.stepping" and sub == "backends.tally":
                    bad.append(f"{me}:{line} imports {t} (the stepping recorder needs only base)")
                if mine == "recurrence" and sub.startswith("backends."):
                    bad.append(f"{me}:{line} imports the engine module {t} (use the registry)")
                if mine == "simulate" and sub.startswith("backends."):
                    bad.append(f"{me}:{line} imports {t} (simulate reads the registry only)")
                if mine == "stream" and sub.startswith("backends.") and sub != "backends.tally":
                    bad.append(f"{me}:{line} imports {t} (stream reads the registry and the tally only)")
    assert not bad, "\n".join(bad)


def test_no_module_imports_another_modules_private_names():
    bad = [f"{path.relative_to(PACKAGE)}:{line} imports {n} from {target}"
           for path in sorted(PACKAGE.rglob("*.py")) for target, names, line in _imports(path)
           for n in names if n.startswith("_") and not n.startswith("__")]
    assert not bad, "\n".join(bad)


def test_the_contract_and_analysis_layers_load_no_engine():
    code = ("import sys, bullet_salt, bullet_salt.backends, bullet_salt.events, bullet_salt.stats, "
            "bullet_salt.theory, bullet_salt.io, bullet_salt.plausibility, bullet_salt.lattice, "
            "bullet_salt.stream; "
            "print(sorted(m for m in ('numba', 'pybullet', 'scipy', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


#: the reference's modules bottom-up (docs/architecture.md, docs/reference.md): each imports only
#: those before it, so the subpackage has no import circle
REFERENCE_ORDER = ("parameters", "records", "contact", "chatter", "plate", "nonlinear", "segments",
                   "kernel", "driver", "backend")
MAX_LINES = 600


def _reference_imports(path: Path) -> list[tuple[str, int]]:
    """(module of the reference subpackage, line) of every import in ``path`` of one of its
    modules, ``from . import X`` forms included."""
    pkg = PACKAGE / "backends" / "reference"
    out = []
    for target, names, line in _imports(path):
        parts = target.split(".")
        if parts[:3] != ["bullet_salt", "backends", "reference"]:
            continue
        if len(parts) > 3:
            out.append((parts[3], line))
        else:
            out += [(n, line) for n in names if (pkg / f"{n}.py").exists()]
    return out


def test_the_reference_is_a_subpackage_of_small_modules_importing_downwards():
    doc = (PACKAGE.parent / "docs" / "architecture.md").read_text()
    ref_doc = (PACKAGE.parent / "docs" / "reference.md").read_text()
    files = sorted((PACKAGE / "backends" / "reference").glob("*.py"))
    assert {p.stem for p in files} == set(REFERENCE_ORDER) | {"__init__"}, \
        "add the module to REFERENCE_ORDER, docs/architecture.md and docs/reference.md"
    bad = []
    for path in files:
        n = len(path.read_text().splitlines())
        if n > MAX_LINES:
            bad.append(f"reference/{path.name}: {n} lines (> {MAX_LINES})")
        if path.stem == "__init__":
            continue
        for text, where in ((doc, "docs/architecture.md"), (ref_doc, "docs/reference.md")):
            if f"reference/{path.name}" not in text:
                bad.append(f"reference/{path.name} is not named in {where}")
        below = REFERENCE_ORDER[:REFERENCE_ORDER.index(path.stem)]
        for mod, line in _reference_imports(path):
            if mod not in below:
                bad.append(f"reference/{path.name}:{line} imports reference.{mod} (only {below} may be)")
    assert not bad, "\n".join(bad)


def test_only_the_contact_search_of_the_reference_is_used_outside_it():
    """Other engines (and every module outside the reference) import of the reference only its
    contact search, and only the registry names the package."""
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if rel.parts[:2] == ("backends", "reference"):
            continue
        for mod, line in _reference_imports(path):
            if mod != "contact":
                bad.append(f"{rel}:{line} imports reference.{mod}")
    assert not bad, "\n".join(bad)


def test_the_kernel_names_its_codes_and_columns():
    """No status, end reason or chatter code of the reference is compared to a bare number, and no
    row, counter or state slot is indexed by one (issue: named records)."""
    import re
    codes = re.compile(r"\b(status|stp|stm|code|summed|chatter|end|reason|after)\s*[!=]=\s*-?\d")
    slots = re.compile(r"\b(out|o|fin|counters|istate|fstate|start|rows)\[(?:[^\]\[,]*,\s*)?\d+\s*\]")
    bad = []
    for path in sorted((PACKAGE / "backends" / "reference").glob("*.py")):
        for i, line in enumerate(path.read_text().splitlines(), 1):
            code = re.sub(r"``[^`]*``", "", line.split("#")[0])      # code quoted in a docstring
            if codes.search(code) or slots.search(code):
                bad.append(f"reference/{path.name}:{i}: {line.strip()}")
    assert not bad, "\n".join(bad)


#: subpackages split by concept (issue 21): every module stays small, and docs/architecture.md
#: names each one
SPLIT = ("backends/bullet", "backends/mujoco", "backends/stepping", "studies/sweep")
#: the sweep's modules bottom-up: each imports only those before it (no circle)
SWEEP_ORDER = ("spec", "tasks", "summary", "store", "worker", "executors", "maps", "run")


def test_split_packages_have_small_modules_each_named_in_the_architecture():
    doc = (PACKAGE.parent / "docs" / "architecture.md").read_text()
    bad = []
    for folder in SPLIT:
        files = sorted((PACKAGE / folder).glob("*.py"))
        assert files, folder
        for path in files:
            n = len(path.read_text().splitlines())
            if n > MAX_LINES:
                bad.append(f"{path.relative_to(PACKAGE)}: {n} lines (> {MAX_LINES})")
            name = f"{folder.split('/')[-1]}/{path.name}"
            if path.name != "__init__.py" and name not in doc:
                bad.append(f"{path.relative_to(PACKAGE)}: not named in docs/architecture.md ({name})")
    assert not bad, "\n".join(bad)


def test_every_time_stepping_engine_is_an_adapter_of_the_one_recorder():
    """PyBullet's and MuJoCo's worlds implement the stepping contract; neither engine package
    holds a step loop of its own (the recorder's ``FixedStepRecorder`` is the only one)."""
    import importlib
    from bullet_salt.backends.stepping import Engine
    for mod, cls in (("bullet_salt.backends.bullet", "BulletWorld"),
                     ("bullet_salt.backends.mujoco", "MujocoWorld")):
        try:
            world = getattr(importlib.import_module(mod), cls)
        except ImportError:
            continue
        assert issubclass(world, Engine) and not getattr(world, "__abstractmethods__", None)
    loops = [p.relative_to(PACKAGE) for folder in ("backends/bullet", "backends/mujoco")
             for p in (PACKAGE / folder).glob("*.py") if "FixedStepRecorder(" in p.read_text()
             and "for step_n in range" in p.read_text()]
    assert not loops, loops


def test_the_sweep_modules_import_only_downwards():
    bad = []
    for path in sorted((PACKAGE / "studies" / "sweep").glob("*.py")):
        if path.stem == "__init__":
            continue
        assert path.stem in SWEEP_ORDER, f"{path.name}: add it to SWEEP_ORDER and docs/architecture.md"
        below = SWEEP_ORDER[:SWEEP_ORDER.index(path.stem)]
        for target, _, line in _imports(path):
            parts = target.split(".")
            if parts[:3] == ["bullet_salt", "studies", "sweep"] and len(parts) > 3 and parts[3] not in below:
                bad.append(f"studies/sweep/{path.name}:{line} imports {target} (only {below} may be)")
    assert not bad, "\n".join(bad)
