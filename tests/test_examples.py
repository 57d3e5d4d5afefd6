"""The scripts in examples/ and the README's "Use from Python" snippet run as they are.

Each example runs as a subprocess with ``--quick`` and a temporary ``--out``; the test checks
its exit status, the files it promises and a meaningful line of its output. A file added to
examples/ without an entry in CHECKS fails ``test_every_example_is_covered``.
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
NUM = r"(-?\d+(?:\.\d*)?(?:e[+-]?\d+)?)"


def _latex(out, d):
    lam = float(re.search(rf"zero-dynamics eigenvalue: {NUM} 1/s", out).group(1))
    assert lam < 0, "the printed Vario's zero dynamics is stable"
    tex = (d / "derivation.tex").read_text()
    assert tex.count(r"\begin{equation*}") == 5 and "M(q) =" in tex and r"\phi(\dot q_3)" in tex


def _study(out, d):
    assert "they coincide" in out
    rows = np.array(re.findall(rf"^\s*{NUM}\s+{NUM}\s+{NUM}\s+{NUM}\s*$", out, re.M), dtype=float)
    assert rows.shape == (4, 4) and np.all(rows[:, 2] < 0)
    np.testing.assert_allclose(rows[:, 2], rows[:, 3], rtol=1e-5)  # eigenvalue == transmission zero


def _closed_loop(out, d):
    assert re.search(r"^ok: 2 s simulated", out, re.M)
    e1 = float(re.search(rf"RMS e1: whole run {NUM} m", out).group(1))
    assert 0 < e1 < 0.1


def _learn(out, d):
    from heli_sym import Knowledge

    k = Knowledge.load(d / "knowledge.h5")
    assert k.W1.shape == (2187,) and np.all(np.isfinite(k.W2))
    rows = re.findall(rf"(adaptive|learned)\s+{NUM}\s+{NUM}\s+{NUM}$", out, re.M)
    assert len(rows) == 4 and all(0 < float(v) < 1e-2 for r in rows for v in r[1:])
    assert out.count("learned is ") == 2


def _nlsys(out, d):
    q2, q2_lin = (float(v) for v in re.search(rf"yaw q2 = {NUM} rad \(linear {NUM}\)", out).groups())
    assert q2 != 0 and abs(q2 - q2_lin) < 1e-3 * abs(q2) + 1e-6


# script -> (files it writes into --out, check of (stdout, out dir))
CHECKS = {
    "derivation_latex.py": (["derivation.tex"], _latex),
    "parameter_study.py": (["parameter_study.png"], _study),
    "closed_loop.py": (["closed_loop.png"], _closed_loop),
    "learn_and_reuse.py": (["knowledge.h5"], _learn),
    "nlsys_response.py": (["nlsys_response.png"], _nlsys),
}


def _run(args, cwd):
    env = os.environ | {"MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"{args[0]} exited {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
    return proc.stdout


def test_every_example_is_covered():
    """Every script is run here; every other example file (a configuration) by a test that names it."""
    files = {p.name for p in EXAMPLES.iterdir() if p.is_file() and not p.name.startswith(".")}
    scripts = {f for f in files if f.endswith(".py")}
    assert scripts == set(CHECKS), f"examples without a test: {sorted(scripts ^ set(CHECKS))}"
    tests = " ".join(p.read_text() for p in Path(__file__).parent.glob("test_*.py"))
    others = sorted(f for f in files - scripts if f not in tests)
    assert not others, f"example files no test uses: {others}"


@pytest.mark.parametrize("script", sorted(CHECKS))
def test_example(script, tmp_path):
    outputs, check = CHECKS[script]
    out_dir = tmp_path / "out"
    stdout = _run([str(EXAMPLES / script), "--quick", "--out", str(out_dir)], cwd=tmp_path)
    for name in outputs:
        f = out_dir / name
        assert f.is_file() and f.stat().st_size > 0, f"{script} did not write {name}"
        if name.endswith(".png"):
            assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 10_000
    check(stdout, out_dir)


def readme_snippet() -> str:
    """The first ```python block of the README's "Use from Python" section."""
    text = (ROOT / "README.md").read_text()
    section = re.search(r"^## Use from Python\n(.*?)(?=^## )", text, re.M | re.S)
    assert section, 'README.md has no "## Use from Python" section'
    block = re.search(r"^```python\n(.*?)^```", section.group(1), re.M | re.S)
    assert block, 'the "Use from Python" section has no ```python block'
    return block.group(1)


def test_readme_snippet_runs(tmp_path):
    code = readme_snippet()
    assert len(code.strip().splitlines()) <= 12, "the README snippet should stay about ten lines"
    (tmp_path / "snippet.py").write_text(code)
    out = _run([str(tmp_path / "snippet.py")], cwd=tmp_path)
    assert re.search(r"zero-dynamics eigenvalue -\d", out) and re.search(r"^ok at t = 5 s", out, re.M)
