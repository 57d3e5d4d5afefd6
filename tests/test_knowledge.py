"""Stored knowledge: format, verification, mismatch; the learned controller uses it."""

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import spec_config
from heli_sym import config, knowledge
from heli_sym.errors import ConfigError, DataError


@pytest.fixture
def kfile(tmp_path, rng):
    cfg = config.load_config()
    n1, n2 = cfg.networks.nodes
    W1, W2 = rng.normal(size=n1) * 1e-5, rng.normal(size=n2) * 1e-5
    p = knowledge.save(tmp_path / "k.h5", W1, W2, cfg, knowledge.default_windows(78.0))
    return p, W1, W2, cfg


def test_roundtrip(kfile):
    p, W1, W2, cfg = kfile
    k = knowledge.load(p, cfg)
    np.testing.assert_array_equal(k.W1, W1)
    np.testing.assert_array_equal(k.W2, W2)
    assert k.config.plant.m11 == 7.5
    assert k.windows[1] == (42.0, 78.0)


def test_altered_file_is_detected(kfile):
    p, *_ = kfile
    with h5py.File(p, "r+") as f:
        f["W2_bar"][5] += 1e-9
    with pytest.raises(DataError, match="hash mismatch"):
        knowledge.load(p)


def test_truncated_file_is_detected(kfile):
    p, *_ = kfile
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 3])
    with pytest.raises(DataError, match="corrupt or truncated"):
        knowledge.load(p)


def test_other_lattice_is_refused(kfile):
    p, _, _, _ = kfile
    other = config.load_config(sets=["network.ranges1=[[-0.5, -0.1], [-0.1, 0.1], [-135.0, -115.0], [-30.0, 30.0], "
                              "[-0.45, -0.15], [-0.015, 0.015], [-0.0015, 0.0015]]"])
    # a mismatched file: exit status 6 (docs/exit-status.md), naming what differs
    with pytest.raises(DataError, match="another lattice.*network 1, input 0: its range differs.*ranges1"):
        knowledge.load(p, other)
    with pytest.raises(DataError, match="another lattice.*network 1, input 0: its width differs.*width1"):
        knowledge.load(p, config.load_config(sets=["network.width1=2.0"]))



def test_other_networks_are_refused_naming_the_field(kfile):
    """Knowledge learned with other network inputs or centres: one line naming the first
    differing field of the specification (exit status 6)."""
    p, _, _, _ = kfile
    with pytest.raises(DataError, match=r"learned with other networks: network\.inputs2 = .*cos_psi.*the controller "
                                        r"has .*sin_psi") as exc:
        knowledge.load(p, config.load_config("sincos"))
    assert "\n" not in str(exc.value) and exc.value.exit_status == 6
    with pytest.raises(DataError, match=r"network\.inputs2 = .*\"cos_psi\".*the controller has .*\"q3\""):
        knowledge.load(p, config.load_config("printed"))
    with pytest.raises(DataError, match=r"network\.centres1 = \[3, 3, 3, 3, 3, 3, 3\], the controller has \[2, 3,"):
        knowledge.load(p, config.load_config(sets=["network.centres1=[2, 3, 3, 3, 3, 3, 3]"]))
    # check_fits on a Knowledge in memory, the same message without a path
    kn = knowledge.load(p)
    with pytest.raises(DataError, match=r"^knowledge file '.*': learned with other networks: network\.inputs2"):
        knowledge.check_fits(kn, config.load_config("sincos"))


def test_the_file_stores_the_specification(kfile):
    p, _, _, cfg = kfile
    with h5py.File(p) as f:
        assert int(f.attrs["format_version"]) == 2 and "q3_input" not in f.attrs
        assert json.loads(f.attrs["network_spec"]) == cfg.networks.to_dict()
    assert knowledge.load(p).spec == cfg.networks


