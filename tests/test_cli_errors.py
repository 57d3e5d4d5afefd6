"""One error format, and a hostile environment survived: every user error of every command is one
line ``heli-sym: error: ...`` with its documented status (argparse's included); an unwritable
cache falls back instead of crashing; a ``CC`` that does not exist is named; a failed command
leaves no empty output directory; the NumPy backend limits BLAS to one thread itself."""

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from heli_sym.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[1]

# (command words, a bad option, a missing required argument or option value)
COMMANDS = [
    (["analyze"], ["--bogus"], ["--out"]),
    (["config"], ["--bogus"], []),                       # no ACTION: the missing "required" one
    (["config", "show"], ["--bogus"], ["--config"]),
    (["config", "signals"], ["--bogus"], ["extra"]),     # takes no arguments
    (["simulate"], ["--bogus", "--out", "x"], []),       # no --out
    (["learn"], ["--bogus", "--out", "x.h5"], []),       # no --out
    (["paper"], ["--workers", "two", "--out", "x"], []),  # no --out
    (["sweep"], ["s.toml", "--bogus"], []),              # no SWEEP.toml
    (["generate"], ["--bogus"], ["--out"]),
]


def _one_error_line(err: str) -> str:
    assert err.count("\n") == 1 and err.startswith("heli-sym: error: "), err
    assert "usage:" not in err and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("words,bad,missing", COMMANDS, ids=[" ".join(c[0]) for c in COMMANDS])
