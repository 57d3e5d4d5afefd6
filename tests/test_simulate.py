"""Closed-loop runs: accuracy against a 10x finer tolerance, files, divergence, bad input."""

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from heli_sym import config
from heli_sym.control.vectors import AUX
from heli_sym.sim import metrics  # noqa: E402
from heli_sym.sim import run as sim_run  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "heli_sym.cli", *args], capture_output=True, text=True, **kw)


@pytest.fixture(scope="module")
def short_runs(cbackend):
    cfg = config.load_config()
    fine = config.load_config(sets=[f"simulation.{k}={getattr(cfg.simulation, k) / 10!r}" for k in ("rtol", "atol", "atol_dq", "atol_w")])
    return (sim_run.run(cfg, cbackend, t_final=2.0, sync_dt=0.5), sim_run.run(fine, cbackend, t_final=2.0, sync_dt=0.5))


def test_default_tolerance_within_1e6_of_10x_finer(short_runs):
    a, b = short_runs
    # compare at the common landing points (multiples of sync_dt)
    for k in np.arange(0, 2.01, 0.5):
        ia, ib = np.argmin(np.abs(a.t - k)), np.argmin(np.abs(b.t - k))
        assert abs(a.t[ia] - k) < 1e-12 and abs(b.t[ib] - k) < 1e-12
        for name in ("e1", "e2"):
            assert abs(a.aux[ia, AUX.index(name)] - b.aux[ib, AUX.index(name)]) <= 1e-6
        assert abs(a.xp[ia, 5] - b.xp[ib, 5]) <= 1e-6 * abs(b.xp[ib, 5])
    assert abs(np.max(np.abs(a.xp[:, 5])) - np.max(np.abs(b.xp[:, 5]))) <= 1e-6 * 125


def test_logged_signals_in_c_equal_the_symbolic_map(short_runs, cbackend):
    """The run's aux signals come from the generated C (heli_aux_series); the CasADi map of the
    same symbolic function is the reference."""
    r = short_runs[0]
    ref = sim_run.aux_signals(r.t, r.xp, r.y, r.cfg.packed, r.cfg.networks)
    np.testing.assert_allclose(r.aux, ref, rtol=1e-12, atol=1e-15)
    assert r.aux.shape == (r.t.size, len(AUX)) and r.t.size > 100


def test_errors_converge_and_rotor_settles(short_runs):
    a, _ = short_runs
    e2 = np.abs(a.sig("e2"))
    assert e2[0] == pytest.approx(np.pi) and e2[-1] < 0.2 * np.pi  # gamma = 1: e2 ~ pi e^-t
    assert abs(a.sig("e1")[-1]) < 0.01
    assert -126 < a.xp[-1, 5] < -123


def test_simulate_cli_writes_results_and_summary(tmp_path):
    out = _cli("simulate", "--t-final", "0.5", "--out", str(tmp_path), "--quiet")
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "summary.json").read_text())
    for k in ("status", "backend", "t_final", "steps", "wall_s", "compile_s", "metrics", "final"):
        assert k in doc
    assert doc["status"] == "ok" and doc["backend"] == "c" and doc["steps"] > 0
    assert set(doc["metrics"]) == {"e1", "e2"} and "rms" in doc["metrics"]["e1"] and "max_abs_steady" in doc["metrics"]["e1"]
    with h5py.File(tmp_path / "results.h5") as f:
        for name in ("t", "q", "dq", "q_d", "e", "s", "tau", "v1", "v2", "nn1", "nn2", "weights/W1", "weights/W2"):
            assert name in f
        assert json.loads(f.attrs["config"])["name"] == "default"
        assert len(f.attrs["config_hash"]) == 64 and "git_commit" in f.attrs
        spec = config.load_config().networks
        assert f["weights/W2"].shape[1] == spec.nodes[1] and f["final_state"].shape == (spec.n_state,)
        assert json.loads(f.attrs["network_spec"]) == spec.to_dict()
        assert (f.attrs["nodes1"], f.attrs["nodes2"]) == spec.nodes
        np.testing.assert_allclose(f["e"][:, 0], f["q"][:, 0] - f["q_d"][:, 0], atol=1e-15)


