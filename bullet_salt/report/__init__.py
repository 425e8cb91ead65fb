"""The validation report and the paper's figures (``bullet-salt validate`` / ``reproduce``).

One study (:func:`run_study`) per scene file: pilot sizing, every engine (PyBullet by default;
any registered backend) and the exact reference, the single-impact fidelity grid, optional
provider sections; then the comparisons, the figures and the outputs. Modules:

- :mod:`.paper`: what the paper reports and which statistic each number is compared with;
- :mod:`.plan`: the sample plan (:class:`RunPlan`: quick, default, full);
- :mod:`.tasks`: the independent runs as task records, what a worker returns, the pool;
- :mod:`.study`: the study and its record (:class:`Study`);
- :mod:`.compare`: KS distances with the noise floor, the reported numbers;
- :mod:`.figures`: Figures 1-8 (``matplotlib.figure.Figure``, no pyplot);
- :mod:`.summary`: summary.json, versions, the terminal lines;
- :mod:`.sections`: the HTML page, one :class:`Section` shape for built-in and provider sections;
- :mod:`.verdict`: the verdict per particle and engine the report opens with, and the words for
  comparisons without sampling spread.

``reproduce`` writes Figures 1-8 (PNG + SVG) and ``numbers.json``; ``validate`` writes the same
figures, a self-contained ``report.html`` and ``summary.json``. See ``docs/report.md``.
"""
from __future__ import annotations

from .compare import fig7_data, ks_distances, ks_table, reported_numbers
from .figures import FIGURES, build_figures, write_figures
from .paper import FIG7_VS, PAPER, QUANTITIES, REPORTED, Reported
from .plan import DEFAULT_ENGINES, PLANS, FidelityGrid, RunPlan, default_engines
from .sections import SECTIONS, Section, build_html, inline_images, section_providers
from .study import Study, load_particles, run_study
from .summary import headline_lines, summary, versions
from .tasks import Analysis, analyze_table, events_per_sample, truncate_to_bounces
from .verdict import verdict_lines, verdicts

__all__ = ["Analysis", "DEFAULT_ENGINES", "FIG7_VS", "FIGURES", "FidelityGrid", "PAPER", "PLANS", "QUANTITIES", "REPORTED",
           "Reported", "RunPlan", "SECTIONS", "Section", "Study", "analyze_table", "build_figures", "default_engines",
           "build_html", "events_per_sample", "fig7_data", "headline_lines", "inline_images", "ks_distances",
           "ks_table", "load_particles", "reported_numbers", "run_study", "section_providers", "summary",
           "truncate_to_bounces", "verdict_lines", "verdicts", "versions", "write_figures"]
