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
def cbackend(_cache_dir):
    from heli_sym.sim.c_backend import CBackend
    return CBackend()
