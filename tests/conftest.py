import numpy as np
import pytest

from heli_sym.model import plant


@pytest.fixture(scope="session")
def P():
    return plant()


@pytest.fixture(scope="session")
def pvec(P):
    return P.pvec()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
