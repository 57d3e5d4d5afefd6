"""Deterministic learning tested as the theory states it (docs/learning.md).

Three pieces, each from the symbolic closed loop and the logged orbit, never retyped:

- **Diagnostics along an orbit** (:func:`diagnose`): the spectrum of the excitation matrix
  ``Psi = (1/T) int v^2 S S^T dt`` of each network over one period of the reference, from the
  Gram matrix of the sampled regressor (the Gaussians are Kronecker-separable, so
  ``S(a)^T S(b)`` is a product of one small dot product per input and no regressor is formed);
  the time constants ``1 / (Gamma (lambda_j / k + sigma))`` its directions imply; and ``eps*``,
  the relative RMS of the best ridge fit of the true ``f_i`` along the orbit by the lattice
  (fitted on half the samples, judged on the other half).
- **Learning runs of N periods** (:func:`learn_periods`): the weights' mean over each period
  of the reference, accumulated as the run goes (one vector per period and network, not the
  weight history), ``W_bar`` over the last whole periods, and convergence judged by the network
  *output* along the orbit.
- **The comparison the theory means** (:func:`compare`): from the same initial state with the
  same gains, adaptive from zero weights, the learned constant ``W_bar``, feedback and robust
  term only, and adaptive started from ``W_bar``, with error statistics per period.

Periods are counted from ``T0`` = 6 s, where ``q1d`` starts its cosine of period
``T = 20 pi`` s. The paper's ``q2d`` is zero from 66 s, which leaves network 2 a degenerate
orbit; the test uses the periodic yaw shape (``reference.q2d_shape = "periodic"``, period T/2),
so the joint reference recurs with ``T`` (docs/learning.md#periods-and-the-orbit).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .control.closed_loop import closed_loop
from .control.vectors import AUX, N_XP
from .errors import ConfigError
from .knowledge import Q1D_PERIOD, Knowledge, WindowMean
from .sim.metrics import masked_rms, time_weights
from .sim.results import MemorySink

T0 = 6.0                 # s, the start of the periodic part of q1d
PERIOD = Q1D_PERIOD      # s, the period of q1d (and of the joint reference with the periodic yaw shape)
PE_LEVEL = 1e-3          # directions of Psi counted above this share of the largest
OUTPUT_SETTLED = 0.01    # converged: W^T S along the orbit changes by less than 1 % per period
GRAM_SAMPLES = 2400      # samples of the orbit for the Gram matrix (half fit eps*, half judge it)
RIDGE = (1e-14, 1e-12, 1e-10, 1e-8, 1e-6, 1e-4, 1e-2)  # ridge levels tried, relative to the Gram's mean diagonal
REPORT_PERIODS = (1, 2, 3, 5, 10)


def period_window(p: int) -> tuple[float, float]:
    """The p-th period (p >= 1) of the reference, ``[T0 + (p - 1) T, T0 + p T]`` (s)."""
    return T0 + (p - 1) * PERIOD, T0 + p * PERIOD


def periods_t_final(periods: int) -> float:
    """The end (s) of a run of ``periods`` whole periods after the 6 s hold."""
    return period_window(int(periods))[1]


# --- the lattice along an orbit ------------------------------------------------------------
def input_gaussians(Z: np.ndarray, lat: np.ndarray, centres) -> list[np.ndarray]:
    """The Gaussians of each input at the rows of Z (N x m): a list of m arrays (N x centres[j]),
    input j's centres at ``lo + k spacing``, length ``lat[j, 2]`` (``lat`` the lattice
    ``[lo, spacing, length]`` per input)."""
    centres = tuple(int(c) for c in centres)
    if len(centres) != Z.shape[1] or lat.shape != (Z.shape[1], 3):
        raise ValueError(f"input_gaussians: {Z.shape[1]} inputs, lattice {lat.shape}, centres {centres}")
    return [np.exp(-(((Z[:, d, None] - (lat[d, 0] + np.arange(c) * lat[d, 1])) / lat[d, 2]) ** 2))
            for d, c in enumerate(centres)]


def network_output(W: np.ndarray, Z: np.ndarray, lat: np.ndarray, centres, chunk: int = 400) -> np.ndarray:
    """W^T S(z) for each row of Z (N x m), by Kronecker contraction (node order: first input
    slowest); ``lat`` (m x 3) the lattice ``[lo, spacing, Gaussian length]`` per input and
    ``centres`` (m) the centres per input (``Network.centres``): input j's Gaussians sit at
    ``lo + k spacing``, k = 0 .. centres[j] - 1."""
    centres = tuple(int(c) for c in centres)
    m = Z.shape[1]
    if len(centres) != m or lat.shape != (m, 3) or W.size != math.prod(centres):
        raise ValueError(f"network_output: {m} inputs, lattice {lat.shape}, centres {centres}, {W.size} weights")
    out = np.empty(Z.shape[0])
    for a in range(0, Z.shape[0], chunk):
        z = Z[a:a + chunk]
        v = np.broadcast_to(W, (z.shape[0], W.size))
        for phi in input_gaussians(z, lat, centres):  # contract the slowest remaining dimension
            v = np.einsum("nkr,nk->nr", v.reshape(z.shape[0], phi.shape[1], -1), phi)
        out[a:a + chunk] = v[:, 0]
    return out


def lattice_bounds(lat: np.ndarray, centres) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` per input of a lattice ``[lo, spacing, length]``: the first and the last
    centre, hi = lo + (centres - 1) spacing."""
    lo = lat[:, 0]
    return lo, lo + (np.asarray(centres, dtype=float) - 1) * lat[:, 1]


