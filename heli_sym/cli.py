"""The ``heli-sym`` command line. Exit statuses are documented in docs/exit-status.md:
0 ok, 1 unexpected internal error, 2 bad configuration, input or command line, 3 simulation
diverged, 4 a solver did not converge, 5 C toolchain missing or failed, 6 corrupt or mismatched
file, 7 the integrator's step budget ran out or its step size underflowed, 130 interrupted.
Every user error is one line on stderr, ``heli-sym: error: ...``, argparse's included.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from .version import __version__
from .errors import ConfigError, HeliSymError, raise_for_status
from .io import output_dir, output_file, removing_empty_outputs

_MAIN_HELP = """Symbolic modelling, analysis and C code generation of the 3-DOF VARIO helicopter
under the global RBF neural controller (Jiang, Yang, Dai, Ren)."""


class _ArgumentError(ConfigError):
    """A command line argparse rejects (exit status 2)."""


class _Parser(argparse.ArgumentParser):
    """argparse, but its errors are one line ``heli-sym: error: COMMAND: ...`` (status 2, no
    usage line): raised as :class:`_ArgumentError` for :func:`main` to print."""

    def error(self, message: str):
        cmd = self.prog.removeprefix("heli-sym").strip()
        text = " ".join(message.split())
        raise _ArgumentError(f"{cmd}: {text}" if cmd else text)


def _named() -> tuple[str, ...]:
    """The named configurations (config.NAMED), without importing the configuration module's
    dependencies at start-up."""
    from .configs import names

    return names()


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default="default", metavar="NAME|FILE",
                   help=f"named configuration ({', '.join(_named())}) or a TOML file merged over default")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="override one field, e.g. --set plant.m11=7.2 (repeatable; a bare "
                        "name such as m11=7.2 means plant.m11)")


def _sets(args) -> list[str]:
    return [s if "." in s.split("=", 1)[0] else f"plant.{s}" for s in args.set]


def _load_cfg(args):
    from . import config

    extra = {}
    if getattr(args, "params", None):
        raw = config._load_toml(Path(args.params), what="parameter file")
        extra = {"plant": raw.get("plant", raw)}
        for k, v in raw.items():
            if k != "plant" and isinstance(v, dict):
                raise ConfigError(f"parameter file '{args.params}': unknown table [{k}] (use names or [plant])")
    return config.load_config(args.config, extra, sets=_sets(args))


# --- subcommands --------------------------------------------------------------------------
def cmd_analyze(args) -> int:
    """Derive, check and report (issue 2)."""
    from .api import analyze

    cfg = _load_cfg(args)
    if not math.isfinite(args.dq3_start):
        raise ConfigError(f"--dq3-start: must be a finite rotor speed in rad/s, got {args.dq3_start!r}")
    if args.out:
        output_dir(args.out)
    if args.json:
        output_file(args.json, "--json")
    ana = analyze(cfg, dq3_start=args.dq3_start)
    doc = ana.to_dict()
    if args.out:
        print(f"report: {ana.write_report(args.out)}")
    if args.json:
        ana.write_json(args.json)
        print(f"json: {args.json}")
    eq = doc["equilibrium"]
    print(f"equilibrium q3'* = {eq['dq3']:.6f} rad/s, tau1* = {eq['tau1']:.6g}, residual {eq['residual']:.2g}")
    print(f"zero-dynamics eigenvalue {doc['zero_dynamics']['eigenvalue']:.6f} 1/s "
          f"(nearest transmission zero {doc['zero_dynamics']['nearest_transmission_zero']:.6f})")
    print(f"minimum phase in the rotor speed: {doc['linearization']['minimum_phase']} "
          f"(zero at origin: {doc['linearization']['zero_at_origin']}: q3 cyclic, only weakly minimum phase in [q3, q3'])")
    pr = doc["properties"]
    print(f"Property 1 skew: symbolic {pr['skew_symmetry_symbolic']}, max abs {pr['skew_symmetry_max_abs']:.2g}; "
          f"Property 2: symbolic {pr['m22dot_minus_2d22_symbolic']}, max abs {pr['m22dot_minus_2d22_max_abs']:.2g}")
    print(f"decomposition max abs residual {doc['decomposition']['max_abs_residual']:.2g}")
    return 0


def cmd_config(args) -> int:
    """``heli-sym config`` without an action."""
    raise _ArgumentError("config: choose an action (show, signals)")


def cmd_config_show(args) -> int:
    """Print the effective configuration."""
    cfg = _load_cfg(args)
    if args.json:
        print(json.dumps(cfg.to_dict(), indent=2))
    else:
        print(cfg.to_toml(), end="")
        print(f"# hash {cfg.hash}")
    return 0


def cmd_config_signals(args) -> int:
    """Print the signals a network may take (``network.inputs1``, ``inputs2``): name, meaning, unit."""
    from .model.signals import OUTPUT_SIGNALS, SIGNALS

    rows = [("name", "meaning", "unit")]
    for name, (meaning, unit, _label) in SIGNALS.items():
        rows.append((name, meaning + (" (network 2 only)" if name in OUTPUT_SIGNALS else ""), unit))
    w0, w1 = (max(len(r[j]) for r in rows) for j in (0, 1))
    for name, meaning, unit in rows:
        print(f"{name:<{w0}}  {meaning:<{w1}}  {unit}".rstrip())
    return 0


def _sim_cfg(args):
    sets = list(args.set)
    if getattr(args, "controller", None):
        sets.append(f'controller.kind="{args.controller}"')
    if getattr(args, "t_final", None) is not None:
        sets.append(f"simulation.t_final={args.t_final!r}")
    args.set = sets
    return _load_cfg(args)


def _num(v, spec: str) -> str:
    """A summary number, or n/a where summary.json has null (no t >= 10 s, or not finite)."""
    return "n/a" if v is None else format(v, spec)


def _warn_space(cfg, out, t_final: float) -> None:
    """One warning line if the projected results file of the run exceeds the free space of DIR's
    file system (the run goes on)."""
    import os

    from .config import log_rates

    rate = sum(log_rates(cfg.simulation.log_dt, cfg.simulation.weight_log_dt, sum(cfg.networks.nodes)))
    need = rate * t_final
    try:
        st = os.statvfs(out)
    except OSError:
        return
    free = st.f_bavail * st.f_frsize
    if need > free:
        print(f"heli-sym: warning: the results of {t_final:g} s would take about {need / 1e9:.3g} GB "
              f"({rate / 1e6:.2g} MB per simulated second), more than the {free / 1e9:.3g} GB free in {out}",
              file=sys.stderr)


def cmd_simulate(args) -> int:
    """Run the closed loop, streaming results.h5 + summary.json to DIR (issue 3)."""
    import warnings

    from .api import simulate
    from .knowledge import Knowledge, KnowledgeWarning, mismatch_warning

    cfg = _sim_cfg(args)
    if args.rate is not None:
        from .embedded.controller import check_rate

        if args.backend != "c":
            raise ConfigError("--rate: a sampled-data run is the exported controller in C on the plant in C; "
                              "--backend does not apply")
        check_rate(cfg, _rate(args.rate))   # before any output
    knowledge = None
    if cfg.controller.kind == "learned":
        if not args.knowledge:
            raise ConfigError("--knowledge: required with --controller learned (a file written by heli-sym learn)")
        knowledge = Knowledge.load(args.knowledge, cfg)
        msg = mismatch_warning(knowledge, cfg)
        if msg:
            print(f"heli-sym: warning: {msg}", file=sys.stderr)
    elif args.knowledge:
        raise ConfigError("--knowledge: only used with --controller learned")
    output_dir(args.out)
    _warn_space(cfg, args.out, cfg.simulation.t_final)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KnowledgeWarning)  # printed above, as one line
        res = simulate(cfg, backend=args.backend, knowledge=knowledge, progress=not args.quiet, out=args.out,
                       rate=_rate(args.rate))
    doc = res.summary
    m = doc["metrics"]
    if not args.quiet:
        how = f"sampled at {args.rate} Hz" if args.rate else args.backend
        print(f"{doc['status']}: {doc['steps']} {'samples' if args.rate else 'steps'} in {doc['wall_s']:.2f} s ({how}), "
              f"e1 rms(t>=10) {_num(m['e1']['rms'], '.3g')} m, e2 rms {_num(m['e2']['rms'], '.3g')} rad, "
              f"final q3' {_num(doc['final']['dq3'], '.4f')} rad/s -> {args.out}")
    raise_for_status(res.status, res.t_reached, res.reason, suffix=f"; partial results written to {args.out}")
    return 0


def cmd_learn(args) -> int:
    """Run the adaptive loop and store W_bar (eq. 56) (issue 4)."""
    from .api import learn
    from .knowledge import parse_window

    cfg = _sim_cfg(args)
    if cfg.controller.kind != "adaptive":
        raise ConfigError("controller.kind: heli-sym learn runs the adaptive controller")
    if args.periods is not None:
        return _learn_periods(cfg, args)
    if args.average is not None:
        raise ConfigError("--average: only with --periods (the number of last periods W_bar averages)")
    window = parse_window(args.window, cfg.simulation.t_final)[0] if args.window else None
    output_file(args.out)
    kn = learn(cfg, window, backend=args.backend, progress=not args.quiet)  # StepError 7, DivergedError 3
    kn.save(args.out)
    if not args.quiet:
        (a1, b1), (a2, b2) = kn.windows
        print(f"stored W1_bar over [{a1:.2f}, {b1:.2f}] s and W2_bar over [{a2:.2f}, {b2:.2f}] s "
              f"(|W1_bar| {abs(kn.W1).max():.3g}, |W2_bar| {abs(kn.W2).max():.3g}) -> {args.out}")
    return 0


def _learn_periods(cfg, args) -> int:
    """``learn --periods N``: N whole periods of q1d after the 6 s hold, W_bar over the last
    ``--average`` (docs/learning.md); prints the output's convergence by period."""
    from .learning import learn_periods, periods_t_final

    if args.window or args.t_final is not None:
        raise ConfigError("--periods: sets the run's length and window itself; drop --t-final and --window")
    average = args.average if args.average is not None else min(2, args.periods)
    output_file(args.out)
    pr = learn_periods(cfg, args.periods, average=average, backend=args.backend, progress=not args.quiet)
    pr.knowledge().save(args.out)
    if not args.quiet:
        conv = pr.convergence()
        change = ("output change in the last period: " + ", ".join(
            f"network {n[1]} {c['output_change'][-1]:.2%}" for n, c in conv.items())
            if args.periods > 1 else "output change: n/a (one period)")
        print(f"learned over {args.periods} period{'s' * (args.periods > 1)} ({periods_t_final(args.periods):.1f} s), "
              f"W_bar over the last {pr.average}; {change} -> {args.out}")
    return 0


