"""The assumptions study as a section of the validation report (a provider of
:data:`bullet_salt.report.sections.SECTION_PROVIDERS`): :mod:`bullet_salt.studies.assumptions`
run, its files written next to the report, its tables as HTML."""
from __future__ import annotations

import html
from pathlib import Path

from ..studies import assumptions as A
from .sections import Section, html_table


def report_section(scene_path, quick: bool, out_dir):
    """For ``bullet-salt validate`` (a section provider): run the study, write its files into
    ``out_dir`` and return the :class:`bullet_salt.report.sections.Section`."""
    out_dir = Path(out_dir)
    result = A.study(scene_path, quick)
    paths = A.write_outputs(result, out_dir)
    head = ["particle", "quantity", "Stokes", "Schiller-Naumann", "SN / Stokes", "z", "matters"]
    agree = [[a["particle"], f"{a['reference_ratio']['ratio']:.3f} ± {a['reference_ratio']['sem']:.3f}",
              f"{a['bullet_ratio']['ratio']:.3f} ± {a['bullet_ratio']['sem']:.3f}", f"{a['z']:+.1f}"]
             for a in result["agreement"]]
    m = result["map"]
    pl = result["plan"]
    map_head = ["α \\ φ_x", *map(A.phase_label, m["phase_x"])]
    frag = (f"<p>Drag beyond Stokes (Schiller-Naumann, F = 3πηDv (1 + 0.15 Re^0.687)), inclined troughs and "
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
    return Section(id="", title="Drag beyond Stokes, inclined troughs, elliptical drives", html=frag,
                   summary=A.summary(result))
