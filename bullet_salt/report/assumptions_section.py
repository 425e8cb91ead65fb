"""The assumptions study as a section of the validation report (a provider of
:data:`bullet_salt.report.sections.SECTION_PROVIDERS`): :mod:`bullet_salt.studies.assumptions`
run, its files written next to the report, its tables as HTML."""
from __future__ import annotations

import html
import math
from dataclasses import replace

from ..studies import assumptions as A
from ..studies.plans import QuickFull
from .markup import StudyRun, html_table, size_note, study_section

__all__ = ["PLANS", "report_cost", "report_section"]

#: the study at the report's plan sizes: ``full`` and ``quick`` are ``bullet-salt assumptions``'
#: own; ``default`` (validate without --full) runs half the reference particles and events,
#: PyBullet on 4 particles x 2 s per law (1/16 of the full runs, most of the study's cost) and a
#: 7 x 5 map of inclination x phase_x with 4 particles x 500 events per cell
PLANS = QuickFull(full=A.PLANS.full, quick=A.PLANS.quick,
                  default=replace(A.PLANS.full, n_particles=12, n_events=1000, bullet_particles=4,
                                  bullet_t_sim=2.0, inclination_deg=(-2.0, 0.0, 1.0, 2.0, 3.0, 4.0, 8.0),
                                  phase_x=tuple(round(k * math.pi / 4, 12) for k in (-2, -1, 0, 1, 2)),
                                  map_particles=4, map_events=500))


def report_cost(size: str) -> float:
    """The section's estimated CPU cost at plan ``size`` in bare PyBullet steps (the study's
    ``stage_costs``; for the progress line)."""
    return sum(A.stage_costs(PLANS.size(size)).values())


def report_section(scene_path, quick: bool, out_dir, size: str | None = None):
    """For ``bullet-salt validate`` (a section provider): the study at plan ``size`` of
    :data:`PLANS`, its files written into ``out_dir`` (:func:`.markup.study_section`; a scene
    without particles A, B, C: a section saying it did not run)."""
    return study_section(A, "Drag beyond Stokes, inclined troughs, elliptical drives", _html, scene_path, quick,
                         out_dir, size, plans=PLANS, paper_particles=True)


def _html(run: StudyRun) -> tuple[str, dict]:
    """The section's HTML and its summary.json data."""
    size, plan, result, paths = run
    head = ["particle", "quantity", "Stokes", "Schiller-Naumann", "SN / Stokes", "z", "matters"]
    agree = [[a["particle"], f"{a['reference_ratio']['ratio']:.3f} ± {a['reference_ratio']['sem']:.3f}",
              f"{a['bullet_ratio']['ratio']:.3f} ± {a['bullet_ratio']['sem']:.3f}", f"{a['z']:+.1f}"]
             for a in result["agreement"]]
    m = result["map"]
    pl = result["plan"]
    map_head = ["α \\ φ_x", *map(A.phase_label, m["phase_x"])]
    frag = (size_note(size, "bullet-salt assumptions", f"reference {plan.n_particles} particles × {plan.n_events} "
                      f"events per law, PyBullet {plan.bullet_particles} × {plan.bullet_t_sim:g} s, map "
                      f"{len(plan.inclination_deg)} × {len(plan.phase_x)} cells (full: {A.PLANS.full.n_particles} × "
                      f"{A.PLANS.full.n_events}, {A.PLANS.full.bullet_particles} × {A.PLANS.full.bullet_t_sim:g} s, "
                      f"{len(A.PLANS.full.inclination_deg)} × {len(A.PLANS.full.phase_x)})")
            + f"<p>Drag beyond Stokes (Schiller-Naumann, F = 3πηDv (1 + 0.15 Re^0.687)), inclined troughs and "
            f"elliptical drives against the paper's model; reference {pl['n_particles']} particles × "
            f"{pl['n_events']} events per law, PyBullet {pl['bullet_particles']} × {pl['bullet_t_sim']:g} s "
            f"(docs/assumptions.md). z = (Schiller-Naumann − Stokes)/s.e.</p>"
            f"<h4>Drag law, exact reference</h4>{html_table(head, A.effect_rows(result['effects']))}"
            f"<h4>Drag law, PyBullet</h4>{html_table(head, A.effect_rows(result['bullet_effects']))}"
            f"<h4>Transport ratio Schiller-Naumann / Stokes in both backends</h4>"
            f"{html_table(['particle', 'reference', 'PyBullet', 'difference / s.e.'], agree)}"
            f"<h4>Reynolds numbers</h4>"
            f"{html_table(['particle', 'backend', 'drag law', 'largest Re', 'median Re at impact', 'periodic particles'], A.reynolds_rows(result))}"
            f"<h4>Transport velocity [mm/s] over inclination × φ_x (particle A, Stokes, reference)</h4>"
            f"{html_table(map_head, A.map_rows(m))}"
            f"<img src='{html.escape(paths['drag'].name)}' alt='drag law'>"
            f"<img src='{html.escape(paths['map'].name)}' alt='inclination and phase map'>")
    return frag, A.summary(result)
