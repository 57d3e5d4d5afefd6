"""Plain NumPy closed loop and ROS34PW2 integrator: the test oracle and the benchmark peer.

Written independently of the symbolic model and the generated C: the plant, the Christoffel
and printed Coriolis matrices, the reference trajectory with its analytic derivatives, the
controller, the model-based terms f1, f2 and the networks are re-derived here by hand, in
NumPy. Only constant tuples (parameter and controller-scalar orders, the signal names) and the
ROS34PW2 coefficients are shared with the rest of the package.

The sizes come from a :class:`~heli_sym.control.networks.NetworkSpec` (the configuration's
``cfg.networks``; default: that of the ``default`` configuration): which signals each network
takes, in which order, and how many lattice centres per input. Each signal a network may take
(``model.signals.SIGNALS``) is formed here by hand and the networks' inputs are stacked in the
specification's order; the model-based terms f1, f2 are always evaluated along their own
canonical arguments (``model.signals.Z1``, ``Z2``, with the raw azimuth q3).

- :meth:`NumpyBackend.rhs` is the full right-hand side of ``x = [xp (7), W1, W2]``
  (``spec.n_state`` entries; network n's weights at ``spec.weights(n)``).
- :meth:`NumpyBackend.advance` reproduces the adaptive loop of ``templates/driver.c``
  (breakpoint landing, restarts, step-size factor, logging, divergence checks) around one
  ROS34PW2 step per iteration, with the same structured approximate Jacobian: the 7 x 7
  plant block with the network outputs frozen (here by complex-step differentiation, exact
  to rounding), the rank-one couplings through ``y_i = W_i^T S_i`` and ``s_i(xp)``, and the
  diagonal weight block; the stage systems are solved by a Schur complement onto the plant.
  The error norm is the driver's: mixed absolute/relative on the plant states, absolute on the
  weights.

The regressors are built straight from the (N, m) matrix of lattice centres (node ``n`` is
the multi-index of ``itertools.product`` over the inputs' centre counts, first input slowest),
not as Kronecker products, so that the generated code's Kronecker construction is checked,
not copied.
"""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np

from ..control.networks import NetworkSpec
from ..control.vectors import CTRL, N_XP
from ..errors import ConfigError
from ..integrator import ros_transformed
from ..model.plant import PARAMETERS
from ..model.reference import PERIODIC_A, PERIODIC_W

_PI = {k: i for i, k in enumerate(PARAMETERS)}
_CI = {k: i for i, k in enumerate(CTRL)}
# the signals _Problem.core forms before network 1's output (network 2 may also take tau1)
_SIGNALS_1 = ("q1", "q2", "q3", "dq1", "dq2", "dq3", "ddq3", "q1d", "dq1d", "ddq1d", "q2d", "dq2d", "ddq2d",
              "cos_psi", "sin_psi")
_CS_H = 1e-30  # complex-step increment (relative derivatives exact to rounding)
_FAR = 1e9     # open ends of the first and last reference segments
_E_FLUSH = 280.0  # regressor entries exp(-E) with E beyond this are flushed to zero

# the reference's non-smooth q2d segments: (start, end, kind, t0); kind 0 zero, 1 rise, 2 const 0.51, 3 fall
_SEGMENTS = ((-_FAR, 6.0, 0, 0.0), (6.0, 12.0, 1, 6.0), (12.0, 24.0, 2, 0.0), (24.0, 30.0, 3, 24.0),
             (30.0, 42.0, 0, 0.0), (42.0, 48.0, 1, 42.0), (48.0, 60.0, 2, 0.0), (60.0, 66.0, 3, 60.0),
             (66.0, _FAR, 0, 0.0))


# --- small helpers (real or complex-step safe) -------------------------------------------------
def _abs(x):
    """|x| that carries a complex-step perturbation (branch on the real part)."""
    return np.where(np.real(x) >= 0, x, -x)


def _sign(x):
    return np.sign(np.real(x))


