"""FMI 2.0 FMUs of the plant, the sampled controller and the sampled-data closed loop
(``heli-sym export fmu --what plant|controller|closed-loop --out FILE.fmu``).

Each FMU wraps the C the embedded target uses, unchanged: the plant of
:func:`heli_sym.embedded.plant.write_plant` (``heli_plant_deriv``, ``heli_plant_hold``), the
controller of :func:`heli_sym.embedded.controller.write_controller` (``heli_ctrl_step``), and for
the closed loop both, stepped as :func:`heli_sym.embedded.sampled.run_sampled` steps them.

- ``plant`` (modelIdentifier ``HeliPlant``): Model Exchange and Co-Simulation in one FMU (one
  binary). Continuous states ``q1 q2 q3 dq1 dq2 dq3`` (outputs, their start values the
  configuration's initial state) with derivatives ``der(q1)`` ... ``der(dq3)``, inputs ``tau1``,
  ``tau2`` (start 0), parameters the plant constants (``heli_sym.model.plant.PARAMETERS``),
  ``d_printed`` and ``max_substep``. Co-Simulation's ``fmi2DoStep(t, h)`` holds the inputs and
  integrates with ``heli_plant_hold``: classical RK4 in ``ceil(h / max_substep)`` equal substeps
  (``max_substep`` defaults to :data:`heli_sym.embedded.sampled.MAX_SUBSTEP`, 0.1 ms, so a step of
  one sample period takes the substeps ``run_sampled`` takes).
- ``controller`` (``HeliController``): Co-Simulation. Inputs the measurements ``q1 ... dq3`` and
  the reference ``ref_q1d ... ref_ddq2d``, used only if the Boolean parameter
  ``external_reference`` is true (default false: the paper's trajectory formed inside); outputs
  the sample's signals in the order ``control.vectors.AUX`` (``tau1``, ``tau2``, ``e1``, ``s1``,
  ``v1``, ``y1``, ...). ``fmi2DoStep`` needs a whole number of sample periods; it takes a sample at
  every period inside the step, with the inputs held at their values at the step's start. The
  outputs at a communication point are the sample taken there from the inputs set there (direct
  feedthrough, taken again if an input changes before the step). The state struct lives in the
  instance, allocated with the environment's ``allocateMemory`` (twice: the state, and its copy
  before the current sample).
- ``closed-loop`` (``HeliClosedLoop``): Co-Simulation, no inputs. Outputs ``q1 ... dq3`` (start:
  the initial state), the controller's signals (``AUX``) and ``xf``; Integer parameter
  ``substeps`` (default :func:`heli_sym.embedded.sampled.default_substeps`). ``fmi2DoStep`` runs
  a whole number of samples of the loop of ``heli_sampled.c``.

The two sampled FMUs declare ``canHandleVariableCommunicationStepSize="false"`` (they take any
whole number of periods, step after step, but a master that shortens a step to reach its stop
time would get fmi2Error); the plant declares true.

Every FMU has ``modelDescription.xml`` (units for every variable, start values wherever FMI 2.0
allows one: not on the calculated outputs and derivatives, where it forbids them), a GUID from the
SHA-256 of its description and sources, the C in ``sources/`` (with the FMI 2.0 headers,
2-Clause BSD License, and a README) and a binary in ``binaries/<platform>/`` compiled with
:func:`heli_sym.codegen.build.compiler_command` and ``-O2 -fPIC -shared -std=c99
-fvisibility=hidden`` (baseline instructions: the binary runs on any machine of the platform).
Without a C compiler the FMU is written with its sources only, and the returned information says
so (``binary`` None, ``warning`` one line).
"""

from __future__ import annotations

import hashlib
import io as _io
import os
import subprocess
import sys
import tempfile
import time
import uuid
import zipfile
from dataclasses import dataclass
from pathlib import Path
from string import Template
from xml.sax.saxutils import escape, quoteattr

from ..control.vectors import AUX, REF
from ..errors import BuildError, ConfigError
from ..model.plant import PARAMETERS
from ..version import __version__
from .plant import TEMPLATES

WHATS = ("plant", "controller", "closed-loop")
MODEL_IDENTIFIERS = {"plant": "HeliPlant", "controller": "HeliController", "closed-loop": "HeliClosedLoop"}
DEFAULT_RATE_HZ = 10_000.0   # the default gains' fastest closed-loop mode is about 7000 1/s (rate.fastest_mode)
FLAGS = ("-O2", "-fPIC", "-shared", "-std=c99", "-fvisibility=hidden")
HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")
STATES = ("q1", "q2", "q3", "dq1", "dq2", "dq3")

