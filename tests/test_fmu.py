"""The FMI 2.0 FMUs (heli-sym export fmu): FMPy, an independent FMI client, validates and
simulates each of them, and what they compute is heli-sym's own C: the plant's derivatives are
heli_plant_deriv's and the NumPy oracle's, a co-simulation of the plant FMU with the controller
FMU (and the closed-loop FMU) is heli-sym's sampled-data simulation ``run_sampled``.

The agreement with run_sampled, measured (default configuration, 10 kHz, 0.5 s, relative to
each state's largest magnitude over the run):

- with the FMUs' binaries rebuilt from their sources/ with the flags of heli-sym's own library
  (``heli_sym.codegen.build.CFLAGS``): bitwise equal (0), at every logged sample: the stepping
  is the same, sample for sample;
- with the binaries as shipped (``-O2`` for baseline x86-64, no fused multiply-adds, against
  run_sampled's ``-O3 -march=native -ffp-contract=fast``): 1e-16 up to t = 0.2 s, then up to
  2.6e-4 (tau2: 2.6e-3 against its 3.1 peak). Not an error of the FMUs but the loop's own
  sensitivity: the differences are rounding-level (1e-16) until t = 0.237 s, where s2 and tau2
  first differ by 1e-10, and grow about 1e5-fold in the next 13 ms. run_sampled against itself
  from q2(0) perturbed by 1e-12 rad differs likewise: 1.7e-9 at t = 0.05 s, 1.4e-5 at 0.1 s,
  1.4e-4 at 0.15 s. The rounding of different instructions is such a perturbation.
"""

import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Model, FMU2Slave
from fmpy.validation import validate_fmu

from heli_sym import config
from heli_sym.codegen.build import CFLAGS, compiler_command
from heli_sym.control.vectors import AUX
from heli_sym.embedded.fmu import MODEL_IDENTIFIERS, export_fmu, platform_dir
from heli_sym.errors import BuildError, ConfigError

try:
    CC = compiler_command()
except BuildError:
    CC = None
needs_cc = pytest.mark.skipif(CC is None, reason="needs a C compiler: an FMU's binary is compiled when it is "
                                                 "exported, and FMPy simulates binaries")

RATE = 10_000.0
T = 1.0 / RATE
T_FINAL = 0.5
STATES = ["q1", "q2", "q3", "dq1", "dq2", "dq3"]
WHATS = ("plant", "controller", "closed-loop")


@pytest.fixture(scope="module")
def cfg():
    return config.load_config("default")


@pytest.fixture(scope="module")
def fmus(cfg, tmp_path_factory):
    if CC is None:
        pytest.skip("needs a C compiler: an FMU's binary is compiled when it is exported")
    d = tmp_path_factory.mktemp("fmu")
    return {w: (d / f"{w}.fmu", export_fmu(cfg, w, d / f"{w}.fmu", rate_hz=None if w == "plant" else RATE))
            for w in WHATS}


@pytest.fixture(scope="module")
def sampled(cfg):
    """heli-sym's own sampled-data simulation: rows every simulation.log_dt (0.01 s)."""
    from heli_sym.embedded.sampled import run_sampled

    res = run_sampled(cfg, RATE, t_final=T_FINAL)
    assert res.status == "ok"
    return res


def _slave(path, name):
    md = read_model_description(str(path))
    f = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=name)
    f.instantiate()
    return f, {v.name: v.valueReference for v in md.modelVariables}


def _start(f, start=None):
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    for vrs, vals in (start or []):
        f.setReal(vrs, vals)
    f.exitInitializationMode()


def _rebuilt(path, out, flags):
    """The FMU at ``path`` with its binary compiled again from its sources/ (its SourceFiles) with
    ``flags``, as ``out``."""
    md = read_model_description(str(path))
    mid = md.coSimulation.modelIdentifier
    d = out.with_suffix("")
    with zipfile.ZipFile(path) as z:
        z.extractall(d)
    plat, suffix = platform_dir()
    lib = d / "binaries" / plat / f"{mid}{suffix}"
    subprocess.run([*CC, *flags, "-o", str(lib), *_sources(md), "-lm"], cwd=d / "sources",
                   check=True, capture_output=True, timeout=300)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for f in sorted(p for p in d.rglob("*") if p.is_file()):
            z.write(f, f.relative_to(d).as_posix())
    return out


