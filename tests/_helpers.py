"""Helpers shared by the test modules (not fixtures)."""



def advance(be, cfg, t0, t1, x, h, log, stats, breaks=(), log_dt=None, max_steps=None):
    """``be.advance`` from t0 to t1 with the numbers of configuration ``cfg`` (x in place); the
    step budget ``max_steps`` (cumulative) that of the run at t1 unless given."""
    from heli_sym.sim.run import step_budget

    sim = cfg.simulation
    budget = step_budget(sim.max_steps_per_s, t1) if max_steps is None else max_steps
    return be.advance(t0, t1, x, h, cfg.packed, cfg.tolerances, sim.rtol, sim.h_max, sim.h0, list(breaks),
                      [sim.max_abs_q1, sim.max_abs_q2, sim.max_abs_dq3], budget,
                      log_dt or sim.log_dt, log, stats)
