"""The conveyor chart as a section of the validation report (a provider of
:data:`bullet_salt.report.sections.SECTION_PROVIDERS`): :mod:`bullet_salt.studies.conveyor`
run, its files written next to the report, its tables as HTML."""
from __future__ import annotations

import html
import math

from ..studies import conveyor as C
from .markup import StudyRun, html_table, size_note, study_section

__all__ = ["report_section"]


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:+.1f} %"


def report_section(scene_path, quick: bool, out_dir, size: str | None = None):
    """For ``bullet-salt validate`` (a section provider): the conveyor chart's study, its files
    written into ``out_dir`` (:func:`.markup.study_section`: below the full size it runs the
    study's quick plan, the full one being an hour's work)."""
    return study_section(C, "The classical conveyor design rule against real particles", _html, scene_path, quick,
                         out_dir, size)


def _html(run: StudyRun) -> tuple[str, dict]:
    """The section's HTML and its summary.json data (the summary's plan, holds, attribution
    and engines)."""
    size, _, result, paths = run
    pl = result["plan"]
    holds = [[p, ", ".join(f"{g:g}" for g in h["holds_at"]) or "nowhere on the grid",
              f"{_pct(h['over'])} (Γ = {h['over_gamma']:g})", f"{_pct(h['under'])} (Γ = {h['under_gamma']:g})"]
             for p, h in result["holds"].items()]
    att = [[p, f"{r['gamma']:g}", f"{r['real']:.3f}", f"{r['theory']:.3f}", f"{r['delta e=0']:+.3f}",
            f"{r['delta no slip']:+.3f}", f"{r['delta no drag']:+.3f}", f"{r['interaction']:+.3f}"]
           for p, rows in result["attribution"].items() for r in rows]
    df = result["table"]
    eng = [[r.particle + (f" ({r.label})" if r.label else ""), r.backend, f"{r.gamma:g}", f"{r.dt:g}",
            "refused: " + r.refused if r.refused else f"{_pct(r.vs_reference)} ± {100 * r.vs_reference_sem:.2f}",
            _pct(r.vs_theory)] for r in df[df.backend != "reference"].itertuples()]
    frag = (size_note(size, "bullet-salt conveyor", f"{len(pl['gammas'])} throw numbers, particles "
                                                     f"{', '.join(pl['particles'])}") +
            f"<p>The classical conveyor theory (perfectly inelastic, non-slipping, drag-free mass point; "
            f"docs/conveyor_theory.md) against the paper's particles and the engines on a trough with "
            f"β = {pl['beta_deg']:g}°, f = {pl['frequency']:g} Hz; {result['n_tasks']} sweep tasks "
            f"(store = statistics). The rule holds where |v/v_theory − 1| ≤ {C.HOLDS:.0%} "
            f"(docs/conveyor.md).</p>"
            f"{html_table(['particle', 'holds at Γ', 'theory/real − 1, largest', 'smallest'], holds)}"
            f"<h4>What carries the difference (v/(Aω cos β); Δ: one idealisation alone − real)</h4>"
            f"{html_table(['particle', 'Γ', 'real', 'theory', 'Δ e = 0', 'Δ no slip', 'Δ no drag', 'interaction'], att)}"
            f"<h4>Engines at the step used</h4>"
            f"{html_table(['scene', 'backend', 'Γ', 'dt [s]', 'vs reference', 'vs theory'], eng)}"
            f"<img src='{html.escape(paths['chart'].name)}' alt='conveyor chart'>"
            f"<img src='{html.escape(paths['attribution'].name)}' alt='what carries the difference'>")
    s = C.summary(result)
    return frag, {k: s[k] for k in ("plan", "n_tasks", "holds_tolerance", "holds", "attribution", "engines")}