def switching(z, lat: np.ndarray, counts, r1: float, r2: float):
    """v(z) = prod_j u(x_j), x_j = (z_j - centre_j) / half_j: input j's range has its centre at
    lo_j + half_j and the half-width half_j = spacing_j (counts_j - 1) / 2 (``counts``: the
    centres per input); u is eq. 13 with r1 < r2. z has shape (m,) or (m, B)."""
    lat = np.asarray(lat, dtype=float)
    counts = np.asarray(counts, dtype=float)
    if lat.shape != (counts.size, 3):
        raise ValueError(f"switching: lattice of shape {lat.shape} for {counts.size} centre counts")
    half = lat[:, 1] * (counts - 1.0) / 2.0
    mid = lat[:, 0] + half
    if np.ndim(z) != 1:
        half, mid = half[:, None], mid[:, None]
    x = (z - mid) / half
    ax = np.abs(np.real(x))
    xm = np.where(ax < r2, x, 0.0)  # keep the blend formula finite where it is not used
    d = r2 * r2 - r1 * r1
    a = (xm * xm - r1 * r1) / d
    mid_u = (r2 * r2 - xm * xm) / d * np.exp(a * a)
    u = np.where(ax <= r1, 1.0, np.where(ax < r2, mid_u, 0.0))
    return np.prod(u, axis=0)


def centres(lat: np.ndarray, counts) -> np.ndarray:
    """(N, m) matrix of node centres, N = prod(counts): row n = [lo_j + k_j spacing_j] for the
    n-th multi-index (k_0..k_{m-1}) of ``itertools.product(range(counts_0), ...)`` (first input
    slowest, k_j < counts_j)."""
    lat = np.asarray(lat, dtype=float)
    counts = tuple(int(c) for c in counts)
    if lat.shape != (len(counts), 3):
        raise ValueError(f"centres: lattice of shape {lat.shape} for {len(counts)} centre counts")
    K = np.array(list(itertools.product(*(range(c) for c in counts))), dtype=float).reshape(-1, len(counts))
    return lat[:, 0][None, :] + K * lat[:, 1][None, :]


# --- reference (paper eq. 63 and the smoothed variant), analytic derivatives ------------------
def _segment(kind: int, t0: float, t: float) -> tuple[float, float, float]:
    """Value, first and second derivative of one q2d segment formula at t."""
    if kind == 0:
        return 0.0, 0.0, 0.0
    if kind == 2:
        return 0.51, 0.0, 0.0
    d = t - t0
    g = np.exp(-d * d / 50.0)
    g1 = -d / 25.0 * g
    g2 = (d * d / 625.0 - 1.0 / 25.0) * g
    if kind == 1:  # 1 - g
        return 1.0 - g, -g1, -g2
    return g - 0.49, g1, g2  # kind 3


def _sig(x: float, w: float) -> tuple[float, float, float]:
    """sig(x) = (1 + tanh(x / w)) / 2 and its first two derivatives."""
    th = np.tanh(x / w)
    s1 = 0.5 * (1.0 - th * th) / w
    return 0.5 * (1.0 + th), s1, -2.0 * th / w * s1


def _window(t: float, a: float, b: float, w: float) -> tuple[float, float, float]:
    sa, sb = _sig(t - a, w), _sig(t - b, w)
    return sa[0] - sb[0], sa[1] - sb[1], sa[2] - sb[2]


def _periodic_q2d(t: float, smooth: float, width: float) -> tuple[float, float, float]:
    """The periodic yaw shape A (1 - cos(w (t - 6))) and its derivatives, from 6 s (printed) or
    times the smooth window from 6 s (smoothed)."""
    A, w = PERIODIC_A, PERIODIC_W
    c, s_ = np.cos(w * (t - 6.0)), np.sin(w * (t - 6.0))
    g = (A * (1 - c), A * w * s_, A * w * w * c)
    if smooth == 0:
        return g if t > 6.0 else (0.0, 0.0, 0.0)
    W = _window(t, 6.0, _FAR, width)
    return g[0] * W[0], g[1] * W[0] + g[0] * W[1], g[2] * W[0] + 2 * g[1] * W[1] + g[0] * W[2]