def orbit_inputs(res) -> tuple[np.ndarray, np.ndarray]:
    """z1 (N x m1) and z2 (N x m2), the networks' inputs (``res.cfg.networks``), at the logged
    samples of a run, from the symbolic controller."""
    cl = closed_loop(res.cfg.networks)
    inp = res.cfg.packed
    n = res.t.size
    z1 = np.asarray(cl.z1_fn.map(n)(res.t[None, :], res.xp.T, inp["pc"])).T
    z2 = np.asarray(cl.z2_fn.map(n)(res.t[None, :], res.xp.T, res.y[:, 0][None, :], inp["pc"], inp["lat1"], inp["pm"])).T
    return z1, z2


def orbit_truth(res) -> tuple[np.ndarray, np.ndarray]:
    """The plant's true f1, f2 (docs/model.md#unknown-functions) at the logged samples of a run."""
    cl = closed_loop(res.cfg.networks)
    inp = res.cfg.packed
    n = res.t.size
    f = cl.truth_fn.map(n)(res.t[None, :], res.xp.T, res.y[:, 0][None, :], inp["pp"], inp["pc"], inp["lat1"], inp["pm"])
    return tuple(np.asarray(v).ravel() for v in f)


def gram(phis_a: list[np.ndarray], phis_b: list[np.ndarray], va=None, vb=None) -> np.ndarray:
    """``G[a, b] = v_a v_b S(z_a)^T S(z_b)`` from the per-input Gaussians (Kronecker separability:
    a product of one small dot product per input; no regressor row is formed)."""
    G = np.ones((phis_a[0].shape[0], phis_b[0].shape[0]))
    for pa, pb in zip(phis_a, phis_b):
        G *= pa @ pb.T
    if va is not None:
        G *= np.outer(va, vb)
    return G


# --- diagnostics ---------------------------------------------------------------------------
def pe_spectrum(G: np.ndarray) -> np.ndarray:
    """The eigenvalues of ``Psi`` (descending) from the Gram matrix of M equally weighted samples
    (``Psi ~ Phi^T Phi / M`` shares its nonzero eigenvalues with ``G / M``)."""
    ev = np.linalg.eigvalsh(G / G.shape[0])[::-1]
    return np.maximum(ev, 0.0)