_STATE_INFO = {   # unit, description
    "q1": ("m", "altitude"), "q2": ("rad", "yaw angle"), "q3": ("rad", "main-rotor azimuth (unwrapped)"),
    "dq1": ("m/s", "altitude rate"), "dq2": ("rad/s", "yaw rate"), "dq3": ("rad/s", "rotor speed"),
}
_DER_UNIT = {"q1": "m/s", "q2": "rad/s", "q3": "rad/s", "dq1": "m/s2", "dq2": "rad/s2", "dq3": "rad/s2"}
_REF_INFO = {
    "q1d": ("m", "altitude reference"), "dq1d": ("m/s", "altitude reference rate"),
    "ddq1d": ("m/s2", "altitude reference acceleration"), "q2d": ("rad", "yaw reference"),
    "dq2d": ("rad/s", "yaw reference rate"), "ddq2d": ("rad/s2", "yaw reference acceleration"),
}
_AUX_INFO = {
    **{k: (u, f"{d} used by the sample") for k, (u, d) in _REF_INFO.items()},
    "e1": ("m", "altitude error q1 - q1d"), "e2": ("rad", "yaw error q2 - q2d"),
    "s1": ("m/s", "filtered error s1 = e1' + gamma1 e1"), "s2": ("rad/s", "filtered error s2 = e2' + gamma2 e2"),
    "tau1": ("1", "main collective (held until the next sample)"),
    "tau2": ("1", "tail collective (held until the next sample)"),
    "v1": ("1", "switching function of network 1"), "v2": ("1", "switching function of network 2"),
    "y1": ("1", "network 1's output W1^T S1"), "y2": ("1", "network 2's output W2^T S2"),
    "ddq3_hat": ("rad/s2", "rotor acceleration from the derivative filter"),
}
# SI base-unit exponents (kg, m, s, rad) of every unit used
_BASE = {"kg": (1, 0, 0, 0), "m": (0, 1, 0, 0), "s": (0, 0, 1, 0), "rad": (0, 0, 0, 1), "N": (1, 1, -2, 0)}


@dataclass
class Var:
    """One scalar variable of a modelDescription.xml (value reference: its index in the list)."""
    name: str
    causality: str
    variability: str
    initial: str | None = None
    type: str = "Real"
    start: float | int | bool | None = None
    unit: str | None = None
    description: str = ""
    derivative_of: str | None = None

    @property
    def macro(self) -> str:
        n = self.name.replace("der(", "der_").replace(")", "").replace(".", "_")
        return "VR_" + n.upper()

    @property
    def settable(self) -> int:
        """0: never; 1: before and during initialization (parameters, exact start values); 2: inputs."""
        if self.causality == "input":
            return 2
        if self.variability == "constant":
            return 0
        return 1 if self.causality == "parameter" or self.initial == "exact" else 0


# --- units ---------------------------------------------------------------------------------------
def unit_name(text: str) -> str:
    """A unit of the PARAMETERS table (``"N m s^2/rad^2"``) in modelDescription's notation
    (``"N.m.s2/rad2"``)."""
    num, _, den = text.partition("/")
    fmt = lambda part: ".".join(t.replace("^", "") for t in part.split())
    return fmt(num) + ("/" + fmt(den) if den else "")


def _exponents(name: str) -> tuple[int, int, int, int]:
    """The base-unit exponents (kg, m, s, rad) of a unit name of :func:`unit_name`'s notation."""
    if name == "1":
        return (0, 0, 0, 0)
    tot = [0, 0, 0, 0]
    num, _, den = name.partition("/")
    for part, sign in ((num, 1), (den, -1)):
        for tok in filter(None, part.split(".")):
            sym = tok.rstrip("0123456789")
            power = int(tok[len(sym):] or 1)
            if sym not in _BASE:
                raise ValueError(f"unit {name!r}: unknown symbol {sym!r}")
            for i, e in enumerate(_BASE[sym]):
                tot[i] += sign * power * e
    return tuple(tot)


