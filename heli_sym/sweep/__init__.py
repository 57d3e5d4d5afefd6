"""Parameter and initial-condition sweeps of the closed loop on dask.distributed (issue 5).

``heli-sym sweep SWEEP.toml --out DIR`` expands a sweep file (a grid or a seeded Monte Carlo
over any configuration fields, see docs/sweep.md) into runs, each an effective, validated
configuration keyed by its hash, and runs the ones not done yet on a dask cluster: a
LocalCluster of worker processes by default, an existing cluster with ``--scheduler``.

Results are never lost: every finished run is written at once, atomically, to
``DIR/runs/<key>.json`` (the key is the configuration hash); a rerun skips the runs that
have a file, so a sweep killed at any moment loses at most the runs in flight. A run that
diverges or raises is a recorded result with its status and reason; a worker that dies is
restarted by its nanny and the run retried. ``DIR/index.csv`` (one row per run: inputs,
status, metrics) is rebuilt from the run files; ``DIR/report.md`` (heli_sym.reports.sweep)
summarizes them with plots.

The generated C library does not depend on the configuration: it is built (or found in the
cache) once by the parent before the workers start, and each worker process loads it once
and reuses it for all its runs.

The modules, in the order of the data flow: ``spec`` (the sweep file), ``expand`` (grid and
Monte Carlo assignments), ``planning`` (the runs with their Config and key), ``task`` (one
run on a worker), ``store`` (run files, sweep.json, index.csv), ``cluster`` (LocalCluster or
``--scheduler``), ``execution`` (submission, collection, interrupts).
"""

from .cluster import check_scheduler_address, connect, default_workers
from .execution import Outcome, SweepError, execute
from .expand import assignments
from .planning import PlannedRun, describe_inputs, plan, run_key
from .spec import Param, Sweep, Target, load_sweep
from .store import converged, index_rows, read_run, run_path, write_index, write_run
from .task import run_task

__all__ = ["load_sweep", "Sweep", "Param", "Target", "assignments", "plan", "PlannedRun", "run_key",
           "describe_inputs", "run_task", "read_run", "write_run", "run_path", "converged", "index_rows",
           "write_index", "execute", "Outcome", "SweepError", "connect", "check_scheduler_address",
           "default_workers"]
