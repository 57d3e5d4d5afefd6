"""Sweeps on dask (issue 5): results never lost, resume, retries, bad input, the report.

The cluster tests run the shipped smoke sweep with t_final 0.2 s on a LocalCluster of 2
worker processes (the library comes from the session's private HELI_SYM_CACHE).
"""

import csv
import json
import os
import re
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")

from heli_sym import sweep  # noqa: E402
from heli_sym.cli import main as cli_main  # noqa: E402
from heli_sym.config import load_config  # noqa: E402

N1, N2 = load_config().networks.nodes   # the default networks' weights (sweeps below use the default)

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "studies" / "sweeps" / "smoke.toml"
ROBUST = ROOT / "studies" / "sweeps" / "robustness.toml"


def _short_smoke(tmp: Path) -> Path:
    """The shipped smoke sweep with 0.2 s runs."""
    text = SMOKE.read_text()
    text = re.sub(r"^t_final = .*$", "t_final = 0.2", text, flags=re.M)
    text = re.sub(r"^steady_from = .*$", "steady_from = 0.1", text, flags=re.M)
    p = tmp / "smoke-short.toml"
    p.write_text(text)
    return p


def _index(out: Path) -> list[dict]:
    with open(out / "index.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _sweep_cli(argv: list[str]) -> int:
    """``heli-sym sweep ARGV`` in this process; its exit status."""
    return cli_main(["sweep", *argv])


def _write(tmp: Path, body: str, name: str = "s.toml") -> Path:
    p = tmp / name
    p.write_text(body)
    return p


# --- the shipped sweep files ------------------------------------------------------------
def test_shipped_sweeps_have_the_promised_size():
    s = sweep.load_sweep(SMOKE)
    runs = sweep.plan(s)
    assert len(runs) == 8 and s.t_final == 5.0
    assert {r.cfg.controller.kind for r in runs} == {"adaptive", "model-based"}
    r = sweep.load_sweep(ROBUST)
    runs = sweep.plan(r)
    assert len(runs) == 64 and r.t_final == 78.0 and r.mode == "monte-carlo"
    assert all(x.cfg.simulation.t_final == 78.0 for x in runs)
    assert {x.cfg.controller.kind for x in runs} == {"adaptive", "model-based"}
    errs = [x.plant_error for x in runs]
    assert 0 <= min(errs) < 0.05 and 0.15 < max(errs) <= 0.2  # sizes spread over 0..20 %
    # paired: both controllers see the same plant in each sample
    assert runs[0].cfg.plant == runs[1].cfg.plant and runs[0].key != runs[1].key


# --- the plan ---------------------------------------------------------------------------
def test_grid_is_the_product_of_its_axes(tmp_path):
    p = _write(tmp_path, """
mode = "grid"
t_final = 1.0
[[param]]
field = "controller.k1"
range = [0.6, 1.4]
num = 3
[[param]]
field = "initial.q[1]"
values = [-3.0, -3.2]
[[param]]
fields = ["plant.m11", "plant.m33"]
relative = [-0.1, 0.1]
num = 2
[[param]]
field = "simulation.max_steps_per_s"
range = [100.4, 200.0]
num = 2
""")
    s = sweep.load_sweep(p)
    runs = sweep.plan(s)
    assert len(runs) == 3 * 2 * 2 * 2
    assert [r.inputs["controller.k1"] for r in runs[::8]] == pytest.approx([0.6, 1.0, 1.4])
    r = runs[0]
    assert r.cfg.initial.q[1] == -3.0 and r.cfg.initial.q[0] == s.base["initial"]["q"][0]
    assert r.cfg.plant.m11 == pytest.approx(7.5 * 0.9) and r.cfg.plant.m33 == pytest.approx(0.4993 * 0.9)
    assert r.relative == {"plant.m11": pytest.approx(-0.1), "plant.m33": pytest.approx(-0.1)}
    assert r.plant_error == pytest.approx(0.1)
    assert all(isinstance(x.cfg.simulation.max_steps_per_s, int) for x in runs)   # rounded
    assert sorted({x.cfg.simulation.max_steps_per_s for x in runs}) == [100, 200]
    assert len({x.key for x in runs}) == len(runs)
    assert all(x.cfg.simulation.t_final == 1.0 for x in runs)


MC = """
mode = "monte-carlo"
seed = {seed}
samples = {samples}
[[param]]
field = "plant.*"
exclude = ["c31_0"]
relative = [-0.2, 0.2]
distribution = "{dist}"
[[param]]
field = "controller.kind"
values = ["adaptive", "model-based"]
cross = true
"""


def test_monte_carlo_is_seeded_and_extensible(tmp_path):
    def keys(seed, samples, dist="uniform"):
        return [r.key for r in sweep.plan(sweep.load_sweep(_write(tmp_path, MC.format(seed=seed, samples=samples,
                                                                                      dist=dist))))]
    a = keys(7, 5)
    assert len(a) == 10 and a == keys(7, 5)
    assert keys(7, 8)[:10] == a          # more samples keep the earlier ones
    assert set(keys(8, 5)).isdisjoint(a)
    runs = sweep.plan(sweep.load_sweep(_write(tmp_path, MC.format(seed=3, samples=40, dist="normal"))))
    rel = np.array([[r.relative[k] for k in sorted(r.relative)] for r in runs])
    assert "plant.c31_0" not in runs[0].relative and "plant.d_amp" not in runs[0].relative
    assert rel.shape[1] == 13 and np.all(np.abs(rel) <= 0.2)   # truncated normal stays in range
    assert 0.05 < rel.std() < 0.13


def test_scaled_spreads_the_error_size(tmp_path):
    body = MC.format(seed=1, samples=60, dist="uniform").replace('distribution = "uniform"',
                                                                 'distribution = "uniform"\nscaled = true')
    errs = sorted(r.plant_error for r in sweep.plan(sweep.load_sweep(_write(tmp_path, body))))
    assert errs[0] < 0.03 and errs[-1] > 0.15 and 0.05 < np.median(errs) < 0.15


# --- bad input: exit status 2, one line naming it ----------------------------------------
BAD = [
    ('[[param]]\nfield = "plant.m99"\nvalues = [1.0]', "plant.m99"),
    ('[[param]]\nfield = "controller.gain"\nvalues = [1.0]', "controller.gain"),
    ('[[param]]\nfield = "initial.q[3]"\nvalues = [1.0]', "initial.q[3]"),
    ('[[param]]\nfield = "plant.m11"\nrange = [8.0, 7.0]\nnum = 2', "empty range"),
    ('[[param]]\nfield = "plant.m11"\nrelative = [0.1, 0.1]\nnum = 2', "empty range"),
    ('[[param]]\nfield = "plant.m11"\nvalues = []', "values: empty"),
    ('mode = "monte-carlo"\nseed = 1\nsamples = 2\n[[param]]\nfield = "plant.m11"\nrelative = [-0.1, 0.1]\n'
     'distribution = "gauss"', "distribution"),
    ('mode = "monte-carlo"\nseed = 1.5\nsamples = 2', "seed: must be an integer"),
    ('mode = "monte-carlo"\nseed = "abc"\nsamples = 2', "seed: must be an integer"),
    ('mode = "monte-carlo"\nsamples = 2', "seed: missing"),
    ('mode = "monte-carlo"\nseed = 1\nsamples = 0', "samples"),
    ('mode = "random"', "mode"),
    ('frobnicate = 1', "unknown key 'frobnicate'"),
    ('[[param]]\nfield = "plant.m11"\nvalues = [-1.0]', "plant.m11: must be positive"),
    ('[[param]]\nfield = "controller.kind"\nvalues = ["learned"]', "knowledge"),
    ('[[param]]\nfield = "controller.kind"\nvalues = ["fuzzy"]', "controller.kind"),
    ('[[param]]\nfield = "plant.m11"\nrelative = [-0.1, 0.1]', "num: missing"),
    ('[[param]]\nfield = "plant.m11"\nvalues = [1.0]\n[[param]]\nfield = "plant.*"\nrelative = [-0.1, 0.1]\nnum = 2',
     "also swept"),
    ('t_final = -1.0', "t_final"),
    ('config = "no-such-config.toml"', "not found"),
]


@pytest.mark.parametrize("body,needle", BAD, ids=[n for _, n in BAD])
def test_bad_sweep_file_exits_2_with_one_line(tmp_path, capsys, body, needle):
    p = _write(tmp_path, body)
    assert _sweep_cli([str(p), "--out", str(tmp_path / "out"), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("heli-sym: error: ") and needle in err, err
    assert not (tmp_path / "out" / "runs").exists()


@pytest.mark.parametrize("argv,needle", [(["--workers", "0"], "--workers"), (["--workers", "two"], "--workers"),
                                         (["--t-final", "x"], "--t-final"), (["--set", "plant.m99=1"], "plant.m99")])
def test_bad_options_exit_2(tmp_path, capsys, argv, needle):
    assert _sweep_cli([str(SMOKE), "--out", str(tmp_path / "o"), *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err


def test_missing_sweep_file_and_command_line(tmp_path):
    """Through a separate process: status 2, one line, no traceback."""
    proc = subprocess.run([sys.executable, "-m", "heli_sym.sweep", str(tmp_path / "nope.toml")], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "nope.toml" in proc.stderr and "not found" in proc.stderr


def test_unreachable_scheduler_fails_fast(tmp_path, capsys):
    t0 = time.monotonic()
    code = _sweep_cli([str(_short_smoke(tmp_path)), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9",
                       "--quiet"])
    dt = time.monotonic() - t0
    err = capsys.readouterr().err
    assert code == 2 and dt < 15, (code, dt)
    assert err.count("\n") == 1 and "--scheduler tcp://127.0.0.1:9: cannot reach the scheduler" in err
    assert not list((tmp_path / "o" / "runs").glob("*.json"))


# --- a run on a worker ------------------------------------------------------------------
def test_a_run_that_raises_is_a_failed_record(cbackend):
    from heli_sym import config
    from heli_sym.sweep import task

    cfg = config.load_config("default", overrides={"simulation": {"t_final": 0.1}, "controller": {"kind": "learned"}})
    task._BACKEND = {cfg.networks: cbackend}   # the worker process's backends: here the session's
    n1, n2 = cfg.networks.nodes
    rec = sweep.run_task({"key": "k", "cfg": cfg, "knowledge": types.SimpleNamespace(W1=np.zeros(3), W2=np.zeros(3)),
                          "steady_from": 10.0})
    assert rec["status"] == "failed" and "ValueError" in rec["reason"] and "\n" not in rec["reason"]
    ok = sweep.run_task({"key": "k", "cfg": cfg, "knowledge": types.SimpleNamespace(W1=np.zeros(n1), W2=np.zeros(n2)),
                         "steady_from": 10.0})
    assert ok["status"] == "ok" and ok["steady"]["from"] == pytest.approx(0.05) and ok["run_wall_s"] > 0


def test_learned_runs_use_the_knowledge_file(tmp_path, monkeypatch):
    """Against the interface heli_sym.knowledge.load(path, cfg) (a stand-in module here)."""
    import types

    import heli_sym

    calls = []
    fake = types.ModuleType("heli_sym.knowledge")
    fake.load = lambda path, cfg: calls.append(Path(path)) or types.SimpleNamespace(W1=np.zeros(N1), W2=np.zeros(N2))
    monkeypatch.setitem(sys.modules, "heli_sym.knowledge", fake)
    monkeypatch.setattr(heli_sym, "knowledge", fake, raising=False)
    kfile = tmp_path / "k.h5"
    kfile.write_bytes(b"weights")
    body = ('knowledge = "k.h5"\n[[param]]\nfield = "controller.kind"\nvalues = ["adaptive", "learned"]\n'
            '[[param]]\nfield = "plant.m11"\nvalues = [7.0, 8.0]\n')
    runs = sweep.plan(sweep.load_sweep(_write(tmp_path, body)))
    learned = [r for r in runs if r.cfg.controller.kind == "learned"]
    assert len(learned) == 2 and calls == [kfile, kfile]   # checked against each run's configuration
    assert learned[0].knowledge_data is learned[1].knowledge_data and learned[0].knowledge_data.W1.size == N1
    assert all(r.key != r.cfg.hash for r in learned)  # the stored weights are part of the key
    kfile.write_bytes(b"other weights")
    again = sweep.plan(sweep.load_sweep(_write(tmp_path, body)))
    assert {r.key for r in again if r.knowledge} != {r.key for r in learned}
    assert [r.key for r in again if not r.knowledge] == [r.key for r in runs if not r.knowledge]


# --- on a LocalCluster of 2 workers -----------------------------------------------------
@pytest.fixture(scope="module")
def smoke_done(tmp_path_factory, _cache_dir):
    tmp = tmp_path_factory.mktemp("sweep")
    path, out = _short_smoke(tmp), tmp / "out"
    t0 = time.monotonic()
    code = _sweep_cli([str(path), "--out", str(out), "--workers", "2", "--quiet"])
    return {"code": code, "path": path, "out": out, "wall": time.monotonic() - t0}


def test_smoke_sweep_writes_results_index_and_report(smoke_done):
    out = smoke_done["out"]
    assert smoke_done["code"] == 0
    files = sorted((out / "runs").glob("*.json"))
    assert len(files) == 8
    rows = _index(out)
    assert len(rows) == 8 and {r["key"] + ".json" for r in rows} == {f.name for f in files}
    assert {r["status"] for r in rows} == {"ok"} and {r["controller"] for r in rows} == {"adaptive", "model-based"}
    assert all(float(r["e1_rms"]) >= 0 and float(r["steady_from"]) == 0.1 for r in rows)
    assert len({r["worker"] for r in rows}) >= 1
    doc = json.loads(files[0].read_text())
    assert doc["key"] == files[0].stem and doc["config"]["simulation"]["t_final"] == 0.2
    from heli_sym.config import config_hash

    assert config_hash(doc["config"]) == doc["key"] and doc["summary"]["config_hash"] == doc["key"]
    report = (out / "report.md").read_text()
    for png in ("by_controller.png", "convergence.png", "steady_errors.png"):
        assert f"]({png})" in report and (out / png).stat().st_size > 1000
    for heading in ("Controller kinds compared", "Converged share against the parameter error",
                    "Distribution of the steady-state errors", "Worst cases"):
        assert heading in report
    assert json.loads((out / "sweep.json").read_text())["runs"][7]["key"] == rows[7]["key"]


def test_second_invocation_does_no_work(smoke_done, capsys):
    out = smoke_done["out"]
    mtimes = {f: f.stat().st_mtime_ns for f in (out / "runs").glob("*.json")}
    t0 = time.monotonic()
    res = sweep.execute(sweep.load_sweep(smoke_done["path"]), out, workers=2, quiet=True)
    assert res.ran == 0 and res.skipped == 8 and res.workers == 0   # no cluster was even started
    assert time.monotonic() - t0 < 20
    assert {f: f.stat().st_mtime_ns for f in (out / "runs").glob("*.json")} == mtimes
    assert len(_index(out)) == 8


def _die_or_raise(task):
    """First attempt of one run kills its worker process; another run raises."""
    marker = Path(os.environ["HELI_SWEEP_TEST_DIR"])
    if task["key"] == (marker / "die").read_text():
        flag = marker / "died"
        if not flag.exists():
            flag.write_text("1")
            os._exit(1)
    if task["key"] == (marker / "raise").read_text():
        raise RuntimeError("boom in a run")
    return sweep.run_task(task)


def test_interrupted_sweep_resumes_with_retries(smoke_done, tmp_path, monkeypatch):
    """Lose 3 results (as if killed half-way), resume: exactly 8 results; a worker that dies
    is replaced and its run retried; a run that raises is recorded as failed."""
    import shutil

    out = tmp_path / "out"
    shutil.copytree(smoke_done["out"], out)
    files = sorted((out / "runs").glob("*.json"))
    gone = [files[1], files[4], files[6]]
    for f in gone:
        f.unlink()
    (tmp_path / "die").write_text(gone[0].stem)
    (tmp_path / "raise").write_text(gone[1].stem)
    monkeypatch.setenv("HELI_SWEEP_TEST_DIR", str(tmp_path))   # inherited by the worker processes
    s = sweep.load_sweep(smoke_done["path"])
    res = sweep.execute(s, out, workers=2, quiet=True, task_fn=_die_or_raise)
    assert res.ran == 3 and res.skipped == 5 and (tmp_path / "died").exists()
    assert sorted(f.name for f in (out / "runs").glob("*.json")) == sorted(f.name for f in files)
    rows = {r["key"]: r for r in _index(out)}
    assert len(rows) == 8
    assert rows[gone[0].stem]["status"] == "ok"            # retried after its worker died
    assert rows[gone[1].stem]["status"] == "failed" and "boom in a run" in rows[gone[1].stem]["reason"]
    assert rows[gone[2].stem]["status"] == "ok"
    assert not list((out / "runs").glob(".*"))              # no temporary files left
    # a failed run is a result: skipped again, unless asked to retry it
    assert sweep.execute(s, out, quiet=True).ran == 0
    again = sweep.execute(s, out, workers=1, quiet=True, retry_failed=True)
    assert again.ran == 1 and {r["status"] for r in _index(out)} == {"ok"}


def test_learned_sweep_on_the_cluster(tmp_path, monkeypatch):
    """controller.kind = "learned" with a sweep-level knowledge file: loaded once by the client
    (a stand-in for heli_sym.knowledge here), shipped to the workers, used as W(0)."""
    import types

    import heli_sym

    fake = types.ModuleType("heli_sym.knowledge")
    fake.load = lambda path, cfg: types.SimpleNamespace(W1=np.full(N1, 1e-3), W2=np.zeros(N2))
    monkeypatch.setitem(sys.modules, "heli_sym.knowledge", fake)
    monkeypatch.setattr(heli_sym, "knowledge", fake, raising=False)
    (tmp_path / "k.h5").write_bytes(b"weights")
    p = _write(tmp_path, 'knowledge = "k.h5"\nt_final = 0.1\n[[param]]\nfield = "controller.kind"\n'
                         'values = ["adaptive", "learned"]\n')
    res = sweep.execute(sweep.load_sweep(p), tmp_path / "out", workers=1, quiet=True)
    assert res.ran == 2 and res.counts["ok"] == 2
    docs = {d["controller"]: d for d in res.docs.values()}
    assert docs["learned"]["knowledge"].endswith("k.h5") and docs["adaptive"]["knowledge"] is None
    # the stored weights changed the run: the network output differs from the adaptive run's
    assert docs["learned"]["summary"]["metrics"] != docs["adaptive"]["summary"]["metrics"]


def test_missing_report_is_written_by_the_next_run(smoke_done, tmp_path, capsys):
    """Interrupted while the report was written: index.csv and every run, but no report.md.
    The next run finds every run done, starts no cluster, and writes the report."""
    import shutil

    out = tmp_path / "out"
    shutil.copytree(smoke_done["out"], out)
    (out / "report.md").unlink()
    assert _sweep_cli([str(smoke_done["path"]), "--out", str(out), "--workers", "2"]) == 0
    text = capsys.readouterr().out
    assert "all 8 runs already done" in text and "ran 0" in text
    assert "Worst cases" in (out / "report.md").read_text()


def test_sweep_file_not_utf8_exits_2_with_one_line(tmp_path, capsys):
    p = tmp_path / "s.toml"
    p.write_bytes(b"name = '\xff\xfe'\n")
    assert _sweep_cli([str(p), "--out", str(tmp_path / "out"), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("heli-sym: error: ") and "UTF-8" in err, err


class _FakeCluster:
    def __init__(self, *args, **kwargs):
        self.closed = False

    def close(self):
        self.closed = True


class _FakeClient:
    def __init__(self, cluster, **kwargs):
        self.cluster = cluster

    def run(self, *args, **kwargs):
        pass

    def close(self):
        raise RuntimeError("client close failed")


def _fake_local_cluster(monkeypatch) -> list:
    import distributed

    made = []
    monkeypatch.setattr(distributed, "LocalCluster", lambda *a, **k: made.append(_FakeCluster()) or made[-1])
    monkeypatch.setattr(distributed, "Client", _FakeClient)
    return made


def test_local_cluster_closed_when_closing_the_client_fails(monkeypatch):
    from heli_sym.sweep.cluster import connect

    made = _fake_local_cluster(monkeypatch)
    with pytest.raises(RuntimeError, match="client close failed"):
        with connect(None, 1):
            pass
    assert len(made) == 1 and made[0].closed


def test_interrupt_silences_logs_only_until_the_sweep_ends(monkeypatch):
    """After an interrupt the dask, tornado and asyncio loggers are at CRITICAL while the cluster
    shuts down, and back at their levels once connect() is left."""
    import logging

    from heli_sym.sweep import cluster

    _fake_local_cluster(monkeypatch)
    monkeypatch.setattr(_FakeClient, "close", lambda self: None)
    names = ("distributed", "distributed.worker", "tornado", "asyncio")
    original = {n: logging.getLogger(n).level for n in names}
    logging.getLogger("distributed.worker").setLevel(logging.INFO)
    before = original | {"distributed.worker": logging.INFO}
    try:
        with pytest.raises(KeyboardInterrupt):
            with cluster.connect(None, 1):
                raise KeyboardInterrupt
        assert {n: logging.getLogger(n).level for n in names} == before
        with cluster.restored_log_levels():
            cluster.silence_logs()
            assert all(logging.getLogger(n).level == logging.CRITICAL for n in names)
        assert {n: logging.getLogger(n).level for n in names} == before
    finally:
        for n, level in original.items():
            logging.getLogger(n).setLevel(level)