def test_the_specification_is_in_the_hash_and_must_match_the_configuration(kfile):
    p, *_ = kfile
    other = json.dumps(config.load_config("sincos").networks.to_dict(), sort_keys=True)
    with h5py.File(p, "r+") as f:
        f.attrs["network_spec"] = other
    with pytest.raises(DataError, match="hash mismatch"):
        knowledge.load(p)
    with h5py.File(p, "r+") as f:   # re-hashed: the attribute now contradicts the stored configuration
        d = [f[k][()] for k in ("W1_bar", "W2_bar", "lat1", "lat2")]
        attrs = {k: (f.attrs[k].item() if hasattr(f.attrs[k], "item") else f.attrs[k]) for k in knowledge._HASHED[2]}
        f.attrs["sha256"] = knowledge._digest(*d, attrs)
    with pytest.raises(DataError, match=r"network_spec attribute contradicts its configuration \(network\.inputs2\)"):
        knowledge.load(p)


@pytest.mark.parametrize("shape", ["2c-3in", "mixed-small2"])
def test_knowledge_of_other_specifications_roundtrips(tmp_path, rng, shape):
    cfg = spec_config(shape)
    n1, n2 = cfg.networks.nodes
    W1, W2 = rng.normal(size=n1), rng.normal(size=n2)
    p = knowledge.save(tmp_path / "k.h5", W1, W2, cfg, [(1.0, 2.0), (1.0, 2.0)])
    kn = knowledge.load(p, cfg)
    np.testing.assert_array_equal(kn.W2, W2)
    assert kn.spec == cfg.networks and kn.lattices[1].shape == (cfg.networks.dims[1], 3)
    field = config.load_config().networks.difference(cfg.networks)
    with pytest.raises(DataError, match=f"learned with other networks: {field} = "):
        knowledge.load(p, config.load_config())
    with pytest.raises(DataError, match=f"W1 has shape \\({n1 + 1},\\), network 1 has {n1:,} nodes"):
        knowledge.save(tmp_path / "bad.h5", np.zeros(n1 + 1), W2, cfg, [(1.0, 2.0), (1.0, 2.0)])


def _write_v1(path, cfg, W1, W2, q3_input: str) -> None:
    """A knowledge file as heli-sym wrote it before the networks were a specification (format
    version 1: no network fields but q3_input in the stored configuration, a q3_input attribute)."""
    stored = cfg.to_dict()
    for k in ("inputs1", "inputs2", "centres1", "centres2", "max_weight_mb"):
        stored["network"].pop(k)
    stored["network"]["q3_input"] = q3_input
    attrs = {"format": knowledge.FORMAT, "format_version": 1, "config": json.dumps(stored, sort_keys=True),
             "q3_input": q3_input, "windows": json.dumps([[10.0, 78.0], [42.0, 78.0]]), "heli_sym_version": "0.1.0"}
    lat1, lat2 = cfg.lattices
    with h5py.File(path, "w") as f:
        for k, v in (("W1_bar", W1), ("W2_bar", W2), ("lat1", lat1), ("lat2", lat2)):
            f.create_dataset(k, data=v)
        for k, v in attrs.items():
            f.attrs[k] = v
        f.attrs["sha256"] = knowledge._digest(W1, W2, lat1, lat2, attrs)


def test_a_version_1_file_is_read_with_the_default_specification(tmp_path, rng):
    cfg = config.load_config()
    n1, n2 = cfg.networks.nodes
    W1, W2 = rng.normal(size=n1), rng.normal(size=n2)
    _write_v1(tmp_path / "old.h5", cfg, W1, W2, "phase")
    kn = knowledge.load(tmp_path / "old.h5", cfg)       # q3_input = "phase": today's default networks
    assert kn.spec == cfg.networks
    np.testing.assert_array_equal(kn.W2, W2)
    _write_v1(tmp_path / "raw.h5", cfg, W1, W2, "raw")  # q3 raw: network 2 takes q3 in place of cos_psi
    kn = knowledge.load(tmp_path / "raw.h5")
    assert kn.spec.net2.inputs == tuple("q3" if v == "cos_psi" else v for v in cfg.networks.net2.inputs)
    with pytest.raises(DataError, match=r"network\.inputs2 = .*\"q3\".*the controller has .*\"cos_psi\""):
        knowledge.load(tmp_path / "raw.h5", cfg)
    with h5py.File(tmp_path / "raw.h5", "r+") as f:     # the attribute against the stored configuration
        f.attrs["q3_input"] = "phase"
        d = [f[k][()] for k in ("W1_bar", "W2_bar", "lat1", "lat2")]
        attrs = {k: (f.attrs[k].item() if hasattr(f.attrs[k], "item") else f.attrs[k]) for k in knowledge._HASHED[1]}
        f.attrs["sha256"] = knowledge._digest(*d, attrs)
    with pytest.raises(DataError, match="q3_input attribute contradicts its configuration"):
        knowledge.load(tmp_path / "raw.h5")


