import os

# One BLAS thread: the suite runs several processes on 2 cores, and OpenBLAS's spinning
# worker threads then slow every NumPy call by an order of magnitude.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import pytest

from heli_sym.model.plant import plant


@pytest.fixture(scope="session")
def P():
    return plant()


@pytest.fixture(scope="session")
def pvec(P):
    return P.pvec()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory):
    """Compile the generated library once per test session into a private cache."""
    import os
    d = tmp_path_factory.mktemp("heli-cache")
    old = os.environ.get("HELI_SYM_CACHE")
    os.environ["HELI_SYM_CACHE"] = str(d)
    yield d
    if old is None:
        os.environ.pop("HELI_SYM_CACHE", None)
    else:
        os.environ["HELI_SYM_CACHE"] = old


@pytest.fixture(scope="session")
def paper_quick():
    """(runs, claims, analysis) of the reproduction's quick plan (heli_sym.reports.paper.collect,
    14 s horizons, two gains), run once per session: the figure checks and the CLI's report
    writing (tests/test_figures.py, tests/test_paper.py) share it."""
    from heli_sym.reports import paper

    return paper.collect(workers=2, progress=False, quick=True)


@pytest.fixture(scope="session")
def cbackend(backend_for):
    from heli_sym.config import load_config
    return backend_for(load_config().networks)


# --- network specifications of several shapes (size-generic tests) ------------------------------
# the lattice range of each signal: the default configuration's where it has one
_EXTRA_RANGES = {"q3": [-3.2, 3.2], "sin_psi": [-1.0, 1.0], "q2d": [-0.6, 0.6]}
SPEC_SHAPES = {
    # name: (inputs1, centres1, inputs2, centres2)
    "default": None,
    "2c-3in": (["q1", "dq1", "q1d"], 2, ["tau1", "q2", "dq2", "q2d"], 2),
    "5c-2in": (["q1", "dq1"], 5, ["q2", "dq2d"], 5),
    "phases": (["q1", "dq1", "q1d", "dq1d"], 3, ["tau1", "q2", "dq2", "q2d", "cos_psi", "sin_psi", "dq3"], 3),
    "mixed-small2": (["q1", "dq1", "dq3", "ddq3", "q1d", "dq1d", "ddq1d"], 3, ["q2", "dq2", "q2d"], [2, 3, 4]),
}


def spec_config(name: str, extra=None):
    """The default configuration with the networks of ``SPEC_SHAPES[name]`` (ranges per signal
    taken from the default's), plus overrides ``extra``."""
    from heli_sym import config

    base = config.load_config()
    shape = SPEC_SHAPES[name]
    if shape is None:
        return base.replace(extra or {})
    ranges = dict(_EXTRA_RANGES)
    for n in (1, 2):
        ranges |= {k: list(v) for k, v in zip(getattr(base.network, f"inputs{n}"), getattr(base.network, f"ranges{n}"))}
    in1, c1, in2, c2 = shape
    over = {"network.inputs1": in1, "network.centres1": c1, "network.ranges1": [ranges[k] for k in in1],
            "network.inputs2": in2, "network.centres2": c2, "network.ranges2": [ranges[k] for k in in2]}
    return base.replace(over | (extra or {}))


_BACKENDS = {}


@pytest.fixture(scope="session")
def backend_for(_cache_dir):
    """A function spec -> the CBackend of that specification (built once per session)."""
    from heli_sym.sim.c_backend import CBackend

    def get(spec):
        if spec not in _BACKENDS:
            _BACKENDS[spec] = CBackend(spec)
        return _BACKENDS[spec]
    return get