def _sources(md):
    """The C files of the FMU's SourceFiles (as FMPy reads them)."""
    (bc,) = md.buildConfigurations
    return bc.sourceFileSets[0].sourceFiles


def _rel(a, ref):
    """max over rows of |a - ref| relative to each column's largest |ref|"""
    return float(np.max(np.abs(a - ref) / np.max(np.abs(ref), axis=0)))


# --- what is written ------------------------------------------------------------------------------------
@needs_cc
def test_every_fmu_validates_with_fmpy(fmus):
    for what, (path, info) in fmus.items():
        assert validate_fmu(str(path)) == [], what
        md = read_model_description(str(path), validate=True)
        assert md.fmiVersion == "2.0" and md.guid == info["guid"] and md.guid.startswith("{")
        mid = MODEL_IDENTIFIERS[what]
        assert md.coSimulation.modelIdentifier == mid
        assert (md.modelExchange is not None) == (what == "plant")
        assert info["types"] == (["ModelExchange", "CoSimulation"] if what == "plant" else ["CoSimulation"])
        names = zipfile.ZipFile(path).namelist()
        assert info["binary"] == f"binaries/{platform_dir()[0]}/{mid}{platform_dir()[1]}" and info["binary"] in names
        assert {f"sources/{h}" for h in ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h",
                                         "README.md")} <= set(names)
        assert all(f"sources/{f}" in names for f in _sources(md))
        assert "BSD" in zipfile.ZipFile(path).read("sources/README.md").decode()
        units = {u.name for u in md.unitDefinitions}
        assert {"m", "rad", "m/s", "rad/s", "1"} <= units
        for v in md.modelVariables:
            assert v.type != "Real" or v.unit in units, (what, v.name)
            # a start value wherever FMI 2.0 allows one (it forbids one on calculated variables)
            assert (v.start is not None) == (v.initial != "calculated"), (what, v.name)
        assert info["warning"] is None


@needs_cc
def test_the_variables_of_each_fmu(fmus, cfg):
    md = {w: read_model_description(str(p)) for w, (p, _) in fmus.items()}
    by = {w: {v.name: v for v in m.modelVariables} for w, m in md.items()}
    p = by["plant"]
    x0 = cfg.initial_state[:6]
    for i, n in enumerate(STATES):
        assert p[n].causality == "output" and float(p[n].start) == x0[i]
        assert p[f"der({n})"].derivative is p[n]
    assert [u.variable.name for u in md["plant"].derivatives] == [f"der({n})" for n in STATES]
    assert p["tau1"].causality == p["tau2"].causality == "input"
    assert p["m11"].causality == "parameter" and float(p["m11"].start) == cfg.packed["pp"][0]
    c = by["controller"]
    assert all(c[n].causality == "input" for n in STATES + ["ref_q1d", "ref_ddq2d"])
    assert c["external_reference"].type == "Boolean" and c["external_reference"].start == "false"
    assert [u.variable.name for u in md["controller"].outputs] == list(AUX)
    cl = by["closed-loop"]
    assert [u.variable.name for u in md["closed-loop"].outputs] == STATES + list(AUX) + ["xf"]
    assert cl["substeps"].type == "Integer" and int(cl["substeps"].start) == 1
    assert float(cl["sample_period"].start) == float(c["sample_period"].start) == T