def test_window_mean_is_the_time_average():
    t = np.linspace(0, 10, 21)
    W = np.column_stack([t, t**2])          # means over [2.3, 7.7]: linear exact, quadratic to O(dt^2)
    m = knowledge.window_mean(t, W, 2.3, 7.7)
    assert m[0] == pytest.approx(5.0, rel=1e-12)
    assert m[1] == pytest.approx((7.7**3 - 2.3**3) / 3 / 5.4, rel=2e-3)
    with pytest.raises(ConfigError):
        knowledge.window_mean(t, W, -1, 5)


def test_learn_and_reuse_cli(tmp_path):
    k = tmp_path / "k.h5"
    run = lambda *a: subprocess.run([sys.executable, "-m", "heli_sym.cli", *a], capture_output=True, text=True)  # noqa: E731
    out = run("learn", "--t-final", "1.0", "--window", "0.5:1.0", "--out", str(k), "--quiet")
    assert out.returncode == 0, out.stderr
    kn = knowledge.load(k, config.load_config())
    assert np.abs(kn.W1).max() > 0
    out = run("simulate", "--t-final", "0.2", "--controller", "learned", "--knowledge", str(k), "--out", str(tmp_path / "s"), "--quiet")
    assert out.returncode == 0, out.stderr
    with h5py.File(tmp_path / "s" / "results.h5") as f:
        np.testing.assert_array_equal(f["weights/W1"][-1], kn.W1)  # constant weights, no adaptation
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"not hdf5")
    out = run("simulate", "--t-final", "0.2", "--controller", "learned", "--knowledge", str(bad), "--out", str(tmp_path / "s2"), "--quiet")
    assert out.returncode == 6 and "corrupt" in out.stderr
    out = run("simulate", "--t-final", "0.2", "--controller", "learned", "--out", str(tmp_path / "s3"), "--quiet")
    assert out.returncode == 2 and "--knowledge" in out.stderr


def test_streamed_window_mean_is_the_mean_of_the_linear_interpolant(rng):
    """knowledge.WindowMean (one sample at a time) against NumPy's trapezoid of the piecewise
    linear interpolant on the samples inside the window and its two interpolated ends."""
    t = np.cumsum(rng.uniform(0.1, 1.0, 40))
    W = rng.normal(size=(40, 5))
    for tb, tc in ((t[3] + 0.05, t[30] - 0.02), (t[0], t[-1]), (t[5], t[5] + 0.01)):
        m = knowledge.WindowMean(tb, tc)
        for ti, wi in zip(t, W):
            m.add(ti, wi)
        grid = np.r_[tb, t[(t > tb) & (t < tc)], tc]
        ref = np.column_stack([np.interp(grid, t, W[:, j]) for j in range(W.shape[1])])
        np.testing.assert_allclose(m.mean(), np.trapezoid(ref, grid, axis=0) / (tc - tb), rtol=1e-12, atol=1e-14)
    short = knowledge.WindowMean(t[0], t[-1] + 1.0)
    for ti, wi in zip(t, W):
        short.add(ti, wi)
    with pytest.raises(ConfigError, match="not covered"):
        short.mean()


def test_learn_in_constant_memory_equals_the_mean_of_a_run(cbackend):
    from heli_sym.sim.run import run

    cfg = config.load_config(overrides={"simulation.t_final": 3.0})
    windows = [(0.7, 2.3), (1.1, 3.0)]
    kn, res = knowledge.learn(cfg, windows, cbackend)
    assert res.w_t.size == 0  # no weight history kept
    full = run(cfg, cbackend, sync_dt=0.5)
    np.testing.assert_allclose(kn.W1, knowledge.window_mean(full.w_t, full.W1, *windows[0]), rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(kn.W2, knowledge.window_mean(full.w_t, full.W2, *windows[1]), rtol=1e-12, atol=1e-18)
    assert np.abs(kn.W2).max() > 0
