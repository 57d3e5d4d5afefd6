"""The sample rate a configuration's controller needs, estimated from its fastest mode."""

from __future__ import annotations

from functools import lru_cache

import numpy as np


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


def minimum_rate(cfg) -> tuple[float, float]:
    """(estimated minimum sample rate in Hz, the fastest mode's |Re lambda| in 1/s): a sampled
    feedback u_k = -K x_k on x' = -lambda x is stable only for T lambda < 2, so the rate must
    exceed lambda / 2. An estimate: the study (studies/study_sample_rate.py) measures the true
    limit of the whole loop."""
    lam = fastest_mode(cfg)
    return lam / 2.0, lam
