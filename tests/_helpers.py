"""Helpers shared by the test modules (not fixtures)."""



def advance(be, cfg, t0, t1, x, h, log, stats, breaks=(), log_dt=None):
    """``be.advance`` from t0 to t1 with the numbers of configuration ``cfg`` (x in place)."""
    sim = cfg.simulation
    return be.advance(t0, t1, x, h, cfg.packed, cfg.tolerances, sim.rtol, sim.h_max, sim.h0, list(breaks),
                      [sim.max_abs_q1, sim.max_abs_q2, sim.max_abs_dq3], sim.max_steps,
                      log_dt or sim.log_dt, log, stats)
