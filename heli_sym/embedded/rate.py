"""The sample rate a configuration's controller needs, estimated from its fastest mode."""

from __future__ import annotations

import math
from functools import lru_cache
from numbers import Real

import numpy as np

from ..errors import ConfigError


def validate_rate(rate_hz) -> float:
    """``rate_hz`` as a float, or ConfigError unless it is a finite positive number (Hz)."""
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, Real) or not math.isfinite(rate_hz) or rate_hz <= 0:
        raise ConfigError(f"--rate: must be a positive number of Hz, got {rate_hz!r}")
    return float(rate_hz)


def fastest_mode(cfg) -> float:
    """The largest |Re lambda| (1/s) of the plant-controller block of the closed loop with the
    networks' outputs frozen (the generated step's Jacobian ``Jpp``, from the symbolic model), on
    the reference at t = 10 s with the rotor at its hover equilibrium and zero network outputs."""
    return _fastest(cfg.hash, cfg)


@lru_cache(maxsize=16)
def _fastest(_key: str, cfg) -> float:
    from ..control.closed_loop import closed_loop
    from ..model.derivations import derive
    from ..model.plant import Plant

    inp = cfg.packed
    cl = closed_loop(cfg.networks)
    t = 10.0
    r = np.asarray(cl.ref_fn(t, inp["pc"])).ravel()
    dq3 = derive(Plant.from_config(cfg)).equilibrium()["dq3"]
    xp = np.array([r[0], r[3], 0.0, r[1], r[4], dq3, dq3])
    P = (inp["pp"], inp["pc"], inp["lat1"], inp["lat2"], inp["pm"])
    Jpp = np.asarray(cl.jac_fn(t, xp, 0.0, 0.0, *P)[0])
    return float(np.max(np.abs(np.linalg.eigvals(Jpp).real)))


def robust_mode(cfg) -> float:
    """``fastest_mode`` with both networks switched off (both robust terms act, as outside the
    networks' domain: their slopes f_iU^2 / omega_i add to the feedback gains)."""
    off = cfg.replace({"controller.r11": 1e-9, "controller.r12": 2e-9, "controller.r21": 1e-9, "controller.r22": 2e-9})
    return fastest_mode(off)


def minimum_rate(cfg) -> tuple[float, float]:
    """(estimated minimum sample rate in Hz, the fastest mode's |Re lambda| in 1/s): a sampled
    feedback u_k = -K x_k on x' = -lambda x is stable only for T lambda < 2, so the rate must
    exceed lambda / 2. An estimate: the study (studies/study_sample_rate.py) measures the true
    limit of the whole loop."""
    lam = fastest_mode(cfg)
    return lam / 2.0, lam


def lowest_passing_rate(passes, lo: float, hi: float, tol: float = 1.05) -> tuple[float, float, list]:
    """(the highest failing rate, the lowest passing rate, the trials [(rate, passed)]) of a test
    ``passes(rate)`` that holds from some rate on (Hz): the bracket [lo, hi] widened by 4x steps
    until it brackets, then bisected on a log scale until hi / lo <= ``tol``. The highest
    failing rate is 0 if the test passes down to 1 Hz, the lowest passing one inf if it fails up
    to 2 MHz."""
    trials = []

    def t(rate):
        ok = bool(passes(rate))
        trials.append((rate, ok))
        return ok

    while not t(hi):
        lo, hi = hi, hi * 4
        if hi > 2e6:
            return lo, math.inf, trials
    while t(lo):
        hi, lo = lo, lo / 4
        if lo < 1.0:
            return 0.0, hi, trials
    while hi / lo > tol:
        mid = math.sqrt(lo * hi)
        if t(mid):
            hi = mid
        else:
            lo = mid
    return lo, hi, trials

