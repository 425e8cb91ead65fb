"""The validation report as HTML: one :class:`Section` shape for the built-in sections and for
those that provider modules add, and the self-contained page (figures inlined)."""
from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any, Callable, Mapping

from ..io import json_clean
from ..plausibility import CHECKS as PLAUSIBILITY_CHECKS
from ..stats import DEFINITIONS
from ..theory import applicability, down_fraction_theory
from .compare import fig7_data, phase_gap
from .markup import (CSS, Section, embed_png, fmt, html_table, inline_images, label,  # noqa: F401
                     needs_paper_particles, notes_html, size_note)  # (importable here too, as before the split)
from .paper import PAPER
from .providers import SECTION_PROVIDERS, provider_section, section_cost, section_providers  # noqa: F401 (as above)
from .record import Study
from .verdict import spread_note, verdict_html

__all__ = ["SECTIONS", "BUILTIN", "build_html", "page_sections", "plausibility_table",
           "reynolds_notes", "scope_notes", "Section", "inline_images", "SECTION_PROVIDERS",
           "section_providers"]

# --- HTML helpers ----------------------------------------------------------------------------

def _pre(title: str, obj: Any) -> str:
    return f"<h3>{html.escape(title)}</h3><pre>" + html.escape(json.dumps(json_clean(obj), indent=1)) + "</pre>"


def _spread_cell(s: Mapping[str, Any], scale: float) -> str:
    if not s or not s.get("n"):
        return "–"
    return f"{fmt(s['mean'], scale)} ± {fmt(s['std'], scale, 2)} [{fmt(s['q05'], scale, 3)}, {fmt(s['q95'], scale, 3)}]"


# --- the built-in sections (study, summary dict, figure paths) -> HTML -------------------------

def section_scene(study: Study, summ: Mapping[str, Any], figs: Mapping[str, Any]) -> str:
    tables = summ["scene_tables"]
    pl = tables.get("plate", {})
    sc0 = next(iter(study.scenes.values()))
    head = (f"<p>Scene file <code>{html.escape(study.scene_path)}</code>: "
            f"{html.escape(str(tables.get('description', '')))}</p>"
            f"<p>Plate: A_x = {fmt(pl.get('ax'), 1e6)} µm, A_y = {fmt(pl.get('ay'), 1e6)} µm, "
            f"f = {fmt(pl.get('frequency'))} Hz, phase {fmt(pl.get('phase', 0.0))} rad; "
            f"Aω = {sc0.plate.speed_amplitude * 1e3:.4g} mm/s, Γ = {sc0.plate.gamma(sc0.gravity):.4g}. "
            f"Fluid η = {sc0.fluid.viscosity:.3g} Pa s, g = {sc0.gravity:g} m/s², drag {'on' if sc0.drag else 'off'}.</p>")
    rows = []
    for n, sc in study.scenes.items():
        q = sc.particle
        prov = tables["particles"][n].get("provenance", tables["particles"][n].get("calibration", ""))
        rows.append([n, fmt(q.diameter, 1e6), fmt(q.density), fmt(q.restitution), fmt(q.friction),
                     fmt(sc.tau, 1e3), str(prov)])
    res = study.resolution
    definition = study.definition
    what = (f"<p><b>Bounce definition: {html.escape(definition)}</b> (<code>--definition</code>, "
            "docs/conventions.md §6a). "
            + ("A bounce is one visible flight. " if definition == "flight" else
               "A bounce runs from one visible landing (an impact that ends a visible flight) to the next; "
               "chatter, sliding contact and sub-resolution hops in between belong to it: its distance, "
               "duration and mean v_x cover the whole interval, its height is the highest point in between, "
               "its rebound and incident velocities are those of the landing. ")
            + "</p>")
    return (head + html_table(["particle", "D [µm]", "ρ [kg/m³]", "e", "μ", "τ [ms]", "provenance"], rows)
            + what
            + f"<p>Resolution (what counts as visible, <code>stats.Resolution</code>): flight time ≥ "
              f"{res.min_flight_time * 1e3:g} ms and rise ≥ {res.min_rise * 1e6:g} µm. Every statistic "
              f"below is over resolved bounces (impact statistics over impacts ending one).</p>")


