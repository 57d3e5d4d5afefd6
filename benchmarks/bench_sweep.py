"""Sweep benchmark (issue 5): 1 worker against 2 workers on the same sweep, and the per-run
overhead of the sweep machinery.

    python benchmarks/bench_sweep.py [--sweep studies/sweeps/robustness.toml] [--runs 64] [--t-final 78]
                                     [--workers 1,2] [--repeat 1]

Each worker count runs the whole sweep from scratch (fresh output directory, a LocalCluster of
that many single-threaded processes, the C library of every network specification of the runs
already in the cache) through
``heli_sym.sweep.execute`` and ``heli_sym.reports.sweep.write_report``, end to end: plan,
cluster start, runs, index, report.

Prints, per worker count: wall time, the sum of the runs' own integration wall times
(``run_wall_s`` of every run file), and the overhead of the machinery per run,
``(workers x wall - sum of integration walls) / runs``, as a % of the mean integration wall
of a run (this charges cluster start, idle tails, result writing, index and report to the
machinery); and the same without the fixed costs (start-up, shut-down and report), which is
what grows with the number of runs. Then the speedup wall(1) / wall(2).

Machines are shared: each measurement prints its "core share" (CPU time / wall time of the
worker tasks; 1.00 when every worker had a core to itself), and ``--repeat K`` alternates the
worker counts K times and also reports the round with the least outside load. A speedup
only means something when no other process competes for the cores.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import distributed  # noqa: E402,F401  (its dask.config defaults loaded before the first sweep; see main)

from heli_sym import sweep  # noqa: E402
from heli_sym.codegen import build_library  # noqa: E402
from heli_sym.reports.sweep import write_report  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def measure(sw, workers: int, runs: int | None) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as d:
        t0 = time.perf_counter()
        res = sweep.execute(sw, Path(d), workers=workers, quiet=True, limit=runs)
        res.finish(write_report(Path(d), sw, res.runs, res.docs))
        wall = time.perf_counter() - t0
        docs = list(res.docs.values())
    n = len(docs)
    integ = [x["run_wall_s"] for x in docs if x.get("run_wall_s") is not None]
    task = [x["task_wall_s"] for x in docs if x.get("task_wall_s") is not None]
    cpu = [x["task_cpu_s"] for x in docs if x.get("task_cpu_s") is not None]
    mean_run = statistics.mean(integ)
    total_over = (workers * wall - sum(integ)) / n
    fixed = res.phases.get("plan_s", 0) + res.phases.get("start_s", 0) + res.phases.get("finish_s", 0)
    run_over = (workers * res.phases["runs_s"] - sum(integ)) / n
    return {"workers": workers, "runs": n, "wall_s": wall, "phases": res.phases, "sum_integration_s": sum(integ),
            "mean_run_s": mean_run, "overhead_per_run_s": total_over, "overhead_pct": 100 * total_over / mean_run,
            "run_phase_overhead_s": run_over, "run_phase_overhead_pct": 100 * run_over / mean_run,
            "task_overhead_pct": 100 * (sum(task) - sum(integ)) / sum(integ), "fixed_s": fixed,
            "statuses": res.counts, "core_share": sum(cpu) / sum(task) if cpu else float("nan")}


def report(w: int, m: dict) -> None:
    ph = m["phases"]
    print(f"  {w} worker{'s' * (w != 1)}: wall {m['wall_s']:.1f} s (plan {ph['plan_s']:.1f}, cluster start "
          f"{ph['start_s']:.1f}, runs {ph['runs_s']:.1f}, shut-down+index+report {ph['finish_s']:.1f}); "
          f"sum of run integration walls {m['sum_integration_s']:.1f} s, mean run {m['mean_run_s']:.2f} s; "
          f"core share {m['core_share']:.2f}; statuses {m['statuses']}")
    print(f"     machinery overhead per run: {m['overhead_per_run_s']:.3f} s = {m['overhead_pct']:.1f} % of a run "
          f"(all of it); {m['run_phase_overhead_s']:.3f} s = {m['run_phase_overhead_pct']:.1f} % "
          f"without the fixed start-up/report {m['fixed_s']:.1f} s; "
          f"inside the worker tasks {m['task_overhead_pct']:.1f} %", flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sweep", default=str(ROOT / "studies" / "sweeps" / "robustness.toml"), help="sweep file")
    ap.add_argument("--runs", type=int, help="only the first N runs of the sweep (default all)")
    ap.add_argument("--t-final", type=float, help="end time of every run (default the sweep file's)")
    ap.add_argument("--workers", default="1,2", help="worker counts to compare (default 1,2)")
    ap.add_argument("--repeat", type=int, default=1, help="alternate the worker counts this many times (default 1)")
    a = ap.parse_args(argv)
    # distributed is imported above, not first inside sweep.execute: cluster.connect's
    # dask.config.set would otherwise, on leaving, drop the "distributed" section its import
    # added meanwhile, and the next LocalCluster of this process fail (KeyError 'comm')
    sw = sweep.load_sweep(a.sweep, t_final=a.t_final)
    planned = sweep.plan(sw)
    planned = planned[:a.runs] if a.runs else planned
    for spec in dict.fromkeys(r.cfg.networks for r in planned):
        build_library(spec)   # each of the runs' network specifications in the cache before anything is timed
    counts = [int(w) for w in a.workers.split(",")]
    n = len(planned)
    print(f"sweep {sw.name}: {n} runs of {sw.t_final:g} s, worker counts {counts}, {os.cpu_count()} cores; "
          f"load average before {os.getloadavg()[0]:.2f}")
    print("core share: CPU time / wall time of the tasks, 1.00 when each worker had a core to itself; "
          "below that the cores were shared with other work and the times are not the machinery's")
    rounds = []
    for rep in range(a.repeat):
        out = {}
        for w in counts:
            out[w] = measure(sw, w, a.runs)
            report(w, out[w])
        rounds.append(out)
        if 1 in out and 2 in out:
            print(f"round {rep + 1}: speedup 2 workers / 1 worker {out[1]['wall_s'] / out[2]['wall_s']:.2f}x "
                  f"(runs phase alone {out[1]['phases']['runs_s'] / out[2]['phases']['runs_s']:.2f}x), "
                  f"core shares {out[1]['core_share']:.2f} / {out[2]['core_share']:.2f}", flush=True)
    pairs = [r for r in rounds if 1 in r and 2 in r]
    if pairs:
        sp = [r[1]["wall_s"] / r[2]["wall_s"] for r in pairs]
        clean = max(pairs, key=lambda r: min(r[1]["core_share"], r[2]["core_share"]))
        print(f"speedup 2 workers / 1 worker: median {statistics.median(sp):.2f}x over {len(sp)} round(s); "
              f"in the round with the least outside load (core shares {clean[1]['core_share']:.2f} / "
              f"{clean[2]['core_share']:.2f}): {clean[1]['wall_s'] / clean[2]['wall_s']:.2f}x")
    print(f"load average after {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
