"""The package's layers (docs/architecture.md) hold: each module imports only from the layers
below it, nothing imports another module's private names, there is no import circle, imports
sit at the top of the file (a lazy one says why), and importing bullet_salt (or its registry,
the table contract and the analysis layer) loads no engine.

Every import form counts: ``import bullet_salt.x``, ``from ..x import y``, ``from ..backends
import bullet`` (a submodule: the edge goes to it), imports inside functions and under
``TYPE_CHECKING``, ``importlib.import_module("bullet_salt.x")`` and modules named by a string
literal (the backend registry, the report's section providers, the command line's
subcommands: loaded by name). docs/architecture.md draws the same rules
(:func:`test_the_architecture_doc_states_exactly_these_rules`)."""
from __future__ import annotations

import ast
import functools
import math
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "bullet_salt"

GROUND = {"errors", "events", "physics", "nonlinear_flight", "params", "grains", "scatter", "lattice", "stats",
          "theory", "plausibility", "periods"}
#: top-level part of a module -> the top-level parts it may import (docs/architecture.md)
ALLOWED = {
    "errors": set(), "events": set(), "physics": set(), "scatter": set(), "lattice": set(),
    "nonlinear_flight": {"physics"},
    "grains": {"errors"},
    "params": {"errors", "grains"},
    "periods": {"errors", "events"},
    "stats": {"errors", "events", "lattice", "periods"},
    # the kick test of the periods: the exact reference re-run through the registry only
    "recurrence": {"errors", "events", "params", "physics", "nonlinear_flight", "periods", "backends"},
    "theory": {"errors", "events", "params", "stats"},
    "plausibility": {"errors", "params"},
    "backends": {"errors", "events", "lattice", "params", "grains", "physics", "nonlinear_flight",
                 "scatter", "backends"},
    "simulate": {"errors", "events", "params", "backends", "plausibility"},
    "stream": {"errors", "events", "lattice", "params", "stats", "simulate", "backends", "plausibility"},
    "io": {"errors"},
    "progress": set(),
    "studies": GROUND | {"backends", "simulate", "stream", "recurrence", "io", "progress", "studies", "__init__"},
    "report": GROUND | {"backends", "simulate", "stream", "recurrence", "io", "progress", "studies", "report"},
    "cli": GROUND | {"backends", "simulate", "stream", "recurrence", "io", "progress", "studies", "report", "cli"},
    "__init__": {"errors", "events", "params", "simulate", "stats", "stream"},
    "__main__": {"cli"},
}
#: the engine modules (one backend each; bullet and mujoco are subpackages)
ENGINES = {"backends.reference", "backends.bullet", "backends.mujoco"}
#: the registry: the one module that names every engine (loaded by name on first ``get``)
REGISTRY = "backends.__init__"
#: the modules every engine may use (never an engine itself)
SHARED_BACKEND = {"backends.base", "backends.stepping", "backends.tally"}
#: the one part of an engine that other engines may import: the exact reference's contact
#: search (PyBullet's event stepping places its impacts with it; docs/architecture.md)
ENGINE_SHARED_PARTS = {"bullet_salt.backends.reference.contact"}
#: backend modules without an engine that a study may import (the contract; the engines' limits
#: as pure checks, docs/engine_limits.md)
PURE_BACKEND_MODULES = {"backends.base", "backends.engine_limits"}
#: engine modules a study may import directly because it is about that engine
ENGINE_MODULES = {"studies.bench": {"backends.bullet"},
                  "studies.cases.probes": {"backends.bullet", "backends.mujoco"}}


def _module_of(path: Path) -> str:
    """``bullet_salt.x.y`` of a file (a package's ``__init__`` is the package)."""
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@functools.lru_cache(maxsize=None)
def _tree(path: Path) -> ast.Module:
    """The parsed file, once per test session."""
    return ast.parse(path.read_text())


@functools.lru_cache(maxsize=None)
def _is_module(name: str) -> bool:
    rel = Path(*name.split(".")[1:]) if "." in name else Path()
    return name.split(".")[0] == "bullet_salt" and (
        (PACKAGE / rel).with_suffix(".py").is_file() or (PACKAGE / rel / "__init__.py").is_file())


def _nodes(tree: ast.AST) -> list[tuple[ast.AST, bool]]:
    """Every node of a tree with whether it sits inside a function (one pass)."""
    out = []
    todo = [(tree, False)]
    while todo:
        node, inside = todo.pop()
        out.append((node, inside))
        inner = inside or isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
        todo += [(c, inner) for c in ast.iter_child_nodes(node)]
    return out


def _in_function(tree: ast.AST) -> set[int]:
    return {id(n) for n, inside in _nodes(tree) if inside}


