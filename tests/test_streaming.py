"""Runs of any length in constant memory: results streamed to DIR as the run goes, the step
budget per simulated second and its status, the output-rate guard, the knowledge's provenance,
and the standalone runner's CSV."""

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

import heli_sym
from conftest import spec_config
from heli_sym import config, knowledge
from heli_sym.errors import ConfigError, DataError
from heli_sym.sim import metrics
from heli_sym.sim.results import FileSink, Result
from heli_sym.sim.run import chunk_edges, run, step_budget

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "heli_sym.cli", *args], capture_output=True, text=True, **kw)


def test_streamed_file_equals_the_in_memory_result(cbackend, tmp_path):
    cfg = config.load_config()
    mem = run(cfg, cbackend, t_final=3.0, sync_dt=0.5)
    st = run(cfg, cbackend, t_final=3.0, sync_dt=0.5, sink=FileSink(tmp_path, flush_s=0.0))  # a flush a chunk
    assert st.status == "ok" and st.summary["flushes"] > 5
    back = Result.load(tmp_path)
    assert sorted(back.signals) == sorted(mem.signals)
    for name, arr in mem.signals.items():
        np.testing.assert_array_equal(back.signals[name], arr, err_msg=name)
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc == st.summary and doc["status"] == "ok" and doc["t_reached"] == 3.0
    for k in ("steps", "rejected_steps", "samples", "final", "config_hash", "knowledge", "t_final"):
        assert doc[k] == mem.summary[k], k
    for e in ("e1", "e2"):
        assert doc["metrics"][e]["rms_all"] == pytest.approx(mem.summary["metrics"][e]["rms_all"], rel=1e-12)
    with h5py.File(tmp_path / "results.h5") as f:
        assert f.attrs["status"] == "ok" and f["weights/W2"].chunks[0] > 1 and f["t"].maxshape == (None,)
        assert f["e"].attrs["units"] == "m, rad" and json.loads(f.attrs["summary"]) == doc


@pytest.mark.parametrize("streamed", [False, True])
def test_results_file_stores_the_network_specification(tmp_path, streamed):
    """results.h5 of a run with small networks (NumPy backend): the specification as the
    ``network_spec`` attribute (JSON of spec.to_dict()) and the node counts ``nodes1``,
    ``nodes2``; the weights and the final state sized by it; loading reads it back and refuses a
    file whose attribute contradicts its configuration."""
    cfg = spec_config("mixed-small2")
    spec = cfg.networks
    if streamed:
        run(cfg, "numpy", t_final=0.02, sync_dt=0.01, sink=FileSink(tmp_path, flush_s=0.0))
    else:
        run(cfg, "numpy", t_final=0.02, sync_dt=0.01).save(tmp_path)
    with h5py.File(tmp_path / "results.h5") as f:
        assert json.loads(f.attrs["network_spec"]) == spec.to_dict()
        assert (int(f.attrs["nodes1"]), int(f.attrs["nodes2"])) == spec.nodes == (2187, 24)
        assert f["weights/W1"].shape[1:] == (2187,) and f["weights/W2"].shape[1:] == (24,)
        assert f["final_state"].shape == (spec.n_state,) and "W2 (24)" in f["final_state"].attrs["layout"]
    back = Result.load(tmp_path)
    assert back.networks == spec and back.W2.shape == (3, 24) and back.x_final.shape == (spec.n_state,)
    with h5py.File(tmp_path / "results.h5", "r+") as f:
        other = config.load_config().networks
        f.attrs["network_spec"] = json.dumps(other.to_dict())
        f.attrs["nodes1"], f.attrs["nodes2"] = other.nodes
    with pytest.raises(DataError, match=r"network_spec attribute contradicts its configuration \(network\.inputs2\)"):
        Result.load(tmp_path)
    with h5py.File(tmp_path / "results.h5", "r+") as f:
        f.attrs["network_spec"] = json.dumps(spec.to_dict())
        f.attrs["nodes1"], f.attrs["nodes2"] = 2187, 25
    with pytest.raises(DataError, match="cannot be read"):
        Result.load(tmp_path)


def test_results_file_without_a_specification_reads_its_configuration(tmp_path):
    """A results file written before the networks were a specification (no network_spec,
    network.q3_input in its configuration) loads with the networks upgrade_stored gives it."""
    cfg = config.load_config()
    run(cfg, "numpy", t_final=0.01, sync_dt=0.01).save(tmp_path)
    with h5py.File(tmp_path / "results.h5", "r+") as f:
        for k in ("network_spec", "nodes1", "nodes2"):
            del f.attrs[k]
        stored = json.loads(f.attrs["config"])
        for k in ("inputs1", "inputs2", "centres1", "centres2", "max_weight_mb"):
            stored["network"].pop(k)
        stored["network"]["q3_input"] = "phase"
        f.attrs["config"] = json.dumps(stored)
    back = Result.load(tmp_path)
    assert back.networks == cfg.networks and back.W2.shape[1] == cfg.networks.nodes[1]


