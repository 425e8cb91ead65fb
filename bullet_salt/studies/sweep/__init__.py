"""``bullet-salt sweep SWEEP.toml``: parameter maps of the paper statistics (docs/sweep.md).

A sweep file names a base scene, one or more grids of scene parameters (product or zip of
lists/ranges), the backends, seeds and the events per task. Every (scene, backend, options,
seed, n_bounces, n_particles, skip, t_end) is one *task*, identified by a hash of that content;
its event table goes to ``OUT/tasks/<id>.parquet`` (written atomically, with the task and its
summary row in the Parquet metadata), a failure to ``OUT/tasks/<id>.error.json``. Rerunning
the sweep runs only the tasks without a table. Tasks run in this process (``workers=0``), on a
local process pool (spawn context, one PyBullet DIRECT client per worker process, numba warmed
once per worker, tiny tasks sent in chunks) or on an existing Dask cluster (``scheduler``).
:class:`Task` and :class:`TaskResult` records travel to and from the workers. Pool workers
write their task files themselves; Dask
workers (which need not share the folder) send the tables back as Parquet bytes and the main
process writes them. Every file is written to a temporary name and renamed.

One concept per module: :mod:`.spec` (the sweep file: reading, grids, points), :mod:`.tasks`
(task ids and records), :mod:`.summary` (a task's table -> its summary row), :mod:`.worker`
(running one task), :mod:`.executors` (serial, process pool, Dask), :mod:`.store` (task files,
manifest, summary table), :mod:`.maps` (maps, plots, the results), :mod:`.run` (:func:`run_sweep`).
Every public name is importable from here.

Command line (:mod:`bullet_salt.cli.sweep`) exit codes: 0 every task has a table; 1 some task
failed (the others ran); 2 bad input; 130 interrupted (Ctrl-C); 143 terminated (SIGTERM, handled like
Ctrl-C: finished tasks kept, pool workers terminated).
"""
from __future__ import annotations

from .executors import (CHUNK_MAX, CHUNK_TARGET_S, IN_FLIGHT_PER_WORKER, chunk_size, run_dask, run_pool,
                        run_serial, terminate_workers)
from .maps import MAP_QUANTITIES, map_table, plot_map, write_results
from .run import run_sweep
from .spec import (DERIVED_PARAMETERS, PARAMETERS, SCENE_PARAMETERS, STORES, Sweep, apply_point,
                   derived_values, expand, parse_values, read_sweep)
from .store import (error_file, is_done, lock_out_dir, record, remove_temporaries, summary_table, task_file,
                    task_meta, write_manifest)
from .summary import recurrence_row, statistics_columns, summary_from_statistics, summary_row
from .tasks import RESULT_TIMINGS, TASK_FORMAT, Task, TaskResult, make_tasks, task_id
from .worker import run_chunk, run_task, table_bytes, warm_worker

__all__ = ["CHUNK_MAX", "CHUNK_TARGET_S", "DERIVED_PARAMETERS", "IN_FLIGHT_PER_WORKER",
           "MAP_QUANTITIES", "PARAMETERS", "RESULT_TIMINGS", "SCENE_PARAMETERS", "STORES",
           "TASK_FORMAT", "Sweep", "Task", "TaskResult", "apply_point", "chunk_size",
           "derived_values", "error_file", "expand", "is_done", "lock_out_dir", "make_tasks",
           "map_table", "parse_values", "plot_map", "read_sweep", "record", "recurrence_row",
           "remove_temporaries", "run_chunk", "run_dask", "run_pool", "run_serial", "run_sweep",
           "run_task", "statistics_columns", "summary_from_statistics", "summary_row",
           "summary_table", "table_bytes", "task_file", "task_id", "task_meta",
           "terminate_workers", "warm_worker", "write_manifest", "write_results"]
