"""Long runs in constant memory (issue "Runs of any length in constant memory").

    python benchmarks/bench_long_run.py [--t-final 3000] [--interrupt-after 30] [--repeats 3]

Prints:
1. `heli-sym simulate --t-final 3000`: the child's peak resident memory (os.wait4) and the
   integration's wall time (summary.json's wall_s); targets <= 400 MB and <= 60 s.
2. `heli-sym simulate --t-final 1e9` interrupted by SIGINT after 30 s: its peak resident memory
   (< 400 MB), how far it got, and that results.h5 reads back (Result.load).
3. The streaming cost on the default 78 s run, in this process: the median of 3 runs' wall time
   streamed to a directory (FileSink) against the median of 3 kept in memory (target <= 5 %).
Machines are shared and noisy: the times are medians where repeated.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from heli_sym import config  # noqa: E402
from heli_sym.sim.results import FileSink, Result  # noqa: E402
from heli_sym.sim.run import make_backend, run  # noqa: E402


def child(args: list[str], interrupt_after: float | None = None) -> tuple[int, float, float]:
    """Run ``heli-sym ARGS`` as a child; return (exit status, peak RSS in MB, wall s)."""
    t0 = time.perf_counter()
    # SIGINT at its default in the child: a shell without job control starts background jobs with it
    # ignored, and Python then installs no handler (the interrupt of the 1e9 s run would go unseen)
    p = subprocess.Popen([sys.executable, "-m", "heli_sym.cli", *args], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    if interrupt_after is not None:
        time.sleep(interrupt_after)
        p.send_signal(signal.SIGINT)
    _pid, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    return p.returncode, usage.ru_maxrss / 1024, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-final", type=float, default=3000.0)
    ap.add_argument("--interrupt-after", type=float, default=30.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cost-only", action="store_true", help="only the streaming cost (3.)")
    a = ap.parse_args()
    make_backend("c")  # build (or take from the cache) once, before anything is timed
    with tempfile.TemporaryDirectory() as tmp:
        if not a.cost_only:
            long_runs(a, Path(tmp))
        streaming_cost(a, Path(tmp))


def long_runs(a, tmp: Path) -> None:
    out = Path(tmp) / "long"
    rc, rss, wall = child(["simulate", "--t-final", repr(a.t_final), "--out", str(out), "--quiet"])
    doc = json.loads((out / "summary.json").read_text())
    size = (out / "results.h5").stat().st_size / 1e6
    print(f"simulate --t-final {a.t_final:g}: exit {rc}, status {doc['status']}, t_reached {doc['t_reached']:g} s, "
          f"{doc['steps']} steps; peak RSS {rss:.0f} MB (target <= 400), integration wall_s {doc['wall_s']:.1f} s "
          f"(target <= 60; process {wall:.1f} s, writing {doc['io_s']:.2f} s), results.h5 {size:.0f} MB")

    out = Path(tmp) / "huge"
    rc, rss, wall = child(["simulate", "--t-final", "1e9", "--out", str(out), "--quiet"], a.interrupt_after)
    doc = json.loads((out / "summary.json").read_text())
    res = Result.load(out)
    print(f"simulate --t-final 1e9, SIGINT after {a.interrupt_after:g} s: exit {rc}, status {doc['status']}, "
          f"t_reached {doc['t_reached']:.1f} s, peak RSS {rss:.0f} MB (target < 400); results.h5 readable: "
          f"{res.t.size} samples to t = {res.t[-1]:.1f} s, {res.w_t.size} weight samples, status {res.status}")



def streaming_cost(a, tmp: Path) -> None:
    cfg = config.load_config()
    be = make_backend("c")
    mem, st, io = [], [], []
    for k in range(a.repeats):
        t0 = time.perf_counter()
        run(cfg, be)
        mem.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        io.append(run(cfg, be, sink=FileSink(Path(tmp) / f"s{k}")).summary["io_s"])
        st.append(time.perf_counter() - t0)
    m, s = statistics.median(mem), statistics.median(st)
    print(f"streaming cost, default {cfg.simulation.t_final:g} s run (median of {a.repeats}): streamed {s:.3f} s, "
          f"in memory {m:.3f} s: {100 * (s / m - 1):+.1f} % (target <= 5 %); the file sink's own time "
          f"{statistics.median(io):.3f} s ({100 * statistics.median(io) / m:.1f} % of the in-memory run)")


if __name__ == "__main__":
    main()
