"""Writing the generated sources: closed_loop.c/.h from the step's functions, the driver, main.c
and the Makefile copied from ``templates/``, and scenario.h for one configuration.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import casadi as ca

from ..control.networks import NetworkSpec
from ..control.vectors import AUX, CTRL, N_XP, REF
from ..model.plant import PARAMETERS
from .ctext import TEMPLATES
from .kernels import contraction, factors_kernel, gauss_kernel, switch_kernel
from .layout import layout
from .step import functions


def _c_list(values) -> str:
    return "{" + ", ".join(str(v) for v in values) + "}" if len(values) else "{0}"


def _bgram(net, dims) -> str:
    """C for B_a^T B_b = prod over B's inputs d of phi_a,d^T phi_b,d (a and b: two stages'
    Gaussians), straight-line as the driver's gram_from_phi takes it."""
    dots = []
    for d in dims:
        o = net.offsets[d]
        dots.append("(" + " + ".join(f"(a)[{o + i}] * (b)[{o + i}]" for i in range(net.centres[d])) + ")")
    return " * ".join(dots) or "1.0"


def _header_defines(spec: NetworkSpec) -> str:
    """The sizes the driver is compiled with, as #defines at the top of closed_loop.h: the
    driver takes every size of the specification from here."""
    lines = [f"#define HELI_N_STATE {spec.n_state}", f"#define HELI_N_XP {N_XP}", f"#define HELI_N1 {spec.nodes[0]}",
             f"#define HELI_N2 {spec.nodes[1]}", f"#define HELI_N_PP {len(PARAMETERS)}", f"#define HELI_N_PC {len(CTRL)}",
             f"#define HELI_D1 {spec.dims[0]}", f"#define HELI_D2 {spec.dims[1]}", f"#define HELI_N_AUX {len(AUX)}",
             f"#define HELI_N_REF {len(REF)}", f"#define HELI_SPEC_TAG \"{spec.tag()}\""]
    for n in range(2):
        lines += _network_defines(spec, n)
    return "\n".join(lines) + "\n"


def _network_defines(spec: NetworkSpec, n: int) -> list[str]:
    """Network n's sizes, weight layout (layout.py) and the names of its kernels."""
    lay, net, k = layout(spec, n), spec[n], n + 1
    nd = lay["ndims"]
    return [f"#define HELI_NPHI{k} {net.nphi}", f"#define HELI_NO{k} {lay['no']}", f"#define HELI_NI{k} {lay['ni']}",
            f"#define HELI_ST{k} {lay['st']}", f"#define HELI_NX{k} {lay['nx']}", f"#define HELI_NR{k} {lay['nr']}",
            f"#define HELI_NB{k} {len(nd)}",
            f"#define HELI_BGRAM{k}(a, b) ({_bgram(net, nd)})",
            f"#define HELI_CEN{k} {_c_list(net.centres)}",
            f"#define HELI_SA{k} {_c_list(lay['sa'])}", f"#define HELI_SB{k} {_c_list(lay['sb'])}",
            f"#define HELI_CONTRACT{k} {contraction(spec, n).name()}",
            f"#define HELI_GAUSS{k} {gauss_kernel(net.centres, str(k)).name()}",
            f"#define HELI_SWITCH{k} {switch_kernel(net.centres, str(k)).name()}",
            f"#define HELI_FACTORS{k} {factors_kernel(spec, n).name()}"]


def _static_scalar_helpers(text: str) -> str:
    """CasADi's scalar helpers (x^2, |x|, sign, max) made static: as global symbols of a shared
    library they are called through the PLT and never inlined, about 150 calls a step (12.78 ->
    12.12 us an attempt). Only these: with all of CasADi's helpers static (copies, clears,
    dense products) the step took 15.4 us, as with -fno-semantic-interposition (docs/integration.md)."""
    return re.sub(r"^casadi_real (casadi_(?:sq|fabs|sign|fmax))\(", r"static casadi_real \1(", text, flags=re.M)


