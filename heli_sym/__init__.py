"""heli-sym: symbolic modelling, analysis and C code generation of the 3-DOF VARIO helicopter
under the global RBF neural controller of Jiang, Yang, Dai and Ren.

The public API (docs/architecture.md shows where each piece lives):

>>> import heli_sym
>>> cfg = heli_sym.load_config("default", {"controller.k1": 2.0})
>>> d = heli_sym.derive(heli_sym.Plant())
>>> round(d.equilibrium()["dq3"], 2)
-124.71
"""

from importlib import import_module

from .version import __version__

# name -> module that defines it. Imported on first use, so that `import heli_sym` (and the
# command line's start) does not pay for CasADi, python-control and SciPy until they are needed.
_API = {
    "load_config": ".config", "Config": ".config", "Plant": ".model.plant", "derive": ".model.derivations",
    "Derivations": ".model.derivations", "linearize": ".model.analysis", "simulate": ".api", "Result": ".sim.results",
    "learn": ".api", "Knowledge": ".knowledge", "analyze": ".api", "Analysis": ".api",
    "NetworkSpec": ".control.networks", "Network": ".control.networks",
}
__all__ = ["load_config", "Config", "Plant", "derive", "Derivations", "linearize", "simulate", "Result",
           "learn", "Knowledge", "analyze", "Analysis", "NetworkSpec", "Network", "__version__"]


def __getattr__(name: str):
    if name in _API:
        value = getattr(import_module(_API[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'heli_sym' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
