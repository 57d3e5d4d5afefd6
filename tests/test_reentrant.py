"""The C runtime is reentrant: its state lives in a heli_work per backend, so two backends of
one library, and the libraries of two specifications, run interleaved as they run alone."""

import numpy as np

from conftest import spec_config
from heli_sym.config import load_config
from heli_sym.sim import backend as sim_backend
from heli_sym.sim.c_backend import CBackend
from heli_sym.sim.run import initial_full_state


def _spans(be, cfg, spans):
    """Integrate span by span; yields the state after each (a generator, to interleave)."""
    sim = cfg.simulation
    x, h, stats, log = initial_full_state(cfg), sim.h0, np.zeros(6), sim_backend.Log()
    bounds = [sim.max_abs_q1, sim.max_abs_q2, sim.max_abs_dq3]
    for a, b in spans:
        status, h = be.advance(a, b, x, h, cfg.packed, cfg.tolerances, sim.rtol, sim.h_max, sim.h0,
                               cfg.breakpoints(b), bounds, 10**8, 0.05, log, stats)
        assert status == 0
        yield x.copy()


def test_two_workspaces_and_two_specifications_interleaved(backend_for):
    a_cfg = load_config().replace({"controller.Gamma1": 30.0})
    b_cfg = spec_config("2c-3in")
    spans = [(0.1 * k, 0.1 * (k + 1)) for k in range(4)]
    alone = {n: list(_spans(be, c, spans)) for n, be, c in
             (("a", backend_for(a_cfg.networks), a_cfg), ("b", backend_for(b_cfg.networks), b_cfg))}
    # a second backend of the same library (same shared object, its own workspace) and the
    # other specification's, stepped alternately
    a2 = CBackend(a_cfg.networks)
    assert a2.path == backend_for(a_cfg.networks).path
    gens = {"a": _spans(a2, a_cfg, spans), "a1": _spans(backend_for(a_cfg.networks), a_cfg.replace(
        {"controller.Gamma1": 5.0}), spans), "b": _spans(backend_for(b_cfg.networks), b_cfg, spans)}
    got = {k: [] for k in gens}
    for _ in spans:
        for k, g in gens.items():
            got[k].append(next(g))
    for k in ("a", "b"):
        for x, y in zip(got[k], alone[k]):
            np.testing.assert_array_equal(x, y)
    assert not np.array_equal(got["a1"][-1], got["a"][-1])  # the third run was a different one


def test_two_workspaces_of_one_library_run_at_once_in_threads(backend_for):
    """ctypes releases the GIL in heli_advance, so two threads integrate at the same time, each
    with its own workspace of the same shared object: any state shared between calls (a static
    buffer, a counter) would mix the runs. Each thread's run equals the run alone, bit for bit."""
    import threading

    cfgs = [load_config().replace({"controller.Gamma1": g, "controller.Gamma2": g}) for g in (30.0, 3.0)]
    spans = [(0.25 * k, 0.25 * (k + 1)) for k in range(4)]
    alone = [list(_spans(backend_for(c.networks), c, spans))[-1] for c in cfgs]
    bes = [CBackend(c.networks) for c in cfgs]
    got = [None, None]

    def work(i):
        got[i] = list(_spans(bes[i], cfgs[i], spans))[-1]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for i in range(2):
        np.testing.assert_array_equal(got[i], alone[i])
    assert not np.array_equal(alone[0], alone[1])