def reference(t: float, q2d_scale: float = 1.0, q1d_phase: float = 0.0, smooth: float = 0.0,
              width: float = 0.5, q2d_periodic: float = 0.0) -> tuple[float, float, float, float, float, float]:
    """(q1d, q1d', q1d'', q2d, q2d', q2d'') at time t (s); ``q2d_periodic`` 1: the periodic yaw
    shape (docs/learning.md#periods-and-the-orbit) instead of the paper's q2d."""
    t = float(t)
    ph = 0.1 * (t - 6.0) + q1d_phase
    after = (0.1 * np.cos(ph) - 0.3, -0.01 * np.sin(ph), -0.001 * np.cos(ph))
    if smooth == 0:
        q1 = (-0.2, 0.0, 0.0) if t <= 6.0 else after
        q2 = (0.0, 0.0, 0.0)
        for a, b, kind, t0 in _SEGMENTS:
            if a <= t < b:
                q2 = _segment(kind, t0, t)
                break
    elif smooth == 1:
        W = _window(t, 6.0, _FAR, width)
        g = (after[0] + 0.2, after[1], after[2])
        q1 = (-0.2 + g[0] * W[0], g[1] * W[0] + g[0] * W[1], g[2] * W[0] + 2 * g[1] * W[1] + g[0] * W[2])
        v = [0.0, 0.0, 0.0]
        for a, b, kind, t0 in _SEGMENTS:
            e = _segment(kind, t0, t)
            W = _window(t, a, b, width)
            v[0] += e[0] * W[0]
            v[1] += e[1] * W[0] + e[0] * W[1]
            v[2] += e[2] * W[0] + 2 * e[1] * W[1] + e[0] * W[2]
        q2 = tuple(v)
    else:
        raise ConfigError(f"reference smooth flag: must be 0 or 1, got {smooth!r}")
    if q2d_periodic == 1:
        q2 = _periodic_q2d(t, smooth, width)
    elif q2d_periodic != 0:
        raise ConfigError(f"reference q2d_periodic flag: must be 0 or 1, got {q2d_periodic!r}")
    return (float(q1[0]), float(q1[1]), float(q1[2]),
            float(q2d_scale * q2[0]), float(q2d_scale * q2[1]), float(q2d_scale * q2[2]))


# --- plant and the model-based terms ------------------------------------------------------------
def _m22(p, q3):
    """m22(q3) and its derivative dm22/dq3 (m22 = m22_0 + m22_1 cos^2(-k q3))."""
    k = p[_PI["m22_k"]]
    c = np.cos(-k * q3)
    return p[_PI["m22_0"]] + p[_PI["m22_1"]] * c * c, -p[_PI["m22_1"]] * k * np.sin(2.0 * k * q3)


def coriolis(p, q3, dq2, dq3, printed: float = 0.0):
    """Nonzero entries (d22, d23, d32) of D (0-based [1,1], [1,2], [2,1]), blended to the printed form."""
    a = 0.5 * _m22(p, q3)[1]
    if printed != 0:
        ap = p[_PI["d_amp"]] * np.sin(-p[_PI["d_freq"]] * q3)
        a = (1.0 - printed) * a + printed * ap
    return a * dq3, a * dq2, -a * dq2


def forward(p, q, dq, tau1, tau2, printed: float = 0.0):
    """q'' = M^-1 (C tau - D q' - G - H)."""
    q3, dq2, w = q[2], dq[1], dq[2]
    m22 = _m22(p, q3)[0]
    m11, m23, m33 = p[_PI["m11"]], p[_PI["m23"]], p[_PI["m33"]]
    d22, d23, d32 = coriolis(p, q3, dq2, w, printed)
    r0 = p[_PI["c11"]] * w * w * tau1 - p[_PI["g1"]] - p[_PI["h1"]] * w
    r1 = p[_PI["c22"]] * w * w * tau2 - d22 * dq2 - d23 * w
    r2 = (p[_PI["c31_1"]] * w + p[_PI["c31_0"]]) * tau1 - d32 * dq2 - p[_PI["g3"]] - p[_PI["h3"]] * w * w
    det = m22 * m33 - m23 * m23
    return r0 / m11, (m33 * r1 - m23 * r2) / det, (m22 * r2 - m23 * r1) / det


def _channel(a, n, b, adot, bdot, s, ddqr):
    """f = -sign(b) u, u = (a q_r'' + n - a' s / 2) / b - sign(b) s a |b'| / (2 b^2)."""
    sg = _sign(b)
    u = (a * ddqr + n - adot * s / 2.0) / b - sg * s * a * _abs(bdot) / (2.0 * b * b)
    return -sg * u


def f1_model(z1, gamma: float, p):
    """f1(z1) of the plant with parameters p, z1 = [q1, q1', q3', q3'', q1d, q1d', q1d'']."""
    q1, dq1, dq3, ddq3, q1d, dq1d, ddq1d = z1
    e, de = q1 - q1d, dq1 - dq1d
    s, ddqr = de + gamma * e, ddq1d - gamma * de
    c11 = p[_PI["c11"]]
    return _channel(p[_PI["m11"]], p[_PI["h1"]] * dq3 + p[_PI["g1"]], c11 * dq3 * dq3, 0.0,
                    2.0 * c11 * dq3 * ddq3, s, ddqr)


