"""The closed loop generated into self-contained C, compiled once and cached by content hash.

Modules, in the order they build on each other:

- ``ctext``: the kernels' C templates (``templates/kernels/``), loaded and filled in;
- ``layout``: the weights' blocked layout in the driver and the regressors' Kronecker split;
- ``kernels``: the C kernels (Gaussians, switching, contraction, factors, a stage's W^T S);
- ``algebra``: straight-line CasADi around them (Kronecker and Gram products, the 7 x 7
  inverse, shared reciprocals);
- ``lanes``: an SX function at several values at once as a vectorized C kernel;
- ``step``: the generated ROS34PW2 step and the other generated functions (``functions()``);
- ``emit``: writing the generated sources and scenario.h (``generate``, ``scenario_header``);
- ``build``: compiling them into a cached shared library (``build_library``).
"""

from .algebra import inverse_7, kron, shared_reciprocals
from .build import CFLAGS, build_library, cache_dir, compiler, source_hash
from .emit import generate, scenario_header
from .lanes import lanes_kernel
from .layout import node_order, padded, positions
from .step import functions

__all__ = ["CFLAGS", "build_library", "cache_dir", "compiler", "functions", "generate", "inverse_7", "kron",
           "lanes_kernel", "node_order", "padded", "positions", "scenario_header", "shared_reciprocals", "source_hash"]
