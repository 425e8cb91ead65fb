"""The grains' effective mass point as a section of the validation report (a provider of
:data:`bullet_salt.report.sections.SECTION_PROVIDERS`): :mod:`bullet_salt.studies.shapes` run
at the report's plan size, its files written next to the report, its table as HTML."""
from __future__ import annotations

import html

from ..studies import shapes as S
from .markup import StudyRun, size_note, study_section

__all__ = ["report_cost", "report_section"]


def report_cost(size: str) -> float:
    """The section's estimated CPU cost at plan ``size`` in bare PyBullet steps
    (:func:`bullet_salt.studies.shapes.stage_cost`; for the progress line)."""
    return S.stage_cost(S.PLANS.size(size))


def report_section(scene_path, quick: bool, out_dir, size: str | None = None):
    """For ``bullet-salt validate`` (a section provider): the study at plan ``size`` of its own
    plans, its files written into ``out_dir`` (:func:`.markup.study_section`)."""
    return study_section(S, "Grains that are not spheres: the effective mass point", _html, scene_path, quick,
                         out_dir, size, plans=S.PLANS)


def _html(run: StudyRun) -> tuple[str, dict]:
    """The section's HTML and its summary.json data (e, μ and χ²/dof per plate and grain)."""
    size, plan, result, paths = run
    esc = html.escape
    head = "".join(f"<th>{esc(c)}</th>" for c in S.COLUMNS)
    rows = "".join(f"<tr>{''.join(f'<td>{esc(c)}</td>' for c in r)}</tr>" for r in S.summary_rows(result))
    p, full = result["plan"], S.PLANS.full
    frag = (size_note(size, "bullet-salt shapes", f"{len(plan.grains)} grains on {len(plan.settings)} plate(s), "
                      f"{plan.n_grains} × {plan.t_sim:g} s each (full: {len(full.grains)} grains on "
                      f"{len(full.settings)} plates, {full.n_grains} × {full.t_sim:g} s)")
            + f"<p>Grains of particle {esc(result['particle'])}'s volume, density, e and μ run in "
            f"{esc(p['backend'])} ({p['n_grains']} grains × {p['t_sim']:g} s per grain and plate); the "
            f"mass point's (e, μ) fitted to what a camera records of them. χ²/dof near 1: a mass point "
            f"describes the grain; far above: none does, and the fitted (e, μ) is then the fit's "
            f"compromise, not a property of the grain (docs/grains.md).</p><table><tr>{head}</tr>{rows}</table>"
            f"<img src='{paths['figure'].name}' alt='effective mass point per grain'>")
    summary = {f"{r['setting']}/{r['grain']}": {k: r[k] for k in ("e", "sigma_e", "mu", "sigma_mu", "chi2_dof")}
               for r in result["rows"]}
    return frag, summary