def section_reported(study: Study, summ: Mapping[str, Any], figs: Mapping[str, Any]) -> str:
    plan, engines = study.plan, study.engines
    rows, cls = [], []
    for r in study.reported:
        sc = r["scale"]
        zs = [r[f"z_{e}_reference"] for e in engines]
        degenerate = spread_note(study, r["particle"], r["reference"])   # no spread: no z-score
        rows.append([r["particle"], r["figure"], r["statistic"], r["unit"], fmt(r["paper"], sc),
                     _spread_cell(r["reference"], sc), *[_spread_cell(r[e], sc) for e in engines],
                     *[degenerate or fmt(z, 1, 2) for z in zs], fmt(r["paper_in_reference_band"])])
        cls.append("bad" if any(isinstance(z, float) and math.isfinite(z) and abs(z) > 3 for z in zs) else "")
    n_ref = next(iter(study.particles.values()))["reference"].spread["n_samples"]
    names = ", ".join(label(e) for e in engines)
    intro = (f"<p>Each sample is one particle from a random drop after {plan.skip} transient events, "
             f"cut to exactly {plan.target_bounces} resolved bounces (the paper's 200 datasets; the "
             f"unresolved chatter between them depends on the backend). Cells: mean ± "
             f"std over samples [5 %, 95 %]; reference {n_ref} samples, {names} "
             f"{plan.engine_particles} samples per particle. z = (engine − reference)/"
             f"standard error of the difference of the means; rows with |z| > 3 are shaded. Where the "
             f"reference's samples all give the same value (every sample on one periodic orbit) there "
             f"is no sampling spread to measure a difference against, and the cell says so instead of a z. "
             f"'paper in band': the paper's number lies within the reference's 5–95 % range of single samples "
             f"(the paper reports one sample).</p>")
    return intro + html_table(["particle", "figure", "statistic", "unit", "paper", "reference",
                               *[label(e) for e in engines], *[f"z {label(e)}" for e in engines],
                               "paper in band"], rows, cls) + section_definitions(study)


def section_definitions(study: Study) -> str:
    """The paper's numbers against the reference under both bounce definitions (C first: the
    particle whose chatter and sliding make the definitions differ most)."""
    rows_in = study.reported_by_definition
    if not rows_in:
        return ""
    order = sorted({r["particle"] for r in rows_in}, key=lambda n: (n != "C", n))
    rows, cls = [], []
    for n in order:
        for r in (r for r in rows_in if r["particle"] == n):
            sc = r["scale"]
            cells = [r["particle"], r["figure"], r["statistic"], r["unit"], fmt(r["paper"], sc)]
            far = []
            for d in DEFINITIONS:
                degenerate = spread_note(study, n, r[d])       # no spread: no z-score
                cells += [_spread_cell(r[d], sc), degenerate or fmt(r[d]["z_paper"], 1, 2),
                          fmt(r[d]["paper_in_band"])]
                z = r[d]["z_paper"]
                far.append(r[d]["paper_in_band"] is False if degenerate else
                           (isinstance(z, float) and math.isfinite(z) and abs(z) > 3))
            rows.append(cells)
            cls.append("bad" if far and all(far) else "")
    head = ["particle", "figure", "statistic", "unit", "paper"]
    for d in DEFINITIONS:
        head += [f"reference, {d}", f"z ({d})", f"in band ({d})"]
    return ("<h3>The paper's numbers under both bounce definitions (reference backend)</h3>"
            f"<p>This report uses <b>{html.escape(study.definition)}</b>. Here the same reference "
            "runs are also summarised under the other definition, each on samples cut to the same number of its "
            "own bounces. z = (mean − paper)/std of single samples (the paper reports one sample); rows where "
            "both |z| > 3 (or, without sampling spread, both miss the paper's value) are shaded. The impact statistics (|v_py1|, φ, N_down) are the same set of impacts "
            "under both definitions; they differ only through the sample cut.</p>"
            + html_table(head, rows, cls))


