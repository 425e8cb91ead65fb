"""What the time-stepping engine backends share (PyBullet, MuJoCo): one fixed-step recorder and
the adapter contract an engine implements to use it.

- :mod:`.engine`: the contract, as numbered rules (:class:`Engine`, :class:`BodyState`,
  :class:`ImpactReading`, :class:`WatchPolicy`);
- :mod:`.recorder`: :class:`FixedStepRecorder`, the step loop and the event machine
  (flight -> pending -> contact -> release) written once;
- :mod:`.grid`: the staggered grid: :func:`grid_start`, :func:`entry_states` (staggered
  starts), :func:`gap_root` (the impact time inside a step);
- :mod:`.rows`: the named row columns, :class:`RowBook`, :func:`rows_to_si` (rows -> the data
  of :func:`bullet_salt.events.build_table`, SI, with each row's ``height`` from the exact
  flight);
- :mod:`.bound`: :func:`impact_error_bound`, the first-order rebound error of a contact solved
  once per step (the stated tolerance of both engines, the base of PyBullet's refusal rule);
- :mod:`.bed`: a bed of grains (rule 9): packing, settling, the periodic seam and the bed's
  state (:class:`BedSampler`), :func:`run_bed`;
- :mod:`.scatter`: :class:`RestitutionScatter`; :mod:`.units`: :class:`Units`;
  :mod:`.options`: the option checks both backends declare.

Nothing here holds an engine handle; everything is in an engine's internal units unless it
says SI.
"""
from __future__ import annotations

from .bed import (STATE_COLUMNS, BedSampler, drive_start_step, overlap_tolerance, pack_grains, run_bed,
                  sample_every, settle, settle_steps, twin_margin, twin_pool)
from .bound import impact_error_bound
from .engine import BodyState, Engine, ImpactReading, WatchPolicy
from .grid import entry_states, gap_root, grid_start
from .options import check_max_steps, settings_check
from .recorder import (CONTACT_MODE, END_NAMES, FLIGHT, PENDING, FixedStepRecorder, monitor_counts,
                       wrap_angle)
from .rows import (IMPACT, RELEASE, ROW_FIELDS, RowBook, impact_row, release_row, rotation_attrs, rows_to_si,
                   stepping_table)
from .scatter import RestitutionScatter
from .units import Units

__all__ = ["STATE_COLUMNS", "BedSampler", "drive_start_step", "overlap_tolerance", "pack_grains",
           "run_bed", "sample_every", "settle", "settle_steps", "twin_margin", "twin_pool", "BodyState", "CONTACT_MODE", "END_NAMES", "Engine", "FLIGHT", "FixedStepRecorder",
           "IMPACT", "ImpactReading", "PENDING", "RELEASE", "ROW_FIELDS", "RestitutionScatter",
           "RowBook", "Units", "WatchPolicy", "check_max_steps", "entry_states", "gap_root",
           "grid_start", "impact_error_bound", "impact_row", "monitor_counts", "release_row",
           "rotation_attrs", "rows_to_si", "settings_check", "stepping_table", "wrap_angle"]