def _unit_definitions(units: list[str]) -> str:
    rows = []
    for u in sorted(set(units)):
        exps = dict(zip(("kg", "m", "s", "rad"), _exponents(u)))
        attrs = " ".join(f'{k}="{v}"' for k, v in exps.items() if v)
        rows.append(f"    <Unit name={quoteattr(u)}><BaseUnit{' ' + attrs if attrs else ''}/></Unit>")
    return "\n".join(rows)


# --- the variables of each FMU -----------------------------------------------------------------------
def _state_vars(cfg, causality="output") -> list[Var]:
    x0 = [float(v) for v in cfg.initial_state[:6]]
    return [Var(n, causality, "continuous", "exact" if causality == "output" else None, start=x0[i],
                unit=_STATE_INFO[n][0], description=_STATE_INFO[n][1]
                + (" (measured)" if causality == "input" else ""))
            for i, n in enumerate(STATES)]


def _aux_vars() -> list[Var]:
    return [Var(n, "output", "discrete", "calculated", unit=_AUX_INFO[n][0], description=_AUX_INFO[n][1])
            for n in AUX]


def plant_variables(cfg) -> list[Var]:
    from .sampled import MAX_SUBSTEP

    pp = [float(v) for v in cfg.packed["pp"]]
    vs = _state_vars(cfg)
    vs += [Var(f"der({n})", "local", "continuous", "calculated", unit=_DER_UNIT[n], derivative_of=n,
               description=f"time derivative of {n}") for n in STATES]
    vs += [Var(f"tau{i}", "input", "continuous", start=0.0, unit="1",
               description=("main" if i == 1 else "tail") + " collective input") for i in (1, 2)]
    vs += [Var(k, "parameter", "fixed", "exact", start=pp[i], unit=unit_name(PARAMETERS[k][1]),
               description=PARAMETERS[k][2]) for i, k in enumerate(PARAMETERS)]
    vs += [Var("d_printed", "parameter", "fixed", "exact", start=1.0 if cfg.plant.d_variant == "printed" else 0.0,
               unit="1", description="D variant: 0 christoffel, 1 printed (values between blend them)"),
           Var("max_substep", "parameter", "fixed", "exact", start=MAX_SUBSTEP, unit="s",
               description="Co-Simulation: the largest RK4 substep of fmi2DoStep (inputs held over the step)")]
    return vs


def _reference_at_zero(cfg) -> list[float]:
    from ..control.closed_loop import closed_loop

    r = closed_loop(cfg.networks).ref_fn(0.0, cfg.packed["pc"])
    return [float(v) for v in r.full().ravel()]


def controller_variables(cfg, rate_hz: float) -> list[Var]:
    r0 = _reference_at_zero(cfg)
    vs = _state_vars(cfg, "input")
    vs += [Var(f"ref_{n}", "input", "continuous", start=r0[i], unit=_REF_INFO[n][0],
               description=f"{_REF_INFO[n][1]} (used if external_reference; start: the paper's at t = 0)")
           for i, n in enumerate(REF)]
    vs += [Var("external_reference", "parameter", "fixed", "exact", type="Boolean", start=False,
               description="true: the reference is the inputs ref_*; false: the paper's trajectory, formed inside")]
    vs += _aux_vars()
    vs += [Var("sample_period", "local", "constant", "exact", start=1.0 / rate_hz, unit="s",
               description="the controller's sample period T; fmi2DoStep takes whole multiples of it")]
    return vs


def closed_loop_variables(cfg, rate_hz: float) -> list[Var]:
    from .sampled import default_substeps

    vs = _state_vars(cfg)
    vs += _aux_vars()
    vs += [Var("xf", "output", "discrete", "calculated", unit="rad/s",
               description="the q3'' derivative filter's state the sample used"),
           Var("substeps", "parameter", "fixed", "exact", type="Integer", start=default_substeps(rate_hz),
               description="RK4 substeps of the plant per sample period"),
           Var("sample_period", "local", "constant", "exact", start=1.0 / rate_hz, unit="s",
               description="the controller's sample period T; fmi2DoStep takes whole multiples of it")]
    return vs


# --- modelDescription.xml --------------------------------------------------------------------------
def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    return repr(float(v))