def section_distributions(study: Study, summ: Mapping[str, Any], figs: Mapping[str, Any]) -> str:
    parts = []
    for stem, title in (("fig1_trajectories", "Fig. 1"), ("fig2_height", "Fig. 2"), ("fig3_distance", "Fig. 3"),
                        ("fig4_incident_velocity", "Fig. 4"), ("fig6_rebound_velocity", "Fig. 6"),
                        ("fig8_mean_velocity", "Fig. 8")):
        parts.append(f"<h3>{title}</h3>{embed_png(figs[stem]['png'], title)}")
    rows, cls = [], []
    for r in study.ks:
        b = r["backend"]
        lo, hi = r[f"ks_{b}_reference_range"]
        rows.append([r["particle"], label(b), r["quantity"], r[f"n_{b}"], r["n_reference_group"],
                     fmt(r[f"ks_{b}_reference"], 1, 3), f"{fmt(lo, 1, 3)}–{fmt(hi, 1, 3)}",
                     fmt(r["noise_median"], 1, 3), fmt(r["noise_q95"], 1, 3), fmt(r["noise_max"], 1, 3),
                     r["n_noise_pairs"], fmt(r["exceeds_noise"])])
        cls.append("bad" if r["exceeds_noise"] else ("ok" if r["exceeds_noise"] is False else ""))
    n_ex = sum(1 for r in study.ks if r["exceeds_noise"])
    n_tot = sum(1 for r in study.ks if r["exceeds_noise"] is not None)
    ks = (f"<h3>Two-sample Kolmogorov–Smirnov distances</h3><p>Each engine vs the reference: median "
          f"over the {study.plan.ref_groups} reference groups, each shaped like the engine's batch (same "
          f"number of particles and events). Noise floor: KS distance between disjoint pairs of reference "
          f"groups. A row is shaded red when the engine's distance exceeds the 95 % quantile of the noise; "
          f"about 1 row in 20 would do so by chance if the backends agreed. {n_ex} of {n_tot} rows exceed "
          f"the noise.</p>"
          + html_table(["particle", "engine", "quantity", "n engine", "n reference group", "KS engine–ref",
                        "range over groups", "noise median", "noise 95 %", "noise max", "noise pairs",
                        "exceeds noise"], rows, cls))
    return "".join(parts) + ks


def reynolds_notes(study: Study) -> list[str]:
    """One note per particle whose drag law is Stokes while a backend met Re > 1 (the largest
    particle Reynolds number of its tables, ``attrs["reynolds"]``)."""
    notes = []
    for n, p in study.particles.items():
        sc = study.scenes[n]
        if not sc.drag or sc.fluid.nonlinear:
            continue
        met = {b: (p[b].attrs.get("reynolds") or {}).get("max") for b in study.backends}
        top = max((v for v in met.values() if v is not None and math.isfinite(v)), default=math.nan)
        if top > 1.0:
            notes.append(f"Particle {n}: the drag law is Stokes but the particle reaches Re = {top:.3g} "
                         f"(Schiller-Naumann would add {100 * (0.15 * top ** 0.687):.0f} % drag there); "
                         f"see <code>bullet-salt assumptions</code> for what that changes.")
    return notes


