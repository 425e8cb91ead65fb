"""The report's HTML pieces: the :class:`Section` record every section has (built-in or from
a provider module), the helpers that sections share (cells, tables, images, notes), and the
frame of a study's section (:func:`study_section`: the study run at the report's plan size, its
files written next to the report)."""
from __future__ import annotations

import base64
import html
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, NamedTuple, Sequence

import numpy as np

from ..params import scene_particles
from .styles import backend_style

__all__ = ["Section", "CSS", "fmt", "label", "html_table", "embed_png", "inline_images", "notes_html",
           "needs_paper_particles", "size_note", "StudyRun", "study_section"]


@dataclass
class Section:
    """One section of the report. ``id``: the HTML anchor (providers' sections get
    ``extra<i>``); ``title``; ``html``: the fragment (local ``<img src>`` files are inlined);
    ``summary``: JSON data for summary.json (providers); ``error``: why a provider failed (the
    section then says so and the report goes on); ``module``: the provider; times [s]."""
    id: str
    title: str
    html: str = ""
    summary: Any = None
    error: str | None = None
    module: str | None = None
    wall_s: float | None = None
    cpu_s: float | None = None

    def record(self) -> dict[str, Any]:
        """The section in summary.json: everything but the HTML, unset fields left out."""
        return {k: v for k, v in self.__dict__.items() if k != "html" and v is not None}


# --- HTML helpers ----------------------------------------------------------------------------

CSS = """body{font-family:sans-serif;max-width:1200px;margin:1em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0;font-size:0.85em}td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}
th{background:#eee}td.l,th.l{text-align:left}.bad{background:#fdd}.ok{background:#dfd}.note{background:#ffd}img{max-width:100%}
nav a{margin-right:1em}pre{background:#f6f6f6;padding:0.5em;font-size:0.8em;overflow-x:auto}"""


def fmt(v: Any, scale: float = 1.0, digits: int = 4) -> str:
    """A table cell: '–' for None/NaN, yes/no for bools, ``digits`` significant digits."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v) * scale:.{digits}g}"


def label(backend: str) -> str:
    """A backend's name in tables: "reference", the engines' display names (PyBullet, ...)."""
    return "reference" if backend == "reference" else backend_style(backend)["label"]


def html_table(header: Sequence[str], rows: Sequence[Sequence[Any]], classes: Sequence[str] | None = None) -> str:
    """A plain HTML table; cells are escaped strings; ``classes`` one CSS class per row (or '')."""
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in header)
    body = []
    for i, r in enumerate(rows):
        cls = f" class='{classes[i]}'" if classes and classes[i] else ""
        body.append(f"<tr{cls}>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>")
    return f"<table><tr>{h}</tr>{''.join(body)}</table>"


def embed_png(path: Path, alt: str) -> str:
    """An ``<img>`` with the PNG inlined as base64."""
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return f"<img alt='{html.escape(alt)}' src='data:image/png;base64,{data}'>"


def inline_images(fragment: str, folder: Path) -> str:
    """Replace ``src`` of ``<img>`` tags that name a local PNG/SVG file in ``folder`` by a data URI,
    so that a provider's section stays self-contained."""
    def repl(m: re.Match) -> str:
        q, src = m.group(1), m.group(2)
        if src.startswith("data:"):
            return m.group(0)
        path = (folder / src)
        if not path.is_file():
            return m.group(0)
        mime = "image/svg+xml" if path.suffix.lower() == ".svg" else "image/png"
        return f"src={q}data:{mime};base64,{base64.b64encode(path.read_bytes()).decode()}{q}"
    return re.sub(r"src=(['\"])([^'\"]+)\1", repl, fragment)


def notes_html(notes: Iterable[str]) -> str:
    """Each note (an engine left out and why, ...) as a highlighted paragraph ``Note: ...``."""
    return "".join(f"<p class='bad'>Note: {html.escape(n)}</p>" for n in notes)


def needs_paper_particles(scene_path, title: str) -> Section | None:
    """For the sections that compare the paper's particles A, B, C with each other (rotation,
    assumptions): None if the scene has all three, else a section titled ``title`` saying it
    was not run and why."""
    have = set(scene_particles(scene_path))
    missing = [p for p in "ABC" if p not in have]
    if not missing:
        return None
    return Section(id="", title=title,
                   html=f"<p>Not run: this study compares the paper's particles A, B and C with each other, "
                        f"and the scene has no particle {', '.join(missing)}.</p>",
                   summary={"skipped": f"no particle {', '.join(missing)}"})


def size_note(size: str, command: str, sizes: str) -> str:
    """The line a reduced section opens with (empty at the full size): what it ran and where the
    full study is."""
    if size == "full":
        return ""
    what = "reduced" if size == "default" else "quick (too small for conclusions)"
    return (f"<p class='note'>This section is the {what} study: {html.escape(sizes)}. "
            f"<code>bullet-salt validate --full</code> or <code>{html.escape(command)} --out DIR</code> "
            f"runs the full one.</p>")


class StudyRun(NamedTuple):
    """A study run for its section of the report: the plan ``size`` (``studies.plans.SIZES``),
    the ``plan`` run (None: the study chose its own), the study's ``result`` and the ``paths``
    of the files it wrote (its ``write_outputs``)."""
    size: str
    plan: Any
    result: Any
    paths: Any


def study_section(study, title: str, render: Callable[[StudyRun], tuple[str, Any]], scene_path, quick: bool,
                  out_dir, size: str | None = None, *, plans=None, paper_particles: bool = False) -> Section:
    """The section of the validate report titled ``title`` that a study module ``study`` (its
    ``study(scene_path, quick, ...)`` and ``write_outputs(result, folder)``) makes, for a
    section provider's ``report_section``.

    At plan ``size`` (None: quick or full as ``quick`` says) the study runs ``plans.size(size)``
    (a :class:`bullet_salt.studies.plans.QuickFull`), or with ``plans`` None its own quick plan
    unless the size is full (a study whose full plan is an hour's work); its files are written
    into ``out_dir``; ``render(run)`` (a :class:`StudyRun`) gives the section's HTML fragment and
    its summary.json data. ``paper_particles``: a study that compares the paper's particles A, B,
    C with each other returns the section saying it did not run when the scene lacks one
    (:func:`needs_paper_particles`)."""
    if paper_particles:
        skipped = needs_paper_particles(scene_path, title)
        if skipped is not None:
            return skipped
    size = size or ("quick" if quick else "full")
    if plans is None:
        plan, result = None, study.study(scene_path, size != "full")
    else:
        plan = plans.size(size)
        result = study.study(scene_path, size == "quick", plan=plan)
    frag, summary = render(StudyRun(size, plan, result, study.write_outputs(result, Path(out_dir))))
    return Section(id="", title=title, html=frag, summary=summary)