def _variables_xml(vs: list[Var]) -> str:
    index = {v.name: i + 1 for i, v in enumerate(vs)}
    rows = []
    for vr, v in enumerate(vs):
        attrs = [f"name={quoteattr(v.name)}", f'valueReference="{vr}"', f"description={quoteattr(v.description)}",
                 f'causality="{v.causality}"', f'variability="{v.variability}"']
        if v.initial and v.causality not in ("input",):
            attrs.append(f'initial="{v.initial}"')
        inner = []
        if v.type == "Real" and v.unit:
            inner.append(f"unit={quoteattr(v.unit)}")
        if v.start is not None:
            inner.append(f'start="{_fmt(v.start)}"')
        if v.derivative_of:
            inner.append(f'derivative="{index[v.derivative_of]}"')
        rows.append(f"    <!-- {vr + 1} -->\n    <ScalarVariable {' '.join(attrs)}>\n"
                    f"      <{v.type}{' ' + ' '.join(inner) if inner else ''}/>\n    </ScalarVariable>")
    return "\n".join(rows)


def _structure_xml(vs: list[Var]) -> str:
    idx = lambda pred: [i + 1 for i, v in enumerate(vs) if pred(v)]
    outputs = idx(lambda v: v.causality == "output")
    ders = idx(lambda v: v.derivative_of is not None)
    initial = idx(lambda v: (v.causality == "output" and v.initial in ("calculated", "approx"))
                  or v.causality == "calculatedParameter" or v.derivative_of is not None)
    out = []
    for tag, items in (("Outputs", outputs), ("Derivatives", ders), ("InitialUnknowns", initial)):
        if items:
            out.append(f"    <{tag}>\n" + "\n".join(f'      <Unknown index="{i}"/>' for i in items) + f"\n    </{tag}>")
    return "\n".join(out)


def _interfaces_xml(model_id: str, me: bool, cs: bool, c_files: list[str], variable_step: bool) -> str:
    common = (f'modelIdentifier="{model_id}" needsExecutionTool="false" canBeInstantiatedOnlyOncePerProcess="false" '
              f'canNotUseMemoryManagementFunctions="false" canGetAndSetFMUstate="false" '
              f'canSerializeFMUstate="false" providesDirectionalDerivative="false"')
    files = "\n".join(f'      <File name="{f}"/>' for f in c_files)
    out = []
    if me:
        out.append(f'  <ModelExchange {common} completedIntegratorStepNotNeeded="true">\n'
                   f"    <SourceFiles>\n{files}\n    </SourceFiles>\n  </ModelExchange>")
    if cs:
        out.append(f'  <CoSimulation {common} canHandleVariableCommunicationStepSize="{str(variable_step).lower()}" '
                   f'canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false">\n'
                   f"    <SourceFiles>\n{files}\n    </SourceFiles>\n  </CoSimulation>")
    return "\n".join(out)


def _fill(name: str, **values) -> str:
    return Template((TEMPLATES / name).read_text(encoding="utf-8")).substitute({k: str(v) for k, v in values.items()})


# --- generated headers ----------------------------------------------------------------------------
def _vars_header(model_id: str, vs: list[Var], me: bool, cs: bool) -> str:
    lines = [(f"/* heli-sym FMU {model_id}: the value references of modelDescription.xml (generated by heli-sym "
              f"{__version__}) */"), "#ifndef FMU_VARS_H", "#define FMU_VARS_H", "",
             f'#define FMU_MODEL_IDENTIFIER "{model_id}"', f"#define FMU_HAS_ME {int(me)}",
             f"#define FMU_HAS_CS {int(cs)}", f"#define FMU_NVARS {len(vs)}"]
    if me:
        lines.append(f"#define FMU_NX {sum(v.derivative_of is not None for v in vs)}")
    for vr, v in enumerate(vs):
        lines.append(f"#define {v.macro} {vr}  /* {v.name} */")
    names = [v.name for v in vs]
    if PARAMETERS and next(iter(PARAMETERS)) in names:
        lines.append(f"#define VR_P_FIRST {names.index(next(iter(PARAMETERS)))}  /* the plant constants, in order */")
    if all(a in names for a in AUX):
        first = names.index(AUX[0])
        assert names[first:first + len(AUX)] == list(AUX), "the signals must be contiguous, in AUX order"
        lines.append(f"#define VR_AUX_FIRST {names.index(AUX[0])}  /* the sample's signals, heli_ctrl.h's order */")
    return "\n".join(lines + ["", "#endif", ""])