def reynolds_html(study: Study) -> str:
    """The largest particle Reynolds number each backend met, per particle, and the notes."""
    rows = []
    for n, p in study.particles.items():
        sc = study.scenes[n]
        for b in study.backends:
            re = p[b].attrs.get("reynolds") or {}
            rows.append([n, label(b), sc.fluid.drag_law if sc.drag else "none", fmt(re.get("max"), 1, 3),
                         fmt(re.get("speed_at_max"), 1e3, 3)])
    notes = "".join(f"<p class='bad'>{t}</p>" for t in reynolds_notes(study))
    return ("<h3>Reynolds numbers (Re = ρ_f |v| D/η, largest over the speeds before and after every "
            "event)</h3>" + html_table(["particle", "backend", "drag law", "largest Re", "at speed [mm/s]"], rows)
            + notes)


def scope_notes(study: Study) -> str:
    """For scenes with the optional departures from the paper's model: which theory results
    no longer hold (:func:`bullet_salt.theory.applicability`)."""
    out = []
    for n, sc in study.scenes.items():
        if sc.ideal:
            continue
        bad = [f"{k}: {v['why']}" for k, v in applicability(sc).items() if not v["holds"]]
        if bad:
            out.append(f"<p class='bad'>Particle {n} ({', '.join(sc.departures())}): "
                       + "; ".join(html.escape(b) for b in bad) + "</p>")
    return "".join(out)


def section_theory(study: Study, summ: Mapping[str, Any], figs: Mapping[str, Any]) -> str:
    gap = [[r["particle"], label(r["backend"]), fmt(r["gap_fraction"], 1, 3), fmt(r["se"], 1, 2), r["n_impacts"],
            "0 (none)" if r["paper"] is not None else "all phases"] for r in phase_gap(study)]
    t2 = []
    for n, p in study.particles.items():
        for b in study.backends:
            r = p[b].table2["resolved"]
            t2.append([n, label(b), fmt(r["speed"], 1e3), fmt(r["reynolds"], 1, 3), fmt(r["drag_force"], 1, 3),
                       fmt(r["gravity_force"], 1, 3), fmt(r["ratio"], 1, 3), fmt(r.get("sn_factor"), 1, 3)])
    t3 = []
    for n, p in study.particles.items():
        sc = study.scenes[n]
        r_med = p["reference"].statistics["resolved"]["incident_vy"]["median"] / (sc.plate.ay * sc.plate.omega)
        th = down_fraction_theory(r_med) if math.isfinite(r_med) and r_med > 0 else math.nan
        t3.append([n, fmt(PAPER["down_fraction"].get(n)),
                   *[fmt(p[b].table3["resolved"]["down_fraction"], 1, 3) for b in study.backends], fmt(th, 1, 3),
                   fmt(PAPER["backward_fraction"].get(n)),
                   *[fmt(p[b].table3["resolved"]["backward_fraction"], 1, 3) for b in study.backends]])
    f7 = []
    for b in (*study.backends, None):
        for n, v in fig7_data(study, b)["particles"].items():
            f7.append([n, label(b) if b else "paper's v_py1", fmt(v["vy1"], 1e3), fmt(v["threshold"], 1e3),
                       fmt(PAPER["fig7_threshold"].get(n), 1e3)])
    names = [label(b) for b in study.backends]
    rho = sorted({sc.fluid.density for sc in study.scenes.values()})
    return (scope_notes(study)
            + f"<h3>Fig. 5</h3>{embed_png(figs['fig5_phase']['png'], 'Fig. 5')}"
            + "<p>Impacts in C's phase gap (the paper: C 'did not collide in the range of 0–3π/4 and "
              "7π/4–2π', φ as in docs/conventions.md §1; A and B 'at all phase angles'). Share of resolved "
              "impacts outside [3π/4, 7π/4], pooled; se from the spread over particle groups.</p>"
            + html_table(["particle", "backend", "share in gap", "se", "impacts", "paper"], gap)
            + f"<h3>Fig. 7</h3>{embed_png(figs['fig7_impulse']['png'], 'Fig. 7')}"
            + html_table(["particle", "v_py1 from", "v_py1 [mm/s]", "threshold [mm/s]", "paper [mm/s]"], f7)
            + f"<h3>Table 2 (at the median |v_py1| of resolved impacts; ρ_air = "
              f"{', '.join(f'{r:g}' for r in rho)} kg/m³)</h3>"
            + html_table(["particle", "backend", "|v_py1| [mm/s]", "Re_p", "F_d [N]", "F_g [N]", "F_d/F_g",
                          "Schiller-Naumann factor at Re_p"], t2)
            + reynolds_html(study)
            + "<h3>Table 3 (pooled over all samples, resolved)</h3>"
            + html_table(["particle", "N_down/N paper", *names, "theory at median r",
                          "N_back/N paper", *names], t3))