def f2_model(z2, gamma: float, p):
    """f2(z2) of the plant (Christoffel D) with parameters p,
    z2 = [tau1, q2, q2', q2d', q2d'', q2d, q3, q3', q3'']; q3'' eliminated with row 3 of M."""
    tau1, q2, dq2, dq2d, ddq2d, q2d, q3, dq3, ddq3 = z2
    e, de = q2 - q2d, dq2 - dq2d
    s, ddqr = de + gamma * e, ddq2d - gamma * de
    m22, dm22 = _m22(p, q3)
    m23, m33, c22 = p[_PI["m23"]], p[_PI["m33"]], p[_PI["c22"]]
    d22, d23, d32 = coriolis(p, q3, dq2, dq3)
    c31 = p[_PI["c31_1"]] * dq3 + p[_PI["c31_0"]]
    n = d22 * dq2 + d23 * dq3 + (m23 / m33) * (c31 * tau1 - d32 * dq2 - p[_PI["g3"]] - p[_PI["h3"]] * dq3 * dq3)
    return _channel(m22 - m23 * m23 / m33, n, c22 * dq3 * dq3, dm22 * dq3, 2.0 * c22 * dq3 * ddq3, s, ddqr)


# --- the numeric problem of one `inp` -----------------------------------------------------------
class _Problem:
    """Everything fixed by one packed configuration and the networks' specification: parameters,
    lattices, node centres, the state's layout."""

    def __init__(self, inp: dict, spec: NetworkSpec):
        self.spec = spec
        self.n_state = spec.n_state
        self.sl = (spec.weights(0), spec.weights(1))  # the weights of network 1, 2 in x
        self.inputs = (tuple(spec[0].inputs), tuple(spec[1].inputs))
        self.counts = (tuple(spec[0].centres), tuple(spec[1].centres))
        for n, known in ((0, _SIGNALS_1), (1, _SIGNALS_1 + ("tau1",))):
            bad = [v for v in self.inputs[n] if v not in known]
            if bad:
                raise ConfigError(f"network.inputs{n + 1}: network {n + 1} cannot take {bad[0]!r} here "
                                  f"(signals: {', '.join(known)})")
        self.pp = np.asarray(inp["pp"], dtype=float).copy()
        self.pm = np.asarray(inp["pm"], dtype=float).copy()
        pcv = np.asarray(inp["pc"], dtype=float)
        if pcv.shape != (len(CTRL),):
            raise ConfigError(f"pc: expected {len(CTRL)} controller scalars, got shape {pcv.shape}")
        self.c = {k: float(pcv[i]) for k, i in _CI.items()}
        for j in (0, 1):
            shape = np.shape(inp[f"lat{j + 1}"])
            if shape != (spec.dims[j], 3):
                raise ConfigError(f"lat{j + 1}: expected a {spec.dims[j]} x 3 array (network {j + 1} has "
                                  f"{spec.dims[j]} inputs), got shape {shape}")
        self.lat1 = np.array(inp["lat1"], dtype=float)
        self.lat2 = np.array(inp["lat2"], dtype=float)
        if self.c["smooth"] not in (0.0, 1.0):
            raise ConfigError(f"pc smooth: must be 0 or 1, got {self.c['smooth']}")
        self.inv_ell1 = 1.0 / self.lat1[:, 2]
        self.inv_ell2 = 1.0 / self.lat2[:, 2]
        # centres / ell, (m, N)
        self.C1n = np.ascontiguousarray((centres(self.lat1, self.counts[0]) * self.inv_ell1).T)
        self.C2n = np.ascontiguousarray((centres(self.lat2, self.counts[1]) * self.inv_ell2).T)
        c = self.c
        self.kappa1 = c["adapt"] * c["wsign"] * c["Gamma1"]
        self.kappa2 = c["adapt"] * c["wsign"] * c["Gamma2"]
        self._ref_cache: dict[float, tuple] = {}
        self._E = (np.empty(spec.nodes[0]), np.empty(spec.nodes[1]))
        self._tmp = (np.empty(spec.nodes[0]), np.empty(spec.nodes[1]))

    def ref(self, t: float) -> tuple:
        r = self._ref_cache.get(t)
        if r is None:
            c = self.c
            r = reference(t, c["q2d_scale"], c["q1d_phase"], c["smooth"], c["smooth_width"], c["q2d_periodic"])
            if len(self._ref_cache) > 64:
                self._ref_cache.clear()
            self._ref_cache[t] = r
        return r

    def regressor(self, i: int, z: np.ndarray) -> np.ndarray:
        """S_n(z) = exp(-sum_j ((z_j - c_nj) / ell_j)^2) for every node n of network i (0 or 1).

        Values below exp(-280) (about 2.5e-122) are flushed to zero: they contribute nothing
        to W^T S, and left alone they make NumPy's exp, and the products S_n r_n of the
        stage solves, land in the subnormal range, where the arithmetic is about 20 times
        slower.
        """
        Cn, inv = (self.C1n, self.inv_ell1) if i == 0 else (self.C2n, self.inv_ell2)
        E, d = self._E[i], self._tmp[i]
        zn = np.asarray(z, dtype=float) * inv
        np.subtract(Cn[0], zn[0], out=E)
        E *= E
        for j in range(1, Cn.shape[0]):
            np.subtract(Cn[j], zn[j], out=d)
            d *= d
            E += d
        np.less(E, _E_FLUSH, out=d)
        np.minimum(E, _E_FLUSH, out=E)
        np.negative(E, out=E)
        S = np.exp(E)
        S *= d
        return S

    # the plant-controller function: y1, y2 come from callbacks (networks, or frozen)
    def core(self, t: float, xp, net1, net2):
        """xp_dot and (s1, s2, v1, v2, y1, y2); xp has shape (7,) (real) or (7, B) (a batch, real or
        complex for the complex-step Jacobian). The network callbacks get z as (m,) or (m, B),
        its rows the network's inputs in the specification's order."""
        c, pp = self.c, self.pp
        ref = self.ref(t)
        q1d, dq1d, ddq1d, q2d, dq2d, ddq2d = ref
        q1, q2, q3, dq1, dq2, dq3, xf = xp
        ddq3h = (dq3 - xf) / c["tau_f"]
        e1, e2 = q1 - q1d, q2 - q2d
        s1 = (dq1 - dq1d) + c["gamma1"] * e1
        s2 = (dq2 - dq2d) + c["gamma2"] * e2
        if np.ndim(q1) == 0:
            stack, full = (lambda items: np.array(items, dtype=float)), (lambda v: v)
        else:
            shape = np.shape(q1)
            stack, full = np.stack, (lambda v: np.full(shape, v))
        # every signal a network may take (model.signals.SIGNALS), formed by hand
        psi = c["phase_freq"] * q3
        sig = {"q1": q1, "q2": q2, "q3": q3, "dq1": dq1, "dq2": dq2, "dq3": dq3, "ddq3": ddq3h,
               "q1d": full(q1d), "dq1d": full(dq1d), "ddq1d": full(ddq1d),
               "q2d": full(q2d), "dq2d": full(dq2d), "ddq2d": full(ddq2d),
               "cos_psi": np.cos(psi), "sin_psi": np.sin(psi)}
        z1 = stack([sig[n] for n in self.inputs[0]])
        v1 = switching(z1, self.lat1, self.counts[0], c["r11"], c["r12"])
        y1 = net1(z1)
        nn1 = v1 * y1 + (1.0 - v1) * (c["f1U"] * np.tanh(s1 * c["f1U"] / c["omega1"]))
        mb = c["model_based"]
        if mb != 0:  # f1 along its own arguments z1 = [q1, q1', q3', q3'', q1d, q1d', q1d'']
            z1t = stack([q1, dq1, dq3, ddq3h, sig["q1d"], sig["dq1d"], sig["ddq1d"]])
            nn1 = (1.0 - mb) * nn1 + mb * f1_model(z1t, c["gamma1"], self.pm)
        tau1 = -c["k1"] * s1 - nn1
        sig["tau1"] = tau1
        z2 = stack([sig[n] for n in self.inputs[1]])
        v2 = switching(z2, self.lat2, self.counts[1], c["r21"], c["r22"])
        y2 = net2(z2)
        nn2 = v2 * y2 + (1.0 - v2) * (c["f2U"] * np.tanh(s2 * c["f2U"] / c["omega2"]))
        if mb != 0:  # f2 along z2 = [tau1, q2, q2', q2d', q2d'', q2d, q3 (raw), q3', q3'']
            z2t = stack([tau1, q2, dq2, sig["dq2d"], sig["ddq2d"], sig["q2d"], q3, dq3, ddq3h])
            nn2 = (1.0 - mb) * nn2 + mb * f2_model(z2t, c["gamma2"], self.pm)
        tau2 = c["k2"] * s2 + nn2
        ddq1, ddq2, ddq3 = forward(pp, (q1, q2, q3), (dq1, dq2, dq3), tau1, tau2, c["d_printed"])
        xp_dot = stack([dq1, dq2, dq3, ddq1, ddq2, ddq3, ddq3h])
        return xp_dot, (s1, s2, v1, v2, y1, y2)

    def evaluate(self, t: float, x: np.ndarray, out: np.ndarray | None = None):
        """Full right-hand side into ``out``; returns (xdot, info) with S1, S2 and the scalars."""
        sl1, sl2 = self.sl
        W1, W2 = x[sl1], x[sl2]
        store = {}

        def net(i, W):
            def f(z):
                S = self.regressor(i, z)
                store[i] = S
                return float(W @ S)
            return f

        xp_dot, (s1, s2, v1, v2, y1, y2) = self.core(t, x[:N_XP], net(0, W1), net(1, W2))
        s1, s2, v1, v2 = float(s1), float(s2), float(v1), float(v2)
        if out is None:
            out = np.empty(self.n_state)
        out[:N_XP] = xp_dot
        c = self.c
        for (S, W, s, v, kap, sig, sl) in ((store[0], W1, s1, v1, self.kappa1, c["sigma1"], sl1),
                                           (store[1], W2, s2, v2, self.kappa2, c["sigma2"], sl2)):
            o = out[sl]
            np.multiply(S, s * v, out=o)
            o -= sig * W
            o *= kap
        return out, {"S": (store[0], store[1]), "s": (s1, s2), "v": (v1, v2), "y": (y1, y2)}

    def jacobian(self, t: float, xp: np.ndarray, y1: float, y2: float):
        """d xp_dot / d xp, / d y1, / d y2 with the network outputs frozen (complex step)."""
        B = N_XP + 2
        X = np.repeat(xp.reshape(N_XP, 1).astype(complex), B, axis=1)
        X[np.arange(N_XP), np.arange(N_XP)] += 1j * _CS_H
        Y1 = np.full(B, y1, dtype=complex)
        Y2 = np.full(B, y2, dtype=complex)
        Y1[N_XP] += 1j * _CS_H
        Y2[N_XP + 1] += 1j * _CS_H
        F, _ = self.core(t, X, lambda z: Y1, lambda z: Y2)
        D = np.imag(F) / _CS_H
        return D[:, :N_XP], D[:, N_XP], D[:, N_XP + 1]