def test_bad_and_missing_arguments_are_one_line_status_2(words, bad, missing, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for argv in (words + bad, words + missing):
        assert cli_main(argv) == 2, argv
        out, err = capsys.readouterr()
        assert out == "", (argv, out)
        _one_error_line(err)
        if words != ["config"] or argv != ["config"]:
            assert f"error: {' '.join(words)}: " in err, err   # names the command
    assert not list(tmp_path.iterdir())   # nothing was written


def test_no_command_and_config_without_action(capsys):
    assert cli_main([]) == 2
    err = _one_error_line(capsys.readouterr().err)
    for name in ("analyze", "config", "simulate", "learn", "paper", "sweep", "generate"):
        assert name in err
    assert cli_main(["config"]) == 2
    assert capsys.readouterr().err == "heli-sym: error: config: choose an action (show, signals)\n"
    assert cli_main(["--help"]) == 0
    out, err = capsys.readouterr()
    assert out.startswith("usage: heli-sym") and err == ""
    assert cli_main(["simulate", "--help"]) == 0 and "--backend" in capsys.readouterr().out


def test_config_signals_lists_every_signal_with_meaning_and_unit(capsys):
    """``heli-sym config signals``: a table of the signals a network may take (SIGNALS), name,
    meaning and unit, status 0; each row starts with a name that network.inputs* accepts."""
    from heli_sym import config
    from heli_sym.model.signals import SIGNALS

    assert cli_main(["config", "signals"]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    lines = out.splitlines()
    assert lines[0].split() == ["name", "meaning", "unit"] and len(lines) == 1 + len(SIGNALS)
    for line, (name, (meaning, unit, _label)) in zip(lines[1:], SIGNALS.items()):
        assert line.split()[0] == name and meaning in line and line.endswith("  " + unit), line
    assert "network 2 only" in next(line for line in lines if line.startswith("tau1 "))
    assert "network 2 only" not in next(line for line in lines if line.startswith("q1 "))
    # every listed name is accepted as an input of network 2 (tau1 too), none of them unknown
    names = [line.split()[0] for line in lines[1:]]
    cfg = config.load_config(sets=[f"network.inputs2={names!r}".replace("'", '"'),
                                   f"network.ranges2={[[-1.0, 1.0]] * len(names)!r}", "network.centres2=2"])
    assert cfg.networks.net2.inputs == tuple(names)


def test_console_script_errors_have_no_traceback(tmp_path):
    """Through a separate process: argparse's error and a missing command."""
    for argv, needle in ((["simulate", "--t-final", "x", "--out", "o"], "invalid float value"), ([], "choose a command")):
        proc = subprocess.run([sys.executable, "-m", "heli_sym.cli", *argv], capture_output=True, text=True,
                              cwd=tmp_path, timeout=120)
        assert proc.returncode == 2 and proc.stdout == ""
        assert needle in _one_error_line(proc.stderr)


# --- the cache ----------------------------------------------------------------------------
def _cli(argv, env, cwd):
    return subprocess.run([sys.executable, "-m", "heli_sym.cli", *argv], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=300)


def _copy_library(lib: Path, into: Path) -> None:
    into.mkdir(parents=True, exist_ok=True)
    for suffix in (".so", ".json"):
        shutil.copy2(lib.with_suffix(suffix), into / lib.with_suffix(suffix).name)


def _fallback(tmp: Path) -> Path:
    """The per-user temporary cache with TMPDIR=tmp."""
    return tmp / f"heli-sym-cache-{os.getuid()}"


SIM = ["simulate", "--t-final", "0.01", "--quiet"]


def test_cache_that_is_a_regular_file_falls_back(cbackend, tmp_path):
    """HELI_SYM_CACHE is a file: the library comes from the per-user temporary cache (here
    filled with the session's library, so nothing compiles), with one note naming both."""
    bad = tmp_path / "cache-file"
    bad.write_text("not a directory")
    tmpdir = tmp_path / "tmp"
    _copy_library(cbackend.path, _fallback(tmpdir))
    env = dict(os.environ, HELI_SYM_CACHE=str(bad), TMPDIR=str(tmpdir))
    proc = _cli([*SIM, "--out", str(tmp_path / "o")], env, tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == (f"heli-sym: note: cache {bad} is not writable (not a directory); "
                           f"using {_fallback(tmpdir)}\n")
    assert (tmp_path / "o" / "summary.json").exists() and bad.read_text() == "not a directory"


def test_cache_whose_lock_cannot_be_created(cbackend, tmp_path, monkeypatch, capsys):
    """In process, no mocks: the lock path is a directory, so creating the lock fails for real
    (IsADirectoryError). With a valid library there it is used without a lock and without a
    word; without one, the library comes from the temporary cache, with one note."""
    from heli_sym import codegen

    key = cbackend.path.stem[len("libheli-"):]
    cache = tmp_path / "cache"
    _copy_library(cbackend.path, cache)
    (cache / f"libheli-{key}.lock").mkdir()
    monkeypatch.setenv("HELI_SYM_CACHE", str(cache))
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    monkeypatch.setattr("tempfile.tempdir", None)   # gettempdir() reads TMPDIR again
    (tmp_path / "tmp").mkdir()
    lib, info = codegen.build_library()
    assert lib == cache / cbackend.path.name and info["cached"] and capsys.readouterr().err == ""
    for suffix in (".so", ".json"):
        (cache / cbackend.path.with_suffix(suffix).name).unlink()
    _copy_library(cbackend.path, _fallback(tmp_path / "tmp"))
    lib, info = codegen.build_library()
    assert lib == _fallback(tmp_path / "tmp") / cbackend.path.name and info["cached"]
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"heli-sym: note: cache {cache} is not writable (")
    assert os.environ["HELI_SYM_CACHE"] == str(_fallback(tmp_path / "tmp"))   # for workers and pools


def _ro_bind_available() -> bool:
    if not shutil.which("unshare") or os.geteuid() != 0:
        return False
    probe = subprocess.run(["unshare", "-m", "sh", "-c", "mount --bind -o ro / / 2>/dev/null || "
                            "mount --bind -o ro /tmp /tmp"], capture_output=True)
    return probe.returncode == 0


@pytest.mark.skipif(not _ro_bind_available(), reason="needs unshare -m and a read-only bind mount (root)")
def test_read_only_cache_with_a_valid_library(cbackend, tmp_path):
    """A real read-only file system (a read-only bind mount in a private mount namespace; root
    ignores chmod): the cached library is used, nothing is written, no note, no traceback."""
    cache = tmp_path / "ro-cache"
    _copy_library(cbackend.path, cache)
    before = sorted(p.name for p in cache.iterdir())
    script = (f"mount --bind -o ro {cache} {cache} && touch {cache}/probe 2>/dev/null && exit 99; "
              f"exec {sys.executable} -m heli_sym.cli {' '.join(SIM)} --out {tmp_path / 'o'}")
    env = dict(os.environ, HELI_SYM_CACHE=str(cache), TMPDIR=str(tmp_path / "tmp"))
    proc = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, env=env,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "" and (tmp_path / "o" / "summary.json").exists()
    assert sorted(p.name for p in cache.iterdir()) == before and not (tmp_path / "tmp").exists()


def test_cc_that_does_not_exist_is_named_and_leaves_no_output_dir(tmp_path):
    env = dict(os.environ, CC="/nonexistent/cc -O1", HELI_SYM_CACHE=str(tmp_path / "empty-cache"))
    out = tmp_path / "new" / "out"
    proc = _cli([*SIM, "--out", str(out)], env, tmp_path)
    assert proc.returncode == 5, proc.stderr
    err = _one_error_line(proc.stderr)
    assert "CC='/nonexistent/cc -O1'" in err and "/nonexistent/cc" in err
    assert not (tmp_path / "new").exists()   # created by the command, still empty: removed


# --- empty output directories ---------------------------------------------------------------
def test_failed_command_removes_only_the_empty_dirs_it_created(tmp_path):
    from heli_sym.errors import BuildError
    from heli_sym.io import output_dir, output_file, removing_empty_outputs

    kept = tmp_path / "existing"
    kept.mkdir()
    for exc in (BuildError("x"), KeyboardInterrupt()):
        with pytest.raises(type(exc)):
            with removing_empty_outputs():
                output_dir(tmp_path / "a" / "b")
                output_dir(kept)
                output_file(tmp_path / "f" / "k.h5")
                output_dir(tmp_path / "full")
                (tmp_path / "full" / "partial.json").write_text("{}")
                raise exc
        assert sorted(p.name for p in tmp_path.iterdir()) == ["existing", "full"]
        shutil.rmtree(tmp_path / "full")
    with removing_empty_outputs():   # success: the directory stays, even empty
        output_dir(tmp_path / "ok")
    assert (tmp_path / "ok").is_dir()
    with pytest.raises(Exception, match="exists and is not a directory"):   # the early check stays
        (tmp_path / "file").write_text("")
        output_dir(tmp_path / "file")


# --- the NumPy backend's BLAS threads -------------------------------------------------------
def test_numpy_backend_limits_blas_to_one_thread(monkeypatch):
    """With the BLAS pool at 2 threads outside, it is 1 inside rhs and inside advance (seen
    from within the stage solves of a step), whichever caller runs it; and 2 again after."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    import heli_sym
    from heli_sym.control.vectors import N_XP
    from heli_sym.sim import numpy_backend as nbm

    def blas_threads():
        return {i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"}

    seen = []

    class Stop(Exception):
        pass

    orig_evaluate = nbm._Problem.evaluate

    def evaluate(self, *a, **k):
        seen.append(blas_threads())
        return orig_evaluate(self, *a, **k)

    def step(self, *a, **k):
        seen.append(blas_threads())
        raise Stop

    monkeypatch.setattr(nbm._Problem, "evaluate", evaluate)
    cfg = heli_sym.load_config("default")
    with threadpoolctl.threadpool_limits(2, user_api="blas"):
        assert blas_threads() == {2}
        x = np.zeros(cfg.networks.n_state)
        x[:N_XP] = cfg.initial_state
        nbm.NumpyBackend(cfg.networks).rhs(0.0, x, cfg.packed)
        assert seen == [{1}]
        monkeypatch.setattr(nbm.NumpyBackend, "_step", step)
        with pytest.raises(Stop):
            heli_sym.simulate(cfg, t_final=0.01, backend="numpy")
        assert seen[-1] == {1} and len(seen) >= 2
        assert blas_threads() == {2}   # restored


# --- a sweep interrupted ------------------------------------------------------------------
_SLOW_SWEEP = """
import sys, time
import heli_sym.sweep.execution as ex
from heli_sym.cli import main

def slow(task):
    time.sleep(3.0)
    from heli_sym.sweep import run_task
    return run_task(task)

orig = ex._submit
ex._submit = lambda client, sweep, todo, task_fn: orig(client, sweep, todo, slow)
sys.exit(main(sys.argv[1:]))
"""


def test_interrupted_sweep_prints_only_its_own_message(tmp_path, _cache_dir):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it) while runs are in flight on
    a LocalCluster: status 130, heli-sym's lines only (no Traceback, no CommClosedError)."""
    pytest.importorskip("distributed")
    import time

    from test_sweep import _short_smoke

    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_SWEEP, "sweep", str(_short_smoke(tmp_path)), "--out",
                             str(out), "--workers", "2", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, cwd=tmp_path)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120 and not list((out / "runs").glob("*.json")) and proc.poll() is None:
        time.sleep(0.1)
    time.sleep(1.0)   # the next runs are in flight now
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "CommClosedError" not in err, err
    assert all(line.startswith("heli-sym: ") for line in err.splitlines()), err
    assert "sweep interrupted with" in err and (out / "index.csv").exists()


def _failing_compilers(tmp: Path) -> Path:
    """A directory of cc, gcc and clang that exit 1 at once (``--version`` included)."""
    bin_dir = tmp / "bin"
    bin_dir.mkdir()
    for name in ("cc", "gcc", "clang"):
        (bin_dir / name).write_text("#!/bin/sh\nexit 1\n")
        (bin_dir / name).chmod(0o755)
    return bin_dir


def test_compiler_that_does_not_run_leaves_the_cached_library(cbackend, tmp_path, monkeypatch):
    """A cc on PATH whose --version fails (CC unset) is no compiler: the verified library of
    the session's cache is used."""
    from heli_sym import codegen

    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", f"{_failing_compilers(tmp_path)}{os.pathsep}{os.environ['PATH']}")
    lib, info = codegen.build_library()
    assert lib == cbackend.path and info["cached"] and info["compile_s"] == 0.0


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="chown needs root")
def test_no_compiler_ignores_a_temporary_cache_of_another_user(cbackend, tmp_path, monkeypatch):
    """No compiler and an unusable cache: a library in a temporary cache directory that another
    user owns is not loaded (the error says there is no compiler)."""
    from heli_sym import codegen
    from heli_sym.errors import BuildError

    bad = tmp_path / "cache-file"
    bad.write_text("not a directory")
    fb = _fallback(tmp_path / "tmp")
    _copy_library(cbackend.path, fb)
    for p in (fb, *fb.iterdir()):
        os.chown(p, 65534, 65534)
    empty = tmp_path / "empty-bin"
    empty.mkdir()
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.setenv("HELI_SYM_CACHE", str(bad))
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    monkeypatch.setattr("tempfile.tempdir", None)   # gettempdir() reads TMPDIR again
    with pytest.raises(BuildError, match="no C compiler found"):
        codegen.build_library()
    os.chown(fb, os.getuid(), os.getgid())   # the same directory, ours: its library serves
    lib, info = codegen.build_library()
    assert lib == fb / cbackend.path.name and info["cached"]
