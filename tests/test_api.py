"""The public Python API (heli_sym.__all__), each checked against an independent computation."""

from __future__ import annotations

import dataclasses
import json

import control
import numpy as np
import pytest

import heli_sym
from heli_sym.config import config_hash
from heli_sym.control.vectors import CTRL, N_XP
from heli_sym.errors import ConfigError, DataError


# --- Config ---------------------------------------------------------------------------------------
def test_config_is_immutable_and_replace_validates():
    cfg = heli_sym.load_config()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.controller.k1 = 3.0
    with pytest.raises(ValueError):
        cfg.packed["pc"][0] = 3.0  # derived arrays are read-only too
    new = cfg.replace({"controller.k1": 2.0})
    assert new.controller.k1 == 2.0 and cfg.controller.k1 == 1.0
    assert new.packed["pc"][CTRL.index("k1")] == 2.0 and cfg.packed["pc"][CTRL.index("k1")] == 1.0
    with pytest.raises(ConfigError, match="controller.k1"):
        cfg.replace({"controller.k1": 0.2})  # Remark 3
    with pytest.raises(ConfigError, match="controller.nope"):
        cfg.replace({"controller.nope": 1})


def test_override_forms_agree_and_the_hash_is_that_of_the_dict():
    a = heli_sym.load_config("default", {"controller.k1": 2.0, "plant.m11": 7.2})
    b = heli_sym.load_config("default", {"controller": {"k1": 2.0}, "plant": {"m11": 7.2}})
    c = heli_sym.load_config("default", ["controller.k1=2.0", "plant.m11=7.2"])
    assert a == b == c and a.hash == b.hash == c.hash
    assert a.hash == config_hash(a.to_dict()) != heli_sym.load_config().hash
    assert dataclasses.replace(a, name="other").hash == a.hash  # the display name is not hashed
    assert heli_sym.Config.from_dict(a.to_dict()) == a
    json.dumps(a.to_dict())  # JSON-ready


def test_derived_quantities_follow_the_fields():
    cfg = heli_sym.load_config()
    lo, hi = cfg.network.ranges1[2]
    lat1, _lat2 = cfg.lattices
    assert lat1[2].tolist() == [lo, (hi - lo) / 2, cfg.network.width1 * (hi - lo) / 2]
    tol = cfg.tolerances
    assert tol.shape == (N_XP + sum(cfg.networks.nodes),) == (cfg.networks.n_state,) and tol[3] == cfg.simulation.atol_dq and tol[-1] == cfg.simulation.atol_w
    assert cfg.initial_state.tolist() == [*cfg.initial.q, *cfg.initial.dq, cfg.initial.dq[2]]
    assert cfg.breakpoints(20.0) == [6.0, 12.0]
    assert cfg.replace({"reference.variant": "smoothed"}).breakpoints() == []


# --- Plant, derive, linearize ------------------------------------------------------------------------
def _numeric_dynamics(plant: heli_sym.Plant, q, dq, tau):
    """q'' from the matrices, solved by NumPy (independent of CasADi's solve)."""
    import casadi as ca

    f = ca.Function("m", [plant.q, plant.dq], [plant.M, plant.D, plant.G, plant.H, plant.C])
    M, D, G, H, C = (np.asarray(m) for m in f(q, dq))
    return np.linalg.solve(M, C @ tau - D @ dq - G.ravel() - H.ravel())


def test_forward_dynamics_against_numpy_solve_of_the_matrices(rng):
    plant = heli_sym.Plant({"m23": 0.12, "c11": 3.0})
    for _ in range(20):
        q, dq, tau = rng.uniform(-3, 3, 3), rng.uniform(-1, 1, 3) * [1, 2, 150], rng.uniform(-1e-3, 1e-3, 2)
        got = np.asarray(plant.forward_dynamics(q, dq, tau)).ravel()
        np.testing.assert_allclose(got, _numeric_dynamics(plant, q, dq, tau), rtol=1e-10, atol=1e-12)


def test_plant_rejects_bad_parameters():
    with pytest.raises(ConfigError, match="m99"):
        heli_sym.Plant({"m99": 1.0})
    with pytest.raises(ConfigError, match="m33"):
        heli_sym.Plant({"m33": -1.0})


def test_nlsys_linearized_by_python_control_equals_linearize():
    plant = heli_sym.Plant()
    eq = heli_sym.derive(plant).equilibrium()
    x0, u0 = [0, 0, 0, 0, 0, eq["dq3"]], [eq["tau1"], eq["tau2"]]
    sys = heli_sym.linearize(plant)
    ref = control.linearize(plant.nlsys(), x0, u0)  # finite differences of the I/O system
    scale = np.max(np.abs(sys.A)), np.max(np.abs(sys.B))
    assert np.max(np.abs(ref.A - sys.A)) < 1e-5 * scale[0] and np.max(np.abs(ref.B - sys.B)) < 1e-5 * scale[1]
    assert sys.output_labels == ["q1", "q2"] and sys.input_labels == ["tau1", "tau2"]


