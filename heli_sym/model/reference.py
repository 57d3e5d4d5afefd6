"""Reference trajectory of paper eq. 63 (docs/model.md#reference-trajectory), symbolic in t with symbolic
derivatives. The printed q2d is not C^3 (Assumption 1): its velocity jumps by about
0.117 rad/s and its value by about 0.0032 rad at t = 12, 30, 48, 66 s. The 'smoothed'
variant blends the segments with a C-infinity partition of unity of width ``smooth_width``.
The 'periodic' yaw shape (``q2d_periodic`` = 1, docs/learning.md#periods-and-the-orbit) replaces
the paper's finite q2d pattern by ``0.255 (1 - cos(0.2 (t - 6)))`` from 6 s on: the same range
[0, 0.51] rad, period 10 pi s (half of q1d's), so the joint reference recurs with q1d's period.
"""

from __future__ import annotations

import casadi as ca

# (start, end) of each q2d segment and its expression in t
BREAKS = (6.0, 12.0, 24.0, 30.0, 42.0, 48.0, 60.0, 66.0)
T_END = 78.0
PERIODIC_W = 0.2      # rad/s, the periodic yaw shape's frequency (period 10 pi s)
PERIODIC_A = 0.255    # rad, its amplitude: q2d in [0, 0.51]


def _q2d_segments(t: ca.SX) -> list[tuple[float, float, ca.SX]]:
    rise = lambda t0: 1 - ca.exp(-((t - t0) ** 2) / 50)  # noqa: E731
    fall = lambda t0: ca.exp(-((t - t0) ** 2) / 50) - 0.49  # noqa: E731
    z = 0 * t
    return [(-1e9, 6, z), (6, 12, rise(6)), (12, 24, z + 0.51), (24, 30, fall(24)), (30, 42, z),
            (42, 48, rise(42)), (48, 60, z + 0.51), (60, 66, fall(60)), (66, 1e9, z)]


def _window(t, a, b, width):
    """Smooth indicator of [a, b): 1 inside, 0 outside, logistic edges of ``width`` s."""
    sig = lambda x: 0.5 * (1 + ca.tanh(x / width))  # noqa: E731
    return sig(t - a) - sig(t - b)


def reference(t: ca.SX, q2d_scale, q1d_phase, smooth, width, q2d_periodic=0.0) -> dict[str, ca.SX]:
    """q1d, q2d and their first two time derivatives as SX expressions of ``t`` (s).

    ``smooth`` is 0 (paper, eq. 63) or 1 (smoothed); ``q2d_scale`` scales q2d and
    ``q1d_phase`` (rad) shifts the cosine of q1d; both default to the paper's 1 and 0;
    ``q2d_periodic`` is 0 (the paper's q2d) or 1 (the periodic yaw shape).
    All may be symbols so one generated function serves every variant.
    """
    q1d_after = 0.1 * ca.cos(0.1 * (t - 6) + q1d_phase) - 0.3
    q1d_printed = ca.if_else(t <= 6, -0.2 + 0 * t, q1d_after)
    q1d_smooth = -0.2 + (q1d_after + 0.2) * _window(t, 6, 1e9, width)
    segs = _q2d_segments(t)
    q2d_printed = 0 * t
    for a, b, e in segs:
        q2d_printed = q2d_printed + ca.if_else(ca.logic_and(t >= a, t < b), e, 0 * t)
    q2d_smooth = 0 * t
    for a, b, e in segs:
        q2d_smooth = q2d_smooth + e * _window(t, a, b, width)
    per = PERIODIC_A * (1 - ca.cos(PERIODIC_W * (t - 6)))
    per = (1 - smooth) * ca.if_else(t <= 6, 0 * t, per) + smooth * per * _window(t, 6, 1e9, width)
    q1d = (1 - smooth) * q1d_printed + smooth * q1d_smooth
    q2d = q2d_scale * ((1 - q2d_periodic) * ((1 - smooth) * q2d_printed + smooth * q2d_smooth) + q2d_periodic * per)
    out = {}
    for name, e in (("q1d", q1d), ("q2d", q2d)):
        d1 = ca.jacobian(e, t)
        out[name] = e
        out["d" + name] = d1
        out["dd" + name] = ca.jacobian(d1, t)
    return out


def reference_function() -> ca.Function:
    """CasADi Function (t, q2d_scale, q1d_phase, smooth, width, q2d_periodic) -> (q1d, dq1d,
    ddq1d, q2d, dq2d, ddq2d)."""
    ins = ("t", "q2d_scale", "q1d_phase", "smooth", "width", "q2d_periodic")
    syms = [ca.SX.sym(n) for n in ins]
    r = reference(*syms)
    names = ["q1d", "dq1d", "ddq1d", "q2d", "dq2d", "ddq2d"]
    return ca.Function("reference", syms, [r[n] for n in names], list(ins), names)