@needs_cc
def test_sources_compile_strictly_export_only_fmi_and_allocate_through_the_callbacks(fmus, tmp_path):
    for what, (path, _) in fmus.items():
        d = tmp_path / what
        with zipfile.ZipFile(path) as z:
            z.extractall(d)
        src = d / "sources"
        md = read_model_description(str(path))
        lib = tmp_path / f"{what}.so"
        subprocess.run([*CC, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-fPIC", "-shared",
                        "-fvisibility=hidden", "-o", str(lib), *_sources(md), "-lm"], cwd=src,
                       check=True, capture_output=True, timeout=300)
        if shutil.which("nm") is None:
            continue
        binary = d / "binaries" / platform_dir()[0] / f"{MODEL_IDENTIFIERS[what]}{platform_dir()[1]}"
        syms = subprocess.run(["nm", "-D", str(binary)], check=True, capture_output=True, text=True).stdout.splitlines()
        exported = {s.split()[-1] for s in syms if len(s.split()) == 3 and s.split()[1] == "T"}
        assert exported and all(s.startswith("fmi2") for s in exported), exported
        assert len(exported) == 44  # every function of fmi2Functions.h, Model Exchange and Co-Simulation
        undefined = {s.split()[-1].split("@")[0] for s in syms if " U " in s}
        assert not undefined & {"malloc", "calloc", "realloc", "free"}, undefined


def test_without_a_compiler_the_fmu_holds_its_sources_and_says_so(cfg, tmp_path, monkeypatch):
    from heli_sym.codegen import build

    def none():
        raise BuildError("no C compiler found (looked for $CC, cc, gcc, clang)")

    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(build, "compiler_command", none)
    info = export_fmu(cfg, "plant", tmp_path / "plant.fmu")
    assert info["binary"] is None and "no C compiler" in info["warning"] and "\n" not in info["warning"]
    names = zipfile.ZipFile(tmp_path / "plant.fmu").namelist()
    assert not [n for n in names if n.startswith("binaries/")] and "sources/fmu_fmi2.c" in names
    assert validate_fmu(str(tmp_path / "plant.fmu")) == []


def test_bad_requests_are_refused(cfg, tmp_path):
    with pytest.raises(ConfigError, match="--what"):
        export_fmu(cfg, "engine", tmp_path / "x.fmu")
    with pytest.raises(ConfigError, match="knowledge"):
        export_fmu(cfg, "plant", tmp_path / "x.fmu", knowledge=object())
    with pytest.raises(ConfigError, match="--rate is for the sampled FMUs"):
        export_fmu(cfg, "plant", tmp_path / "x.fmu", rate_hz=1e4)
    with pytest.raises(ConfigError, match="rate"):
        export_fmu(cfg, "controller", tmp_path / "x.fmu", rate_hz=-1.0)
    with pytest.raises(ConfigError, match="minimum"):
        export_fmu(cfg, "closed-loop", tmp_path / "x.fmu", rate_hz=10.0)
    with pytest.raises(ConfigError, match="model-based"):
        export_fmu(cfg.replace({"controller.kind": "model-based"}), "controller", tmp_path / "x.fmu")
    assert not (tmp_path / "x.fmu").exists()


# --- the plant ---------------------------------------------------------------------------------------------
@needs_cc
def test_plant_derivatives_are_heli_plant_deriv_and_the_numpy_oracle(fmus, cfg, rng):
    from heli_sym.embedded.plant import load_plant
    from heli_sym.sim.numpy_backend import forward

    path = fmus["plant"][0]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    f = FMU2Model(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.modelExchange.modelIdentifier,
                  instanceName="plant-me")
    f.instantiate()
    _start(f)
    f.enterContinuousTimeMode()
    lib = load_plant(cfg)
    p = np.ascontiguousarray(cfg.packed["pp"], dtype=float)
    D = fmpy.fmi2.fmi2Real * 6
    for _ in range(5):
        x = np.array([-0.2, 0.3, 2.0, 0.01, -0.05, -124.0]) + rng.normal(size=6) * [0.05, 0.3, 3.0, 0.05, 0.1, 5.0]
        tau = rng.normal(size=2) * [1e-3, 1e-3]
        f.setContinuousStates(D(*x), 6)
        f.setReal([vr["tau1"], vr["tau2"]], list(tau))
        dx = D()
        f.getDerivatives(dx, 6)
        dx = np.array(dx)
        ref = np.empty(6)
        lib.heli_plant_deriv(p.ctypes.data_as(lib.heli_plant_deriv.argtypes[0]), 0.0,
                             x.ctypes.data_as(lib.heli_plant_deriv.argtypes[0]),
                             tau.ctypes.data_as(lib.heli_plant_deriv.argtypes[0]),
                             ref.ctypes.data_as(lib.heli_plant_deriv.argtypes[0]))
        # the same C (heli-sym's library is compiled with fused multiply-adds, the FMU's binary without)
        np.testing.assert_allclose(dx, ref, rtol=1e-13, atol=1e-14 * np.max(np.abs(ref)))
        oracle = np.concatenate([x[3:], forward(p, x[:3], x[3:], tau[0], tau[1], 0.0)])
        np.testing.assert_allclose(dx, oracle, rtol=1e-12, atol=1e-12 * np.max(np.abs(oracle)))
        assert np.array_equal(f.getReal([vr[f"der({n})"] for n in STATES]), dx)
    f.terminate()
    f.freeInstance()


