"""The generated ROS34PW2 step and the functions around it, as CasADi functions (``functions()``).

The functions generated into closed_loop.c (CasADi MX, so the networks become loops, not
straight-line code):

- ``heli_step(t, h, xp, p1, p2, ws0, phi0, sw0, rs, r0, pp, pc, lat1, lat2, pm, atol, rtol)
  -> (xp_new, err_p, c1, phi1, c2, phi2)``:
  one step of the Rosenbrock-W method ROS34PW2 (Rang & Angermann 2005: 4 stages, order 3,
  L-stable, embedded order 2). Its approximate Jacobian keeps the structure of the problem: the
  7 x 7 plant-controller block with the network outputs frozen, the diagonal weight block
  ``-kappa sigma I``, and the rank-one couplings ``xp_dot <- y_i = W_i^T S_i`` and
  ``W_i' <- kappa_i v_i S_i s_i(xp)``. The stage systems are solved by a Schur complement
  onto the 7 plant states, and the step never reads the weights: stage 0's outputs ``ws0``
  come in, and so do ``p1, p2``, the weights contracted over each network's time inputs (the
  inputs that depend on the reference alone) at the stage times 1..3, from which a later
  stage's ``W^T S`` costs a pass over B's nodes per node of A's extra inputs (``layout``), ``rs``, the reference values there,
  ``r0``, stage 0's, and stage 0's Gaussians and switching values ``phi0, sw0``. The algebra
  between the C kernels is straight-line SX (``_Segments``).
  The weights' new values and error estimate come out as coefficients ``c`` of a rank-4 update
  whose Kronecker factors the driver forms from the stages' Gaussians ``phi1, phi2``.
- ``heli_stagefac(t, h, pc, lat1, lat2) -> (rs, R1, R2)``: the reference values (one lane
  kernel for the three times, ``lanes_kernel``) and each network's time factor at the stage
  times 1..3 of a step (the driver's contractions ``p``).
- ``heli_ref(t, pc) -> r``: the reference values at t (the step takes stage 0's as ``r0``: the
  driver keeps them from the step before, whose last stage time is the new time).
- ``heli_fac1/heli_fac2(r, xp, ...) -> (phi, sw)``: the Gaussians and switching values of
  networks 1 and 2 at a state (stage 0 of the steps from there; the driver forms its factors
  for the stage-0 contractions), and the kernels exported for the driver and its test hooks:
  ``heli_contract1/2`` (W^T S), ``heli_gauss1/2`` (the Gaussians, which the step inlines),
  ``heli_factors1/2`` (the Kronecker factors, which the driver calls), ``heli_switch1/2`` (the
  switching functions, inlined in the step).
- ``heli_rhs(t, x, ...) -> xdot``: the full right-hand side (for tests and the NumPy oracle).
- ``heli_aux(t, xp, y, ...) -> aux``: the logged signals (controller.AUX) of a logged sample.

The adaptive loop (step-size control, breakpoints, logging, divergence) is the C driver
``templates/driver.c``; ``main`` in ``templates/main.c`` runs a scenario and writes CSV.
"""

from __future__ import annotations

import re
from functools import lru_cache

import casadi as ca

from ..control.closed_loop import closed_loop
from ..control.networks import NetworkSpec
from ..control.vectors import CTRL, N_XP, REF
from ..integrator import ros_transformed
from ..model.plant import PARAMETERS
from .algebra import gram_fn, inverse_7, regressor, shared_reciprocals, vmax
from .kernels import (PREFIX, contraction, factors_kernel, gauss_kernel, gaussians, pdot_kernel, stage_kron_kernel,
                      switch_kernel, time_centres)
from .lanes import lanes_kernel
from .layout import layout


def _is_zero(c) -> bool:
    return isinstance(c, (int, float)) and c == 0


def _comb(weights, coefs: list[list], base: bool) -> list:
    """Coefficients (over basis W, S0..S3) of [W if base] + sum_j weights_j U_j."""
    out = [1 if base else 0, 0, 0, 0, 0]
    for w, u in zip(weights, coefs):
        if w != 0:
            out = [a if _is_zero(b) else a + w * b for a, b in zip(out, u + [0] * (5 - len(u)))]
    return out