def section_fidelity(study: Study, summ: Mapping[str, Any], figs: Mapping[str, Any]) -> str:
    rows = []
    for n, p in study.particles.items():
        for e, f in p.fidelity.items():
            s = f["summary"]
            rows.append([n, label(e), "all", s["n_cases"], fmt(s["median_dvx"], 1, 2), fmt(s["max_dvx"], 1, 2),
                         fmt(s["median_dvy"], 1, 2), fmt(s["max_dvy"], 1, 2), fmt(s["median_dt_impact"], 1, 2),
                         fmt(s["max_dt_impact"], 1, 2)])
            for slip, v in f["by_slip"].items():
                rows.append([n, label(e), slip, v["n"], fmt(v["median_dvx"], 1, 2), fmt(v["max_dvx"], 1, 2),
                             fmt(v["median_dvy"], 1, 2), fmt(v["max_dvy"], 1, 2), "", ""])
    if not rows:
        return "<p>Not run.</p>"
    g = study.plan.fidelity
    opts = "; ".join(f"{label(e)}: {json.dumps(json_clean(study.plan.options(e)))}" for e in study.engines)
    return (f"<p>Each engine's single impacts against the exact impact law (Eqs. 6, 11, 12), options "
            f"{html.escape(opts)}: {g.n_phases} plate phases × normal approach speeds "
            f"{list(g.normal_speeds)} Aω × slips {list(g.slips)} (<code>fidelity.impact_errors</code>). "
            f"Velocity errors in units of Aω; impact time errors in s. docs/bullet.md target: median |Δv_y| ≤ "
            f"0.005 Aω, max ≤ 0.02 Aω.</p>"
            + html_table(["particle", "engine", "slip", "cases", "median |Δv_x|", "max |Δv_x|", "median |Δv_y|",
                          "max |Δv_y|", "median |Δt| [s]", "max |Δt| [s]"], rows))


def section_attractors(study: Study, summ: Mapping[str, Any], figs: Mapping[str, Any]) -> str:
    rows = []
    for n, p in study.particles.items():
        for b in study.backends:
            a = p[b].attractors
            for c in a["clusters"]:
                rows.append([n, label(b), a["n_samples"], c["label"], c["n"], fmt(c["share"], 1, 3),
                             fmt(c["feature_min"], 1e3, 3), fmt(c["feature_max"], 1e3, 3)])
    return ("<p>Samples clustered by the log10 of their mean flight time (<code>stats.attractors</code>, "
            "gap 0.5 decade); more than one cluster means coexisting long-time states. Label −1: samples "
            "without any flight (locked on the plate).</p>"
            + html_table(["particle", "backend", "samples", "cluster", "n", "share", "mean flight time min [ms]",
                          "max [ms]"], rows))


