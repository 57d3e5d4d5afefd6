"""Deterministic learning tested as the theory states it, on the wide grid (docs/learning.md).

    python studies/study_dl.py [--quick] [--workers 2] [--periods 20] [--compare-periods 10]
    python studies/study_dl.py --render | --scan-only | --relearn   (from the last run's runs.json)

The same jobs as the paper reproduction's section (heli_sym/reports/learning.py), on more
gains, two adaptation gains and two trajectories: for each variant (the named configurations
``default``, ``sincos`` and ``designed``), a probe run of two periods gives the excitation
spectrum, from which Gamma and sigma are chosen; a learning run of ``--periods`` periods of q1d
gives W_bar (the mean over the last two periods), the output convergence by period and eps*;
then the four controllers (adaptive from zero, learned, feedback only, warm start) run
``--compare-periods`` periods from the same initial state (on the reference, at hover) for
k = 1, 0.1, 0.01, 0.001 and Gamma x 1 and x 0.1 on the paper's trajectory, and Gamma x 1 on the
similar one (q2d x 0.8, q1d's phase + pi/4).

Writes studies/results/dl/{summary.json, README.md, dl_*.png}.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(1, str(Path(__file__).resolve().parent.parent))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

OUT = Path(__file__).resolve().parent / "results" / "dl"
PLAN = {"periods": 20, "average": 2, "compare_periods": 10, "gains": (1.0, 0.1, 0.01, 0.001),
        "gamma_factors": (1.0, 0.1), "trajectories": ("same", "similar"), "variants": ("default", "sincos", "designed"),
        "narrow": ("sincos",),   # sincos (61,243 states): the paper's trajectory at the chosen Gamma only
        "gamma_scan": {"designed": (0.1, 0.01, 0.001), "default": (0.1, 10.0)}}
QUICK = {"periods": 2, "average": 1, "compare_periods": 1, "gains": (1.0, 0.01), "gamma_factors": (1.0,),
         "trajectories": ("same",), "variants": ("designed",), "probe_periods": 1, "adapt_limit": 1.0}


class _Log:
    """The progress of the paper's job runner as one line per finished run (the study's log)."""

    def __init__(self, log):
        self.log, self.n = log, 0

    def update(self, k: int) -> None:
        self.n += k

    def set_postfix_str(self, name: str) -> None:
        self.log(f"{self.n:4d} {name}")


def _run(pool, jobs: list[dict], done: dict, log) -> dict:
    """Run ``jobs`` with the paper's runner (a failed run is recorded, not raised) into ``done``."""
    from heli_sym.reports.paper import _run_all

    done.update(_run_all(jobs, pool, _Log(log)))
    return done


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a smoke run of the pipeline (short, one variant)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--periods", type=int, default=None, help="periods of the learning runs (default 20)")
    ap.add_argument("--compare-periods", type=int, default=None, help="periods of the comparison runs (default 10)")
    ap.add_argument("--scan-only", action="store_true", help="run only the Gamma scan's learning runs and add them "
                    "to the runs.json of the last run, then render")
    ap.add_argument("--relearn", action="store_true", help="rerun every learning run (with the scan) and replace them "
                    "in the runs.json of the last run, keeping its comparison runs (their W_bar is the same: the "
                    "runs are deterministic), then render")
    ap.add_argument("--render", action="store_true", help="no runs: rewrite README.md, summary.json and the figures "
                    "from the runs.json of the last run")
    args = ap.parse_args(argv)
    import multiprocessing as mp

    from heli_sym.codegen import build_library
    from heli_sym.config import load_config
    from heli_sym.io import atomic_write_text
    from heli_sym.reports import learning as R
    from heli_sym.reports.figures import savefig_atomic
    from heli_sym.sim.metrics import finite_or_none

    plan = dict(QUICK if args.quick else PLAN)
    if args.periods:
        plan["periods"] = args.periods
    if args.compare_periods:
        plan["compare_periods"] = args.compare_periods
    out = OUT if not args.quick else OUT.parent / "dl_quick"
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    log = lambda s: print(f"[{time.perf_counter() - t0:7.1f} s] {s}", file=sys.stderr, flush=True)  # noqa: E731
    if args.render or args.scan_only or args.relearn:
        saved = json.loads((out / "runs.json").read_text())
        runs, wall = saved["runs"], saved["wall_s"]
        plan = {**{k: (tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v)
                   for k, v in saved["plan"].items()}, "gamma_scan": plan.get("gamma_scan", {})}
        if args.scan_only or args.relearn:
            jobs = R.scan_jobs(plan) + (R.learn_jobs(plan) if args.relearn else [])
            for v in plan["variants"]:
                build_library(load_config(v).networks)
            with ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn")) as pool:
                _run(pool, sorted(jobs, key=lambda j: j["variant"] != "sincos"), runs, log)
            wall += time.perf_counter() - t0
            keep = {n: {k: v for k, v in r.items() if k != "W_bar"} for n, r in runs.items()}
            atomic_write_text(out / "runs.json", json.dumps(finite_or_none({"runs": keep, "plan": plan, "wall_s": wall})) + "\n")
    else:
        for v in plan["variants"]:
            build_library(load_config(v).networks)
        runs = {}
        with ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn")) as pool:
            _run(pool, R.learn_jobs(plan) + R.scan_jobs(plan), runs, log)
            jobs = R.compare_jobs(plan, runs)
            jobs.sort(key=lambda j: ("adaptive" not in j["name"] and "warm" not in j["name"], j["name"]))
            _run(pool, jobs, runs, log)
        wall = time.perf_counter() - t0
        keep = {n: {k: v for k, v in r.items() if k != "W_bar"} for n, r in runs.items()}
        atomic_write_text(out / "runs.json", json.dumps(finite_or_none({"runs": keep, "plan": plan, "wall_s": wall})) + "\n")
    dl = R.dl_claims(runs, plan)
    dl["wall_s"] = wall
    for name, fig in R.figure_list(runs, dl):
        savefig_atomic(fig, out / name)
    atomic_write_text(out / "summary.json", json.dumps(finite_or_none(dl), indent=2) + "\n")
    fig = lambda alt, png, cap: [f"![{alt}]({png})", "", f"*{cap}*", ""]  # noqa: E731
    head = ["# Deterministic learning, tested as the theory states it (the wide grid)", "",
            f"`python studies/study_dl.py{' --quick' if args.quick else ''}`: {len(runs)} runs in "
            f"{dl['wall_s']:.0f} s on {args.workers} workers. Plan: {json.dumps(dl['plan'])}. The method, the "
            "variants and the choice of Gamma and sigma: docs/learning.md.", ""]
    atomic_write_text(out / "README.md", "\n".join(head + R.section(dl, fig)[1:]) + "\n")
    log(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