_POOLS = None   # threadpoolctl's controller of the loaded BLAS/OpenMP pools, made at first use


def _one_blas_thread(fn):
    """Run ``fn`` with the BLAS (and OpenMP) thread pools limited to one thread, and restore
    them after. The arrays here are small and the calls many: with more threads, OpenBLAS's
    spinning workers on a busy core made a 1 s run take 50 s instead of 3 s. Limited here, not
    by OPENBLAS_NUM_THREADS, so that every command and API call gets it."""
    @functools.wraps(fn)
    def limited(*args, **kwargs):
        global _POOLS
        if _POOLS is None:
            from threadpoolctl import ThreadpoolController

            _POOLS = ThreadpoolController()
        with _POOLS.limit(limits=1):
            return fn(*args, **kwargs)

    return limited


class NumpyBackend:
    """Independent NumPy implementation of the closed loop and of the C driver's integrator,
    sized by the networks' specification ``spec``."""

    name = "numpy"
    info = {"compile_s": 0.0}

    def __init__(self, spec: NetworkSpec | None = None, coefficients: dict | None = None):
        """``spec``: the networks (``cfg.networks``); None for those of the ``default``
        configuration. The packed inputs ``inp`` given to the methods must be those of a
        configuration with this specification (their lattices' shapes are checked; which signal
        each input is cannot be, so give the matching ``spec``). ``coefficients``: another
        tableau in the transformed form (``tableau.transformed``; 4 stages) for experiments with
        the scheme; default ROS34PW2, as the generated step."""
        if spec is None:
            from ..config import load_config

            spec = load_config("default").networks
        if not isinstance(spec, NetworkSpec):
            raise TypeError(f"NumpyBackend: spec must be a NetworkSpec (cfg.networks) or None, got "
                            f"{type(spec).__name__} (the tableau is the keyword argument coefficients=)")
        self.spec = spec
        self._co = coefficients if coefficients is not None else ros_transformed()
        self._prob: tuple[bytes, _Problem] | None = None

    def problem(self, inp: dict) -> _Problem:
        key = b"".join(np.ascontiguousarray(inp[k], dtype=float).tobytes() for k in ("pp", "pc", "lat1", "lat2", "pm"))
        if self._prob is None or self._prob[0] != key:
            self._prob = (key, _Problem(inp, self.spec))
        return self._prob[1]

    def _check_x(self, x: np.ndarray) -> None:
        if np.shape(x) != (self.spec.n_state,):
            raise ValueError(f"state of shape {np.shape(x)}, expected ({self.spec.n_state},) for the networks "
                             f"{self.spec.net1.describe()} and {self.spec.net2.describe()}")

    @_one_blas_thread
    def rhs(self, t: float, x: np.ndarray, inp: dict) -> tuple[np.ndarray, np.ndarray]:
        """Full right-hand side xdot (spec.n_state,) and network outputs y (2,) at (t, x)."""
        x = np.asarray(x, dtype=float)
        self._check_x(x)
        with np.errstate(all="ignore"):
            xdot, info = self.problem(inp).evaluate(float(t), x)
        return xdot, np.array(info["y"])

    @_one_blas_thread
    def step(self, t: float, h: float, x: np.ndarray, inp: dict, atol: np.ndarray, rtol: float):
        """One ROS34PW2 step (as CBackend.step): returns (x_new, scaled error, y at t)."""
        x = np.array(x, dtype=float)
        self._check_x(x)
        n = self.spec.n_state
        x_new, U, Xs = np.empty(n), np.empty((4, n)), np.empty((2, n))
        with np.errstate(all="ignore"):
            err, y = self._step(self.problem(inp), float(t), float(h), x, np.asarray(atol, dtype=float), float(rtol),
                                x_new, U, Xs)
        return x_new, err, np.array(y)

    # --- one ROS34PW2 step ----------------------------------------------------------------
    def _step(self, P: _Problem, t: float, h: float, x: np.ndarray, atol: np.ndarray, rtol: float,
              x_new: np.ndarray, U: np.ndarray, Xs: np.ndarray):
        """One step from (t, x) with h into x_new; returns (errnorm, y at the start)."""
        co = self._co
        F, ev = P.evaluate(t, x, out=Xs[1])
        Jpp, g1, g2 = P.jacobian(t, x[:N_XP], *ev["y"])
        S1, S2 = ev["S"]
        v1, v2 = ev["v"]
        k1, k2 = P.kappa1, P.kappa2
        hg = 1.0 / (h * co["gamma"])
        aw1 = hg + k1 * P.c["sigma1"]
        aw2 = hg + k2 * P.c["sigma2"]
        c1 = np.zeros(N_XP)
        c1[0], c1[3] = P.c["gamma1"], 1.0
        c2 = np.zeros(N_XP)
        c2[1], c2[4] = P.c["gamma2"], 1.0
        b1 = k1 * v1 / aw1  # u_W1 = r_W1 / aw1 + b1 (c1 . u_p) S1
        b2 = k2 * v2 / aw2
        K = hg * np.eye(N_XP) - Jpp - np.outer(g1, b1 * (S1 @ S1) * c1) - np.outer(g2, b2 * (S2 @ S2) * c2)
        Kinv = np.linalg.inv(K)
        sl1, sl2 = P.sl

        def solve(r, u):
            rp = r[:N_XP] + g1 * ((S1 @ r[sl1]) / aw1) + g2 * ((S2 @ r[sl2]) / aw2)
            up = Kinv @ rp
            u[:N_XP] = up
            o = u[sl1]
            np.multiply(r[sl1], 1.0 / aw1, out=o)
            o += (b1 * (c1 @ up)) * S1
            o = u[sl2]
            np.multiply(r[sl2], 1.0 / aw2, out=o)
            o += (b2 * (c2 @ up)) * S2

        A, C, alpha = co["A"], co["C"], co["alpha"]
        for i in range(4):
            if i > 0:
                Xi = Xs[0]
                np.dot(A[i, :i], U[:i], out=Xi)  # X_i = x + sum_j A_ij U_j
                Xi += x
                F, _ = P.evaluate(t + alpha[i] * h, Xi, out=Xs[1])
                F += (C[i, :i] / h) @ U[:i]
            solve(F, U[i])
        np.dot(co["m"], U, out=x_new)
        x_new += x
        err = Xs[0]
        np.dot(co["m"] - co["mhat"], U, out=err)
        scale = np.maximum(np.abs(x), np.abs(x_new))
        scale *= rtol
        scale += atol
        # the weights: absolute error, one atol per network (driver.c, docs/integration.md)
        scale[sl1] = atol[sl1].min()
        scale[sl2] = atol[sl2].min()
        np.abs(err, out=err)
        err /= scale
        e = float(np.max(err))
        return e, ev["y"]

    # --- the adaptive loop of driver.c ----------------------------------------------------
    @_one_blas_thread
    def advance(self, t0, t1, x, h, inp, atol, rtol, h_max, h_restart, breaks, bounds, max_steps,
                log_dt, log, stats):
        """Integrate x in place from t0 to t1; returns (status code, next step size)."""
        P = self.problem(inp)
        atol = np.asarray(atol, dtype=float)
        breaks = [float(b) for b in breaks]
        bounds = [float(b) for b in bounds]
        t0, t1, h = float(t0), float(t1), float(h)
        cap = int(min((t1 - t0) / log_dt + 4, 400_000))
        lt, lx, ly = [], [], []
        last = log.last
        self._check_x(x)
        n = P.n_state
        x_new = np.empty(n)
        U = np.empty((4, n))
        Xs = np.empty((2, n))
        t, status, rejected_last = t0, 0, False
        h_ceil, since_rej = math.inf, 0  # the step ceiling learnt from rejections
        h_cap = math.inf  # a retry stays shorter than the attempt it replaces (driver.c: plan)
        for b in breaks:
            if abs(t0 - b) <= 1e-12 * (1 + abs(t0)) and h > h_restart:
                h = h_restart
        with np.errstate(all="ignore"):
            while t < t1:
                target = t1
                if int(stats[0]) >= max_steps:
                    status, stats[5] = 2, 2
                    break
                for b in breaks:
                    if b > t * (1 + 1e-15) + 1e-15 and b < target:
                        target = b
                if h > h_max:
                    h = h_max
                h_keep, hit_break = h, False
                if t + h >= target - 1e-13 * abs(target) and target - t < h_cap:
                    h, hit_break = target - t, True
                elif t + 2 * h > target:
                    h = 0.5 * (target - t)
                err, y = self._step(P, t, h, x, atol, rtol, x_new, U, Xs)
                if not np.isfinite(err):
                    err = 1e10
                if err <= 1.0:
                    if len(lt) < cap and (t >= last + log_dt * (1 - 1e-9) or len(lt) == 0):
                        lt.append(t)
                        lx.append(x[:N_XP].copy())
                        ly.append(y)
                        last = t
                    t = target if hit_break else t + h
                    np.copyto(x, x_new)
                    stats[0] += 1
                    if stats[2] == 0 or h < stats[2]:
                        stats[2] = h
                    if h > stats[3]:
                        stats[3] = h
                    xp = x[:N_XP]
                    if (not np.all(np.isfinite(xp)) or abs(xp[0]) > bounds[0] or abs(xp[1]) > bounds[1]
                            or abs(xp[5]) > bounds[2]):
                        status = 1
                        break
                    # factor 0.9 err^(-1/3) within [0.1, 5], no growth right after a
                    # rejection, at most 0.85 x the last rejected step (relaxed by 1 % per
                    # accepted step, dropped after 50); written as driver.c does (h / quot)
                    # to round alike
                    quot = max(err, 1e-10) ** (1.0 / 3.0) / 0.9
                    quot = min(max(quot, 0.2), 10.0)
                    if rejected_last and quot < 1.0:
                        quot = 1.0
                    h = (max(h_keep, h) if hit_break else h) / quot
                    if not rejected_last:
                        since_rej += 1
                        h_ceil = math.inf if since_rej > 50 else 1.01 * h_ceil
                    h = min(h, h_ceil)
                    rejected_last = False
                    h_cap = math.inf
                    if hit_break and target < t1 and h > h_restart:
                        h, h_ceil = h_restart, math.inf
                else:
                    fac = max(0.9 * err ** (-1.0 / 3.0), 0.1)
                    h_ceil, since_rej, h_cap = 0.85 * h, 0, h
                    h = h * fac
                    stats[1] += 1
                    rejected_last = True
                    if h < 1e-14 * (1 + abs(t)):
                        status = 1 if err >= 1e10 else 2
                        stats[5] = 1
                        break
        stats[4] = t
        log.t.append(np.array(lt, dtype=float))
        log.xp.append(np.array(lx, dtype=float).reshape(-1, N_XP))
        log.y.append(np.array(ly, dtype=float).reshape(-1, 2))
        log.last = float(last)
        return status, float(h)


__all__ = ["NumpyBackend", "reference", "f1_model", "f2_model", "forward", "coriolis", "switching", "centres"]