def _tables_header(model_id: str, vs: list[Var]) -> str:
    types = {"Real": 0, "Integer": 1, "Boolean": 2}
    arr = lambda kind, name, vals: f"static const {kind} {name}[FMU_NVARS] = {{{', '.join(vals)}}};"
    starts = [repr(float(v.start)) if v.start is not None else "0.0" for v in vs]
    return "\n".join([
        (f"/* heli-sym FMU {model_id}: the variables' types, settability and start values (generated by "
         f"heli-sym {__version__}); included by fmu_fmi2.c only */"), "#ifndef FMU_TABLES_H", "#define FMU_TABLES_H",
        "/* 0 Real, 1 Integer, 2 Boolean */",
        arr("signed char", "fmu_var_type", [str(types[v.type]) for v in vs]),
        "/* 0 computed, 1 settable before and during initialization, 2 input (also after) */",
        arr("signed char", "fmu_var_set", [str(v.settable) for v in vs]),
        arr("signed char", "fmu_var_has_start", [str(int(v.start is not None and v.variability != "constant"))
                                                 for v in vs]),
        arr("double", "fmu_var_start", starts),
        arr("char *const", "fmu_var_name", [f'"{v.name}"' for v in vs]),
        "#endif", ""])


# --- the FMU -----------------------------------------------------------------------------------------
def platform_dir() -> tuple[str, str]:
    """(the FMI 2.0 binaries directory of this platform, the shared-library suffix)."""
    bits = "64" if sys.maxsize > 2 ** 32 else "32"
    if sys.platform.startswith("win"):
        return "win" + bits, ".dll"
    if sys.platform == "darwin":
        return "darwin" + bits, ".dylib"
    return "linux" + bits, ".so"


def _compile(src: Path, c_files: list[str], out: Path) -> tuple[bool, str | None, dict]:
    """Compile the FMU's C into ``out``: (built, the reason it was not, build info). A missing
    compiler is a reason; a ``$CC`` naming no executable, or a failed compilation, a BuildError."""
    from ..codegen.build import compiler_command, compiler_id

    try:
        cc = compiler_command()
    except BuildError as exc:
        if os.environ.get("CC", "").strip():
            raise
        return False, str(exc), {}
    cmd = [*cc, *FLAGS, "-I", str(src), "-o", str(out), *(str(src / f) for f in c_files), "-lm"]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=900)
    except (OSError, subprocess.SubprocessError) as exc:
        raise BuildError(f"C compiler {' '.join(cc)} failed to run ({exc})") from None
    if proc.returncode != 0:
        msg = (proc.stderr or proc.stdout).strip().splitlines() or ["no message"]
        raise BuildError(f"compiling the FMU with {' '.join(cc)} failed (exit status {proc.returncode}: {msg[0]})")
    return True, None, {"compiler": compiler_id(cc), "flags": list(FLAGS), "compile_s": time.perf_counter() - t0}


_SEMANTICS = {
    "plant": (
        "The plant: states q1 q2 q3 dq1 dq2 dq3 (m, rad, rad, m/s, rad/s, rad/s), inputs tau1, tau2.\n"
        "Model Exchange: the derivatives are `heli_plant_deriv` at the states and inputs. Co-Simulation:\n"
        "`fmi2DoStep(t, h)` holds the inputs over the step and integrates with `heli_plant_hold`,\n"
        "classical RK4 in `ceil(h / max_substep)` equal substeps (any h > 0). No events."),
    "controller": (
        "The sampled controller (period `sample_period`). `fmi2DoStep(t, h)` needs h to be a whole\n"
        "number m of periods (to 1e-6 of a period; otherwise fmi2Error) and takes m samples: at t from the\n"
        "inputs set at t, and at t + T, ..., t + (m - 1) T with the inputs held. The outputs at a\n"
        "communication point are the sample taken there from the inputs set there (direct feedthrough):\n"
        "read tau after setting the measurements, then step. The internal reference is the paper's at\n"
        "k T, k counted from the initialization (start at t = 0). The controller's state is allocated\n"
        "per instance with the environment's allocateMemory."),
    "closed-loop": (
        "The sampled-data closed loop of heli-sym's `run_sampled`: at every sample t_k = k T the plant\n"
        "state is measured, the controller forms tau, and tau is held over the period while the plant\n"
        "advances by RK4 in `substeps` substeps. `fmi2DoStep(t, h)` runs h / T samples (h a whole number\n"
        "of periods); the outputs are the state at the communication point and the sample taken there."),
}