def pe_summary(ev: np.ndarray, Gamma: float, k: float, sigma: float) -> dict:
    """What the spectrum ``ev`` of Psi implies for the weight law ``W' = Gamma (s v S - sigma W)``
    with the error quasi-static (``s ~ (f - W^T S) / k``: the feedback's mode is fast): direction
    j converges at the rate ``Gamma (lambda_j / k + sigma)`` (1/s)."""
    top = float(ev[0]) if ev.size and ev[0] > 0 else float("nan")
    rel = ev / top if np.isfinite(top) else np.zeros_like(ev)
    n_above = int(np.sum(rel > PE_LEVEL))
    rate = Gamma * (ev / k + sigma)
    tau = 1.0 / rate
    pick = lambda j: float(rel[j - 1]) if ev.size >= j else float("nan")  # noqa: E731
    return {"directions_above_1e-3": n_above, "eig_ratio_5": pick(5), "eig_ratio_10": pick(10),
            "lambda_max": top, "samples": int(ev.size),
            "tau_s": {str(j): float(tau[j - 1]) for j in (1, 2, 5, 10, 20, 50) if ev.size >= j},
            "tau_last_above_s": float(tau[n_above - 1]) if n_above else float("nan"),
            "lambda_last_above": float(ev[n_above - 1]) if n_above else float("nan")}


def ridge_fit(G_tr: np.ndarray, f_tr: np.ndarray, G_te: np.ndarray, f_te: np.ndarray) -> dict:
    """The best ridge least-squares fit of f by the lattice, in the dual (``w = Phi^T a``,
    ``a = (G + l I)^-1 f``): fitted on the training samples, judged by the relative RMS on the
    test samples, the ridge level ``l`` the best of :data:`RIDGE` (relative to mean diag G)."""
    scale = float(np.mean(np.diag(G_tr))) or 1.0
    rms_f = float(np.sqrt(np.mean(f_te ** 2))) or 1e-300
    best = None
    for lev in RIDGE:
        try:
            L = np.linalg.cholesky(G_tr + lev * scale * np.eye(G_tr.shape[0]))
        except np.linalg.LinAlgError:
            continue
        a = np.linalg.solve(L.T, np.linalg.solve(L, f_tr))
        err = float(np.sqrt(np.mean((G_te @ a - f_te) ** 2))) / rms_f
        if best is None or err < best["rel_rms"]:
            best = {"rel_rms": err, "ridge": lev}
    return best or {"rel_rms": float("nan"), "ridge": float("nan")}