def cmd_paper(args) -> int:
    """The reproduction of the paper: DIR/REPORT.md, DIR/claims.json, figures (issue 4)."""
    from . import config
    from .reports import paper

    if args.workers < 1:
        raise ConfigError(f"--workers: must be a positive integer, got {args.workers}")
    config.load_config(args.config)   # a bad --config: exit 2 before any run or output
    output_dir(args.out)
    claims = paper.reproduce(Path(args.out), workers=args.workers, progress=not args.quiet, quick=args.quick,
                             config=args.config, backend=args.backend)
    if not args.quiet:
        r = claims["reuse"]["same"]
        print(f"report: {Path(args.out) / 'REPORT.md'} ({claims['wall_s']:.0f} s); e1 RMS adaptive "
              f"{r['e1_rms']['adaptive']:.3g}, learned {r['e1_rms']['learned']:.3g} m")
    return 0


_SWEEP_HELP = "run a grid or seeded Monte Carlo sweep of closed-loop runs on dask; write DIR/runs, index.csv, report.md"
_SWEEP_DESCRIPTION = """Expand SWEEP.toml (a grid or a seeded Monte Carlo over any configuration fields: plant
constants, initial state, gains, controller kind; format in docs/sweep.md) into closed-loop
runs and run the ones not done yet on dask.distributed: a LocalCluster of --workers
single-threaded processes, or the cluster of --scheduler. Every finished run is written at
once to DIR/runs/<config hash>.json; the same command again skips them, so an interrupted
sweep resumes. Writes DIR/index.csv (one row per run) and DIR/report.md with plots."""