@needs_cc
def test_plant_simulates_as_model_exchange_and_as_co_simulation(fmus, cfg):
    """A constant input (the hover collective): Model Exchange integrated by FMPy's CVode, and
    Co-Simulation stepped by the FMU's RK4, agree to CVode's tolerance; Co-Simulation's steps are
    heli_plant_hold's."""
    import heli_sym
    from heli_sym.embedded.plant import load_plant

    path = fmus["plant"][0]
    tau = [heli_sym.derive(heli_sym.Plant.from_config(cfg)).equilibrium()["tau1"], 2e-6]
    sv = {"tau1": tau[0], "tau2": tau[1]}
    me = fmpy.simulate_fmu(str(path), fmi_type="ModelExchange", start_values=sv, stop_time=T_FINAL,
                           relative_tolerance=1e-9, output_interval=0.01, output=STATES)
    cs = fmpy.simulate_fmu(str(path), fmi_type="CoSimulation", start_values=sv, stop_time=T_FINAL,
                           output_interval=0.01, output=STATES)
    X_me, X_cs = (np.stack([r[n] for n in STATES], axis=1) for r in (me, cs))
    assert np.isclose(cs["time"][-1], T_FINAL) and len(cs) == len(me) == 51
    assert np.all(np.abs(X_me - X_cs) <= 1e-6 * (1 + np.abs(X_cs)))
    assert abs(X_cs[-1, 5] - X_cs[0, 5]) > 0.1    # the rotor spins up: something happened
    # each 0.01 s step is heli_plant_hold over 0.01 s in ceil(0.01 / max_substep) = 100 substeps
    # (to rounding: heli-sym's library is compiled with fused multiply-adds, the FMU's binary without)
    lib = load_plant(cfg)
    P = lib.heli_plant_hold.argtypes[0]
    p = np.ascontiguousarray(cfg.packed["pp"], dtype=float)
    x, u = np.array(cfg.initial_state[:6]), np.array(tau)
    for k in range(1, len(cs)):
        lib.heli_plant_hold(p.ctypes.data_as(P), 0.0, x.ctypes.data_as(P), u.ctypes.data_as(P), 0.01, 100)
        np.testing.assert_allclose(x, X_cs[k], rtol=1e-12, atol=1e-15, err_msg=str(k))


# --- the controller ------------------------------------------------------------------------------------------
@needs_cc
def test_controller_simulates_and_its_outputs_follow_its_inputs(fmus, cfg, sampled):
    path = fmus["controller"][0]
    r = fmpy.simulate_fmu(str(path), stop_time=0.01, output_interval=T, output=["tau1", "tau2", "e1", "y2"])
    assert len(r) == 101 and np.all(np.isfinite(r["tau1"])) and np.all(np.isfinite(r["tau2"]))
    # at t = 0, from the initial state (the inputs' start values): the sampled loop's first sample
    assert r["tau1"][0] == sampled.sig("tau1")[0] and r["tau2"][0] == sampled.sig("tau2")[0]

    f, vr = _slave(path, "ctrl")
    g, _ = _slave(path, "ctrl-fresh")
    meas, tau = [vr[n] for n in STATES], [vr["tau1"], vr["tau2"]]
    _start(f)
    x = list(cfg.initial_state[:6])
    first = f.getReal(tau)
    y = [x[0] + 0.01, *x[1:]]
    f.setReal(meas, y)             # an input changes at the same communication point: the sample is taken again
    again = f.getReal(tau)
    _start(g, [(meas, y)])
    assert again == g.getReal(tau) and again != first
    for fmu in (f, g):
        fmu.doStep(0.0, 3 * T)     # three samples
    assert f.getReal(tau) == g.getReal(tau)
    with pytest.raises(FMICallException):
        f.doStep(3 * T, 1.5 * T)   # not a whole number of periods: fmi2Error
    for fmu in (f, g):
        fmu.freeInstance()

    # the external reference, set to the paper's at t = 0, gives the internal reference's sample
    h, vr = _slave(path, "ctrl-ext")
    h.setBoolean([vr["external_reference"]], [True])
    _start(h)
    assert h.getReal(tau) == first
    h.setReal([vr["ref_q1d"]], [-0.1])
    assert h.getReal(tau)[0] != first[0]
    h.freeInstance()


