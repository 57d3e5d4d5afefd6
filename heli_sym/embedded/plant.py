"""The plant in C for the embedded target and the sampled-data simulation: ``heli_plant.h`` and
``heli_plant.c`` (C99, no heap, no static mutable state, libm only).

The accelerations are CasADi's generated code for the symbolic model
(:mod:`heli_sym.model.plant`, the single source of truth): both D variants, blended by the flag
``d_printed`` as :meth:`heli_sym.control.closed_loop.ClosedLoop._forward` blends them (0
christoffel, 1 printed), the parameters an input. Only ``heli_plant_p0`` and
``heli_plant_d_printed`` (the configuration's true plant) depend on the configuration.

The C API (``heli_plant.h``)::

    #define HELI_PLANT_NX 6     q1 q2 q3 dq1 dq2 dq3 (m, rad, rad, m/s, rad/s, rad/s)
    #define HELI_PLANT_NU 2     tau1, tau2 (1)
    #define HELI_PLANT_NP 16    len(PARAMETERS)
    extern const double heli_plant_p0[HELI_PLANT_NP];
    extern const double heli_plant_d_printed;
    void heli_plant_deriv(const double *p, double d_printed, const double x[6], const double tau[2],
                          double xdot[6]);
    void heli_plant_hold(const double *p, double d_printed, double x[6], const double tau[2],
                         double T, int n);          classical RK4, n substeps of T / n

Also here: :func:`compile_library`, the content-hashed build of a set of C sources into a
shared library in :func:`heli_sym.codegen.build.cache_dir` (the sampled-data simulation's, and
the tests' of the plant alone).
"""

from __future__ import annotations

import os
import re
import tempfile
from functools import lru_cache
from pathlib import Path
from string import Template

import casadi as ca

from ..errors import BuildError
from ..model.plant import PARAMETERS, plant
from ..version import __version__

TEMPLATES = Path(__file__).parent / "templates"
PREFIX = "heli_plant_"
GEN_NAME = "heli_plant_xdot_gen"   # the generated function (static in heli_plant.c)


def xdot_function() -> ca.Function:
    """``(x[6], tau[2], p[NP], d_printed) -> xdot[6]``: the plant's state derivative, both D
    variants blended by ``d_printed`` (0 christoffel, 1 printed), from the symbolic model."""
    x, tau = ca.SX.sym("x", 6), ca.SX.sym("tau", 2)
    p, fl = ca.SX.sym("p", len(PARAMETERS)), ca.SX.sym("d_printed")
    ddq = []
    for v in ("christoffel", "printed"):
        P = plant(v)
        ddq.append(ca.substitute(P.ddq, ca.vertcat(P.q, P.dq, P.tau, P.p), ca.vertcat(x[:3], x[3:], tau, p)))
    xdot = ca.vertcat(x[3:], (1 - fl) * ddq[0] + fl * ddq[1])
    return ca.Function("xdot", [x, tau, p, fl], [ca.cse(xdot)], ["x", "tau", "p", "d_printed"], ["xdot"])


def _extract(text: str) -> str:
    """From CasADi's generated file: its scalar helpers and the function body, renamed into the
    ``heli_plant_`` namespace and made static (the exported wrappers, sparsity tables and version
    functions dropped: unused, they would warn under -Wall -Wextra), unused work arguments
    cast to void."""
    helpers = re.findall(r"^casadi_real casadi_(\w+)\(.*$", text, flags=re.MULTILINE)
    body = re.search(r"^static int casadi_f0\(.*?\n\}\n", text, flags=re.MULTILINE | re.DOTALL)
    if body is None:
        raise BuildError("the plant's generated C has an unexpected form (no casadi_f0); CasADi version?")
    out = [re.sub(r"^casadi_real ", "static casadi_real ", line)
           for line in text.splitlines() if re.match(r"^casadi_real casadi_\w+\(", line)]
    f0 = re.sub(r"\n  return 0;\n\}\n$", "\n  (void)iw; (void)w; (void)mem;\n  return 0;\n}\n", body.group(0))
    if "(void)iw" not in f0:
        raise BuildError("the plant's generated C has an unexpected form (casadi_f0 does not end in return 0)")
    out.append(f0.rstrip("\n"))
    code = "\n".join(out)
    code = code.replace("casadi_f0", GEN_NAME)
    for h in helpers:
        code = re.sub(rf"\bcasadi_{h}\b", f"{PREFIX}{h}", code)
    code = code.replace("casadi_real", "double").replace("casadi_int", "long long int")
    if re.search(r"\bcasadi_\w+", code):
        raise BuildError(f"the plant's generated C uses CasADi symbols not handled: "
                         f"{sorted(set(re.findall(r'casadi_[a-z0-9_]+', code)))}")
    return code