class _Segments:
    """Straight-line SX between the C kernels of an MX function.

    MX evaluates its graph operation by operation through a work vector: the step's small
    algebra (7-vectors, a 7 x 7 matrix, coefficients) cost copies, sparsity projections and a
    loop per operation. Here that algebra is SX: each MX value it reads is bound to an SX
    symbol (a leaf), and where a kernel needs MX arguments, one straight-line SX function of
    the leaves they use evaluates them (``flush``), together with values that later segments
    read (``keep``: they become leaves, so that no segment recomputes them). Kernel outputs
    are bound as leaves by the caller.
    """

    def __init__(self, prefix: str):
        self.prefix = prefix
        self.leaves: dict[str, tuple[ca.SX, ca.MX]] = {}
        self.count = 0

    def leaf(self, mx: ca.MX) -> ca.SX:
        """An SX symbol standing for the MX value ``mx`` (same sparsity)."""
        name = f"L{len(self.leaves)}"
        sym = ca.SX.sym(name, mx.sparsity())
        self.leaves[name] = (sym, mx)
        return sym

    def flush(self, exprs: list, keep: list = ()) -> tuple[list[ca.MX], list[ca.SX]]:
        """The MX values of the SX expressions ``exprs``, and leaves for those in ``keep``: one
        SX function (a segment) over the leaves they depend on."""
        outs = [ca.SX(e) for e in [*exprs, *keep]]
        used = {re.match(r"(L\d+)", v.name()).group(1) for e in outs for v in ca.symvar(e)}
        names = sorted(used, key=lambda k: int(k[1:]))
        f = shared_reciprocals(ca.Function(f"{self.prefix}_seg{self.count}", [self.leaves[k][0] for k in names], outs))
        self.count += 1
        res = f.call([self.leaves[k][1] for k in names])
        return res[:len(exprs)], [self.leaf(m) for m in res[len(exprs):]]