def test_divergence_writes_partial_results_and_exits_3(tmp_path):
    # q1 starts at -0.15 and heads for q1d = -0.2: a bound of 0.16 m is crossed after ~0.2 s
    out = _cli("simulate", "--t-final", "1", "--out", str(tmp_path), "--quiet", "--set", "simulation.max_abs_q1=0.16")
    assert out.returncode == 3
    assert "diverged at t =" in out.stderr and len(out.stderr.strip().splitlines()) == 1
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["status"] == "diverged" and doc["t_reached"] < 1.0
    with h5py.File(tmp_path / "results.h5") as f:
        assert f["t"].shape[0] > 0


def test_short_and_early_diverging_runs_print_their_summary(tmp_path):
    """Without --quiet: a run shorter than 10 s has no steady metrics (n/a, null in the file);
    one that diverges before 10 s still exits 3 with one line."""
    out = _cli("simulate", "--t-final", "0.2", "--out", str(tmp_path / "a"))
    assert out.returncode == 0, out.stderr
    assert "n/a" in out.stdout and "Traceback" not in out.stderr
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["metrics"]["e1"]["rms"] is None
    out = _cli("simulate", "--t-final", "1", "--out", str(tmp_path / "b"), "--set", "simulation.max_abs_q1=0.16")
    assert out.returncode == 3 and "Traceback" not in out.stderr
    assert "diverged at t =" in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_unwritable_outputs_are_refused_before_the_run(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    cases = [["simulate", "--t-final", "0.01", "--quiet", "--out", str(f)],
             ["simulate", "--t-final", "0.01", "--quiet", "--out", str(f / "sub")],
             ["analyze", "--out", str(f)],
             ["generate", "--out", str(f)],
             ["paper", "--quick", "--out", str(f)],
             ["sweep", "studies/sweeps/smoke.toml", "--out", str(f)],
             ["learn", "--t-final", "0.01", "--window", "0:0.01", "--quiet", "--out", str(tmp_path)]]
    for args in cases:
        out = _cli(*args, cwd=ROOT)
        assert out.returncode == 2, (args, out.stderr)
        assert "--out" in out.stderr and "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    assert f.read_text() == "x"


def test_unreadable_configuration_files_exit_2(tmp_path):
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe[controller]\n")
    scalar = tmp_path / "p.toml"
    scalar.write_text("plant = 3\n")
    for path, fragment in ((tmp_path, "cannot be read"), (binary, "not UTF-8"), (scalar, "plant: must be a table")):
        out = _cli("config", "show", "--config", str(path))
        assert out.returncode == 2 and fragment in out.stderr, out.stderr
        assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
    out = _cli("analyze", "--params", str(tmp_path / "nope.toml"))
    assert out.returncode == 2 and "parameter file" in out.stderr


@pytest.mark.parametrize("args, fragment", [
    (["paper", "--quick", "--workers", "0", "--out", "unused"], "--workers"),
    (["learn", "--t-final", "5", "--quiet", "--out", "unused.h5"], "--window"),
    (["analyze", "--dq3-start", "nan"], "--dq3-start"),
])
def test_bad_options_exit_2_before_any_work(tmp_path, args, fragment):
    out = _cli(*args, cwd=tmp_path)
    assert out.returncode == 2 and fragment in out.stderr, out.stderr
    assert "Traceback" not in out.stderr and not list(tmp_path.iterdir())


def test_clean_metrics_leave_out_the_jumps():
    """steady_mask and masked_rms against a direct construction: a signal that is 1 only within
    0.2 s after the jumps has clean RMS 0; a constant has RMS 1 whatever the mask."""
    t = np.linspace(0.0, 78.0, 78_001)
    jump = np.zeros_like(t)
    for b in metrics.JUMPS:
        jump[(t >= b) & (t < b + 0.1)] = 1.0
    m = metrics.steady_mask(t, 10.0, metrics.S_CLEAN_S)
    assert metrics.masked_rms(jump, t, m) == 0.0
    assert metrics.masked_rms(jump, t, metrics.steady_mask(t, 10.0)) > 0.0
    assert metrics.masked_rms(np.ones_like(t), t, m) == pytest.approx(1.0, rel=1e-12)
    assert not m[t < 10.0].any() and m[(t > 20.0) & (t < 29.0)].all()


def test_written_files_follow_the_umask(tmp_path):
    from heli_sym.io import atomic_write_text

    old = os.umask(0o022)
    try:
        p = atomic_write_text(tmp_path / "a.json", "{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE(p.stat().st_mode) == 0o644


@pytest.mark.parametrize("args, fragment", [
    (["--set", "controller.r11=3"], "controller.r11: must be below controller.r12"),
    (["--set", "controller.k1=0.2"], "Remark 3"),
    (["--set", "network.ranges1=[[0, 1]]"], "network.ranges1: must be a list of 7"),
    (["--set", "network.ranges2=[[1,0],[0,1],[0,1],[0,1],[0,1],[0,1],[0,1],[0,1],[0,1]]"], "empty range"),
    (["--set", "controller.Gamma1=-1"], "controller.Gamma1: must be positive"),
    (["--set", "simulation.bogus=1"], "simulation.bogus: unknown field"),
    (["--config", "/nonexistent.toml"], "not found"),
])
def test_bad_configuration_exit_2(tmp_path, args, fragment):
    out = _cli("simulate", "--t-final", "0.01", "--out", str(tmp_path), "--quiet", *args)
    assert out.returncode == 2, out.stderr
    assert fragment in out.stderr and "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_config_show_prints_effective_configuration():
    out = _cli("config", "show", "--json", "--set", "controller.k1=2.5")
    cfg = json.loads(out.stdout)
    assert cfg["controller"]["k1"] == 2.5 and cfg["plant"]["m11"] == 7.5
    out = _cli("config", "show", "--config", "printed")
    assert out.returncode == 0 and 'width_units = "raw"' in out.stdout


def test_model_based_and_printed_sign_run(cbackend):
    mb = sim_run.run(config.load_config(sets=['controller.kind="model-based"']), cbackend, t_final=0.3)
    assert mb.status == "ok"
    assert np.all(mb.W2 == 0)  # no adaptation


def test_configuration_doc_lists_every_field():
    from pathlib import Path
    from heli_sym.config import schema_markdown
    doc = (Path(__file__).resolve().parents[1] / "docs" / "configuration.md").read_text()
    assert schema_markdown() in doc, "docs/configuration.md is stale: regenerate its table from config.schema_markdown()"


def test_configuration_doc_lists_every_signal():
    """docs/configuration.md's table of the signals a network may take is SIGNALS'."""
    from heli_sym.model.signals import OUTPUT_SIGNALS, SIGNALS
    doc = (ROOT / "docs" / "configuration.md").read_text()
    for name, (meaning, unit, _label) in SIGNALS.items():
        row = f"| `{name}` | {meaning}{' (network 2 only)' if name in OUTPUT_SIGNALS else ''} | {unit} |"
        assert row in doc, f"docs/configuration.md is stale: no row {row}"
    assert "network.q3_input` is removed" in doc and "heli-sym config signals" in doc


def test_tight_tolerances_pass_the_yaw_jump(tmp_path):
    """All tolerances 1000x tighter, chunks of 0.5 s: the landing on the q2d jump at 12 s was
    rejected, and its retries were snapped back to the rejected size for ever (driver.c: plan).
    The run now ends (about 100k steps); a timeout here is that loop."""
    sets = [f"simulation.{k}={v!r}" for k, v in (("rtol", 1e-10), ("atol", 1e-11), ("atol_dq", 1e-9),
                                                 ("atol_w", 1e-11), ("weight_log_dt", 0.5))]
    args = [sys.executable, "-m", "heli_sym.cli", "simulate", "--t-final", "12.5", "--out", str(tmp_path / "o"), "--quiet"]
    for a in sets:
        args += ["--set", a]
    out = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert doc["status"] == "ok" and doc["t_reached"] == 12.5
