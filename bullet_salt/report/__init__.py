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
- :mod:`.record`: the study's record (:class:`Study`), read by everything below;
- :mod:`.markup`, :mod:`.styles`: the :class:`Section` record, HTML helpers, backend styles;
- :mod:`.providers`: the optional sections (provider modules loaded by name);
- :mod:`.sections`: the HTML page of built-in and provider sections;
- :mod:`.verdict`: the verdict per particle and engine the report opens with, and the words for
  comparisons without sampling spread.

``reproduce`` writes Figures 1-8 (PNG + SVG) and ``numbers.json``; ``validate`` writes the same
figures, a self-contained ``report.html`` and ``summary.json``. See ``docs/report.md``.

Exported here: what the command line, the docs and the tests call (a study, its plan, its
outputs, the comparisons, the provider hook); the rest stays in its module.
"""
from __future__ import annotations

from .compare import ks_distances, ks_table, reported_numbers
from .figures import FIGURES, build_figures, write_figures
from .markup import Section, inline_images
from .paper import PAPER, QUANTITIES, REPORTED, Reported
from .plan import DEFAULT_ENGINES, PLANS, FidelityGrid, RunPlan, default_engines
from .providers import SECTION_PROVIDERS, section_providers
from .record import Study
from .sections import SECTIONS, build_html
from .study import load_particles, run_study
from .summary import headline_lines, summary
from .tasks import events_per_sample, truncate_to_bounces
from .verdict import verdict_lines, verdicts

__all__ = ["run_study", "load_particles", "Study", "RunPlan", "PLANS", "FidelityGrid", "DEFAULT_ENGINES",
           "default_engines", "build_figures", "write_figures", "FIGURES", "build_html", "SECTIONS", "Section",
           "SECTION_PROVIDERS", "section_providers", "inline_images", "summary", "headline_lines", "verdicts",
           "verdict_lines", "ks_distances", "ks_table", "reported_numbers", "PAPER", "REPORTED", "QUANTITIES",
           "Reported", "events_per_sample", "truncate_to_bounces"]
