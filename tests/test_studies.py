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
    monkeypatch.setattr(C, "backend", lambda: cbackend)
    res = C.run(C.load_cfg("default"), 12.0)
    out = C.tracking(res)
    assert out["status"] == "ok" and np.isfinite(out["e1_rms"]) and 0 < out["share_net1"] <= 1.5
    assert out["e1_floor"] <= out["e1_rms"] * 1.0001