def _positive_int(name: str, v: str | None) -> int | None:
    if v is None:
        return None
    try:
        n = int(v)
    except ValueError:
        raise ConfigError(f"{name}: must be a positive integer, got {v!r}") from None
    if n < 1:
        raise ConfigError(f"{name}: must be a positive integer, got {v!r}")
    return n


def _sweep_t_final(v: str | None) -> float | None:
    """``--t-final`` as a float (load_sweep checks that it is positive)."""
    if v is None:
        return None
    try:
        return float(v)
    except ValueError:
        raise ConfigError(f"--t-final: must be a positive number of seconds, got {v!r}") from None


def _print_sweep_plan(sweep, out: Path) -> None:
    """``--dry-run``: the number of runs, how many are done, and the first 20."""
    from .sweep import describe_inputs, plan, read_run, run_path

    runs = plan(sweep, load_knowledge=True)
    done = sum(1 for r in runs if read_run(run_path(out, r.key)) is not None)
    print(f"sweep '{sweep.name}': {len(runs)} runs ({sweep.mode}), {done} already done in {out}")
    for r in runs[:20]:
        print(f"  {r.index:4d} {r.key[:12]}  {describe_inputs(r.inputs, r.relative, sweep.params)}")
    if len(runs) > 20:
        print(f"  ... {len(runs) - 20} more")


