"""The optional sections of the validate report: provider modules, each with
``report_section(scene_path, quick, out_dir[, size])`` returning a :class:`~.markup.Section`
(or ``(title, html_fragment, summary_dict)``), loaded by name; a provider imports the report's
HTML pieces from :mod:`.markup` (never from :mod:`.sections`, which loads the providers)."""
from __future__ import annotations

import importlib
import inspect
import time
from typing import Sequence

from .markup import Section

__all__ = ["SECTION_PROVIDERS", "SECTION_COST", "section_providers", "section_cost", "provider_section"]

#: Modules that may add a section to the validate report: ``report_section(scene_path, quick,
#: out_dir)`` returning a :class:`Section` (or the tuple ``(title, html_fragment,
#: summary_dict)``); skipped when the module or the function is absent.
SECTION_PROVIDERS = ("bullet_salt.report.rotation_section", "bullet_salt.report.assumptions_section",
                     "bullet_salt.report.conveyor_section", "bullet_salt.report.bed_section",
                     "bullet_salt.report.shapes_section")
#: an optional section's cost when its provider states none (``report_cost``), in bare steps
SECTION_COST = 1e7


def _provider(name: str):
    """The provider module ``name`` if it exists and defines ``report_section``, else None (an
    import error inside an existing module still raises)."""
    try:
        mod = importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == name:
            return None
        raise
    return mod if callable(getattr(mod, "report_section", None)) else None


def section_providers(names: Sequence[str] | None = None) -> list[str]:
    """The provider modules (default :data:`SECTION_PROVIDERS`) that exist and define ``report_section``."""
    return [n for n in (SECTION_PROVIDERS if names is None else names) if _provider(n) is not None]


def _takes_size(fn) -> bool:
    try:
        return "size" in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


def section_cost(module: str, size: str | None) -> float:
    """A provider's estimated CPU cost in bare PyBullet steps (its ``report_cost(size)``, for the
    progress line; :data:`SECTION_COST` when it has none)."""
    mod = _provider(module)
    fn = getattr(mod, "report_cost", None) if mod is not None else None
    return float(fn(size or "full")) if callable(fn) else SECTION_COST


def provider_section(module: str, scene_path: str, quick: bool, out_dir: str, size: str | None = None) -> Section:
    """Run one provider's ``report_section`` (with ``size=`` when it takes one: the plan size of
    :data:`bullet_salt.studies.plans.SIZES`); a failure becomes a section that says so."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        fn = _provider(module).report_section
        got = fn(scene_path, quick, out_dir, size=size) if size is not None and _takes_size(fn) else \
            fn(scene_path, quick, out_dir)
        if isinstance(got, Section):
            sec = got
        else:
            title, frag, summ = got
            sec = Section(id="", title=str(title), html=str(frag), summary=summ)
        sec.module, sec.wall_s, sec.cpu_s = module, time.perf_counter() - t0, time.process_time() - c0
        return sec
    except Exception as exc:  # the report shows the failure instead of losing everything else
        return Section(id="", title=f"{module} (failed)", summary={}, module=module,
                       error=f"{type(exc).__name__}: {exc}", wall_s=time.perf_counter() - t0)
