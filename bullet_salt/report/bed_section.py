"""The bed study as a section of the validation report (a provider of
:data:`bullet_salt.report.sections.SECTION_PROVIDERS`): :mod:`bullet_salt.studies.beds` run,
its files written next to the report, the chart's numbers as HTML."""
from __future__ import annotations

import html

from ..studies import beds as B
from .markup import StudyRun, notes_html, size_note, study_section

__all__ = ["report_section"]


def report_section(scene_path, quick: bool, out_dir, size: str | None = None):
    """For ``bullet-salt validate`` (a section provider): the bed study, its files written into
    ``out_dir`` (:func:`.markup.study_section`). The default report runs the study's ``--quick``
    plan (its full plan is an hour's work; ``--full`` runs it)."""
    return study_section(B, "Beds of many grains", _html, scene_path, quick, out_dir, size)


def _html(run: StudyRun) -> tuple[str, dict]:
    """The section's HTML and its summary.json data."""
    size, _, result, paths = run
    s = B.summary(result)
    esc = html.escape
    pl = result["plan"]
    parts = [size_note(size, "bullet-salt bed", f"{len(pl['coverages'])} coverages, {pl['t_sim']:g} periods, "
                                                f"settings {', '.join(pl['cases'])}")]
    parts += [f"<p>Beds of grains on a strip ({result['plan']['length_d']:g} D × {result['plan']['width_d']:g} D, "
             f"periodic in x, side walls) in {esc(', '.join(B.ENGINES[e] for e in result['engines']))}: the "
             f"conveying velocity against coverage, with the single particle (exact reference) and the "
             f"classical perfectly inelastic mass point (docs/beds.md).</p>"]
    for case, c in s["cases"].items():
        x = c["crossovers"]
        rows = "".join(f"<tr><td>{esc(p['engine'])}</td><td>{p['coverage']}</td><td>{p['grains']}</td>"
                       f"<td>{p['velocity_mm_s']} ± {p['sem_mm_s']}</td><td>{p['height_mean_d']}</td>"
                       f"<td>{p['height_top_d']}</td></tr>" for p in c["points"])
        cl = "n/a" if c["classical_mm_s"] is None else f"{c['classical_mm_s']:.3f} mm/s"
        parts.append(f"<h4>{esc(B.CASE_LABELS.get(case, case))}</h4><p>single particle "
                     f"{c['reference_mm_s'][0]:.3f} ± {c['reference_mm_s'][1]:.3f} mm/s; inelastic mass point {cl}; "
                     f"departs from the single particle at coverage {x['departs_single']}, within 2 σ of the "
                     f"mass point from {x['reaches_classical']}</p><table><tr><th>engine</th><th>coverage</th>"
                     f"<th>grains</th><th>velocity [mm/s]</th><th>mean height [D]</th><th>top [D]</th></tr>"
                     f"{rows}</table>")
    parts.append(notes_html(s["notes"]))
    parts.append(f"<img src='{paths['chart'].name}' alt='bed chart'>")
    return "".join(parts), s
