"""The study scripts still run against the package: each imports (its module-level setup runs),
and the shared metrics work on a short run of the C backend. The studies themselves take
5-25 s each and are run by hand (studies/README.md)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

STUDIES = Path(__file__).resolve().parents[1] / "studies"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, STUDIES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", sorted(p.stem for p in STUDIES.glob("study_*.py")))
def test_study_imports(name, monkeypatch):
    monkeypatch.syspath_prepend(str(STUDIES))
    mod = _load(name)
    assert callable(getattr(mod, "main", None)), f"{name} has no main()"


def test_shared_metrics_on_a_short_run(monkeypatch, cbackend):
    monkeypatch.syspath_prepend(str(STUDIES))
    C = _load("_common")
    monkeypatch.setattr(C, "backend", lambda spec=None: cbackend)
    res = C.run(C.load_cfg("default"), 12.0)
    out = C.tracking(res)
    assert out["status"] == "ok" and np.isfinite(out["e1_rms"]) and 0 < out["share_net1"] <= 1.5
    assert out["e1_floor"] <= out["e1_rms"] * 1.0001


def test_study_helpers_follow_the_network_specification(monkeypatch):
    """The studies take the networks' inputs and centres from the configuration: how network 2
    takes the azimuth, and the lattice's last centre lo + (c - 1) spacing."""
    monkeypatch.syspath_prepend(str(STUDIES))
    C = _load("_common")
    assert C.azimuth_input(C.load_cfg("default")) == "phase"
    assert C.azimuth_input(C.load_cfg("printed")) == "raw"
    assert C.azimuth_input(C.load_cfg("sincos")) == "phase (cos, sin)"
    cfg = C.load_cfg("default", ["network.centres1=[2, 3, 4, 5, 3, 3, 3]"])
    lo, hi = C.lattice_bounds(cfg.lattices[0], cfg.networks[0].centres)
    np.testing.assert_allclose(np.column_stack([lo, hi]), np.array(cfg.network.ranges1), rtol=1e-12, atol=1e-15)


def test_network_output_contracts_lattices_of_any_centres(monkeypatch, rng):
    """W^T S(z) by Kronecker contraction (heli_sym.learning.network_output, the studies'
    net_output) against the sum over every node, for centres that differ per input."""
    import itertools

    monkeypatch.syspath_prepend(str(STUDIES))
    C = _load("_common")
    centres = (2, 4, 3)
    lat = np.array([[0.0, 1.0, 0.8], [-1.0, 0.5, 0.4], [2.0, 0.3, 0.3]])
    W, Z = rng.normal(size=24), rng.normal(size=(9, 3)) + np.array([0.5, -0.2, 2.3])
    ref = [sum(w * np.prod([np.exp(-((z[d] - (lat[d, 0] + k[d] * lat[d, 1])) / lat[d, 2]) ** 2) for d in range(3)])
               for w, k in zip(W, itertools.product(*(range(c) for c in centres)))) for z in Z]
    np.testing.assert_allclose(C.net_output(W, lat, Z, centres, chunk=4), ref, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="centres"):
        C.net_output(W, lat, Z, (3, 3, 3))


def test_tolerance_study_compares_with_its_own_shapes_reference(monkeypatch):
    """study_tolerance: the period means pick each period's samples, and every run's weights are
    compared with the reference run of its own yaw shape (relative 2-norm)."""
    monkeypatch.syspath_prepend(str(STUDIES))
    T = _load("study_tolerance")
    from heli_sym.learning import period_window

    w_t = np.arange(0.0, period_window(2)[1] + 1.0, 1.0)
    # 3 from the last sample before period 2 on: period 2 sees only 3, period 1 its last 2 s
    W = np.where((w_t >= np.floor(period_window(2)[0]))[:, None], 3.0, 1.0) * np.ones((w_t.size, 4))
    m1, m2 = T._period_means(w_t, W, 2)
    assert np.allclose(m2, 3.0) and 1.0 <= m1[0] < 1.1   # period 1 ends where period 2 starts

    def row(shape, tol, w):
        w = np.asarray(w, dtype=float)
        return {"shape": shape, "tol": tol, "e1_rms_78": 1.0, "e2_rms_78": 2.0,
                "series": {k: w for k in ("W1_78", "W2_78", "W1_end", "W2_end", "W2_mean_last")}}
    rows = [row("paper", "reference", [1, 0]), row("paper", "default", [1, 1]),
            row("periodic", "reference", [0, 2]), row("periodic", "default", [0, 3])]
    T.compare(rows)
    assert rows[1]["err_W2_end"] == pytest.approx(1.0) and rows[3]["err_W2_end"] == pytest.approx(0.5)
    assert rows[0]["err_W2_end"] == 0.0 and rows[1]["dev_e2_rms_78"] == 0.0
