"""Speed and size of the exported controller (heli-sym export controller).

    python benchmarks/bench_ctrl.py [--calls 100000] [--config NAME|FILE]

Writes the adaptive controller and the learned one (constant W_bar: random weights of the
configuration's sizes, only their number matters here) of the configuration, compiles each
standalone program (heli_ctrl_main) with the Makefile's -O3 and with -O3 -march=native, runs
--calls samples and prints the median time of heli_ctrl_step (over 100 batches), its share of a
1 kHz period, and the state's size against the weights' (targets: adaptive <= 10 us, learned
<= 5 us, the adaptive state <= 2x its weights).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from heli_sym import config
from heli_sym.codegen.build import compiler_command
from heli_sym.embedded.controller import write_controller
from heli_sym.knowledge import Knowledge


def run(d: Path, flags: list[str], calls: int) -> tuple[float, int]:
    srcs = [str(d / n) for n in ("heli_ctrl.c", "heli_ctrl_fn.c", "heli_ctrl_main.c")]
    exe = d / ("main" + "_".join(f.strip("-=") for f in flags))
    subprocess.run([*compiler_command(), *flags, "-std=c99", "-o", str(exe), *srcs, "-lm"], check=True, timeout=600)
    out = subprocess.run([str(exe), str(calls)], capture_output=True, text=True, check=True, timeout=600).stdout
    m = re.search(r"median ([\d.]+) us .* state (\d+) bytes", out)
    return float(m.group(1)), int(m.group(2))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=100_000)
    ap.add_argument("--config", default="default")
    a = ap.parse_args()
    cfg = config.load_config(a.config)
    spec = cfg.networks
    weights_bytes = 8 * sum(spec.nodes)
    rng = np.random.default_rng(0)
    learned = cfg.replace({"controller.kind": "learned"})
    kn = Knowledge(rng.normal(size=spec.nodes[0]) * 1e-5, rng.normal(size=spec.nodes[1]) * 1e-5, learned,
                   [(10.0, 78.0), (42.0, 78.0)])
    print(f"{cfg.name}: {spec[0].describe()}; {spec[1].describe()}; weights {weights_bytes / 1024:.0f} KB")
    with tempfile.TemporaryDirectory(prefix="bench-ctrl-") as tmp:
        for name, c, k, target in (("adaptive", cfg, None, 10.0), ("learned", learned, kn, 5.0)):
            d = Path(tmp) / name
            write_controller(c, d, 10000.0, knowledge=k)
            for flags in (["-O3"], ["-O3", "-march=native"]):
                us, size = run(d, flags, a.calls)
                print(f"{name:8s} {' '.join(flags):18s}: heli_ctrl_step median {us:6.2f} us (target <= {target:g}), "
                      f"{us / 10:.1f} % of a 1 kHz period; state {size / 1024:.0f} KB = "
                      f"{size / weights_bytes:.2f}x the weights")
    return 0


if __name__ == "__main__":
    sys.exit(main())