def _split(n: int, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of two interleaved halves of ``min(n, samples)`` samples spread over n."""
    idx = np.unique(np.linspace(0, n - 1, min(n, samples)).round().astype(int))
    return idx[0::2], idx[1::2]


def ridge_at(G_tr: np.ndarray, f_tr: np.ndarray, G_te: np.ndarray, f_te: np.ndarray, level: float) -> float:
    """Relative RMS on the test samples of the ridge fit at ``level`` in the units of Psi
    (``a = (G + M level I)^-1 f``, M the training samples)."""
    a = np.linalg.solve(G_tr + G_tr.shape[0] * level * np.eye(G_tr.shape[0]), f_tr)
    return float(np.sqrt(np.mean((G_te @ a - f_te) ** 2)) / max(np.sqrt(np.mean(f_te ** 2)), 1e-300))


def diagnose(orbit, W_bar=None, samples: int = GRAM_SAMPLES, t_learn: float | None = None,
             inputs=None, truth=None) -> dict:
    """Diagnostics of both networks along one period of a logged orbit (a Result of that period:
    ``t``, ``xp``, ``y``, ``aux`` and its ``cfg``).

    Returns per network ``n1``, ``n2``: ``pe`` (:func:`pe_summary`), ``spectrum`` (the
    eigenvalues of Psi over the larger half of the samples, descending), ``epsilon_star`` (relative
    RMS of the best ridge fit of f_i), ``f_rms``, and with ``W_bar`` = (W1, W2): ``approximation``
    (relative RMS of f_i - W_bar^T S along the orbit) and its ratio to ``epsilon_star``. With
    ``t_learn`` (s): ``epsilon_reach``, the ridge fit at the level ``k / (Gamma t_learn) + k sigma``,
    which keeps only the directions the weight law can converge along within ``t_learn`` (gradient
    flow stopped at ``t`` acts as ridge regression at level ``1 / t``, and the leak sigma settles
    the weights at the ridge level ``k sigma``). ``inputs`` and ``truth``: the orbit's
    :func:`orbit_inputs` and :func:`orbit_truth` where the caller has them.
    """
    cfg = orbit.cfg
    spec = cfg.networks
    inp = cfg.packed
    c = cfg.controller
    zs = orbit_inputs(orbit) if inputs is None else inputs
    fs = orbit_truth(orbit) if truth is None else truth
    tr, te = _split(orbit.t.size, samples)
    out = {}
    for n in range(2):
        lat, centres = inp[f"lat{n + 1}"], spec[n].centres
        v = orbit.sig(f"v{n + 1}")
        phis = input_gaussians(zs[n], lat, centres)
        pa = [p[tr] for p in phis]
        pb = [p[te] for p in phis]
        G_tr, G_te = gram(pa, pa, v[tr], v[tr]), gram(pb, pa, v[te], v[tr])
        ev = pe_spectrum(G_tr)
        k, Gamma, sigma = (getattr(c, f"{name}{n + 1}") for name in ("k", "Gamma", "sigma"))
        # eps*: the network's output is v W^T S; fit f by it
        fit = ridge_fit(G_tr, fs[n][tr], G_te, fs[n][te])
        d = {"pe": pe_summary(ev, Gamma, k, sigma), "spectrum": ev[:200].tolist(),
             "epsilon_star": fit["rel_rms"], "ridge": fit["ridge"], "f_rms": float(np.sqrt(np.mean(fs[n] ** 2))),
             "f_std": float(np.std(fs[n])), "nodes": spec[n].nodes}
        if t_learn:
            d["epsilon_reach"] = ridge_at(G_tr, fs[n][tr], G_te, fs[n][te], k / (Gamma * t_learn) + k * sigma)
        if W_bar is not None:
            y = v * network_output(np.asarray(W_bar[n]), zs[n], lat, centres)
            d["approximation"] = float(np.sqrt(np.mean((y - fs[n]) ** 2)) / max(d["f_rms"], 1e-300))
            d["approximation_over_epsilon_star"] = d["approximation"] / max(d["epsilon_star"], 1e-300)
        out[f"n{n + 1}"] = d
    return out


# --- learning runs of N periods ------------------------------------------------------------
class _PeriodSink(MemorySink):
    """Keeps the weights' mean over each period (:class:`WindowMean`: one sum per closed period
    and network, two vectors while a period is open) and the logged samples of the last period
    only, never the weight history."""

    def __init__(self, periods: int, weight_dt: float = 0.5):
        self.periods = periods
        self.margin = 2.0 * weight_dt   # a window needs the samples that bracket its ends

    def open(self, info):
        super().open(info)
        self.means = [[WindowMean(*period_window(p)) for p in range(1, self.periods + 1)] for _ in range(2)]
        self.keep_from = period_window(self.periods)[0]

    def chunk(self, t, xp, y, aux, weights=None):
        keep = t >= self.keep_from - 1e-9
        if np.any(keep):
            self.rows.append((t[keep], xp[keep], y[keep], aux[keep]))
        if weights is not None:
            wt, W1, W2 = weights
            p = int((wt - T0) // PERIOD)   # the period wt is in (0-based; -1 in the hold)
            for n, W in enumerate((W1, W2)):
                if 0 <= p - 2 < len(self.means[n]):
                    self.means[n][p - 2].prev = None   # closed: keep its sum only
                for m in self.means[n][max(0, p - 1):max(0, p + 2)]:   # the windows that can bracket wt
                    if m.tb - self.margin <= wt <= m.tc + self.margin:
                        m.add(wt, W)


@dataclass
class PeriodRun:
    """A learning run of ``periods`` periods: the weights' mean per period (``means[n][p - 1]``),
    ``W_bar`` (the mean over the last ``average`` periods), the last period's logged samples
    (``orbit``, a Result), and the run's counters."""

    cfg: object
    periods: int
    average: int
    means: list
    orbit: object
    steps: int
    wall_s: float
    W_bar: tuple = field(init=False)

    def __post_init__(self):
        self.W_bar = tuple(np.mean(self.means[n][-self.average:], axis=0) for n in range(2))

    @cached_property
    def inputs(self) -> tuple[np.ndarray, np.ndarray]:
        """The networks' inputs along the last period (:func:`orbit_inputs`)."""
        return orbit_inputs(self.orbit)

    @cached_property
    def truth(self) -> tuple[np.ndarray, np.ndarray]:
        """The true f1, f2 along the last period (:func:`orbit_truth`)."""
        return orbit_truth(self.orbit)

    def output(self, n: int, W: np.ndarray) -> np.ndarray:
        """The output ``v W^T S`` of network ``n`` (0, 1) with weights ``W`` along the last period."""
        net = self.cfg.networks[n]
        return self.orbit.sig(f"v{n + 1}") * network_output(W, self.inputs[n], self.cfg.packed[f"lat{n + 1}"], net.centres)

    def diagnose(self) -> dict:
        """:func:`diagnose` of the last period with ``W_bar`` and the run's length."""
        return diagnose(self.orbit, self.W_bar, t_learn=self.t_learn, inputs=self.inputs, truth=self.truth)

    @property
    def t_learn(self) -> float:
        """The simulated length (s) of the run."""
        return periods_t_final(self.periods)

    def knowledge(self) -> Knowledge:
        """``W_bar`` as a :class:`Knowledge` (windows: the averaged periods)."""
        win = (period_window(self.periods - self.average + 1)[0], period_window(self.periods)[1])
        return Knowledge(W1=self.W_bar[0], W2=self.W_bar[1], config=self.cfg, windows=[win, win])

    def convergence(self) -> dict:
        """Per network and period p >= 2: the change of the output ``v W_p^T S`` along the last
        period's orbit from period p - 1 (relative RMS) and the change of the mean weights
        (relative norm), ``W_p`` the weights' mean over period p."""
        out = {}
        for n in range(2):
            ys = [self.output(n, W) for W in self.means[n]]
            rel = lambda a, b: float(np.sqrt(np.mean((a - b) ** 2)) / max(np.sqrt(np.mean(a ** 2)), 1e-300))  # noqa: E731
            out[f"n{n + 1}"] = {
                "output_change": [rel(ys[p], ys[p - 1]) for p in range(1, len(ys))],
                "weight_change": [float(np.linalg.norm(self.means[n][p] - self.means[n][p - 1])
                                        / max(np.linalg.norm(self.means[n][p]), 1e-300)) for p in range(1, len(ys))],
                "output_rms": [float(np.sqrt(np.mean(y ** 2))) for y in ys]}
        return out


