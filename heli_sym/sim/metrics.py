"""Error metrics of logged runs: time-weighted RMS, steady-stage masks, and the summary's metrics."""

from __future__ import annotations

import numpy as np

from ..model.reference import BREAKS

STEADY_T = 10.0


def _trapz(y, t):
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t))) if t.size > 1 else 0.0


# The reference's q2d jumps (value 0.0032 rad, velocity 0.117 rad/s) at 12, 30, 48, 66 s decay
# in e2 as exp(-gamma2 t) whatever the controller does (docs/deviations.md row 12): "clean"
# metrics leave out E_CLEAN_S after each jump for e (e^-8 of the jump left), S_CLEAN_S for s
# (the loop settles s within milliseconds).
JUMPS = BREAKS[1::2]
E_CLEAN_S = 8.0
S_CLEAN_S = 0.2


def time_weights(t: np.ndarray) -> np.ndarray:
    """Trapezoidal time weight (s) of each sample."""
    if t.size < 2:
        return np.ones_like(t)
    d = np.diff(t)
    return np.r_[d[0] / 2, (d[:-1] + d[1:]) / 2, d[-1] / 2]


def masked_rms(x, t: np.ndarray, mask=None) -> float:
    """Time-weighted RMS of x over the samples in ``mask`` (NaN if none), in x's units."""
    w = time_weights(t)
    if mask is not None:
        w = w * mask
    if w.sum() <= 0:
        return float("nan")
    return float(np.sqrt(np.sum(w * np.asarray(x) ** 2) / w.sum()))


def steady_mask(t: np.ndarray, t_from: float = STEADY_T, clean: float = 0.0, t_to: float | None = None) -> np.ndarray:
    """Samples with t >= t_from (s) (and <= t_to), without the ``clean`` seconds after each jump."""
    m = t >= t_from
    if t_to is not None:
        m &= t <= t_to
    for b in JUMPS:
        if clean > 0:
            m &= ~((t >= b - 1e-9) & (t < b + clean))
    return m


def error_metrics(t: np.ndarray, e: np.ndarray, t_from: float = STEADY_T) -> dict:
    """RMS, integral absolute error and max |e| over t >= t_from (time-weighted): one
    :class:`ErrorMetrics` given all samples at once."""
    acc = ErrorMetrics(t_from)
    acc.add(t, e)
    return acc.result()


def finite_or_none(obj):
    """Replace NaN/inf by None (null) so the JSON is standard."""
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [finite_or_none(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


class _Sum:
    """A compensated (Neumaier) running sum: the chunk sums of a long run added without the
    rounding a plain running sum collects."""

    __slots__ = ("s", "c")

    def __init__(self):
        self.s, self.c = 0.0, 0.0

    def add(self, v: float) -> None:
        t = self.s + v
        self.c += (self.s - t) + v if abs(self.s) >= abs(v) else (v - t) + self.s
        self.s = t

    @property
    def value(self) -> float:
        return self.s + self.c


class ErrorMetrics:
    """:func:`error_metrics` accumulated over samples given chunk by chunk, in constant memory.

    ``add(t, e)`` takes the next samples (times ascending across calls); ``result()`` is the
    trapezoidal RMS, IAE and max |e| over t >= t_from of all samples given, the same however they
    were split into chunks, to rounding (the chunk sums are compensated).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 20.0, 2001); e = np.sin(t)
    >>> acc = ErrorMetrics(10.0)
    >>> for k in range(0, t.size, 300):
    ...     acc.add(t[k:k + 300], e[k:k + 300])
    >>> abs(acc.result()["rms"] - error_metrics(t, e, 10.0)["rms"]) < 1e-14
    True
    """

    def __init__(self, t_from: float = STEADY_T):
        self.t_from = float(t_from)
        self.n = 0
        self.t0 = self.t_last = self.e_last = float("nan")
        self.sq, self.ab = _Sum(), _Sum()
        self.max_abs = 0.0

    def add(self, t, e) -> None:
        t, e = np.asarray(t, dtype=float), np.asarray(e, dtype=float)
        m = t >= self.t_from
        if not m.any():
            return
        tt, ee = t[m], e[m]
        if self.n:  # the trapezoid from the previous chunk's last sample
            tt, ee = np.r_[self.t_last, tt], np.r_[self.e_last, ee]
        else:
            self.t0 = float(tt[0])
        self.sq.add(_trapz(ee**2, tt))
        self.ab.add(_trapz(np.abs(ee), tt))
        self.max_abs = float(np.maximum(self.max_abs, np.max(np.abs(ee))))  # NaN propagates, as in np.max
        self.n += int(m.sum())
        self.t_last, self.e_last = float(tt[-1]), float(ee[-1])

    def result(self) -> dict:
        """``{"rms", "max_abs_steady", "iae"}`` as :func:`error_metrics` (NaN with fewer than two samples)."""
        if self.n < 2:
            return {"rms": float("nan"), "max_abs_steady": float("nan"), "iae": float("nan")}
        span = self.t_last - self.t0
        return {"rms": float(np.sqrt(self.sq.value / span)), "max_abs_steady": self.max_abs, "iae": self.ab.value}