class Generator:
    """Builds the MX functions from the symbolic closed loop of a network specification."""

    def __init__(self, spec: NetworkSpec):
        self.spec = spec
        self.cl = closed_loop(spec)
        self.t = ca.MX.sym("t")
        self.h = ca.MX.sym("h")
        self.x = ca.MX.sym("x", spec.n_state)
        self.xp = ca.MX.sym("xp", N_XP)
        # W contracted over the time inputs at the stage times 1..3 of a step (driver: precontract)
        self.P = [ca.MX.sym(f"p{n + 1}", 3 * layout(spec, n)["nx"] * layout(spec, n)["st"]) for n in range(2)]
        self.rs = ca.MX.sym("rs", len(REF), 3)  # the reference values at the stage times 1..3
        self.r0 = ca.MX.sym("r0", len(REF))  # and at t (the driver keeps them from the step before)
        self.pp = ca.MX.sym("pp", len(PARAMETERS))
        self.pc = ca.MX.sym("pc", len(CTRL))
        self.lat1 = ca.MX.sym("lat1", spec.dims[0], 3)
        self.lat2 = ca.MX.sym("lat2", spec.dims[1], 3)
        self.pm = ca.MX.sym("pm", len(PARAMETERS))
        self.atol = ca.MX.sym("atol", spec.n_state)
        self.ws0 = ca.MX.sym("ws0", 2)
        # stage 0's Gaussians (network 1's, then network 2's) and switching values (heli_fac1/2)
        self.phi0 = ca.MX.sym("phi0", spec[0].nphi + spec[1].nphi)
        self.sw0 = ca.MX.sym("sw0", 2)
        self.rtol = ca.MX.sym("rtol")
        # the core functions take the reference values r = ref_fn(t), formed once per stage time
        self.f = {k: shared_reciprocals(self.cl.staged(k)) for k in ("z1", "z2", "core", "jac", "aux")}
        self.f["ref"] = shared_reciprocals(self.cl.ref_fn)

    def pc_(self, name):
        return self.pc[CTRL.index(name)]

    def switching(self, n: int, z: ca.MX) -> ca.MX:
        """v_n(z) of network n (0, 1) by the C kernel."""
        lat, r = (self.lat1, ("r11", "r12")) if n == 0 else (self.lat2, ("r21", "r22"))
        return switch_kernel(self.spec[n].centres, str(n + 1))(z, lat, ca.vertcat(*(self.pc_(k) for k in r)))

    def gaussians(self, n: int, z: ca.MX) -> ca.MX:
        """Network n's Gaussians at its input z (the step's kernel)."""
        return gaussians(z, (self.lat1, self.lat2)[n], self.spec[n].centres, str(n + 1))

    def split(self, x):
        w1, w2 = self.spec.weights(0), self.spec.weights(1)
        return x[:N_XP], x[w1.start:w1.stop], x[w2.start:w2.stop]

    def evaluate(self, t, x) -> tuple[ca.MX, ca.MX]:
        """Full right-hand side at (t, x) and the network outputs y = (y1, y2)."""
        xp, W1, W2 = self.split(x)
        r = self.f["ref"](t, self.pc)
        z1 = self.f["z1"](r, xp, self.pc)
        S1 = regressor(z1, self.lat1, self.spec[0].centres, "1")
        y1 = ca.dot(W1, S1)
        sw1 = self.switching(0, z1)
        z2 = self.f["z2"](r, sw1, xp, y1, self.pc, self.lat1, self.pm)
        S2 = regressor(z2, self.lat2, self.spec[1].centres, "2")
        y2 = ca.dot(W2, S2)
        xp_dot, s1, s2, v1, v2 = self.f["core"](r, sw1, self.switching(1, z2), xp, y1, y2, self.pp, self.pc,
                                                self.lat1, self.lat2, self.pm)
        k1 = self.pc_("adapt") * self.pc_("wsign") * self.pc_("Gamma1")
        k2 = self.pc_("adapt") * self.pc_("wsign") * self.pc_("Gamma2")
        W1_dot = k1 * (s1 * v1 * S1 - self.pc_("sigma1") * W1)
        W2_dot = k2 * (s2 * v2 * S2 - self.pc_("sigma2") * W2)
        return ca.vertcat(xp_dot, W1_dot, W2_dot), ca.vertcat(y1, y2)

    def step(self) -> ca.Function:
        """One ROS34PW2 step with the structured Jacobian: the new plant state, the plant's
        error (max-norm) and, per network, the coefficients of the new weights and their error
        and the Gaussians of stages 1..3 (the driver forms the weights from them).

        The weight dynamics are linear and the weights enter only through W^T S, so every
        weight-space vector of the step lies in span{W, S(stage 0..3)}: the stages carry
        5 coefficients per network instead of 21,870 numbers. Products W^T S come from the
        driver's contractions (stage 0's as ``ws0``, the later stages' from ``P``: no S built),
        and S_a^T S_b = prod_d phi_a,d^T phi_b,d costs 27 flops.

        The algebra between the C kernels is straight-line SX (``_Segments``): a stage's
        plant, controller and coefficient algebra in one function, not MX operation by
        operation (``_Stages``, stage by stage).
        """
        st = _Stages(self)
        for i in range(4):
            st.stage(i)
        args = [self.t, self.h, self.xp, *self.P, self.ws0, self.phi0, self.sw0, self.rs, self.r0, self.pp, self.pc,
                self.lat1, self.lat2, self.pm, self.atol, self.rtol]
        names = ["t", "h", "xp", "p1", "p2", "ws0", "phi0", "sw0", "rs", "r0", "pp", "pc", "lat1", "lat2", "pm", "atol",
                 "rtol"]
        return ca.Function("heli_step", args, st.outputs(), names, ["xp_new", "err_p", "c1", "phi1", "c2", "phi2"])

    def stage_factors(self) -> ca.Function:
        """``heli_stagefac(t, h, pc, lat1, lat2) -> (rs, R1, R2)``: the reference values at the
        stage times 1..3 of a step of size h from t (the step takes them) and per network the
        Kronecker factor A of its time inputs there (3 columns), with which the driver contracts
        the weights before the step (precontract, weight_apply)."""
        co = ros_transformed()
        if co["alpha"][3] != 1.0:
            # the driver takes the last stage's reference values as the next step's stage 0's
            raise ValueError("the tableau's last stage time must be t + h exactly (alpha_4 = 1)")
        rds = [list(layout(self.spec, n)["rdims"]) for n in range(2)]
        zref = self.cl.zref_fn()
        # the reference at the three stage times in one lane kernel (a fourth lane pads)
        ts = ca.vertcat(*(self.t + co["alpha"][i] * self.h for i in (1, 2, 3, 3)))
        r3 = lanes_kernel(self.f["ref"], 4, 3, f"{PREFIX}ref_lanes")(ts, self.pc)
        rs = [r3[:, i] for i in range(3)]
        # the time inputs of both networks at the three stage times: one Gaussian kernel (54 exp
        # in one vectorized loop) and one kernel for the six Kronecker products
        lat = ca.vertcat(self.lat1[rds[0], :], self.lat2[rds[1], :])
        tc = time_centres(self.spec)
        if lat.size1():
            phi = gauss_kernel((*tc[0], *tc[1]) * 3, "t")(ca.vertcat(*(zref(r, self.pc) for r in rs)),
                                                           ca.repmat(lat, 3, 1))
        else:  # neither network has time inputs: R1, R2 are ones
            phi = ca.MX.zeros(1, 1)
        R1, R2 = stage_kron_kernel(self.spec)(phi)
        return ca.Function("heli_stagefac", [self.t, self.h, self.pc, self.lat1, self.lat2],
                           [r3, R1, R2],
                           ["t", "h", "pc", "lat1", "lat2"], ["rs", "R1", "R2"])

    def stage0(self) -> tuple[ca.Function, ca.Function]:
        """The Gaussians phi and the switching value sw of network 1 and of network 2 at
        (t, xp), with r the reference values at t (network 2's input also needs y1 = W1^T S1
        and sw1): a step's stage 0 for every attempt from (t, xp). The driver forms the
        Kronecker factors from phi and contracts the weights with them for the next step's
        stage 0, fused into the pass that updates the weights; the step takes phi and sw."""
        xp, y1, sw1, r = ca.MX.sym("xp", N_XP), ca.MX.sym("y1"), ca.MX.sym("sw1"), self.r0
        z1 = self.f["z1"](r, xp, self.pc)
        z2 = self.f["z2"](r, sw1, xp, y1, self.pc, self.lat1, self.pm)
        return (ca.Function("heli_fac1", [r, xp, self.pc, self.lat1],
                            [self.gaussians(0, z1), self.switching(0, z1)],
                            ["r", "xp", "pc", "lat1"], ["phi", "sw"]),
                ca.Function("heli_fac2", [r, xp, y1, sw1, self.pc, self.lat1, self.lat2, self.pm],
                            [self.gaussians(1, z2), self.switching(1, z2)],
                            ["r", "xp", "y1", "sw1", "pc", "lat1", "lat2", "pm"], ["phi", "sw"]))

    def reference(self) -> ca.Function:
        """``heli_ref(t, pc) -> r``: the reference values at t (the driver's, where no step
        formed them: at the start and after a step that landed on a breakpoint)."""
        return ca.Function("heli_ref", [self.t, self.pc], [self.f["ref"](self.t, self.pc)], ["t", "pc"], ["r"])

    def rhs(self) -> ca.Function:
        f, y = self.evaluate(self.t, self.x)
        return ca.Function("heli_rhs", [self.t, self.x, self.pp, self.pc, self.lat1, self.lat2, self.pm],
                           [f, y], ["t", "x", "pp", "pc", "lat1", "lat2", "pm"], ["xdot", "y"])

    def aux(self) -> ca.Function:
        """The logged signals (controller.AUX) from a logged sample (t, xp, y): the driver's
        heli_aux_series runs it over a whole log."""
        xp, y = ca.MX.sym("xp", N_XP), ca.MX.sym("y", 2)
        a = self.f["aux"](self.f["ref"](self.t, self.pc), xp, y[0], y[1], self.pp, self.pc, self.lat1, self.lat2,
                          self.pm)
        return ca.Function("heli_aux", [self.t, xp, y, self.pp, self.pc, self.lat1, self.lat2, self.pm],
                           [a], ["t", "xp", "y", "pp", "pc", "lat1", "lat2", "pm"], ["aux"])