@functools.lru_cache(maxsize=None)
def _edges(path: Path) -> list[tuple[str, list[str], int, str]]:
    """(absolute target module, imported names, line, form) of every internal import of a file:
    form "top" (module level, TYPE_CHECKING blocks included), "lazy" (inside a function) or
    "name" (``importlib.import_module`` of a literal, or a string literal naming a module)."""
    me = _module_of(path)
    pkg = me.split(".") if path.name == "__init__.py" else me.split(".")[:-1]
    out = []
    for node, inside in _nodes(_tree(path)):
        form = "lazy" if inside else "top"
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg[:len(pkg) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "bullet_salt":
                continue
            plain = []
            for a in node.names:                      # from ..backends import bullet: the submodule
                if _is_module(f"{target}.{a.name}"):
                    out.append((f"{target}.{a.name}", [], node.lineno, form))
                else:
                    plain.append(a.name)
            if plain or not node.names:
                out.append((target, plain, node.lineno, form))
        elif isinstance(node, ast.Import):
            out += [(a.name, [], node.lineno, form) for a in node.names if a.name.split(".")[0] == "bullet_salt"]
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and _is_module(node.value) \
                and "." in node.value:
            out.append((node.value, [], node.lineno, "name"))
        elif (isinstance(node, ast.Call) and ast.unparse(node.func).endswith("import_module") and node.args
              and isinstance(node.args[0], ast.Constant) and not _is_module(str(node.args[0].value))):
            out.append((str(node.args[0].value), [], node.lineno, "name"))   # a module that does not exist
    return out


def _imports(path: Path) -> list[tuple[str, list[str], int]]:
    """(absolute target module, imported names, line) of every internal import, every form."""
    return [(t, names, line) for t, names, line, _ in _edges(path)]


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
                if (mine == "backends" and sub in ENGINES and sub != my_pkg and me != REGISTRY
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
            "bullet_salt.stream, bullet_salt.periods; "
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
SPLIT = ("backends/bullet", "backends/mujoco", "backends/stepping", "studies/sweep", "studies/cases",
         "nonlinear_flight")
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


#: the report's modules bottom-up: each imports only those before it (the providers are loaded
#: by name from ``providers``; they take the HTML pieces from ``markup``)
REPORT_ORDER = ("paper", "plan", "styles", "markup", "assumptions_section", "bed_section", "conveyor_section",
                "rotation_section", "shapes_section", "providers", "tasks", "record", "verdict", "compare", "figures", "summary",
                "sections", "study")
#: the studies bottom-up (a subpackage is one entry): each imports only the studies before it
STUDIES_ORDER = ("plans", "plots", "fidelity", "cases", "rotation", "assumptions", "bench", "sweep", "beds",
                 "conveyor", "calibrate", "grain_checks", "shapes")
#: the hard cases' modules bottom-up
CASES_ORDER = ("records", "start", "exact", "probes", "checks", "loader", "run", "verdict")
#: the calibration's modules bottom-up
CALIBRATE_ORDER = ("parameters", "targets", "surface", "settings", "camera", "noise", "samples", "fitter",
                   "outputs", "pipeline")
#: the nonlinear flight's modules bottom-up (the method, the searches' statuses, the parameter
#: vector F, the integrator, the gap search, riding the plate, the flight law)
NONLINEAR_FLIGHT_ORDER = ("dop853", "status", "parameters", "integrator", "gap", "riding", "law")
#: the one module of cli/ that the subcommand modules import (cli/__init__ loads them by name)
CLI_SHARED = "common"


def _within(folder: str, order: tuple[str, ...], depth: int = 1) -> list[str]:
    """Violations of ``order`` among the modules of ``folder`` (``depth``: the dotted parts
    below the folder that name one entry: 1 = a module or a whole subpackage)."""
    root = "bullet_salt." + folder.replace("/", ".")
    bad = []
    for path in sorted((PACKAGE / folder).rglob("*.py")):
        me = _module_of(path)
        if me == root:
            continue
        mine = me[len(root) + 1:].split(".")[0]
        assert mine in order, f"{path.relative_to(PACKAGE)}: add {mine!r} to its order and docs/architecture.md"
        below = order[:order.index(mine)]
        for target, _, line in _imports(path):
            if not target.startswith(root + "."):
                continue
            part = target[len(root) + 1:].split(".")[0]
            if part != mine and part not in below:
                bad.append(f"{me}:{line} imports {target} (only {', '.join(below) or 'nothing'} of "
                           f"{folder}/ may be)")
    return bad


def test_the_report_studies_and_cli_modules_import_only_downwards():
    bad = _within("report", REPORT_ORDER) + _within("studies", STUDIES_ORDER)
    bad += _within("studies/calibrate", CALIBRATE_ORDER) + _within("studies/cases", CASES_ORDER)
    for path in sorted((PACKAGE / "cli").glob("*.py")):
        me = _module_of(path)
        for target, _, line in _imports(path):
            if target.startswith("bullet_salt.cli") and target != me and path.stem != "__init__" \
                    and target != f"bullet_salt.cli.{CLI_SHARED}":
                bad.append(f"{me}:{line} imports {target} (a subcommand module imports only cli.{CLI_SHARED})")
    assert not bad, "\n".join(bad)


def test_the_nonlinear_flight_modules_import_only_downwards():
    bad = _within("nonlinear_flight", NONLINEAR_FLIGHT_ORDER)
    assert not bad, "\n".join(bad)


def test_no_import_circle_of_any_form():
    """No circle among the modules, counting every edge (top-level, lazy, TYPE_CHECKING, by
    name); a package's ``__init__`` is the package (importing a.b runs a's ``__init__`` first,
    which is not an edge here: re-exporting a package's modules is no circle)."""
    graph = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        me = _module_of(path)
        graph.setdefault(me, set()).update(t for t, _, _, _ in _edges(path) if t != me)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    circles = []

    def visit(v: str) -> None:                  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not circles, "\n".join(" <-> ".join(c) for c in circles)


def _reason(lines: list[str], node: ast.stmt) -> bool:
    """An import says why it is not at the top: a comment on its line, or on the line above it
    (past the other imports of its group)."""
    if "#" in lines[node.lineno - 1] or "#" in lines[node.end_lineno - 1]:
        return True
    i = node.lineno - 2
    while i >= 0 and lines[i].strip().startswith(("import ", "from ")):
        i -= 1
    return i >= 0 and lines[i].strip().startswith("#")


def test_imports_sit_at_the_top_and_the_lazy_ones_say_why():
    """Every import is at module level before the first function or class, except those that
    say why not on their line or the line above: optional extras, slow third-party modules
    and numba-compiled ones kept off the start-up path (docs/architecture.md, Imports)."""
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        lines = path.read_text().splitlines()
        tree = _tree(path)
        defs = [n.lineno for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))]
        first_def = min(defs) if defs else math.inf
        lazy = _in_function(tree)
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)) or _reason(lines, node):
                continue
            if id(node) in lazy:
                bad.append(f"{path.relative_to(PACKAGE)}:{node.lineno} imports inside a function "
                           f"without a reason: {ast.unparse(node)}")
            elif node.lineno > first_def:
                bad.append(f"{path.relative_to(PACKAGE)}:{node.lineno} imports below the first "
                           f"definition without a reason: {ast.unparse(node)}")
    assert not bad, "\n".join(bad)