def learn_periods(cfg, periods: int, average: int = 2, backend="c", progress: bool = False,
                  weight_dt: float = 0.5) -> PeriodRun:
    """Run the adaptive loop of ``cfg`` for ``periods`` whole periods of the reference after the
    6 s hold and keep the weights' mean over each period; ``W_bar`` is the mean over the last
    ``average`` periods. The weights are sampled every ``weight_dt`` s. DivergedError (exit 3) or
    StepError (exit 7) if the run fails."""
    from .errors import raise_for_status
    from .sim.run import run

    if cfg.controller.kind != "adaptive":
        raise ConfigError("controller.kind: learning needs the adaptive controller")
    if not (isinstance(periods, int) and periods >= 1):
        raise ConfigError(f"periods: need a whole number >= 1, got {periods!r}")
    if not (isinstance(average, int) and 1 <= average <= periods):
        raise ConfigError(f"average: need a whole number in [1, periods = {periods}], got {average!r}")
    mb = 8 * periods * sum(cfg.networks.nodes) / 1e6   # one mean vector per period and network
    if mb > cfg.network.max_weight_mb:
        raise ConfigError(f"periods: {periods} periods keep {mb:.0f} MB of per-period mean weights, more than "
                          f"network.max_weight_mb = {cfg.network.max_weight_mb:g}")
    sink = _PeriodSink(periods, weight_dt)
    t0 = time.perf_counter()
    res = run(cfg, backend, t_final=periods_t_final(periods), progress=progress, sync_dt=weight_dt, sink=sink)
    raise_for_status(res.status, res.t_reached, res.reason, "learning run")
    means = [[m.mean() for m in sink.means[n]] for n in range(2)]
    return PeriodRun(cfg=cfg, periods=periods, average=average, means=means, orbit=res, steps=res.steps,
                     wall_s=time.perf_counter() - t0)


# --- the comparison ------------------------------------------------------------------------
CONTROLLERS = ("adaptive", "learned", "feedback", "warm")