# --- against heli-sym's sampled-data simulation ------------------------------------------------------------
def _cosimulate(plant_fmu, ctrl_fmu, n):
    """The plant FMU and the controller FMU through FMPy's FMU2Slave, in run_sampled's order: at
    t_k measure, take the sample, hold tau over the period."""
    P, pv = _slave(plant_fmu, "plant")
    C, cv = _slave(ctrl_fmu, "controller")
    _start(P)
    _start(C)
    ps, cm = [pv[s] for s in STATES], [cv[s] for s in STATES]
    ct, pt = [cv["tau1"], cv["tau2"]], [pv["tau1"], pv["tau2"]]
    X, U = np.empty((n + 1, 6)), np.empty((n, 2))
    for k in range(n):
        X[k] = x = P.getReal(ps)
        C.setReal(cm, x)
        U[k] = u = C.getReal(ct)
        P.setReal(pt, u)
        t = k * T
        C.doStep(t, T)
        P.doStep(t, T)
    X[n] = P.getReal(ps)
    for f in (P, C):
        f.terminate()
        f.freeInstance()
    return X, U


def _check(X, U, res, exact):
    rows = np.round(res.t / T).astype(int)
    tau = np.stack([res.sig("tau1"), res.sig("tau2")], axis=1)
    if exact:
        assert np.array_equal(X[rows], res.xp[:, :6])
        assert np.array_equal(U[rows[:-1]], tau[:-1])
        return
    early = res.t <= 0.2 + 1e-12
    assert _rel(X[rows][early], res.xp[early, :6]) < 1e-12
    assert _rel(X[rows], res.xp[:, :6]) < 1e-2      # measured 2.6e-4: the loop's sensitivity (module docstring)
    assert _rel(U[rows[:-1]], tau[:-1]) < 1e-2


@needs_cc
def test_cosimulation_of_plant_and_controller_fmus_is_run_sampled(fmus, sampled, tmp_path):
    n = round(T_FINAL / T)
    X, U = _cosimulate(fmus["plant"][0], fmus["controller"][0], n)
    _check(X, U, sampled, exact=False)
    # the binaries built as run_sampled's library is: the same numbers, sample for sample
    plant = _rebuilt(fmus["plant"][0], tmp_path / "plant.fmu", CFLAGS)
    ctrl = _rebuilt(fmus["controller"][0], tmp_path / "controller.fmu", CFLAGS)
    X2, U2 = _cosimulate(plant, ctrl, n)
    _check(X2, U2, sampled, exact=True)


@needs_cc
def test_closed_loop_fmu_is_run_sampled(fmus, sampled, tmp_path):
    out = STATES + ["xf", "tau1", "tau2"]
    for path, exact in ((fmus["closed-loop"][0], False),
                        (_rebuilt(fmus["closed-loop"][0], tmp_path / "cl.fmu", CFLAGS), True)):
        r = fmpy.simulate_fmu(str(path), stop_time=T_FINAL, output_interval=1e-3, output=out)
        assert len(r) == 501 and np.isclose(r["time"][-1], T_FINAL)
        idx = np.round(sampled.t / 1e-3).astype(int)
        X = np.stack([r[n] for n in STATES + ["xf"]], axis=1)[idx]
        U = np.stack([r["tau1"], r["tau2"]], axis=1)[idx]
        tau = np.stack([sampled.sig("tau1"), sampled.sig("tau2")], axis=1)
        if exact:
            assert np.array_equal(X, sampled.xp) and np.array_equal(U[:-1], tau[:-1])
        else:
            early = sampled.t <= 0.2 + 1e-12
            assert _rel(X[early], sampled.xp[early]) < 1e-12
            assert _rel(X, sampled.xp) < 1e-2 and _rel(U[:-1], tau[:-1]) < 1e-2