def test_a_backend_of_other_networks_is_refused(tmp_path):
    from heli_sym.sim.run import make_backend

    be = make_backend("numpy", spec_config("2c-3in").networks)
    with pytest.raises(ConfigError, match=r"^network\.inputs1: the numpy backend was made for other networks"):
        run(config.load_config(), be, t_final=0.01)
    assert make_backend("numpy").spec == config.load_config().networks
    with pytest.raises(ConfigError, match="--backend: must be 'c' or 'numpy'"):
        make_backend("fortran")


def test_chunk_edges_are_lazy_and_land_on_the_multiples():
    assert list(chunk_edges(2.0, 0.5)) == [(0.0, 0.5), (0.5, 1.0), (1.0, 1.5), (1.5, 2.0)]
    assert list(chunk_edges(0.3, 0.1))[-1] == (0.2, 0.3)
    edges = chunk_edges(1e12, 1.0)
    assert next(edges) == (0.0, 1.0) and not isinstance(edges, list)
    assert step_budget(0, 5.0) > 2**61 and step_budget(50, 2.0) == 1100 and step_budget(3, 0.5) == 1002


def test_killed_run_leaves_readable_partial_files(cbackend, tmp_path):
    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "heli_sym.cli", "simulate", "--t-final", "1e9", "--out", str(out),
                          "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 40
        while time.time() < deadline:
            time.sleep(0.5)
            s = out / "summary.json"
            if s.exists() and json.loads(s.read_text())["t_reached"] > 5:
                break
        assert p.poll() is None, p.stderr.read()
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    doc = json.loads((out / "summary.json").read_text())
    assert doc["status"] == "running" and doc["t_reached"] > 5 and doc["t_final"] == 1e9
    res = Result.load(out)
    assert res.status == "running" and res.t_reached >= doc["t_reached"] and res.t.size > 100
    assert res.t[-1] <= res.t_reached and np.all(np.diff(res.t) > 0)
    assert res.W2.shape[1] == res.cfg.networks.nodes[1] and res.w_t[-1] <= res.t_reached and np.isfinite(res.x_final).all()


def test_streaming_metrics_equal_error_metrics(rng):
    t = np.sort(rng.uniform(0.0, 40.0, 20_000))
    e = rng.normal(size=t.size) * np.exp(-t / 10)
    for t_from in (10.0, 0.0, 39.99):
        acc = metrics.ErrorMetrics(t_from)
        cuts = np.sort(rng.choice(t.size, 37, replace=False))
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, t.size]):
            acc.add(t[a:b], e[a:b])
        m = t >= t_from  # the reference, by NumPy's trapezoid over the steady samples
        tt, ee = t[m], e[m]
        want = {"rms": np.sqrt(np.trapezoid(ee**2, tt) / (tt[-1] - tt[0])), "max_abs_steady": np.max(np.abs(ee)),
                "iae": np.trapezoid(np.abs(ee), tt)}
        got = acc.result()
        assert metrics.error_metrics(t, e, t_from) == pytest.approx(got, rel=1e-12)  # one chunk or many
        for k in want:
            assert got[k] == pytest.approx(want[k], rel=1e-12, abs=0), (t_from, k)
    acc = metrics.ErrorMetrics(10.0)
    acc.add(t[:5], e[:5])
    assert all(np.isnan(v) for v in acc.result().values())


def test_step_budget_is_its_own_status_and_exit_7(cbackend, tmp_path):
    out = _cli("simulate", "--t-final", "2", "--out", str(tmp_path), "--quiet", "--set", "simulation.max_steps_per_s=50")
    assert out.returncode == 7, out.stderr
    assert "step budget exhausted" in out.stderr and "partial results written" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["status"] == "step_budget" and 1.0 < doc["t_reached"] < 2.0 and doc["steps"] == 1100
    with h5py.File(tmp_path / "results.h5") as f:
        assert f.attrs["status"] == "step_budget" and f["t"].shape[0] > 0
    res = run(config.load_config(sets=["simulation.max_steps_per_s=50"]), cbackend, t_final=2.0)
    assert res.status == "step_budget" and res.steps == 1100


def test_max_steps_is_refused_naming_its_replacement(tmp_path):
    toml = tmp_path / "old.toml"
    toml.write_text("[simulation]\nmax_steps = 400000\n")
    for args in (["--set", "simulation.max_steps=1000"], ["--config", str(toml)]):
        out = _cli("simulate", "--t-final", "0.01", "--out", str(tmp_path / "o"), "--quiet", *args)
        assert out.returncode == 2 and "simulation.max_steps_per_s" in out.stderr, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    # files written before the change still load (their fixed budget becomes none)
    raw = config.load_config().to_dict()
    raw["simulation"].pop("max_steps_per_s")
    raw["simulation"].pop("max_log_mb_per_s")
    raw["simulation"]["max_steps"] = 400000
    assert config.Config.from_dict(config.upgrade_stored(raw)).simulation.max_steps_per_s == 0