def section_recurrence(study: Study, summ: Mapping[str, Any], figs: Mapping[str, Any]) -> str:
    """Exact recurrences (:func:`bullet_salt.recurrence.recurrence`): the samples of every backend
    and one long reference run per particle kind, with the kick verdict (docs/recurrence.md)."""
    def per(d):
        top = d.get("periods") or []
        period = "; ".join(f"{e} events / {c} cycles ×{n}" for e, c, n in top) or "–"
        return [d.get("n_particles"), d.get("n_periodic"), period, d.get("n_robust"), d.get("n_fragile"),
                d.get("n_untested"), d.get("n_lock_robust"), d.get("n_lock_fragile"),
                d.get("n_release_particles"), d.get("n_release_states")]
    rows, cls = [], []
    for n, p in study.particles.items():
        tables = [("long reference run", p.recurrence_long)]
        tables += [(f"{label(b)} samples", p[b].recurrence) for b in study.backends]
        for name, d in tables:
            if d:
                rows.append([n, name] + per(d))
                cls.append("bad" if d.get("n_fragile") or d.get("n_lock_fragile") else "")
    long_n = (next(iter(study.particles.values())).recurrence_long or {}).get("n_events")
    return ("<p>A particle is <i>periodic</i> when its events end in an exactly repeating sequence (every "
            "column of row i equals row i + p to 1e-9 of its scale, the period seen at least twice). The "
            "reference keeps the phase as cycles + θ, so every release (normal force falling to 0) happens "
            "at a bit-identical phase with the plate's vertical velocity, and the normal motion does not "
            "depend on v_x: a run can repeat one release-to-release segment forever. <i>Robust</i>: re-runs of the "
            "reference with the post-release vertical velocity kicked by 1e-12 and 1e-9 (relative) follow "
            "the same orbit for two periods; <i>fragile</i> (shaded): a kick changes the segment, so the "
            "statistics are those of one segment selected by round-off (a physical scatter of e, "
            "<code>restitution_spread</code>, removes it). <i>Tolerance</i>: the same re-run, unkicked, with "
            "the reference's lock_velocity (where its chatter sequences are summed) × 0.1 and × 10: "
            "<i>robust</i> if the releases and the impacts above the chatter follow the same orbit, so no "
            "numerical tolerance selects it (a kick-fragile orbit is usually tolerance-fragile too: the "
            "changed tolerance moves the run by round-off). Engine periods are detected but not kicked. "
            "'release states': distinct bit-identical (phase, v_y) release states over all particles: "
            "particles released at the same state have identical flights from then on, so they are not "
            f"independent samples. Long run: one particle, {long_n} events after the default transient "
            "(samples are often shorter than one period).</p>"
            + html_table(["particle", "table", "particles", "periodic", "periods (most common)", "robust",
                          "fragile", "not kicked", "tolerance-robust", "tolerance-fragile",
                          "particles with a release", "release states"], rows, cls))


def plausibility_table(study: Study) -> str:
    """Plausibility-monitor counts (``attrs["plausibility"]``, :mod:`bullet_salt.plausibility`)
    per particle and backend."""
    rows, bad = [], False
    for n, p in study.particles.items():
        for b in study.backends:
            c = p[b].attrs.get("plausibility") or {}
            bad |= any(c.get(k) for k in PLAUSIBILITY_CHECKS)
            rows.append([n, label(b)] + [c.get(k, "n/a") for k in PLAUSIBILITY_CHECKS])
    return ("<h3>Plausibility monitor</h3><p>Counts of results the physics cannot produce "
            "(<code>df.attrs['plausibility']</code>, docs/plausibility.md): "
            + ("<b class='bad'>non-zero counts: read these tables with care</b>" if bad else "all zero")
            + ".</p>" + html_table(["particle", "backend", *PLAUSIBILITY_CHECKS], rows))