def _rules_text() -> str:
    """The rules of this file as docs/architecture.md states them (between the layout markers)."""
    out = ["layer rules (a module may import its own part and these parts):"]
    out += [f"  {part}: {' '.join(sorted(ALLOWED[part])) or '-'}" for part in sorted(ALLOWED)]
    out += [f"engines: {' '.join(sorted(ENGINES))}",
            f"shared by the engines: {' '.join(sorted(SHARED_BACKEND))}",
            f"the one engine part other engines may import: {' '.join(sorted(ENGINE_SHARED_PARTS))}",
            f"engine-free backend modules a study may import: {' '.join(sorted(PURE_BACKEND_MODULES))}",
            *(f"engine modules {study} may import: {' '.join(sorted(mods))}" for study, mods in sorted(ENGINE_MODULES.items())),
            f"names every engine: {REGISTRY}",
            f"report/ bottom-up: {' '.join(REPORT_ORDER)}",
            f"studies/ bottom-up: {' '.join(STUDIES_ORDER)}",
            f"studies/sweep/ bottom-up: {' '.join(SWEEP_ORDER)}",
            f"studies/calibrate/ bottom-up: {' '.join(CALIBRATE_ORDER)}",
            f"studies/cases/ bottom-up: {' '.join(CASES_ORDER)}",
            f"nonlinear_flight/ bottom-up: {' '.join(NONLINEAR_FLIGHT_ORDER)}",
            f"cli/ subcommand modules import: cli.{CLI_SHARED}"]
    return "\n".join(out)


def test_the_architecture_doc_states_exactly_these_rules():
    """docs/architecture.md's rules block is this file's rules, word for word (regenerate it
    with ``python -c "import tests.test_layout as t; print(t._rules_text())"`` after a change)."""
    doc = (PACKAGE.parent / "docs" / "architecture.md").read_text()
    begin, end = "<!-- layout rules: tests/test_layout.py -->\n```\n", "\n```\n<!-- end of layout rules -->"
    assert begin in doc and end in doc, "docs/architecture.md has no layout rules block"
    assert doc[doc.index(begin) + len(begin):doc.index(end)] == _rules_text()
