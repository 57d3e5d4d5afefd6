"""python-control against CasADi, and the analyze command end to end."""

import json
import subprocess
import sys

import numpy as np
import pytest

from heli_sym.model import analysis


@pytest.fixture(scope="module")
def res(P, pvec):
    return analysis.analyze(P, pvec)


def test_casadi_jacobians_match_control_linearize(res):
    assert res["lin"]["casadi_vs_control"]["A_max_rel"] < 1e-6
    assert res["lin"]["casadi_vs_control"]["B_max_rel"] < 1e-6


def test_zero_at_origin_and_zero_dynamics_eigenvalue(res):
    z = res["lin"]["finite_zeros"]
    assert np.min(np.abs(z)) < 1e-9  # q3 cyclic
    assert res["zd_vs_zero"]["abs_diff"] < 1e-6 * abs(res["eigenvalue"])
    assert res["lin"]["minimum_phase"] is True
    assert max(res["lin"]["zero_min_singular_value"]) < 1e-8


def test_poles_are_eigenvalues_of_a_finite_difference_jacobian(res, P, pvec):
    x0, u0 = res["lin"]["x0"], res["lin"]["u0"]

    def f(x):
        return np.concatenate([x[3:], np.asarray(P.forward(x[:3], x[3:], u0, pvec)).ravel()])

    h = 1e-6
    J = np.column_stack([(f(x0 + h * e) - f(x0 - h * e)) / (2 * h) for e in np.eye(6)])
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(J).real), np.sort(res["lin"]["poles"].real), atol=1e-6)


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "heli_sym.cli", *args], capture_output=True, text=True, **kw)


def test_analyze_cli_writes_report_and_json(tmp_path):
    out = _cli("analyze", "--out", str(tmp_path / "rep"), "--json", str(tmp_path / "a.json"))
    assert out.returncode == 0, out.stderr
    doc = json.loads((tmp_path / "a.json").read_text())
    for key, fields in {"equilibrium": ("dq3", "tau1", "tau2", "residual"), "zero_dynamics": ("eigenvalue",),
                        "linearization": ("poles", "transmission_zeros", "minimum_phase"),
                        "properties": ("skew_symmetry_max_abs", "m22dot_minus_2d22_max_abs"),
                        "decomposition": ("max_abs_residual",)}.items():
        for f in fields:
            assert f in doc[key], (key, f)
    assert all(len(p) == 2 for p in doc["linearization"]["poles"])
    text = (tmp_path / "rep" / "report.md").read_text()
    assert "minimum phase" in text and "pole_zero.png" in text
    for png in ("pole_zero.png", "zero_dynamics.png"):
        data = (tmp_path / "rep" / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("args, fragment", [
    (["--set", "m11=-2"], "plant.m11: must be positive"),
    (["--set", "nonsense=1"], "plant.nonsense: unknown name"),
    (["--set", "m33=abc"], "plant.m33: not a number"),
])
def test_analyze_bad_input_exit_2_one_line(args, fragment):
    out = _cli("analyze", *args)
    assert out.returncode == 2
    assert fragment in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_parameter_file(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("m11 = 8.0\n")
    assert _cli("analyze", "--params", str(f)).returncode == 0
    f.write_text("m11 = 8.0\n[extra]\nx = 1\n")
    out = _cli("analyze", "--params", str(f))
    assert out.returncode == 2 and "unknown table" in out.stderr


def test_nonconverging_rootfinder_exits_nonzero(tmp_path):
    out = _cli("analyze", "--dq3-start=0", "--json", str(tmp_path / "a.json"))
    assert out.returncode == 4
    assert "did not converge" in out.stderr and "residual" in out.stderr
    assert not (tmp_path / "a.json").exists()



def test_pole_zero_map_counts_coincident_points():
    """The pole-zero map labels repeated points with their count (poles at the origin of the
    hover linearization coincide); points 1e-3 apart stay distinct."""
    import numpy as np

    from heli_sym.reports.analysis import _multiplicities
    got = sorted((round(v.real, 3), round(v.imag, 3), n)
                 for v, n in _multiplicities(np.array([0, 0, 1e-12, -2.438, -2.438 + 1e-9, 5j])))
    assert got == [(-2.438, 0.0, 2), (0.0, 0.0, 3), (0.0, 5.0, 1)]
    assert sorted(n for _, n in _multiplicities(np.array([1.0, 2.0, 1.0 + 1e-3]))) == [1, 1, 1]