def cmd_sweep(args) -> int:
    """Run a sweep on dask; write DIR/runs, DIR/index.csv and DIR/report.md (issue 5)."""
    from .reports.sweep import write_report
    from .sweep import SweepError, execute, load_sweep

    workers = _positive_int("--workers", args.workers)
    if not args.dry_run:
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise SweepError("heli-sym sweep needs dask.distributed (a dependency of heli-sym): "
                             "reinstall with pip install .") from None
    if workers is not None and args.scheduler:
        raise ConfigError("--workers: only for a LocalCluster (the cluster of --scheduler has its own workers)")
    sweep = load_sweep(args.sweep_file, config=args.config, sets=args.set, t_final=_sweep_t_final(args.t_final))
    out = Path(args.out) if args.out else Path("sweep-results") / Path(args.sweep_file).stem
    if args.dry_run:
        _print_sweep_plan(sweep, out)
        return 0
    output_dir(out)
    res = execute(sweep, out, scheduler=args.scheduler, workers=workers, quiet=args.quiet,
                  retry_failed=args.retry_failed)
    try:
        report = write_report(out, sweep, res.runs, res.docs)
    except KeyboardInterrupt:
        # report.md is written atomically: it is the old one or missing, and the next run,
        # which finds every run done, writes it
        print("heli-sym: sweep interrupted while writing the report; every run is kept and the same command "
              "writes it", file=sys.stderr)
        raise
    res.finish(report)
    if not args.quiet:
        print(res.summary)
    return 0


def _add_sweep_parser(sub) -> None:
    p = sub.add_parser("sweep", help=_SWEEP_HELP, description=_SWEEP_DESCRIPTION,
                       epilog="Exit status: 0 every run has a result (diverged and failed runs included), "
                              "2 bad sweep file, option or unreachable scheduler, 5 C toolchain, "
                              "6 bad knowledge file, 130 interrupted (finished runs are kept).")
    p.add_argument("sweep_file", metavar="SWEEP.toml", help="the sweep file (docs/sweep.md)")
    p.add_argument("--out", metavar="DIR", help="output directory (default sweep-results/<sweep file name>)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of an existing dask scheduler (tcp://host:8786); default: a new LocalCluster")
    p.add_argument("--workers", metavar="N",
                   help="worker processes of the LocalCluster (default: the number of cores)")
    _add_config_args(p)
    p.set_defaults(config=None)  # None: the base configuration named in the sweep file
    for action in p._actions:
        if action.dest == "config":
            action.help = "base configuration of every run, instead of the sweep file's 'config'"
        elif action.dest == "set":
            action.help = ("set one field in every run, e.g. --set simulation.rtol=1e-6 (repeatable; a bare "
                           "name such as m11=7.2 means plant.m11; not a field the sweep varies)")
    p.add_argument("--t-final", metavar="T", help="end time of every run in s (default: the sweep file's t_final)")
    p.add_argument("--retry-failed", action="store_true", help="run again the runs recorded as failed")
    p.add_argument("--dry-run", action="store_true", help="check the sweep file and print the plan; run nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary line")
    p.set_defaults(func=cmd_sweep)


