"""The rotation study as a section of the validation report (a provider of
:data:`bullet_salt.report.sections.SECTION_PROVIDERS`): :mod:`bullet_salt.studies.rotation`
run, its files written next to the report, its tables as HTML."""
from __future__ import annotations

import html
from pathlib import Path

from ..studies import rotation as R
from .sections import Section


def report_section(scene_path, quick: bool, out_dir):
    """For ``bullet-salt validate`` (a section provider): run the study, write its files into
    ``out_dir`` and return the :class:`bullet_salt.report.sections.Section`."""
    out_dir = Path(out_dir)
    result = R.study(scene_path, quick)
    paths = R.write_outputs(result, out_dir)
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
    notes = "".join(f"<p class='bad'>Note: {esc(n)}</p>" for n in result.get("notes", []))
    frag = (f"<p>Exact reference, rotating solid sphere (I = 0.4 m r²) vs mass point; the same in "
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
    return Section(id="", title="Rotation vs the mass-point assumption", html=frag, summary=R.summary(result))
