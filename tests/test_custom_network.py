"""A network written by a user in a TOML file (examples/my_networks.toml) through the commands:
simulate and learn with both backends (which agree), paper on it, and its knowledge refused by
a controller with other networks."""

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
TOML = ROOT / "examples" / "my_networks.toml"


def _cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "heli_sym.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def runs(tmp_path_factory, _cache_dir):
    d = tmp_path_factory.mktemp("custom")
    out = {}
    for be in ("c", "numpy"):
        r = _cli("simulate", "--config", str(TOML), "--t-final", "0.4", "--backend", be, "--out", str(d / be),
                 "--quiet")
        assert r.returncode == 0, r.stderr
        out[be] = d / be
    return out


def test_simulate_with_both_backends_agrees(runs):
    states = {}
    for be, d in runs.items():
        s = json.loads((d / "summary.json").read_text())
        assert s["status"] == "ok"
        with h5py.File(d / "results.h5") as f:
            spec = json.loads(f.attrs["network_spec"])
            states[be] = f["final_state"][()]
        assert spec["inputs2"][-1] == "sin_psi" and spec["centres2"][1] == 5 and spec["centres1"] == [4] * 4
        assert states[be].size == 7 + 4**4 + 5 * 3**6
    np.testing.assert_allclose(states["c"][:7], states["numpy"][:7], rtol=1e-8, atol=1e-10)
    w = np.max(np.abs(states["numpy"][7:]))
    assert w > 0
    np.testing.assert_allclose(states["c"][7:], states["numpy"][7:], rtol=0, atol=1e-8 * w)


@pytest.mark.parametrize("backend", ["c", "numpy"])
def test_learn_with_both_backends_and_the_knowledge_fits_only_its_networks(backend, tmp_path, _cache_dir):
    kn = tmp_path / "k.h5"
    r = _cli("learn", "--config", str(TOML), "--t-final", "0.5", "--window", "0.2:0.5", "--backend", backend, "--out",
             str(kn), "--quiet")
    assert r.returncode == 0, r.stderr
    with h5py.File(kn) as f:
        assert f["W1_bar"].shape == (4**4,) and f["W2_bar"].shape == (5 * 3**6,)
    # the default controller has other networks: refused, one line naming the field, exit 6
    r = _cli("simulate", "--set", 'controller.kind="learned"', "--knowledge", str(kn), "--t-final", "0.1",
             "--out", str(tmp_path / "o"), "--quiet")
    assert r.returncode == 6 and len(r.stderr.strip().splitlines()) == 1 and "network.inputs1" in r.stderr, r.stderr


def test_paper_runs_on_a_network_of_ones_own(tmp_path, _cache_dir):
    out = tmp_path / "report"
    r = _cli("paper", "--config", str(TOML), "--quick", "--quiet", "--out", str(out), timeout=900)
    assert r.returncode == 0, r.stderr
    claims = json.loads((out / "claims.json").read_text())
    assert claims["config"] == "my-networks" and claims["networks"]["default"]["inputs2"][-1] == "sin_psi"
    text = (out / "REPORT.md").read_text()
    assert "4^4 = 256 nodes" in text