def _closed_loop_sources(tmp: Path, spec: NetworkSpec) -> dict[str, str]:
    """closed_loop.c and closed_loop.h: CasADi's code for the step's functions (written in tmp,
    CasADi's working directory while it generates), the .c with its scalar helpers static, the .h
    with the sizes."""
    cg = ca.CodeGenerator("closed_loop.c", {"with_header": True, "casadi_real": "double", "casadi_int": "long long int",
                                            "verbose": False, "indent": 2})
    for f in functions(spec).values():
        cg.add(f)
    cwd = os.getcwd()
    try:
        os.chdir(tmp)
        cg.generate()
    finally:
        os.chdir(cwd)
    c, h = (tmp / "closed_loop.c").read_text(), (tmp / "closed_loop.h").read_text()
    guard = "#ifdef __cplusplus\nextern \"C\" {"
    return {"closed_loop.c": _static_scalar_helpers(c), "closed_loop.h": h.replace(guard, _header_defines(spec) + guard, 1)}


def generate(out_dir: Path | str, spec: NetworkSpec | None = None, scenario=None) -> list[Path]:
    """Write the generated C (closed_loop.c/.h), the driver, main.c and a Makefile to out_dir
    for the networks ``spec`` (default: the ``scenario``'s, else the default configuration's),
    and scenario.h (the numbers main.c runs) for the configuration ``scenario`` (a ``Config``)
    if given.

    The output depends only on the symbolic model and the network specification (inputs and
    centres), never on numeric configuration values, so the same files serve every
    configuration with that specification.
    """
    if spec is None:
        from ..config import load_config

        spec = scenario.networks if scenario is not None else load_config("default").networks
    if scenario is not None and scenario.networks != spec:
        raise ValueError("generate: the scenario's networks differ from spec")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / ".gen"
    tmp.mkdir(exist_ok=True)
    written = []
    for name, text in _closed_loop_sources(tmp, spec).items():
        (out / name).write_text(text)
        written.append(out / name)
    shutil.rmtree(tmp)
    for name in ("driver.c", "driver.h", "main.c", "Makefile"):
        shutil.copyfile(TEMPLATES / name, out / name)
        written.append(out / name)
    if scenario is not None:
        (out / "scenario.h").write_text(scenario_header(scenario))
        written.append(out / "scenario.h")
    return written


def scenario_header(cfg) -> str:
    """scenario.h for main.c: the numeric inputs of one configuration (a ``Config``) as C arrays."""
    inp, sim = cfg.packed, cfg.simulation
    arr = lambda name, v: f"static const double {name}[{max(len(v), 1)}] = {{{', '.join(repr(float(a)) for a in v) or '0'}}};"  # noqa: E731
    br = cfg.breakpoints(sim.t_final)
    lines = [f"/* scenario '{cfg.name}' generated by heli-sym from its configuration */",
             "#ifndef HELI_SCENARIO_H", "#define HELI_SCENARIO_H",
             arr("scn_pp", inp["pp"]), arr("scn_pc", inp["pc"]),
             arr("scn_lat1", inp["lat1"].T.ravel()), arr("scn_lat2", inp["lat2"].T.ravel()),  # column-major
             arr("scn_pm", inp["pm"]), arr("scn_x0", cfg.initial_state), arr("scn_breaks", br),
             arr("scn_bounds", [sim.max_abs_q1, sim.max_abs_q2, sim.max_abs_dq3]),
             f"#define SCN_N_BREAKS {len(br)}", f"#define SCN_T_FINAL {sim.t_final!r}",
             f"#define SCN_RTOL {sim.rtol!r}", f"#define SCN_ATOL {sim.atol!r}",
             f"#define SCN_ATOL_DQ {sim.atol_dq!r}", f"#define SCN_ATOL_W {sim.atol_w!r}",
             f"#define SCN_H0 {sim.h0!r}", f"#define SCN_H_MAX {sim.h_max!r}",
             f"#define SCN_LOG_DT {sim.log_dt!r}", f"#define SCN_SPAN {sim.weight_log_dt!r}",
             f"#define SCN_MAX_STEPS_PER_S {sim.max_steps_per_s}", "#endif", ""]
    return "\n".join(lines)
