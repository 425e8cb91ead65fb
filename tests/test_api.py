"""The public API is deliberate (issue 21): every public module declares ``__all__`` and each
name in it exists; the package exports the scene, the run, the table contract, the paper's
statistics and the errors users catch; ``bullet_salt.report`` exports what the command line,
the docs and the tests call; the public entry points carry numpydoc Parameters / Returns /
Raises sections that name every parameter. Static checks and imports only: no simulation."""
from __future__ import annotations

import ast
import inspect
import re
from pathlib import Path

import pytest

import bullet_salt
from bullet_salt import errors, report, stats

PACKAGE = Path(__file__).resolve().parent.parent / "bullet_salt"
#: modules exempt while another branch restructures them (path prefixes below bullet_salt/;
#: none since the reference subpackage came with its ``__all__``)
PENDING: tuple[str, ...] = ()


def _public_modules() -> list[Path]:
    """Every module of the package except ``__main__`` and private (``_name``) ones."""
    return [p for p in sorted(PACKAGE.rglob("*.py")) if p.name != "__main__.py"
            and not (p.name.startswith("_") and p.name != "__init__.py")
            and not any(str(p.relative_to(PACKAGE)).startswith(x) for x in PENDING)]


def _defined(tree: ast.Module) -> set[str]:
    """Names bound at module level (definitions, assignments, imports; inside top-level
    ``if`` / ``try`` blocks too)."""
    out: set[str] = set()
    todo = list(tree.body)
    while todo:
        n = todo.pop()
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(n.name)
        elif isinstance(n, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
            for t in (n.targets if isinstance(n, ast.Assign) else [n.target]):
                out |= {e.id for e in ast.walk(t) if isinstance(e, ast.Name)}
        elif isinstance(n, (ast.Import, ast.ImportFrom)):
            out |= {(a.asname or a.name).split(".")[0] for a in n.names}
        elif isinstance(n, (ast.If, ast.Try)):
            todo += n.body + n.orelse + getattr(n, "finalbody", []) + \
                [s for h in getattr(n, "handlers", []) for s in h.body]
    return out


def _all_of(tree: ast.Module) -> list[str] | None:
    for n in tree.body:
        if isinstance(n, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in n.targets):
            assert isinstance(n.value, (ast.List, ast.Tuple)), "__all__ must be a literal list"
            return [ast.literal_eval(e) for e in n.value.elts]
    return None


def test_every_public_module_declares_all_and_each_name_exists():
    missing, bad = [], []
    for path in _public_modules():
        tree = ast.parse(path.read_text())
        names = _all_of(tree)
        rel = path.relative_to(PACKAGE)
        if names is None:
            missing.append(str(rel))
            continue
        defined = _defined(tree)
        if path.name == "__init__.py":            # a package's submodules are its names too
            defined |= {p.stem for p in path.parent.glob("*.py")} | {p.name for p in path.parent.iterdir() if p.is_dir()}
        bad += [f"{rel}: {n!r} in __all__ is not defined" for n in names if n not in defined]
        bad += [f"{rel}: {n!r} twice in __all__" for n in set(names) if names.count(n) > 1]
        bad += [f"{rel}: private {n!r} in __all__" for n in names if n.startswith("_")]
    assert not missing, f"no __all__ in: {', '.join(missing)}"
    assert not bad, "\n".join(bad)


def test_the_package_exports_the_errors_and_the_statistics():
    """What the README and docs/python_api.md tell users to call or catch is at the top."""
    assert bullet_salt.InputError is errors.InputError and issubclass(errors.InputError, ValueError)
    assert bullet_salt.RefusedSetting is errors.RefusedSetting
    assert issubclass(errors.RefusedSetting, errors.InputError)
    assert bullet_salt.ImplausibleResult is errors.ImplausibleResult
    assert bullet_salt.bounce_statistics is stats.bounce_statistics
    assert bullet_salt.Resolution is stats.Resolution
    for name in bullet_salt.__all__:
        assert getattr(bullet_salt, name) is not None


#: what users call from bullet_salt.report: the command line (cli/report.py), the docs and the tests
REPORT_API = {"run_study", "load_particles", "Study", "RunPlan", "PLANS", "FidelityGrid", "DEFAULT_ENGINES",
              "default_engines", "build_figures", "write_figures", "FIGURES", "build_html", "SECTIONS",
              "Section", "SECTION_PROVIDERS", "section_providers", "inline_images", "summary", "headline_lines",
              "verdicts", "verdict_lines", "ks_distances", "ks_table", "reported_numbers", "PAPER", "REPORTED",
              "QUANTITIES", "Reported", "events_per_sample", "truncate_to_bounces"}


def test_the_report_exports_what_users_call_and_no_internals():
    assert set(report.__all__) == REPORT_API
    cli = (PACKAGE / "cli" / "report.py").read_text()
    used = set(re.findall(r"\bR\.([A-Za-z_]\w*)", cli)) - {"sections", "summary"}   # submodules
    assert used <= REPORT_API, used - REPORT_API
    for internal in ("Analysis", "analyze_table", "fig7_data", "FIG7_VS", "versions"):
        assert not hasattr(report, internal) or internal not in report.__all__


def test_stats_recurrence_says_where_it_went():
    """The kick test re-runs the reference, so it left the analysis layer: a clear error."""
    with pytest.raises(AttributeError, match=r"bullet_salt\.recurrence\.recurrence"):
        stats.recurrence
    assert "recurrence" not in dir(stats) or not callable(getattr(stats, "recurrence", None))


def _public_functions():
    from bullet_salt import periods, recurrence
    from bullet_salt.backends import base
    from bullet_salt.params import load_scene
    from bullet_salt.simulate import simulate
    from bullet_salt.stream import run_statistics
    return [simulate, run_statistics, load_scene, stats.bounce_statistics,
            recurrence.recurrence, recurrence.recurrence_of_rows, recurrence.kicked_start,
            periods.find_periods, periods.find_periods_of_rows, periods.digest, base.Backend.run]


@pytest.mark.parametrize("fn", _public_functions(), ids=lambda f: f.__qualname__)
def test_public_functions_have_numpydoc_sections_naming_every_parameter(fn):
    doc = inspect.getdoc(fn)
    sections = dict(re.findall(r"^(\w[\w ]*)\n-{3,}\n(.*?)(?=^\w[\w ]*\n-{3,}\n|\Z)", doc, re.S | re.M))
    assert {"Parameters", "Returns"} <= set(sections), f"{fn.__qualname__}: {sorted(sections)}"
    if fn.__name__ not in ("digest", "kicked_start"):   # these raise nothing of their own
        assert "Raises" in sections, fn.__qualname__
    entries = {n.strip().lstrip("*") for line in sections["Parameters"].splitlines()
               if line and not line.startswith(" ") for n in line.split(":")[0].split(",")}
    params = [p for p in inspect.signature(fn).parameters if p != "self"]
    assert set(params) <= entries, f"{fn.__qualname__}: undocumented {set(params) - entries}"


def test_the_backend_contract_is_stated_as_numbered_rules():
    from bullet_salt.backends import Backend
    doc = inspect.getdoc(Backend)
    rules = [int(m) for m in re.findall(r"^(\d+)\. \*\*", doc, re.M)]
    assert rules == list(range(1, len(rules) + 1)) and len(rules) >= 6
    for word in ("Options", "Capabilities", "Inputs", "The table", "Refusals", "Streaming"):
        assert f"**{word}" in doc