def cmd_generate(args) -> int:
    """Write the generated C sources, driver, main and Makefile for a configuration."""
    from . import codegen

    cfg = _load_cfg(args)
    output_dir(args.out)
    files = codegen.generate(Path(args.out), scenario=cfg)
    print(f"wrote {len(files)} files to {args.out} (build: make -C {args.out})")
    return 0


def _export_cfg_and_knowledge(args):
    """The configuration of ``export`` (a learned controller when --knowledge is given) and its
    knowledge (checked against it: exit 6 as for simulate)."""
    from .knowledge import Knowledge

    cfg = _load_cfg(args)
    if not args.knowledge:
        return cfg, None
    cfg = cfg.replace({"controller.kind": "learned"})
    return cfg, Knowledge.load(args.knowledge, cfg)


def _rate(v: str | None) -> float | None:
    if v is None:
        return None
    try:
        return float(v)
    except ValueError:
        raise ConfigError(f"--rate: must be a positive number of Hz, got {v!r}") from None


def _export_what(args) -> int:
    raise ConfigError("export: say what to export (controller, fmu)")


def cmd_export(args) -> int:
    """Export the controller as embedded C, or an FMU (issue 18)."""
    cfg, kn = _export_cfg_and_knowledge(args)
    rate = _rate(args.rate)
    if args.what == "controller":
        from .embedded.controller import check_rate, compile_controller, write_controller

        if rate is None:
            raise ConfigError("--rate: required for export controller (the sample rate, Hz)")
        check_rate(cfg, rate)
        output_dir(args.out)
        files = write_controller(cfg, Path(args.out), rate, knowledge=kn)
        exe = compile_controller(Path(args.out))
        built = f"; built {exe.name}" if exe else "; no C compiler found: the sources are written, not built"
        print(f"wrote the {'learned' if kn is not None else 'adaptive'} controller at {rate:g} Hz, {len(files)} files, "
              f"to {args.out}{built} (make -C {args.out})")
        return 0
    from .embedded.fmu import export_fmu

    output_file(args.out, "--out")
    info = export_fmu(cfg, args.fmu, Path(args.out), rate_hz=rate, knowledge=kn)
    if info.get("warning"):
        print(f"heli-sym: warning: {info['warning']}", file=sys.stderr)
    at = f", controller sampled at {info['rate_hz']:g} Hz" if args.fmu != "plant" and info.get("rate_hz") else ""
    print(f"wrote {args.out} ({args.fmu}, FMI 2.0 {', '.join(info.get('types', []))}{at})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="heli-sym", description=_MAIN_HELP,
                 epilog="Exit status: 0 ok, 2 bad input, 3 diverged, 4 no convergence, 5 C toolchain, "
                        "6 corrupt file, 7 step budget or step size, 130 interrupted, 1 internal error "
                        "(docs/exit-status.md). Environment: HELI_SYM_CACHE (the compiled-library cache), "
                        "CC (the C compiler).")
    ap.add_argument("--version", action="version", version=f"heli-sym {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    a = sub.add_parser("analyze", help="derive the model's properties, decomposition, zero dynamics "
                       "and hover linearization; write a stability report",
                       description="Derive and check Properties 1-2, the subsystem decomposition, "
                       "f1/f2, the zero dynamics and its equilibrium, and the python-control "
                       "linearization with poles, transmission zeros and the minimum-phase verdict.")
    _add_config_args(a)
    a.add_argument("--params", metavar="FILE", help="TOML file of plant parameters (names or a [plant] table)")
    a.add_argument("--out", metavar="DIR", help="write DIR/report.md and its PNG figures")
    a.add_argument("--json", metavar="PATH", help="write the analysis numbers as JSON")
    a.add_argument("--dq3-start", type=float, default=-120.0,
                   help="rotor speed (rad/s) where the equilibrium rootfinder starts (default -120)")
    a.set_defaults(func=cmd_analyze)

    c = sub.add_parser("config", help="inspect configurations", description="Inspect configurations.")
    c.set_defaults(func=cmd_config)  # no ACTION: one error line, status 2
    csub = c.add_subparsers(dest="config_command", metavar="ACTION", parser_class=_Parser)
    cs = csub.add_parser("show", help="print the effective configuration (after --config and --set)",
                         description="Print the effective, validated configuration.")
    _add_config_args(cs)
    cs.add_argument("--json", action="store_true", help="print JSON instead of TOML")
    cs.set_defaults(func=cmd_config_show)
    csg = csub.add_parser("signals", help="list the signals a network may take as an input (network.inputs1, "
                          "network.inputs2): name, meaning, unit",
                          description="List the signals a network may take as an input (the names for "
                          "network.inputs1 and network.inputs2): name, meaning and unit.")
    csg.set_defaults(func=cmd_config_signals)

    sm = sub.add_parser("simulate", help="integrate the closed loop; write results.h5 and summary.json",
                        description="Integrate the closed loop (plant, filter, controller, weight laws) with "
                        "the adaptive ROS34PW2 method, streaming DIR/results.h5 and DIR/summary.json as it goes. "
                        "Exit 3 if the run diverges, 7 if its step budget runs out or its step size "
                        "underflows (partial results are written either way).")
    _add_config_args(sm)
    sm.add_argument("--t-final", type=float, help="end time in s (default simulation.t_final, 78)")
    sm.add_argument("--backend", choices=("c", "numpy"), default="c",
                    help="c: generated and compiled (default); numpy: the independent plain implementation")
    sm.add_argument("--rate", metavar="HZ", help="a sampled-data run: the exported controller sampled at HZ, its "
                    "inputs held on the plant between samples (docs/embedded.md; --backend is not used)")
    sm.add_argument("--controller", choices=("adaptive", "learned", "model-based"),
                    help="override controller.kind")
    sm.add_argument("--knowledge", metavar="FILE", help="stored weights for --controller learned")
    sm.add_argument("--out", required=True, metavar="DIR", help="output directory")
    sm.add_argument("--quiet", action="store_true", help="no progress bar or summary line")
    sm.set_defaults(func=cmd_simulate)

    ln = sub.add_parser("learn", help="run the adaptive loop and store the mean weights W_bar (eq. 56)",
                        description="Run the adaptive closed loop and store W_bar, the mean of the weights "
                        "over a window of the steady stage, with the lattice, configuration and a content hash.")
    _add_config_args(ln)
    ln.add_argument("--t-final", type=float, help="end time in s (default simulation.t_final, 78)")
    ln.add_argument("--window", metavar="TB:TC", help="averaging window in s for both networks (default: the last "
                    "full period of each network's reference: 62.8 s for W1, 36 s for W2)")
    ln.add_argument("--periods", type=int, metavar="N", help="learn for N whole periods of q1d (62.8 s) after the "
                    "6 s hold instead of --t-final; W_bar over the last --average periods (docs/learning.md)")
    ln.add_argument("--average", type=int, metavar="M", help="with --periods: W_bar over the last M periods "
                    "(default 2, or 1 with one period)")
    ln.add_argument("--backend", choices=("c", "numpy"), default="c", help="integration backend")
    ln.add_argument("--out", required=True, metavar="FILE", help="knowledge file to write (HDF5)")
    ln.add_argument("--quiet", action="store_true", help="no progress bar or summary line")
    ln.set_defaults(func=cmd_learn, controller=None)

    pp = sub.add_parser("paper", help="reproduce the paper: REPORT.md with Figures 2-8, the evidence and the claims table",
                        description="Run every closed loop of the reproduction (adaptive, learned, model-based, similar "
                        "trajectory, far initial states, printed setup and sign, gain study) on a process pool and write "
                        "DIR/REPORT.md, DIR/claims.json, DIR/knowledge.h5 and the figures.")
    pp.add_argument("--out", required=True, metavar="DIR", help="output directory")
    pp.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    pp.add_argument("--quiet", action="store_true", help="no progress display")
    pp.add_argument("--quick", action="store_true", help="smoke check: the same plan on 14 s horizons with two gains "
                    "(not the reproduction)")
    pp.add_argument("--config", default="default", metavar="NAME|FILE",
                    help=f"base configuration of every run but the printed setup's: a named one ({', '.join(_named())}) "
                    "or a TOML file merged over default, e.g. with networks of its own")
    pp.add_argument("--backend", choices=("c", "numpy"), default="c",
                    help="integration backend (numpy: the independent oracle, about 200x slower)")
    pp.set_defaults(func=cmd_paper)

    _add_sweep_parser(sub)

    g = sub.add_parser("generate", help="write the generated C closed loop, driver, main.c and Makefile",
                       description="Generate the self-contained C sources of the closed loop and a "
                       "scenario.h holding the configuration's numbers; build with make.")
    _add_config_args(g)
    g.add_argument("--out", default="generated", metavar="DIR", help="output directory (default generated)")
    g.set_defaults(func=cmd_generate)

    ex = sub.add_parser("export", help="the controller for a real target: embedded C, or an FMI 2.0 FMU",
                        description="Export the sampled controller as C99 sources with a Makefile (export controller), "
                                    "or the plant, the controller or the closed loop as an FMI 2.0 FMU (export fmu). "
                                    "Interface and discretization: docs/embedded.md.")
    exs = ex.add_subparsers(dest="what", metavar="WHAT", parser_class=_Parser)
    ec = exs.add_parser("controller", help="C99 sources of the sampled controller, a header and a Makefile",
                        description="Write DIR/heli_ctrl.h, heli_ctrl.c and the generated functions of the controller "
                                    "sampled at --rate Hz; with --knowledge the learned controller (constant W_bar).")
    ef = exs.add_parser("fmu", help="an FMI 2.0 FMU of the plant, the controller or the closed loop",
                        description="Write FILE.fmu: the plant (Model Exchange and Co-Simulation), the sampled "
                                    "controller or the closed loop (Co-Simulation), with its sources and a binary.")
    for p_, out_help in ((ec, "output directory"), (ef, "the FMU file to write")):
        _add_config_args(p_)
        p_.add_argument("--knowledge", metavar="FILE", help="stored W_bar (heli-sym learn): the learned controller")
        p_.add_argument("--rate", metavar="HZ", help="sample rate of the controller (Hz)")
        p_.add_argument("--out", required=True, metavar="DIR" if p_ is ec else "FILE", help=out_help)
    ef.add_argument("--what", dest="fmu", choices=("plant", "controller", "closed-loop"), required=True,
                    help="what the FMU holds")
    ex.set_defaults(func=_export_what)
    ec.set_defaults(func=cmd_export)
    ef.set_defaults(func=cmd_export)
    return ap