def test_output_rate_guard():
    with pytest.raises(ConfigError, match=r"simulation.weight_log_dt: .*1.75e\+05 MB per simulated second.*"
                                          r"simulation.max_log_mb_per_s = 5"):
        config.load_config(sets=["simulation.weight_log_dt=1e-6"])
    with pytest.raises(ConfigError, match=r"^simulation.log_dt: the run would write 20.2 MB"):
        config.load_config(sets=["simulation.log_dt=1e-5"])
    n_weights = sum(config.load_config().networks.nodes)
    assert sum(config.log_rates(0.01, 1.0, n_weights)) == pytest.approx(0.195e6, rel=0.01)  # the default: 0.2 MB/s
    cfg = config.load_config(sets=["simulation.log_dt=1e-5", "simulation.max_log_mb_per_s=25"])
    assert cfg.simulation.log_dt == 1e-5


def test_learned_run_records_its_knowledge_and_warns_once(cbackend, tmp_path):
    cfg = config.load_config()
    kn = heli_sym.Knowledge(*(np.zeros(n) for n in cfg.networks.nodes), cfg, [(0.0, 1.0), (0.0, 1.0)])
    path = kn.save(tmp_path / "knowledge.h5")
    with h5py.File(path) as f:
        sha = str(f.attrs["sha256"])
    assert kn.sha256 == sha
    common = ("simulate", "--controller", "learned", "--knowledge", str(path), "--t-final", "0.2", "--quiet")
    out = _cli(*common, "--out", str(tmp_path / "same"))
    assert out.returncode == 0 and out.stderr == "", out.stderr
    out = _cli(*common, "--out", str(tmp_path / "other"), "--set", "controller.k1=2", "--set", "plant.m11=7.2")
    assert out.returncode == 0, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("heli-sym: warning: ")
    assert "knowledge.h5 was learned with controller.k1 = 1 (now 2), plant.m11 = 7.5 (now 7.2)" in lines[0]
    doc = json.loads((tmp_path / "other" / "summary.json").read_text())
    assert doc["knowledge"] == {"path": str(path.resolve()), "sha256": sha, "learned_config_hash": cfg.hash}
    with h5py.File(tmp_path / "other" / "results.h5") as f:
        assert f.attrs["knowledge_sha256"] == sha and f.attrs["knowledge_learned_config_hash"] == cfg.hash
    assert Result.load(tmp_path / "other").knowledge == doc["knowledge"]
    adaptive = _cli("simulate", "--t-final", "0.05", "--quiet", "--out", str(tmp_path / "ad"))
    assert adaptive.returncode == 0 and json.loads((tmp_path / "ad" / "summary.json").read_text())["knowledge"] is None
    # at most five fields, then how many more; the API warns with a KnowledgeWarning
    many = cfg.replace({f"plant.{k}": v * 1.1 for k, v in list(cfg.params.items())[:8]} | {"controller.kind": "learned"})
    msg = knowledge.mismatch_warning(knowledge.load(path), many)
    assert msg.count("(now") == 5 and msg.endswith("and 3 more")
    with pytest.warns(knowledge.KnowledgeWarning, match="and 3 more"):
        heli_sym.simulate(many, t_final=0.01, knowledge=knowledge.load(path, many))
    # a directory is not a knowledge file
    out = _cli("simulate", "--controller", "learned", "--knowledge", str(tmp_path), "--t-final", "0.01", "--quiet",
               "--out", str(tmp_path / "d"))
    assert out.returncode == 2 and "is a directory" in out.stderr and len(out.stderr.strip().splitlines()) == 1


@pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")
def test_standalone_runner_streams_and_ends_at_t_final(tmp_path):
    d = tmp_path / "gen"
    shutil.copytree(ROOT / "generated", d)
    subprocess.run(["make", "-s", "-C", str(d), "heli_sim"], check=True, capture_output=True)
    out = subprocess.run([str(d / "heli_sim"), "2.5", str(tmp_path / "run.csv")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    lines = (tmp_path / "run.csv").read_text().splitlines()
    assert lines[0] == "t,q1,q2,q3,dq1,dq2,dq3,xf,y1,y2"
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[1:]])
    assert rows[-1, 0] == 2.5 and np.all(np.diff(rows[:, 0]) > 0) and np.isfinite(rows).all()
    assert rows.shape == (rows.shape[0], 10) and 200 < rows.shape[0] < 300
    assert "status 0, t 2.5" in out.stderr