class _NoWeights(MemorySink):
    """A MemorySink that drops the weight history (the comparison needs the errors only)."""

    def chunk(self, t, xp, y, aux, weights=None):
        self.rows.append((t, xp, y, aux))


def _by_period(t: np.ndarray, x: np.ndarray, periods: int) -> tuple[list, list]:
    """RMS and max |x| per period; period 1 includes the 6 s hold (``[0, T0 + T]``)."""
    rms, mx = [], []
    for p in range(1, periods + 1):
        a, b = period_window(p)
        m = (t >= (0.0 if p == 1 else a)) & (t <= b)
        rms.append(masked_rms(x, t, m) if m.sum() > 2 else float("nan"))
        mx.append(float(np.max(np.abs(x[m]))) if m.any() else float("nan"))
    return rms, mx


def settle_time(t: np.ndarray, e: np.ndarray, band: float) -> float:
    """The time (s) after which |e| stays within ``band`` (0 if it always does)."""
    out = np.nonzero(np.abs(e) > band)[0]
    if out.size == 0:
        return 0.0
    i = out[-1]
    return float(t[i + 1]) if i + 1 < t.size else float("inf")


def controller_config(cfg, controller: str):
    """The configuration of one comparison controller (``warm`` and ``adaptive`` adapt;
    ``learned`` and ``feedback`` hold their weights, ``feedback`` at zero)."""
    if controller not in CONTROLLERS:
        raise ConfigError(f"controller: one of {', '.join(CONTROLLERS)}, got {controller!r}")
    kind = "adaptive" if controller in ("adaptive", "warm") else "learned"
    return cfg.replace({"controller.kind": kind})


def compare_one(cfg, controller: str, W_bar, periods: int, backend="c") -> dict:
    """One controller of the comparison on ``periods`` periods (:data:`CONTROLLERS`): error
    statistics per period, the settling time, the control effort ``int tau1^2 + tau2^2 dt``, the
    number of integrated states and the wall time (s)."""
    from .sim.run import run

    ccfg = controller_config(cfg, controller)
    spec = cfg.networks
    if controller == "feedback":
        W_bar = (np.zeros(spec.nodes[0]), np.zeros(spec.nodes[1]))
    kn = None if controller == "adaptive" else Knowledge(np.asarray(W_bar[0]), np.asarray(W_bar[1]), ccfg, [])
    t0 = time.perf_counter()
    res = run(ccfg, backend, t_final=periods_t_final(periods), knowledge=kn, sink=_NoWeights(), sync_dt=5.0)
    wall = time.perf_counter() - t0
    out = {"status": res.status, "t_reached": res.t_reached, "wall_s": wall, "steps": res.steps,
           "states": N_XP + (sum(spec.nodes) if ccfg.controller.kind == "adaptive" else 0)}
    if res.status != "ok":
        return out
    t = res.t
    tau = res.aux[:, [AUX.index("tau1"), AUX.index("tau2")]]
    out["effort"] = float(time_weights(t) @ np.sum(tau ** 2, axis=1))   # trapezoidal
    settle = []
    for name in ("e1", "e2"):
        e = res.sig(name)
        out[f"{name}_rms_by_period"], out[f"{name}_max_by_period"] = _by_period(t, e, periods)
        last = t >= period_window(periods)[0]
        band = 2.0 * float(np.max(np.abs(e[last])))  # the final band: twice the last period's maximum
        settle.append(settle_time(t, e, band))
    out["settle_s"] = float(max(settle))
    out["settle_by_channel_s"] = settle
    return out


def pick_periods(values: list, periods=REPORT_PERIODS) -> list:
    """The entries of a per-period list at the reported periods (1-based) that it has."""
    return [values[p - 1] for p in periods if p <= len(values)]


__all__ = ["CONTROLLERS", "PERIOD", "T0", "PeriodRun", "compare_one", "controller_config", "diagnose", "gram",
           "input_gaussians", "lattice_bounds", "learn_periods", "network_output", "orbit_inputs", "orbit_truth",
           "pe_spectrum", "pe_summary", "period_window", "periods_t_final", "ridge_fit", "settle_time"]