@lru_cache(maxsize=1)
def generated_code() -> tuple[str, dict[str, int]]:
    """The C of :func:`xdot_function` (CasADi CodeGenerator, in a temporary directory) and its
    work sizes ``sz_arg``, ``sz_res``, ``sz_iw``, ``sz_w`` (each at least 1: C has no empty arrays)."""
    f = xdot_function()
    cg = ca.CodeGenerator("heli_plant_gen.c", {"with_header": False, "casadi_real": "double",
                                               "casadi_int": "long long int", "prefix": PREFIX,
                                               "verbose": False, "indent": 2})
    cg.add(f)
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="heli-plant-") as tmp:
        try:
            os.chdir(tmp)
            cg.generate()
        finally:
            os.chdir(cwd)
        text = (Path(tmp) / "heli_plant_gen.c").read_text()
    sizes = {"sz_arg": f.sz_arg(), "sz_res": f.sz_res(), "sz_iw": f.sz_iw(), "sz_w": f.sz_w()}
    return _extract(text), {k: max(int(v), 1) for k, v in sizes.items()}


def _fill(name: str, **values) -> str:
    return Template((TEMPLATES / name).read_text(encoding="utf-8")).substitute({k: str(v) for k, v in values.items()})


def write_plant(cfg, out_dir: Path | str) -> list[Path]:
    """Write ``heli_plant.h`` and ``heli_plant.c`` for the configuration ``cfg`` (a
    :class:`heli_sym.Config`: its plant constants and D variant become ``heli_plant_p0`` and
    ``heli_plant_d_printed``) into ``out_dir``; return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    code, sizes = generated_code()
    pp = [float(v) for v in cfg.packed["pp"]]
    d = 1.0 if cfg.plant.d_variant == "printed" else 0.0
    common = {"config": cfg.name, "d_variant": cfg.plant.d_variant, "version": __version__}
    h = _fill("plant.h", np=len(PARAMETERS), pnames=" ".join(PARAMETERS), **common)
    c = _fill("plant.c", p0=", ".join(repr(v) for v in pp), d_printed=repr(d), generated=code, **sizes, **common)
    paths = [out / "heli_plant.h", out / "heli_plant.c"]
    paths[0].write_text(h)
    paths[1].write_text(c)
    return paths


# --- building ------------------------------------------------------------------------------------
def compile_library(files: list[Path], stem: str) -> tuple[Path, dict]:
    """Compile the ``*.c`` among ``files`` into the cached library ``lib<stem>-<key>.so``
    (:func:`heli_sym.codegen.build.cached_library`: keyed by the sources, compiler and flags,
    locked, atomic, with the read-only and temporary-cache fallbacks of every build)."""
    from ..codegen.build import cached_library

    return cached_library(list(files), stem)


def plant_library(cfg) -> tuple[Path, dict]:
    """The plant of ``cfg`` alone compiled into a shared library (cached): ``heli_plant_deriv``,
    ``heli_plant_hold`` and the constants, for tests and for calling from Python."""
    with tempfile.TemporaryDirectory(prefix="heli-plant-") as tmp:
        return compile_library(write_plant(cfg, tmp), "heli-plant")


def load_plant(cfg):
    """The plant library of ``cfg`` loaded with ctypes, its functions' signatures set."""
    import ctypes

    lib = ctypes.CDLL(str(plant_library(cfg)[0]))
    set_plant_signatures(lib)
    return lib


def set_plant_signatures(lib) -> None:
    """ctypes signatures of heli_plant.h's functions in ``lib``."""
    import ctypes

    D = ctypes.POINTER(ctypes.c_double)
    lib.heli_plant_deriv.restype = None
    lib.heli_plant_deriv.argtypes = [D, ctypes.c_double, D, D, D]
    lib.heli_plant_hold.restype = None
    lib.heli_plant_hold.argtypes = [D, ctypes.c_double, D, D, ctypes.c_double, ctypes.c_int]


__all__ = ["write_plant", "xdot_function", "generated_code", "compile_library", "plant_library", "load_plant",
           "set_plant_signatures"]