def test_equilibrium_holds_and_its_eigenvalue_is_the_transmission_zero():
    plant = heli_sym.Plant()
    d = heli_sym.derive(plant)
    eq = d.equilibrium()
    ddq = np.asarray(plant.forward_dynamics([0, 0, 0], [0, 0, eq["dq3"]], [eq["tau1"], eq["tau2"]])).ravel()
    assert np.max(np.abs(ddq)) < 1e-8 and eq["residual"] < 1e-8
    zeros = heli_sym.linearize(plant).zeros()
    nonzero = zeros[np.isfinite(zeros) & (np.abs(zeros) > 1e-6)]
    assert np.min(np.abs(nonzero - d.eigenvalue())) < 1e-6 * abs(d.eigenvalue()) and d.eigenvalue() < 0
    # a finite difference of the zero dynamics along q3' gives the same eigenvalue
    import casadi as ca

    phi = ca.Function("phi", [plant.q, plant.dq], [d.zero_dynamics])
    h = 1e-4
    fd = (float(phi([0, 0, 0], [0, 0, eq["dq3"] + h])) - float(phi([0, 0, 0], [0, 0, eq["dq3"] - h]))) / (2 * h)
    assert fd == pytest.approx(d.eigenvalue(), rel=1e-6)


def test_decomposition_and_f1_against_the_full_model(rng):
    import casadi as ca

    plant = heli_sym.Plant()
    d = heli_sym.derive(plant)
    res = ca.Function("r", [plant.q, plant.dq, plant.tau, d.acc], [ca.vertcat(*(s.residual for s in d.decomposition))])
    for _ in range(10):
        q, dq, tau = rng.uniform(-3, 3, 3), rng.uniform(-1, 1, 3) * [1, 2, 150], rng.uniform(-1e-3, 1e-3, 2)
        ddq = _numeric_dynamics(plant, q, dq, tau)
        assert np.max(np.abs(np.asarray(res(q, dq, tau, ddq)))) < 1e-9
    # at hover on the reference, f1 is minus the collective that holds the altitude
    eq = d.equilibrium()
    f1 = ca.Function("f1", [d.z1, d.gamma], [d.f1])
    assert float(f1([-0.2, 0, eq["dq3"], 0, -0.2, 0, 0], 1.0)) == pytest.approx(-eq["tau1"], rel=1e-9)
    latex = d.latex()
    assert {"M", "D", "f1", "f2", "zero_dynamics"} <= set(latex) and r"\dot q_{3}" in latex["zero_dynamics"]


# --- simulate, Result, learn, Knowledge ------------------------------------------------------------------
@pytest.fixture(scope="module")
def short_cfg():
    return heli_sym.load_config(overrides={"simulation.t_final": 0.2})


def test_simulate_numpy_and_c_agree_and_a_result_survives_save_and_load(short_cfg, cbackend, tmp_path):
    res_np = heli_sym.simulate(short_cfg, backend="numpy")
    res_c = heli_sym.simulate(short_cfg, backend="c")
    assert res_np.status == res_c.status == "ok"
    np.testing.assert_allclose(res_c.signals["q"][-1], res_np.signals["q"][-1], rtol=1e-9, atol=1e-12)
    res_c.save(tmp_path)
    back = heli_sym.Result.load(tmp_path)
    assert set(back.signals) == set(res_c.signals)
    for k, v in res_c.signals.items():
        np.testing.assert_array_equal(back.signals[k], v, err_msg=k)
    assert back.summary == res_c.summary == json.loads((tmp_path / "summary.json").read_text())
    assert back.config == short_cfg


def test_result_load_refuses_what_is_not_a_results_file(tmp_path):
    (tmp_path / "results.h5").write_bytes(b"not hdf5")
    with pytest.raises(DataError, match="results file"):
        heli_sym.Result.load(tmp_path)


def test_learn_save_load_and_reuse(short_cfg, cbackend, tmp_path):
    k = heli_sym.learn(short_cfg, window=(0.1, 0.2))
    assert (k.W1.shape, k.W2.shape) == tuple((n,) for n in short_cfg.networks.nodes) and np.abs(k.W1).max() > 0
    path = k.save(tmp_path / "k.h5")
    back = heli_sym.Knowledge.load(path, short_cfg)
    np.testing.assert_array_equal(back.W2, k.W2)
    assert back.config == short_cfg and back.windows == [(0.1, 0.2), (0.1, 0.2)]
    learned = short_cfg.replace({"controller.kind": "learned"})
    res = heli_sym.simulate(learned, knowledge=back)
    np.testing.assert_array_equal(res.W1[-1], k.W1)  # constant weights: no adaptation
    with pytest.raises(ConfigError, match="knowledge"):
        heli_sym.simulate(learned)
    with pytest.raises(ConfigError, match="knowledge"):
        heli_sym.simulate(short_cfg, knowledge=back)
    with pytest.raises(DataError, match="network.width1"):
        heli_sym.simulate(learned.replace({"network.width1": 2.0}), knowledge=back)
    with pytest.raises(ConfigError, match="window"):
        heli_sym.learn(short_cfg, window=(0.1, 5.0))


# --- analyze ---------------------------------------------------------------------------------------------
def test_analyze_a_config_and_its_plant_alike_and_the_cli_writes_the_same(tmp_path):
    from heli_sym.cli import main

    cfg = heli_sym.load_config(overrides={"plant.m23": 0.11})
    a = heli_sym.analyze(cfg).to_dict()
    b = heli_sym.analyze(heli_sym.Plant({"m23": 0.11})).to_dict()
    assert a["equilibrium"] == b["equilibrium"] and a["linearization"] == b["linearization"]
    assert main(["analyze", "--set", "plant.m23=0.11", "--json", str(tmp_path / "a.json")]) == 0
    cli = json.loads((tmp_path / "a.json").read_text())
    assert cli["equilibrium"] == json.loads(json.dumps(a["equilibrium"]))
    path = heli_sym.analyze().write_report(tmp_path / "rep")
    assert path.name == "report.md" and (tmp_path / "rep" / "pole_zero.png").is_file()
