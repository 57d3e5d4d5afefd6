"""The global adaptive RBF neural controller closed around the plant (docs/controller.md).

Split for speed: everything except the two networks is a small CasADi SX function of the
plant state ``xp = [q (3), q' (3), xf]`` (``xf`` is the state of the q3'' derivative
filter) and the network outputs ``y1 = W1^T S1(z1)``, ``y2 = W2^T S2(z2)``. The networks
themselves are Kronecker products of per-dimension Gaussians, built in :mod:`codegen` as
loops. The networks' inputs and centre counts come from the specification
(:class:`~heli_sym.control.networks.NetworkSpec`); every other setting enters as a numeric
parameter, so one generated library serves every configuration with the same specification.

Controller kinds (runtime flags): adaptive (eqs. 25, 27, 43, 45 with the stable sign),
learned (eq. 60: the same law, constant weights) and model-based (the same feedback plus
the derived f_i of a nominal model with a relative parameter error,
docs/controller.md#comparison-controller).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import casadi as ca

from ..model.derivations import UnknownFunctions
from ..model.plant import PARAMETERS, plant
from ..model.reference import reference
from ..model.signals import Z1, Z2
from .networks import NetworkSpec
from .vectors import AUX, CTRL, N_XP, REF


def switching_u(x: ca.SX, r1: ca.SX, r2: ca.SX) -> ca.SX:
    """Eq. 13 with r1 < r2: 1 inside r1, the printed blend between, 0 beyond r2.

    ``x`` is measured from the domain centre in half-widths. Continuous and monotone;
    its slope jumps at r1 (the printed function is not C^1 there).
    """
    d = r2**2 - r1**2
    a = (x**2 - r1**2) / d
    mid = (r2**2 - x**2) / d * ca.exp(a**2)
    return ca.if_else(ca.fabs(x) <= r1, 1.0, ca.if_else(ca.fabs(x) < r2, mid, 0.0))


@dataclass(frozen=True)
class Symbols:
    """The symbolic inputs of the closed-loop core functions."""

    t: ca.SX
    xp: ca.SX
    y1: ca.SX
    y2: ca.SX
    pp: ca.SX   # true plant parameters (16)
    pc: ca.SX   # controller scalars, order CTRL
    lat1: ca.SX  # m1 x 3: lo, spacing, Gaussian length per input of network 1
    lat2: ca.SX  # m2 x 3
    pm: ca.SX   # model-based controller's plant parameters (16)
    r: ca.SX    # the reference values REF at t (the only way t enters)
    sw1: ca.SX  # the switching values v1(z1), v2(z2) as inputs (see ClosedLoop.staged)
    sw2: ca.SX


class ClosedLoop:
    """Symbolic closed loop: plant (christoffel and printed D, blended by a flag) + controller,
    its networks as the specification ``spec`` says."""

    def __init__(self, spec: NetworkSpec):
        self.spec = spec
        self.plants = {v: plant(v) for v in ("christoffel", "printed")}
        P = self.plants["christoffel"]
        self.sym = Symbols(ca.SX.sym("t"), ca.SX.sym("xp", N_XP), ca.SX.sym("y1"), ca.SX.sym("y2"),
                           ca.SX.sym("pp", len(PARAMETERS)), ca.SX.sym("pc", len(CTRL)),
                           ca.SX.sym("lat1", spec.dims[0], 3), ca.SX.sym("lat2", spec.dims[1], 3),
                           ca.SX.sym("pm", len(PARAMETERS)), ca.SX.sym("r", len(REF)), ca.SX.sym("sw1"),
                           ca.SX.sym("sw2"))
        self._P = P
        self._uf = UnknownFunctions(P)
        self._staged: dict[str, ca.Function] = {}

    def c(self, name: str) -> ca.SX:
        return self.sym.pc[CTRL.index(name)]

    # --- pieces ---------------------------------------------------------------------------
    @cached_property
    def reference(self) -> ca.SX:
        """The reference values REF as SX expressions of t and the controller scalars."""
        c = self.c
        r = reference(self.sym.t, c("q2d_scale"), c("q1d_phase"), c("smooth"), c("smooth_width"), c("q2d_periodic"))
        return ca.vertcat(*(r[k] for k in REF))

    def signals(self, r: dict, tau1=None) -> dict[str, ca.SX]:
        """The signals a network may take (model.signals.SIGNALS) as SX expressions of the state
        and the reference values ``r``; ``tau1`` once network 1's output is formed."""
        S, c = self.sym, self.c
        q, dq, xf = S.xp[0:3], S.xp[3:6], S.xp[6]
        psi = c("phase_freq") * q[2]
        out = {"q1": q[0], "q2": q[1], "q3": q[2], "dq1": dq[0], "dq2": dq[1], "dq3": dq[2],
               "ddq3": (dq[2] - xf) / c("tau_f"), "cos_psi": ca.cos(psi), "sin_psi": ca.sin(psi),
               **{k: r[k] for k in REF}}
        if tau1 is not None:
            out["tau1"] = tau1
        return out

    @cached_property
    def pieces(self) -> dict[str, ca.SX]:
        """All closed-loop signals as SX expressions of the symbols (y1, y2 as inputs; the
        reference through the symbols r and the switching values through sw1, sw2, see _fn).
        ``z1``, ``z2`` are the networks' inputs (the specification's); ``f1_true``, ``f2_true``
        the unknown functions along their own arguments (model.signals.Z1, Z2)."""
        S, c = self.sym, self.c
        q, dq = S.xp[0:3], S.xp[3:6]
        r = dict(zip(REF, ca.vertsplit(S.r)))
        e1, e2 = q[0] - r["q1d"], q[1] - r["q2d"]
        de1, de2 = dq[0] - r["dq1d"], dq[1] - r["dq2d"]
        s1, s2 = de1 + c("gamma1") * e1, de2 + c("gamma2") * e2
        sig = self.signals(r)
        z1 = ca.vertcat(*(sig[n] for n in self.spec[0].inputs))
        z1_true = ca.vertcat(*(sig[n] for n in Z1))
        v1 = S.sw1
        mb = c("model_based")
        f1m = self._uf.f1(z1_true, c("gamma1"), S.pm)
        zeta_b1 = c("f1U") * ca.tanh(s1 * c("f1U") / c("omega1"))
        nn1 = v1 * S.y1 + (1 - v1) * zeta_b1
        tau1 = -c("k1") * s1 - ((1 - mb) * nn1 + mb * f1m)
        sig = self.signals(r, tau1)
        z2 = ca.vertcat(*(sig[n] for n in self.spec[1].inputs))
        z2_true = ca.vertcat(*(sig[n] for n in Z2))
        v2 = S.sw2
        f2m = self._uf.f2(z2_true, c("gamma2"), S.pm)
        zeta_b2 = c("f2U") * ca.tanh(s2 * c("f2U") / c("omega2"))
        nn2 = v2 * S.y2 + (1 - v2) * zeta_b2
        tau2 = c("k2") * s2 + ((1 - mb) * nn2 + mb * f2m)
        tau = ca.vertcat(tau1, tau2)
        ddq = self._forward(q, dq, tau)
        xp_dot = ca.vertcat(dq, ddq, sig["ddq3"])
        return {"xp_dot": xp_dot, "z1": z1, "z2": z2, "s1": s1, "s2": s2, "v1": v1, "v2": v2,
                "v1_of_z": self._v(z1, S.lat1, self.spec[0].centres, c("r11"), c("r12")),
                "v2_of_z": self._v(z2, S.lat2, self.spec[1].centres, c("r21"), c("r22")),
                "tau1": tau1, "tau2": tau2, "e1": e1, "e2": e2, "ddq3_hat": sig["ddq3"],
                "f1_true": self._uf.f1(z1_true, c("gamma1"), S.pp), "f2_true": self._uf.f2(z2_true, c("gamma2"), S.pp),
                **{k: r[k] for k in REF}}

    def _forward(self, q, dq, tau) -> ca.SX:
        """Plant accelerations, D blended between christoffel (0) and printed (1)."""
        fl = self.c("d_printed")
        out = []
        for v in ("christoffel", "printed"):
            P = self.plants[v]
            out.append(ca.substitute(P.ddq, ca.vertcat(P.q, P.dq, P.tau, P.p),
                                     ca.vertcat(q, dq, tau, self.sym.pp)))
        return (1 - fl) * out[0] + fl * out[1]

    @staticmethod
    def _v(z: ca.SX, lat: ca.SX, centres, r1, r2) -> ca.SX:
        """Switching function v(z) = prod u(x_j), x_j = (z_j - centre_j) / half-width_j (the
        centre and half-width of input j's range: lo + (c_j - 1) spacing / 2 and that offset)."""
        v = ca.SX(1)
        for j in range(z.numel()):
            half = lat[j, 1] * ((centres[j] - 1) / 2)
            x = (z[j] - (lat[j, 0] + half)) / half
            v = v * switching_u(x, r1, r2)
        return v

    # --- functions ------------------------------------------------------------------------
    def _full(self, vals: list[ca.SX], ins=()) -> list[ca.SX]:
        """vals with the switching values formed from z inside, unless sw1/sw2 are inputs (v2
        first: z2 depends on v1 through tau1)."""
        S, p = self.sym, self.pieces
        if "sw2" not in ins:
            vals = ca.substitute(vals, [S.sw2], [p["v2_of_z"]])
        if "sw1" not in ins:
            vals = ca.substitute(vals, [S.sw1], [p["v1_of_z"]])
        return vals

    def _fn(self, name: str, ins: list[str], outs: dict[str, ca.SX]) -> ca.Function:
        """A function of the named symbols. With "t" among them the reference is formed from t
        inside; with "r" it comes in; likewise the switching values with sw1, sw2 (``staged``)."""
        S = self.sym
        vals = self._full(list(outs.values()), ins)
        if "t" in ins:
            vals = ca.substitute(vals, [S.r], [self.reference])
        # identical subexpressions built apart (e.g. the same tanh window in q1d and q2d, or a
        # term in two outputs) are formed once: the same values, fewer operations
        return ca.Function(name, [getattr(S, i) for i in ins], ca.cse(vals), ins, list(outs))

    _CORE_IN = ["xp", "y1", "y2", "pp", "pc", "lat1", "lat2", "pm"]

    def _spec(self, kind: str) -> tuple[list[str], dict[str, ca.SX]]:
        """Inputs (besides t or r) and outputs of each core function."""
        p, S = self.pieces, self.sym
        if kind == "z1":
            return ["xp", "pc"], {"z1": p["z1"]}
        if kind == "z2":
            return ["xp", "y1", "pc", "lat1", "pm"], {"z2": p["z2"]}
        if kind == "core":
            return self._CORE_IN, {k: p[k] for k in ("xp_dot", "s1", "s2", "v1", "v2")}
        if kind == "jac":
            xp_dot, s1, s2 = self._full([p["xp_dot"], p["s1"], p["s2"]])  # v(z(xp)) differentiated
            return self._CORE_IN, {
                "Jpp": ca.jacobian(xp_dot, S.xp), "g1": ca.jacobian(xp_dot, S.y1),
                "g2": ca.jacobian(xp_dot, S.y2), "c1": ca.jacobian(s1, S.xp).T,
                "c2": ca.jacobian(s2, S.xp).T}
        if kind == "aux":
            outs = {k: p[k] for k in AUX if k not in ("y1", "y2")} | {"y1": S.y1, "y2": S.y2}
            return self._CORE_IN, {"aux": ca.vertcat(*(outs[k] for k in AUX))}
        if kind == "truth":
            return ["xp", "y1", "pp", "pc", "lat1", "pm"], {"f1": p["f1_true"], "f2": p["f2_true"]}
        raise KeyError(kind)

    def _timed(self, kind: str) -> ca.Function:
        ins, outs = self._spec(kind)
        return self._fn(f"cl_{kind}", ["t", *ins], outs)

    def staged(self, kind: str) -> ca.Function:
        """Core function ``kind`` (z1, z2, core, jac, aux) with the reference values r = ref_fn(t)
        as its first input in place of t, and for z2 and core the switching values (z2: sw1;
        core: sw1, sw2) as inputs: the generated step forms each once per stage (the
        reference's 14 tanh and the switching functions were otherwise formed in each of z1,
        z2, core and the Jacobian) and the switching values in a vectorized C kernel."""
        if kind not in self._staged:
            ins, outs = self._spec(kind)
            sw = {"z2": ["sw1"], "core": ["sw1", "sw2"]}.get(kind, [])
            self._staged[kind] = self._fn(f"cl_{kind}_r", ["r", *sw, *ins], outs)
        return self._staged[kind]

    def control_law(self, name: str = "cl_law") -> ca.Function:
        """``(r, sw1, sw2, xp, y1, y2, pc, lat1, lat2, pm) -> (tau, s, aux)``: the controller alone
        (no plant parameters), from the reference values, the switching values, the measured
        state with the filter state ``xp[6]``, and the network outputs: the inputs ``tau``
        (tau1, tau2), the filtered errors ``s`` and the logged signals ``aux`` (order AUX). The
        embedded controller's law (heli_sym.embedded.controller)."""
        p, S = self.pieces, self.sym
        outs = {k: p[k] for k in AUX if k not in ("y1", "y2")} | {"y1": S.y1, "y2": S.y2}
        return self._fn(name, ["r", "sw1", "sw2", "xp", "y1", "y2", "pc", "lat1", "lat2", "pm"],
                        {"tau": ca.vertcat(p["tau1"], p["tau2"]), "s": ca.vertcat(p["s1"], p["s2"]),
                         "aux": ca.vertcat(*(outs[k] for k in AUX))})

    def time_dims(self, n: int) -> tuple[int, ...]:
        """The inputs of network n (0, 1) that depend on the reference alone (not on the state,
        the other network, the switching or the parameters of plant and lattice): their
        Gaussians are known at every stage time before the stage is formed, which the
        generated step uses to contract the weights over them in advance (codegen.layout)."""
        S = self.sym
        z = self.pieces["z1" if n == 0 else "z2"]
        if z.numel() == 0:
            return ()
        others = ca.vertcat(S.xp, S.y1, S.y2, S.sw1, S.sw2, S.pp, S.pm, ca.vec(S.lat1), ca.vec(S.lat2))
        return tuple(j for j in range(z.numel()) if not ca.depends_on(z[j], others))

    def zref_fn(self) -> ca.Function:
        """(r, pc) -> the time_dims inputs of network 1, then those of network 2."""
        p = self.pieces
        zr = ca.vertcat(ca.SX(0, 1), *(p[k][j] for n, k in enumerate(("z1", "z2")) for j in self.time_dims(n)))
        return ca.Function("cl_zref", [self.sym.r, self.sym.pc], [zr], ["r", "pc"], ["zr"])

    @cached_property
    def ref_fn(self) -> ca.Function:
        """(t, pc) -> r, the reference values REF."""
        return ca.Function("cl_ref", [self.sym.t, self.sym.pc], [ca.cse(self.reference)], ["t", "pc"], ["r"])

    @cached_property
    def z1_fn(self) -> ca.Function:
        """(t, xp, pc) -> z1."""
        return self._timed("z1")

    @cached_property
    def z2_fn(self) -> ca.Function:
        """(t, xp, y1, pc, lat1, pm) -> z2 (through tau1)."""
        return self._timed("z2")

    @cached_property
    def core_fn(self) -> ca.Function:
        """(t, xp, y1, y2, pp, pc, lat1, lat2, pm) -> xp_dot and the weight-law factors."""
        return self._timed("core")

    @cached_property
    def jac_fn(self) -> ca.Function:
        """Jacobian pieces of the W-method: d xp_dot/d xp, /d y1, /d y2 and d s_i/d xp."""
        return self._timed("jac")

    @cached_property
    def aux_fn(self) -> ca.Function:
        """Logged signals, order AUX."""
        return self._timed("aux")

    @cached_property
    def truth_fn(self) -> ca.Function:
        """True f1(z1), f2(z2) of the plant along the state (for the learning evidence)."""
        return self._timed("truth")


@lru_cache(maxsize=4)
def closed_loop(spec: NetworkSpec) -> ClosedLoop:
    """The symbolic closed loop of a specification, built once per process (building it takes
    about a second: the plant, both D variants, the unknown functions)."""
    return ClosedLoop(spec)


__all__ = ["ClosedLoop", "closed_loop", "switching_u"]
