"""heli-sym: symbolic modelling, analysis and C code generation of the 3-DOF VARIO helicopter
under the global RBF neural controller of Jiang, Yang, Dai and Ren.

The public API (docs/architecture.md shows where each piece lives):

>>> import heli_sym
>>> cfg = heli_sym.load_config("default", {"controller.k1": 2.0})
>>> d = heli_sym.derive(heli_sym.Plant())
>>> round(d.equilibrium()["dq3"], 2)
-124.71
"""

__version__ = "0.1.0"

from .api import Analysis, analyze, learn, simulate  # noqa: E402
from .config import Config, load_config  # noqa: E402
from .knowledge import Knowledge  # noqa: E402
from .model.analysis import linearize  # noqa: E402
from .model.derivations import Derivations, derive  # noqa: E402
from .model.plant import Plant  # noqa: E402
from .sim.results import Result  # noqa: E402

__all__ = ["load_config", "Config", "Plant", "derive", "Derivations", "linearize", "simulate", "Result",
           "learn", "Knowledge", "analyze", "Analysis", "__version__"]