def section_settings(study: Study, summ: Mapping[str, Any], figs: Mapping[str, Any]) -> str:
    rows = []
    for n, p in study.particles.items():
        for b in study.backends:
            a = p[b].attrs
            rb = a.get("resolved_bounces_per_sample", {})
            rows.append([n, label(b), a.get("seed"), a.get("n_particles"), a.get("n_bounces"), a.get("skip"),
                         fmt(a.get("t_end"), 1, 3), a.get("n_rows"), a.get("n_rows_used"),
                         f"{rb.get('min')}/{rb.get('median')}/{rb.get('max')}", rb.get("short_samples"),
                         json.dumps(a.get("ended_by")),
                         fmt(p[b].wall_simulate_s, 1, 3), fmt(p[b].wall_analyze_s, 1, 3)])
    first = next(iter(study.particles.values()))
    solvers = "".join(_pre(f"{label(b)} settings (df.attrs['solver'])", first[b].attrs["solver"])
                      for b in study.backends)
    return (html_table(["particle", "backend", "seed", "particles", "events each", "skip", "t_end [s]", "rows",
                        "rows used", "resolved bounces/sample min/median/max", "short samples", "ended by",
                        "simulate [s]", "analyse [s]"], rows)
            + plausibility_table(study)
            + _pre("Pilot runs (sample sizing)", summ["pilots"]) + _pre("Sample plan", summ["plan"])
            + solvers + _pre("Versions", summ["versions"]) + _pre("Wall times [s]", summ["wall_times_s"]))


#: the built-in sections: (id, title, renderer)
BUILTIN: tuple[tuple[str, str, Callable[..., str]], ...] = (
    ("scene", "Scene and parameters", section_scene),
    ("reported", "Reported numbers: paper vs reference vs engines", section_reported),
    ("distributions", "Distributions and KS distances", section_distributions),
    ("theory", "Theory: Fig. 5, Fig. 7, Tables 2 and 3", section_theory),
    ("fidelity", "Single-impact fidelity", section_fidelity),
    ("attractors", "Attractors", section_attractors),
    ("recurrence", "Exact recurrences and their robustness", section_recurrence),
    ("settings", "Settings, versions, seeds and wall times", section_settings),
)
#: (id, title) of the built-in sections, in page order
SECTIONS = tuple((sid, title) for sid, title, _ in BUILTIN)


def page_sections(study: Study, summ: Mapping[str, Any], figs: Mapping[str, Any], out_dir: Path) -> list[Section]:
    """Every section of the page: the built-in ones, then the providers' (``extra<i>``, images
    inlined; a failed provider's section says why)."""
    out = [Section(sid, title, render(study, summ, figs)) for sid, title, render in BUILTIN]
    for i, s in enumerate(study.sections):
        body = (f"<p class='bad'>Section failed: {html.escape(s.error)}</p>" if s.error
                else inline_images(s.html, out_dir))
        out.append(Section(f"extra{i}", s.title, body))
    return out


def build_html(study: Study, summ: Mapping[str, Any], figs: Mapping[str, Any], out_dir: Path) -> str:
    """The whole report as one HTML string (figures inlined, no external files)."""
    secs = page_sections(study, summ, figs, out_dir)
    nav = "".join(f"<a href='#{s.id}'>{html.escape(s.title)}</a>" for s in secs)
    content = "".join(f"<section id='{s.id}'><h2>{html.escape(s.title)}</h2>{s.html}</section>" for s in secs)
    mode = {"quick": "quick (small samples: smoke test only)",
            "default": (f"default ({study.plan.engine_particles} samples per engine and particle, reduced optional "
                        f"sections; <code>--full</code> runs the full study)"),
            "full": "full"}.get(study.size, study.size)
    engines = ", ".join(label(e) for e in study.engines)
    notes = notes_html(study.notes)
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>bullet-salt validation report</title>"
            f"<style>{CSS}</style></head><body><h1>bullet-salt validation report</h1>"
            f"<p>Kobayakawa et al., particle saltation on an obliquely oscillating plate: the mass-point model in the "
            f"exact event-driven reference and in {html.escape(engines)}. Mode: {mode}. Total wall time "
            f"{summ['wall_times_s'].get('total_s', float('nan')):.1f} s.</p>{notes}"
            f"<section id='verdict'><h2>Verdict</h2>{verdict_html(study)}</section>"
            f"<nav>{nav}</nav>{content}</body></html>")
