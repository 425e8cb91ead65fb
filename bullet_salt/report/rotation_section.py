"""The rotation study as a section of the validation report (a provider of
:data:`bullet_salt.report.sections.SECTION_PROVIDERS`): :mod:`bullet_salt.studies.rotation`
run, its files written next to the report, its tables as HTML."""
from __future__ import annotations

import html
from dataclasses import replace

from ..studies import rotation as R
from ..studies.plans import QuickFull
from .markup import StudyRun, notes_html, size_note, study_section

__all__ = ["PLANS", "report_cost", "report_section"]

#: the study at the report's plan sizes: ``full`` and ``quick`` are ``bullet-salt rotation``'s
#: own; ``default`` (validate without --full) runs half the reference particles and events, a
#: 3 x 3 map of 4 particles x 500 events, and each engine on 4 particles x 2 s per model (1/16 of
#: the full engine runs, which are nine tenths of the study's cost)
PLANS = QuickFull(full=R.PLANS.full, quick=R.PLANS.quick,
                  default=replace(R.PLANS.full, n_particles=12, n_events=1000, map_particles=4, map_events=500,
                                  e=(0.1, 0.5, 0.9), mu=(0.05, 0.2, 0.8), bullet_particles=4,
                                  bullet_t_sim=2.0))


def report_cost(size: str) -> float:
    """The section's estimated CPU cost at plan ``size`` in bare PyBullet steps (the study's
    ``stage_costs``; for the progress line)."""
    return sum(R.stage_costs(PLANS.size(size), R.available_engines()[0]).values())


def report_section(scene_path, quick: bool, out_dir, size: str | None = None):
    """For ``bullet-salt validate`` (a section provider): the study at plan ``size`` of
    :data:`PLANS` in every engine that runs here, its files written into ``out_dir``
    (:func:`.markup.study_section`; a scene without particles A, B, C: a section saying it did
    not run)."""
    return study_section(R, "Rotation vs the mass-point assumption", _html, scene_path, quick, out_dir, size,
                         plans=PLANS, paper_particles=True)


def _html(run: StudyRun) -> tuple[str, dict]:
    """The section's HTML and its summary.json data."""
    size, plan, result, paths = run
    esc = html.escape
    rows = "".join(f"<tr>{''.join(f'<td>{esc(c)}</td>' for c in r)}</tr>" for r in R.summary_rows(result["particles"]))
    concl = "".join(f"<tr><td>{esc(c['claim'])}</td><td>{c['mass_point']}</td><td>{c['rotating']}</td>"
                    f"<td><b>{c['survives_rotation']}</b></td><td>{esc(c['mass_point_evidence'])}; "
                    f"{esc(c['rotating_evidence'])}</td></tr>" for c in result["conclusions"])
    engines = [result[e] for e in result.get("engines", ["bullet"])]
    names = ", ".join(f"{b['label']} (dt = {b['sizes']['dt']:g} s, {b['sizes']['n_particles']} particles × "
                      f"{b['sizes']['t_sim']:g} s per model)" for b in engines)
    agree = "".join(f"<tr><td>{a['particle']}</td><td>{esc(b['label'])}</td><td>{a['reference_ratio']['ratio']:.3f} ± "
                    f"{a['reference_ratio']['sem']:.3f}</td><td>{a['engine_ratio']['ratio']:.3f} ± "
                    f"{a['engine_ratio']['sem']:.3f}</td><td>{a['z']:+.1f}</td></tr>"
                    for b in engines for a in b["agreement"])
    notes = notes_html(result.get("notes", []))
    frag = (size_note(size, "bullet-salt rotation", f"reference {plan.n_particles} particles × {plan.n_events} events "
                      f"per model, engines {plan.bullet_particles} particles × {plan.bullet_t_sim:g} s per model "
                      f"(full: {R.PLANS.full.n_particles} × {R.PLANS.full.n_events}, {R.PLANS.full.bullet_particles} × "
                      f"{R.PLANS.full.bullet_t_sim:g} s)")
            + f"<p>Exact reference, rotating solid sphere (I = 0.4 m r²) vs mass point; the same in "
            f"{esc(names)}. Its statistics use the <b>flight</b> bounce definition (one visible "
            f"flight per bounce, <code>bullet-salt rotation</code>'s own), whatever this report's "
            f"definition: the study compares two models with each other, not with the paper.</p>{notes}"
            f"<table><tr><th>particle</th><th>quantity</th><th>mass point</th><th>rotating</th></tr>{rows}</table>"
            f"<h4>The paper's conclusions with rotation</h4><table><tr><th>claim</th><th>mass point</th>"
            f"<th>rotating</th><th>survives</th><th>evidence</th></tr>{concl}</table>"
            f"<h4>Transport ratio rotating / mass point in the reference and each engine</h4><table><tr>"
            f"<th>particle</th><th>engine</th><th>reference</th><th>engine</th><th>difference / s.e.</th></tr>"
            f"{agree}</table>"
            f"<img src='{paths['comparison'].name}' alt='rotation comparison'>"
            f"<img src='{paths['map'].name}' alt='rotation map'>"
            f"<img src='{paths['backends'].name}' alt='rotation in every backend'>")
    return frag, R.summary(result)