class _Stages:
    """The algebra of one step (``Generator.step``), stage by stage, in the leaves of its segments.

    Per stage i: the plant increment ``Up[i]`` and per network the coefficients ``UW[n][i]`` of
    the weight increment over the basis W, S(stage 0..3); per network and stage the Gaussians
    (``phis``, leaves; ``gauss``, the MX values the step outputs) and W . S (``wdots``). A stage's
    values that later stages read become leaves at the next stage's first segment (``keep``), and
    so do the stage-0 factorization ``Kinv, g, c, v0``.
    """

    def __init__(self, gen: Generator):
        self.gen, self.f, self.co = gen, gen.f, ros_transformed()
        self.tr = _Segments("heli_step")
        leaf = self.tr.leaf
        self.h, self.xp, self.ws0, self.rs, self.r0 = (leaf(v) for v in (gen.h, gen.xp, gen.ws0, gen.rs, gen.r0))
        self.phi0, self.sw0 = leaf(gen.phi0), leaf(gen.sw0)
        self.pp, self.pc, self.lat1, self.lat2, self.pm = (leaf(v) for v in
                                                           (gen.pp, gen.pc, gen.lat1, gen.lat2, gen.pm))
        self.atol, self.rtol = leaf(gen.atol), leaf(gen.rtol)
        pcx = lambda name: self.pc[CTRL.index(name)]  # noqa: E731
        self.kap = [pcx("adapt") * pcx("wsign") * pcx(f"Gamma{i + 1}") for i in range(2)]
        self.sig = [pcx(f"sigma{i + 1}") for i in range(2)]
        self.rr, _ = self.tr.flush([ca.vertcat(pcx("r11"), pcx("r12")), ca.vertcat(pcx("r21"), pcx("r22"))])
        self.phis = ([], [])        # per network: the Gaussians (phi, 3 per dimension) of each stage
        self.wdots = ([], [])       # per network: W . S(stage)
        self.gauss = ([], [])       # per network: each stage's Gaussians (MX, for the outputs)
        self.hg = 1 / (self.h * self.co["gamma"])
        self.Up, self.UW, self.keep = [], ([], []), []
        self.Kinv = self.g = self.c = self.v0 = None  # the factorization, from stage 0 on

    def gram(self, n, k, i):
        """<basis_k, S(stage i)> for network n; basis 0 is W, basis k>=1 is S(stage k-1)."""
        if k == 0:
            return self.wdots[n][i]
        a, b = sorted((k - 1, i))
        return gram_fn(self.gen.spec[n].centres, str(n + 1))(self.phis[n][a], self.phis[n][b])

    def kernels(self, n, z, i):
        """Network n's C kernels at stage i > 0 on its input z (MX): Gaussians, W^T S
        (from W contracted over the time inputs in advance, P) and the switching value
        (a leaf)."""
        lat, leaf, spec = (self.gen.lat1, self.gen.lat2)[n], self.tr.leaf, self.gen.spec
        phi = self.gen.gaussians(n, z)
        self.gauss[n].append(phi)
        self.phis[n].append(leaf(phi))
        self.wdots[n].append(leaf(pdot_kernel(spec, n, i - 1)(self.gen.P[n], phi)))
        return leaf(switch_kernel(spec[n].centres, str(n + 1))(z, lat, self.rr[n]))

    def output(self, n, coef, i):
        return sum(coef[k] * self.gram(n, k, i) for k in range(len(coef)) if not _is_zero(coef[k]))

    def point(self, i):
        """Stage i's plant state xp + sum_j a_ij U_j."""
        A = self.co["A"]
        return self.xp + sum((A[i, j] * self.Up[j] for j in range(i) if A[i, j] != 0), ca.SX.zeros(N_XP))

    def stage(self, i: int) -> None:
        """Stage i: its network values, the core at its point, its increments."""
        # the later stages' reference values come in (the driver formed them for P)
        ri = self.r0 if i == 0 else self.rs[:, i - 1]
        z1 = self._carry_over(i, ri) if i > 0 else None
        Xp = self.point(i)  # from the leaves
        XW = [_comb([self.co["A"][i, j] for j in range(i)], self.UW[n], base=True) for n in range(2)]
        sw1, sw2, y1, y2 = self._networks(i, ri, Xp, XW, z1)
        xp_dot, s1, s2, v1, v2 = self.f["core"](ri, sw1, sw2, Xp, y1, y2, self.pp, self.pc, self.lat1, self.lat2,
                                                self.pm)
        if i == 0:
            self._factorize(ri, Xp, y1, y2, (v1, v2))
        self._increments(i, xp_dot, ((s1, v1), (s2, v2)), XW)

    def _carry_over(self, i: int, ri) -> ca.MX:
        """Network 1's input at stage i > 0, in the segment that turns the stage before's values
        into leaves (from here on read, not recomputed)."""
        (z1,), kept = self.tr.flush([self.f["z1"](ri, self.point(i), self.pc)], self.keep)
        it = iter(kept)
        self.Up[-1] = next(it)
        for n in range(2):
            self.UW[n][-1] = [a if _is_zero(a) else next(it) for a in self.UW[n][-1]]
        if i == 1:
            self.Kinv, self.g = next(it), (next(it), next(it))
            self.c, self.v0 = (next(it), next(it)), (next(it), next(it))
        return z1

    def _networks(self, i: int, ri, Xp, XW, z1):
        """(sw1, sw2, y1, y2): the networks' switching values and outputs at stage i."""
        if i == 0:  # stage 0 is at (t, xp) for every attempt: its values come in
            d1 = self.gen.spec[0].nphi
            self.phis[0].append(self.phi0[:d1])
            self.phis[1].append(self.phi0[d1:])
            self.wdots[0].append(self.ws0[0])
            self.wdots[1].append(self.ws0[1])
            return self.sw0[0], self.sw0[1], self.ws0[0], self.ws0[1]
        sw1 = self.kernels(0, z1, i)
        y1 = self.output(0, XW[0], i)
        (z2,), (y1,) = self.tr.flush([self.f["z2"](ri, sw1, Xp, y1, self.pc, self.lat1, self.pm)], [y1])
        sw2 = self.kernels(1, z2, i)
        return sw1, sw2, y1, self.output(1, XW[1], i)

    def _factorize(self, ri, Xp, y1, y2, v0) -> None:
        """The stage matrix K = I / (h gamma) - J, the weights eliminated (Schur complement onto
        the plant states), and its inverse."""
        kap, sig, hg = self.kap, self.sig, self.hg
        Jpp, g1, g2, c1, c2 = self.f["jac"](ri, Xp, y1, y2, self.pp, self.pc, self.lat1, self.lat2, self.pm)
        self.g, self.c, self.v0 = (g1, g2), (c1, c2), v0
        K = hg * ca.SX.eye(N_XP) - Jpp
        for n in range(2):
            K = K - self.g[n] @ (kap[n] * v0[n] * self.gram(n, 1, 0) / (hg + kap[n] * sig[n]) * self.c[n].T)
        # a W-method keeps K for all stages: invert it once (7 x 7)
        self.Kinv = inverse_7()(ca.densify(K))

    def _increments(self, i: int, xp_dot, sv, XW) -> None:
        """Solve stage i's system: U_i of the plant and the weights' coefficients."""
        co, h, kap, sig, hg, g = self.co, self.h, self.kap, self.sig, self.hg, self.g
        aw = [hg + kap[n] * sig[n] for n in range(2)]
        # right-hand side of stage i in coefficients: F + sum C_ij / h U_j
        rp = xp_dot + sum(((co["C"][i, j] / h) * self.Up[j] for j in range(i) if co["C"][i, j] != 0),
                          ca.SX.zeros(N_XP))
        rW = [self._weight_rhs(i, n, s_, v_, XW[n]) for n, (s_, v_) in enumerate(sv)]
        rhs = rp
        for n in range(2):
            rhs = rhs + g[n] * (sum(rW[n][k] * self.gram(n, k, 0) for k in range(5) if not _is_zero(rW[n][k])) / aw[n])
        up = ca.mtimes(self.Kinv, rhs)
        self.Up.append(up)
        for n in range(2):
            u = [0 if _is_zero(a) else a / aw[n] for a in rW[n]]
            u[1] = u[1] + kap[n] * self.v0[n] * ca.dot(self.c[n], up) / aw[n]
            self.UW[n].append(u)
        # kept as leaves at the next stage's first kernel call (the later stages use them)
        self.keep = [up, *(a for n in range(2) for a in self.UW[n][-1] if not _is_zero(a))]
        if i == 0:
            self.keep += [self.Kinv, *self.g, *self.c, *self.v0]

    def _weight_rhs(self, i: int, n: int, s_, v_, xw) -> list:
        """Network n's part of stage i's right-hand side, in coefficients over W, S(stage 0..3)."""
        co, h = self.co, self.h
        coef = [0 if _is_zero(a) else -self.kap[n] * self.sig[n] * a for a in xw]
        coef[i + 1] = coef[i + 1] + self.kap[n] * s_ * v_
        for j in range(i):
            if co["C"][i, j] != 0:
                coef = [a if _is_zero(b) else a + (co["C"][i, j] / h) * b for a, b in zip(coef, self.UW[n][j])]
        return coef

    def outputs(self) -> list:
        """The step's outputs after stage 3: xp_new, err_p, c1, phi1, c2, phi2."""
        co, Up, xp = self.co, self.Up, self.xp
        xp_new = xp + sum(co["m"][i] * Up[i] for i in range(4))
        err_p = sum((co["m"][i] - co["mhat"][i]) * Up[i] for i in range(4))
        ap = self.atol[:N_XP]
        err = ca.norm_inf(err_p / (ap + self.rtol * vmax(ca.fabs(xp), ca.fabs(xp_new))))
        coefs = []
        for n in range(2):
            # The weights' x_new and error are W_mat c0 + B diag(c) A^T (rank 4); the driver
            # forms them from these factors (driver.c: weight_error, weight_apply).
            cn = _comb(list(co["m"]), self.UW[n], base=True)
            ce = _comb(list(co["m"] - co["mhat"]), self.UW[n], base=False)
            coefs.append(ca.vertcat(*(ca.SX(a) for a in cn + ce)))
        (xp_new, err, cf1, cf2), _ = self.tr.flush([xp_new, err, *coefs])
        # the driver forms the stages' Kronecker factors from their Gaussians in its own
        # buffers (a kernel call each, stage 0's at the accepted point before: accept)
        return [xp_new, err, cf1, ca.horzcat(*self.gauss[0]), cf2, ca.horzcat(*self.gauss[1])]


@lru_cache(maxsize=4)
def functions(spec: NetworkSpec) -> dict[str, ca.Function]:
    """The MX functions of a network specification (built once per process and specification)."""
    g = Generator(spec)
    fac1, fac2 = g.stage0()
    out = {"step": g.step(), "rhs": g.rhs(), "aux": g.aux(), "fac1": fac1, "fac2": fac2,
           "stagefac": g.stage_factors(), "ref": g.reference()}
    for n in range(2):
        c, k = spec[n].centres, str(n + 1)
        out |= {f"contract{k}": contraction(spec, n), f"gauss{k}": gauss_kernel(c, k),
                f"switch{k}": switch_kernel(c, k), f"factors{k}": factors_kernel(spec, n)}
    return out