def _commands(parser: argparse.ArgumentParser) -> list[str]:
    return [name for a in parser._actions if isinstance(a, argparse._SubParsersAction) for name in a.choices]


def _parse(parser: argparse.ArgumentParser, argv: list[str] | None):
    """The parsed arguments; _ArgumentError for a bad command line, SystemExit(0) after --help."""
    args, extra = parser.parse_known_args(argv)
    if extra:
        where = " ".join(x for x in (getattr(args, "command", None), getattr(args, "config_command", None)) if x)
        raise _ArgumentError(f"{where + ': ' if where else ''}unrecognized arguments: {' '.join(extra)}")
    if not getattr(args, "func", None):
        raise _ArgumentError(f"choose a command ({', '.join(_commands(parser))}); heli-sym --help explains them")
    return args


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status. Every user error is one
    line ``heli-sym: error: ...`` on stderr and its status (docs/exit-status.md)."""
    parser = build_parser()
    try:
        args = _parse(parser, argv)
        with removing_empty_outputs():
            return int(args.func(args) or 0)
    except SystemExit as exc:   # --help, --version
        return exc.code if isinstance(exc.code, int) else 0
    except HeliSymError as exc:
        print(f"heli-sym: error: {' '.join(str(exc).split()) or type(exc).__name__}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print("heli-sym: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of stdout went away (| head): stop quietly, as Unix tools do
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