@needs_cc
def test_closed_loop_fmu_is_the_cosimulation_of_the_two_fmus(fmus):
    """The same binaries' flags, the same C: the closed loop inside one FMU and the plant and
    controller FMUs co-simulated take the same steps, to the last bit."""
    n = 2000
    X, U = _cosimulate(fmus["plant"][0], fmus["controller"][0], n)
    f, vr = _slave(fmus["closed-loop"][0], "cl")
    _start(f)
    ps, ts = [vr[s] for s in STATES], [vr["tau1"], vr["tau2"]]
    for k in range(0, n, 10):
        assert np.array_equal(f.getReal(ps), X[k]) and np.array_equal(f.getReal(ts), U[k]), k
        f.doStep(k * T, 10 * T)
    f.reset()                      # back to the start values: the same run again
    _start(f)
    assert np.array_equal(f.getReal(ps), X[0]) and np.array_equal(f.getReal(ts), U[0])
    f.doStep(0.0, 10 * T)
    assert np.array_equal(f.getReal(ps), X[10])
    f.freeInstance()


@needs_cc
def test_learned_controller_of_another_network_in_the_closed_loop_fmu(tmp_path, rng):
    """The FMUs follow the configuration's networks and a stored W_bar (the learned controller):
    the closed-loop FMU of a small specification with random knowledge is run_sampled's loop."""
    from heli_sym.embedded.sampled import run_sampled
    from heli_sym.knowledge import Knowledge

    cfg = config.load_config("default", {"controller.kind": "learned", "network.inputs1": ["q1", "dq1", "q1d"],
                                         "network.centres1": [2, 5, 3],
                                         "network.ranges1": [[-1, 1], [-0.4, 0.4], [-0.9, 0.3]]})
    spec = cfg.networks
    kn = Knowledge(rng.normal(size=spec.nodes[0]) * 1e-3, rng.normal(size=spec.nodes[1]) * 1e-3, cfg,
                   [(10.0, 78.0), (42.0, 78.0)])
    info = export_fmu(cfg, "closed-loop", tmp_path / "learned.fmu", rate_hz=RATE, knowledge=kn)
    assert validate_fmu(info["path"]) == [] and "learned" in read_model_description(info["path"]).description
    # built as run_sampled's library is (this loop, with random weights, amplifies rounding faster)
    path = _rebuilt(Path(info["path"]), tmp_path / "learned-rebuilt.fmu", CFLAGS)
    r = fmpy.simulate_fmu(str(path), stop_time=0.1, output_interval=0.01, output=STATES + ["xf", "y1", "y2"])
    res = run_sampled(cfg, RATE, t_final=0.1, knowledge=kn)
    assert np.array_equal(np.stack([r[n] for n in STATES + ["xf"]], axis=1), res.xp)
    assert np.array_equal(r["y1"], res.sig("y1")) and np.array_equal(r["y2"], res.sig("y2"))
    assert np.max(np.abs(r["y1"])) > 0 and np.max(np.abs(r["y2"])) > 0  # the stored weights act


@needs_cc
def test_export_is_deterministic(cfg, fmus, tmp_path):
    info = export_fmu(cfg, "controller", tmp_path / "c.fmu", rate_hz=RATE)
    assert info["guid"] == fmus["controller"][1]["guid"]
    other = export_fmu(cfg.replace({"controller.k1": 2.0}), "controller", tmp_path / "c2.fmu", rate_hz=RATE)
    assert other["guid"] != info["guid"]