def export_fmu(cfg, what: str, out_path: Path | str, rate_hz: float | None = None, knowledge=None) -> dict:
    """Write the FMI 2.0 FMU ``what`` (``"plant"``, ``"controller"`` or ``"closed-loop"``; module
    docstring) of the configuration ``cfg`` to ``out_path`` (a ``.fmu`` file, written atomically).

    ``rate_hz``: the controller's sample rate for ``controller`` and ``closed-loop`` (default
    :data:`DEFAULT_RATE_HZ`, 10 kHz; checked by :func:`heli_sym.embedded.controller.check_rate`);
    for ``plant`` only the default experiment's step size. ``knowledge``: stored ``W_bar`` for the
    learned controller (``controller.kind = "learned"``), not for ``plant``.

    Returns ``{"path", "what", "model_identifier", "types" (["ModelExchange", "CoSimulation"] or
    ["CoSimulation"]), "guid", "platform", "binary" (its path inside the FMU, or None if no C
    compiler was found), "warning" (None, or one line saying the binary is missing), "rate_hz",
    "sample_period_s", "variables" (name -> causality), "files", "build"}``.

    Raises ConfigError for an unknown ``what``, a bad rate, knowledge given for the plant, or a
    controller kind that is not exported (model-based); BuildError if ``$CC`` names no compiler or
    the compilation fails (a missing compiler is not an error: see ``warning``).
    """
    from ..io import atomic_write_bytes
    from .controller import state_bytes_estimate, write_controller
    from .plant import write_plant
    from .rate import validate_rate

    if what not in WHATS:
        raise ConfigError(f"export fmu --what: must be one of {', '.join(WHATS)}, got {what!r}")
    if what == "plant" and knowledge is not None:
        raise ConfigError("export fmu --what plant: --knowledge is for the controller (controller, closed-loop)")
    if what == "plant" and rate_hz is not None:
        raise ConfigError("export fmu --what plant: --rate is for the sampled FMUs (controller, closed-loop); the "
                          "plant's step is the master's")
    rate = validate_rate(DEFAULT_RATE_HZ if rate_hz is None else rate_hz)
    out_path = Path(out_path)
    model_id = MODEL_IDENTIFIERS[what]
    me, cs = what == "plant", True
    model_file = f"fmu_{what.replace('-', '_')}.c"
    with tempfile.TemporaryDirectory(prefix="heli-fmu-") as tmp:
        src = Path(tmp) / "sources"
        src.mkdir()
        made = list(write_plant(cfg, src)) if what != "controller" else []
        if what != "plant":
            made += write_controller(cfg, src, rate, knowledge=knowledge)
            for extra in ("heli_ctrl_main.c", "Makefile", "README.md"):   # the standalone program's, not the FMU's
                (src / extra).unlink(missing_ok=True)
        if what == "plant":
            vs, model_c = plant_variables(cfg), ["heli_plant.c"]
        elif what == "controller":
            vs, model_c = controller_variables(cfg, rate), ["heli_ctrl.c", "heli_ctrl_fn.c"]
        else:
            vs, model_c = closed_loop_variables(cfg, rate), ["heli_ctrl.c", "heli_ctrl_fn.c", "heli_plant.c"]
        c_files = ["fmu_fmi2.c", model_file, *model_c]
        kind = "learned (constant W_bar)" if knowledge is not None else "adaptive"
        vals = {"model_identifier": model_id, "model_file": model_file, "version": __version__, "config": cfg.name,
                "kind": kind, "rate": f"{rate:g}", "dt": repr(1.0 / rate),
                "state_kb": f"{state_bytes_estimate(cfg.networks, knowledge is None) / 1024:.0f}"}
        texts = {"fmu_model.h": _fill("fmu_model.h", **vals), "fmu_fmi2.c": _fill("fmu_fmi2.c", **vals),
                 model_file: _fill(model_file, **vals), "fmu_vars.h": _vars_header(model_id, vs, me, cs),
                 "fmu_tables.h": _tables_header(model_id, vs)}
        texts |= {h: (TEMPLATES / f"fmu_{h}").read_text(encoding="utf-8") for h in HEADERS}
        for name, text in texts.items():
            (src / name).write_text(text, encoding="utf-8")
        types = ["ModelExchange", "CoSimulation"] if me else ["CoSimulation"]
        names = {"plant": "heli-sym plant", "controller": "heli-sym controller", "closed-loop": "heli-sym closed loop"}
        desc = {"plant": f"the 3-DOF VARIO helicopter on its test stand (configuration '{cfg.name}')",
                "controller": f"the sampled {kind} RBF neural controller at {rate:g} Hz (configuration '{cfg.name}')",
                "closed-loop": f"the sampled-data closed loop, the {kind} controller at {rate:g} Hz on the plant "
                               f"(configuration '{cfg.name}')"}[what]
        step = 1.0 / rate if what != "plant" else _max_substep()
        xml_args = {"model_name": escape(names[what]), "description": escape(desc), "version": __version__,
                    "interfaces": _interfaces_xml(model_id, me, cs, c_files, variable_step=what == "plant"), "stop_time": "1.0",
                    "step_size": repr(step), "units": _unit_definitions([v.unit for v in vs if v.unit]),
                    "variables": _variables_xml(vs), "structure": _structure_xml(vs)}
        # the GUID: a hash of the description (GUID left out) and of every source
        h = hashlib.sha256(_fill("fmu_model_description.xml", guid="", **xml_args).encode())
        for f in sorted(src.iterdir()):
            h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
        guid = "{" + str(uuid.UUID(bytes=h.digest()[:16], version=4)) + "}"
        xml = _fill("fmu_model_description.xml", guid=guid, **xml_args)
        (src / "fmu_guid.h").write_text(f'/* the GUID of modelDescription.xml */\n#define FMU_GUID "{guid}"\n')
        plat, suffix = platform_dir()
        lib = Path(tmp) / f"{model_id}{suffix}"
        built, reason, build = _compile(src, c_files, lib)
        binary = f"binaries/{plat}/{model_id}{suffix}" if built else None
        note = (f"This FMU holds a binary for {plat} ({binary}), compiled with {build['compiler']} "
                f"and `{' '.join(FLAGS)}`." if built else
                f"This FMU holds no binary: heli-sym found no C compiler when writing it ({reason}).")
        rows = "\n".join(f"| `{v.name}` | {i} | {v.causality} | {v.variability} | {v.unit or ''} | "
                         f"{'' if v.start is None else _fmt(v.start)} | {v.description} |" for i, v in enumerate(vs))
        readme = _fill("fmu_README.md", **vals, title=desc, types=" and ".join(types), config_hash=cfg.hash[:12],
                       guid=guid, semantics=_SEMANTICS[what], variable_rows=rows, c_files=" ".join(c_files),
                       model_sources=_model_sources(what), binary_note=note)
        (src / "README.md").write_text(readme, encoding="utf-8")
        entries = [("modelDescription.xml", xml.encode())]
        entries += [(f"sources/{f.name}", f.read_bytes()) for f in sorted(src.iterdir())]
        if built:
            entries.append((binary, lib.read_bytes()))
        buf = _io.BytesIO()
        with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name, data in entries:
                zi = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
                zi.external_attr = (0o755 if name.startswith("binaries/") else 0o644) << 16
                zi.compress_type = zipfile.ZIP_DEFLATED
                zf.writestr(zi, data)
        out_path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out_path, buf.getvalue())
    warning = None if built else (f"no C compiler found: {out_path} holds the FMU's sources but no binary for {plat} "
                                  f"(build it from its sources/, README.md there)")
    return {"path": str(out_path), "what": what, "model_identifier": model_id, "types": types, "guid": guid,
            "platform": plat, "binary": binary, "warning": warning,
            "rate_hz": None if what == "plant" else rate, "sample_period_s": None if what == "plant" else 1.0 / rate,
            "variables": {v.name: v.causality for v in vs}, "files": [n for n, _ in entries], "build": build}


def _max_substep() -> float:
    from .sampled import MAX_SUBSTEP

    return MAX_SUBSTEP


def _model_sources(what: str) -> str:
    return {"plant": "`heli_plant.c`/`.h` are the plant (heli-sym's embedded plant, CasADi's code for the symbolic "
                     "model).",
            "controller": "`heli_ctrl.c`/`.h`, `heli_ctrl_fn.c`/`.h` and `heli_ctrl_config.h` are heli-sym's "
                          "embedded controller (`heli-sym export controller`).",
            "closed-loop": "`heli_ctrl*` are heli-sym's embedded controller, `heli_plant.c`/`.h` its embedded "
                           "plant."}[what]


__all__ = ["DEFAULT_RATE_HZ", "FLAGS", "MODEL_IDENTIFIERS", "WHATS", "closed_loop_variables", "controller_variables",
           "export_fmu", "plant_variables", "platform_dir"]
