"""Study: time constant tau_f of the q3'' derivative filter.

q3'' is an input of both networks and is itself driven by tau1 (an algebraic loop as
printed); heli-sym estimates it from the rotor speed with the filter
xf' = (q3' - xf) / tau_f, q3''_hat = (q3' - xf) / tau_f (docs/deviations.md row 6).
A short tau_f follows q3'' closely but passes measurement noise on q3' with gain 1 / tau_f;
a long one lags. Grid: tau_f in {1, 2, 5, 10, 20 [default], 50, 100, 200} ms, the paper's
78 s run.

Measured: the noise-free accuracy of q3''_hat against the plant's true q3'' (forward
dynamics with the logged tau), its best-fit delay, the share of time the q3'' input leaves
its lattice range, tracking, integration steps; and, offline (the filter is linear), the
standard deviation of q3''_hat caused by white noise on a sampled q3' measurement.

    python studies/study_filter.py
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common as C  # noqa: E402
import numpy as np  # noqa: E402

NAME = "filter"
TAUS = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2)
DEFAULT = 0.02
T_FINAL = 78.0
NOISE_SIGMA = 0.1      # rad/s, assumed white noise of a q3' measurement (about 0.1 % of 125 rad/s)
NOISE_DT = 1e-3        # s, its sample interval (1 kHz)
_NET = C.load_cfg("default").network
LOG_DT = C.load_cfg("default").simulation.log_dt               # s, the logged sample interval (10 ms)
_J1, _J2 = (_NET.inputs1.index("ddq3"), _NET.inputs2.index("ddq3"))   # where q3'' is in each network's inputs
DDQ3_HALF1 = (_NET.ranges1[_J1][1] - _NET.ranges1[_J1][0]) / 2   # rad/s^2, network 1's q3'' range: 120
DDQ3_HALF = (_NET.ranges2[_J2][1] - _NET.ranges2[_J2][0]) / 2    # rad/s^2, network 2's q3'' range: 30 (the narrower)
KICK_END = 0.2         # s: the initial kick (q1 error 0.05 m -> tau1 = -0.05 for about 1 ms)


def _time_above(t, x, level):
    """Total time (s) with x > level (sample weights)."""
    return float(np.sum(C.weights_dt(t) * (x > level)))


def noise_std(tau: float, n: int = 200_000, seed: int = 0) -> float:
    """Std of q3''_hat for unit white noise on q3' sampled every NOISE_DT (exact ZOH
    discretization of the filter), times NOISE_SIGMA."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n) * NOISE_SIGMA
    a = np.exp(-NOISE_DT / tau)
    from scipy.signal import lfilter
    xf = lfilter([1 - a], [1, -a], np.r_[0.0, u[:-1]])   # xf_k from u up to k-1 (held)
    y = (u - xf) / tau
    return float(np.std(y[n // 10:]))


def best_delay(t, yhat, ytrue, mask, delays):
    """Delay d minimizing RMS(yhat(t) - ytrue(t - d)) over the masked samples."""
    errs = [C.rms(yhat[mask] - np.interp(t[mask] - dd, t, ytrue), t[mask]) for dd in delays]
    k = int(np.argmin(errs))
    return float(delays[k]), float(errs[k])


def work(tau):
    cfg = C.load_cfg("default", [f"filter.tau_f={tau!r}"])
    res = C.run(cfg, T_FINAL)
    out = {"tau_f": tau} | C.tracking(res)
    if res.status != "ok":
        return out
    t, hat = res.t, res.sig("ddq3_hat")
    true = C.true_ddq3(res)
    spin = (t > KICK_END) & (t <= 10.0)               # the rotor spin-up, -122 -> -124.7 rad/s
    st = C.steady_mask(t, C.T_STEADY, 1.0)            # steady, 1 s after each reference jump left out
    delays = np.r_[0.0, np.geomspace(1e-4, 0.4, 160)]
    d_fit, e_fit = best_delay(t, hat, true, (t > KICK_END + 0.4) & (t <= 10.0), delays)
    # the kick, resolved: a separate 0.2 s run logged every 0.1 ms
    fine = C.run(C.load_cfg("default", [f"filter.tau_f={tau!r}", "simulation.log_dt=1e-4"]), KICK_END)
    fh, ft = fine.sig("ddq3_hat"), C.true_ddq3(fine)
    out |= {"kick_dq3_jump": float(np.interp(0.005, fine.t, fine.xp[:, 5]) - fine.xp[0, 5]),
            "kick_peak_true": float(np.max(np.abs(ft))), "kick_peak_hat": float(np.max(np.abs(fh))),
            "kick_time_out_of_range": _time_above(fine.t, np.abs(fh), DDQ3_HALF),
            "err_rms_spin": C.rms(hat - true, t, spin), "true_rms_spin": C.rms(true, t, spin),
            "err_rel_spin": C.rms(hat - true, t, spin) / C.rms(true, t, spin),
            "err_rms_steady": C.rms(hat - true, t, st), "true_rms_steady": C.rms(true, t, st),
            "hat_rms_steady": C.rms(hat, t, st),
            "delay_fit": d_fit, "err_rms_after_delay": e_fit,
            "ddq3_out_of_range_share": C.share(np.abs(hat) > DDQ3_HALF, t),
            "noise_std": noise_std(tau)}
    out["noise_over_range"] = out["noise_std"] / DDQ3_HALF
    tr = t <= 3.0
    tt, hh, trr = C.thin(t[tr], hat[tr], true[tr], n=3000)
    out["series"] = {"t": tt, "hat": hh, "true": trr}
    return out


def plots(rows, d):
    by = {r["tau_f"]: r for r in rows}
    fig, ax = C.figure(1, 2, figsize=(12, 4))
    true_done = False
    for tau in TAUS:
        r = by.get(tau)
        if r and "series" in r:
            s = r["series"]
            if not true_done:
                ax[0].plot(s["t"], s["true"], "k", lw=2, label="true q3''")
                true_done = True
            ax[0].plot(s["t"], s["hat"], lw=1, label=f"tau_f = {tau * 1e3:g} ms")
    ax[0].set(xlim=(0, 1.5), ylim=(-120, 5), xlabel="t (s)", ylabel="q3'' (rad/s^2)",
              title="spin-up: filter against truth (true peak -1.4e4 at t = 0 clipped)")
    ax[0].legend(fontsize=7)
    xs = [tau for tau in TAUS if "err_rms_spin" in by.get(tau, {})]
    ax[1].loglog(xs, [by[x]["err_rms_spin"] for x in xs], "o-", label="noise-free error RMS, spin-up (0.2, 10] s")
    ax[1].loglog(xs, [by[x]["kick_peak_hat"] for x in xs], "s-", label="peak |q3''_hat| of the initial kick")
    ax[1].loglog(xs, [by[x]["noise_std"] for x in xs], "^-", label=f"noise std ({NOISE_SIGMA} rad/s on q3' at 1 kHz)")
    ax[1].axhline(DDQ3_HALF, color="0.5", ls=":", label="half-width of network 2's q3'' range")
    ax[1].axhline(DDQ3_HALF1, color="0.5", ls="-.", label="half-width of network 1's q3'' range")
    ax[1].axvline(DEFAULT, color="0.7", ls="--")
    ax[1].set(xlabel="tau_f (s)", ylabel="rad/s^2", title="lag against noise")
    ax[1].legend(fontsize=7)
    ax[1].grid(True, which="both", alpha=0.3)
    C.savefig(fig, d / "lag_vs_noise.png")


def readme(rows, wall, d):
    by = {r["tau_f"]: r for r in rows}
    g = C.g
    tab = C.table(["tau_f (s)", "status", "steps", "kick: peak abs q3''_hat", "kick: time out of range (s)",
                   "spin-up: err RMS", "spin-up: err / RMS q3''", "fitted delay (s)", "steady: err RMS",
                   "steady: RMS q3'' true / hat", "noise std", "e1 RMS", "e2 RMS clean", "s1 RMS", "s2 RMS"],
                  [[r["tau_f"], r["status"], r["steps"], r.get("kick_peak_hat"), r.get("kick_time_out_of_range"),
                    r.get("err_rms_spin"), r.get("err_rel_spin"), r.get("delay_fit"), r.get("err_rms_steady"),
                    f"{C.g(r.get('true_rms_steady'))} / {C.g(r.get('hat_rms_steady'))}", r.get("noise_std"),
                    r.get("e1_rms"), r.get("e2_rms_clean"), r.get("s1_rms_clean"), r.get("s2_rms_clean")]
                   for r in (by[t] for t in TAUS if t in by)])
    text = f"""# Study: q3'' derivative filter time constant tau_f

Rerun: `python studies/study_filter.py` (about {wall:.0f} s on 2 cores).

**What was varied.** `filter.tau_f` in {{{", ".join(f"{t * 1e3:g}" for t in TAUS)}}} ms, the
paper's 78 s run, everything else default.

**Measured.** Against the plant's true q3'' (forward dynamics at the logged state and tau),
in three stretches. *Kick*, t <= {KICK_END:g} s: the initial altitude error (0.05 m) gives
tau1 = -k1 s1 = -0.05 for about a millisecond, the fast altitude loop's own time scale; through
C31 = 1e5 this is a q3'' impulse of about -1.4e4 rad/s^2 that turns q3' by about
{g(by[DEFAULT].get('kick_dq3_jump'))} rad/s within 5 ms (peak true q3'' {g(by[DEFAULT].get('kick_peak_true'))} rad/s^2). No filter
can follow it; the filter answers with about (jump) / tau_f (measured in a separate {KICK_END:g} s
run logged every 0.1 ms), and `time out of range` is how long |q3''_hat| exceeds {g(DDQ3_HALF)} rad/s^2,
the edge of network 2's q3'' range (which switches network 2 off meanwhile; network 1's range is
[-{g(DDQ3_HALF1)}, {g(DDQ3_HALF1)}] since `ranges1` was widened 4x). *Spin-up*,
{KICK_END:g} s < t <= 10 s: the rotor settles from -122 to -124.7 rad/s (q3'' about -4 -> 0
rad/s^2 on a one-second scale): `err RMS` = RMS(q3''_hat - q3''), and `fitted delay` = the
delay d minimizing RMS(q3''_hat(t) - q3''(t - d)). *Steady*, t >= 10 s (1 s after each
reference jump left out): the true q3'' there is mostly the 164 Hz rotor-azimuth ripple,
which the filter rejects (the logged samples alias it, so only RMS values are meaningful).
`noise std` = std of q3''_hat for white noise of {NOISE_SIGMA} rad/s on a q3' measurement sampled
at {1 / NOISE_DT:g} Hz (an assumption: heli-sym simulates no sensor noise; the filter is linear,
so this adds to the noise-free q3''_hat). Tracking metrics as in `studies/_common.py`.

{tab}

Figure: `lag_vs_noise.png` (left: the spin-up, filter against truth; right: noise-free error
and noise std against tau_f).

## Conclusion

{conclusion(by)}
"""
    C.write_text(d / "README.md", text)


def conclusion(by) -> str:
    g = C.g
    D = by[DEFAULT]
    ok = [by[t] for t in TAUS if by.get(t, {}).get("status") == "ok"]
    e1 = [r["e1_rms"] for r in ok]
    s1 = [r["s1_rms_clean"] for r in ok]

    out1 = "both ranges" if by.get(0.001, {}).get("noise_std", 0) > DDQ3_HALF1 else "network 2's range"

    def span(v):
        a, b = g(min(v)), g(max(v))
        return a if a == b else f"{a} to {b}"
    s2 = [r["s2_rms_clean"] for r in ok]
    st = [r["steps"] for r in ok]
    short, long_ = by.get(0.005, {}), by.get(0.05, {})
    lag_list = ", ".join(f"{1e3 * r['delay_fit']:.3g} ms at {1e3 * r['tau_f']:g} ms" for r in ok
                         if r["tau_f"] in (0.005, 0.02, 0.1))
    lines = [
        f"- **The closed loop does not care**: over the {TAUS[-1] / TAUS[0]:g}-fold range of tau_f every run is ok, e1 RMS "
        f"is {span(e1)} m (the floor the initial error leaves is {g(D['e1_floor'])} m), s1 RMS {span(s1)} rad/s, "
        f"s2 RMS {span(s2)} rad/s, and the integration takes {span(st)} steps. The q3'' input barely moves once the "
        f"rotor has settled (steady RMS {g(D['true_rms_steady'])} rad/s^2 against the narrower range half-width of {g(DDQ3_HALF)}), "
        "so the networks see nearly the same input whatever the filter. The choice is about the estimate itself.",
        f"- **Lag**: the fitted delay follows tau_f to within a few ms ({lag_list}; the samples are "
        f"{g(1e3 * LOG_DT)} ms apart, and the first run of this study fitted 17.5 ms at 20 ms); "
        f"the noise-free spin-up error grows with it, from {g(100 * short.get('err_rel_spin', float('nan')))} % of the RMS q3'' at 5 ms to "
        f"{g(100 * D['err_rel_spin'])} % at 20 ms and {g(100 * long_.get('err_rel_spin', float('nan')))} % at 50 ms "
        f"({g(100 * by.get(0.2, {}).get('err_rel_spin', float('nan')))} % at 200 ms). In steady flight every filter leaves about "
        f"{g(D['err_rms_steady'])} rad/s^2 RMS, the azimuth ripple it rejects.",
        f"- **Noise and the kick** go the other way, like 1 / tau_f: {NOISE_SIGMA} rad/s of white noise on q3' gives a "
        f"q3''_hat noise std of {g(short.get('noise_std'))} rad/s^2 at 5 ms ({g(100 * short.get('noise_std', float('nan')) / DDQ3_HALF)} % of the "
        f"{g(DDQ3_HALF)} rad/s^2 half-width of network 2's q3'' range, {g(100 * short.get('noise_std', float('nan')) / DDQ3_HALF1)} % of "
        f"network 1's {g(DDQ3_HALF1)}), {g(D['noise_std'])} at 20 ms ({g(100 * D['noise_std'] / DDQ3_HALF)} % / "
        f"{g(100 * D['noise_std'] / DDQ3_HALF1)} %) and {g(long_.get('noise_std'))} at 50 ms; a 1 ms filter "
        f"({g(by.get(0.001, {}).get('noise_std'))}) would push the input out of "
        f"{out1} on noise alone. "
        f"The initial kick drives |q3''_hat| to {g(D['kick_peak_hat'])} rad/s^2 at 20 ms "
        f"({g(by.get(0.001, {}).get('kick_peak_hat'))} at 1 ms), out of network 2's range for "
        f"{g(D['kick_time_out_of_range'])} s, {'beyond' if D['kick_peak_hat'] > DDQ3_HALF1 else 'inside'} network 1's.",
        f"- **Chosen: tau_f = {DEFAULT:g} s (the default).** It keeps the lag ({g(D['delay_fit'])} s) far below the "
        "time scales the networks see (the 1 s spin-up, the reference's 5-7 s segments), the noise-free error at "
        f"{g(100 * D['err_rel_spin'])} % of the signal, and the assumed sensor noise at {g(100 * D['noise_std'] / DDQ3_HALF)} % of the "
        "narrower (network 2's) range. "
        "Shorter filters buy accuracy the loop does not use at a 1 / tau_f noise cost; longer ones lag without a "
        "benefit in simulation (their lower noise would matter only with a noisier sensor than assumed).",
    ]
    return "\n".join(lines)


def main():
    C.run_study(NAME, work, TAUS, plots, readme,
                {"varied": {"filter.tau_f": TAUS}, "default": DEFAULT, "t_final": T_FINAL,
                 "noise_model": {"sigma_dq3": NOISE_SIGMA, "dt": NOISE_DT}})


if __name__ == "__main__":
    main()
