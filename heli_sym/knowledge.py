"""Deterministic-learning knowledge (paper eqs. 55-60, SPEC section 5).

``W_bar_i = mean of W_i(t) over [tb_i, tc_i]`` (eq. 56), stored with everything needed to
reuse it safely. The file is HDF5 (format ``heli-sym knowledge``, version 1):

- datasets ``W1_bar`` (2187), ``W2_bar`` (19683), ``lat1`` (7 x 3), ``lat2`` (9 x 3): the
  lattices as [lo, centre spacing, Gaussian length] per input dimension;
- attributes ``format``, ``format_version``, ``config`` (JSON of the configuration it was
  learned on, plant parameters included), ``q3_input``, ``windows`` (JSON: [tb, tc] per
  network, s), ``heli_sym_version``, ``sha256`` (of the four datasets and the attributes
  above, so a truncated or altered file is detected).

Loading checks the hash, the lattice sizes, and that the controller's lattice (ranges,
widths, units, q3 input) is the one the weights were learned on.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from . import __version__
from .controller import NODES, pack
from .errors import ConfigError, DataError
from .io import atomic_path
from .reference import BREAKS, T_END

FORMAT = "heli-sym knowledge"
VERSION = 1
Q1D_PERIOD = 2 * np.pi / 0.1           # q1d = 0.1 cos(0.1 (t - 6)) - 0.3
Q2D_PERIOD = BREAKS[4] - BREAKS[0]     # the q2d pattern repeats after 36 s


def default_windows(t_final: float) -> list[tuple[float, float]]:
    """The last full period of each network's reference before t_final (s).

    W1 follows q1d (period 62.8 s), W2 follows q2d (period 36 s, repeating from t = 6 s).
    If a period does not fit, the window starts at 10 s (after the transient)."""
    if t_final <= 10.0:
        raise ConfigError(f"simulation.t_final = {t_final:g} s: the default averaging window starts at 10 s "
                          f"(after the transient); run longer or give --window TB:TC within [0, t_final]")
    out = []
    for period in (Q1D_PERIOD, Q2D_PERIOD):
        tb = t_final - period
        out.append((max(tb, 10.0) if tb < 6.0 else tb, t_final))
    return out


def parse_window(text: str | None, t_final: float) -> list[tuple[float, float]]:
    """``TB:TC`` (s) for both networks, or the default windows."""
    if not text:
        return default_windows(t_final)
    try:
        tb, tc = (float(v) for v in text.split(":"))
    except ValueError:
        raise ConfigError(f"--window {text}: expected TB:TC in seconds, e.g. 42:78") from None
    if not 0 <= tb < tc <= t_final:
        raise ConfigError(f"--window {text}: need 0 <= TB < TC <= t_final ({t_final})")
    return [(tb, tc), (tb, tc)]


def _digest(W1, W2, lat1, lat2, attrs: dict) -> str:
    h = hashlib.sha256()
    for a in (W1, W2, lat1, lat2):
        h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    h.update(json.dumps(attrs, sort_keys=True).encode())
    return h.hexdigest()


def save(path: Path, W1: np.ndarray, W2: np.ndarray, cfg: dict, windows) -> Path:
    """Write a knowledge file atomically."""
    import h5py

    inp = pack(cfg)
    attrs = {"format": FORMAT, "format_version": VERSION, "config": json.dumps(cfg, sort_keys=True),
             "q3_input": cfg["network"]["q3_input"], "windows": json.dumps([list(w) for w in windows]),
             "heli_sym_version": __version__}
    digest = _digest(W1, W2, inp["lat1"], inp["lat2"], attrs)

    def write(tmp):
        with h5py.File(tmp, "w") as f:
            f.create_dataset("W1_bar", data=W1)
            f.create_dataset("W2_bar", data=W2)
            f.create_dataset("lat1", data=inp["lat1"])
            f.create_dataset("lat2", data=inp["lat2"])
            for k, v in attrs.items():
                f.attrs[k] = v
            f.attrs["sha256"] = digest

    return atomic_path(path, write)


def load(path: Path, cfg: dict | None = None) -> dict:
    """Read and verify a knowledge file; check it fits the lattice of ``cfg`` if given.

    Raises ConfigError (no such file) or DataError (corrupt, truncated, altered, wrong format,
    or learned on a lattice or q3 input that does not match the controller's: exit status 6)."""
    import h5py

    path = Path(path)
    if not path.exists():
        raise ConfigError(f"knowledge file '{path}': not found")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise DataError(f"knowledge file '{path}': not a heli-sym knowledge file")
            if int(f.attrs.get("format_version", -1)) != VERSION:
                raise DataError(f"knowledge file '{path}': format version {f.attrs.get('format_version')} "
                                f"is not supported (this heli-sym reads {VERSION})")
            d = {k: f[k][()] for k in ("W1_bar", "W2_bar", "lat1", "lat2")}
            attrs = {k: (f.attrs[k].item() if hasattr(f.attrs[k], "item") else f.attrs[k])
                     for k in ("format", "format_version", "config", "q3_input", "windows", "heli_sym_version")}
            stored = f.attrs["sha256"]
    except (OSError, KeyError, ValueError) as exc:
        raise DataError(f"knowledge file '{path}': corrupt or truncated ({exc.__class__.__name__})") from None
    attrs["format_version"] = int(attrs["format_version"])
    if _digest(d["W1_bar"], d["W2_bar"], d["lat1"], d["lat2"], attrs) != stored:
        raise DataError(f"knowledge file '{path}': content hash mismatch (altered or damaged)")
    if d["W1_bar"].shape != (NODES[0],) or d["W2_bar"].shape != (NODES[1],):
        raise DataError(f"knowledge file '{path}': lattice sizes {d['W1_bar'].shape}, {d['W2_bar'].shape} "
                        f"do not match the controller's {NODES}")
    if cfg is not None:
        inp = pack(cfg)
        for n in ("lat1", "lat2"):
            if d[n].shape != inp[n].shape:
                raise DataError(f"knowledge file '{path}': learned on another lattice (network {n[-1]} has "
                                f"{d[n].shape[0]} inputs, the controller {inp[n].shape[0]})")
            bad = ~np.isclose(d[n], inp[n], rtol=1e-12, atol=0)
            if bad.any():
                j = int(np.argmax(bad.any(axis=1)))
                what = "width" if not bad[j, :2].any() else "range"
                field = f"network.width{n[-1]}" if what == "width" else f"network.ranges{n[-1]}"
                raise DataError(f"knowledge file '{path}': learned on another lattice (network {n[-1]}, "
                                f"input {j}: its {what} differs from the controller's {field})")
        if attrs["q3_input"] != cfg["network"]["q3_input"]:
            raise DataError(f"knowledge file '{path}': learned with network.q3_input = {attrs['q3_input']!r}, "
                            f"controller uses {cfg['network']['q3_input']!r}")
    return {"W1": d["W1_bar"], "W2": d["W2_bar"], "config": json.loads(attrs["config"]),
            "windows": json.loads(attrs["windows"]), "path": str(path)}


def window_mean(w_t: np.ndarray, W: np.ndarray, tb: float, tc: float) -> np.ndarray:
    """Time mean of sampled weights over [tb, tc] (s): trapezoidal over the samples, with
    the end points linearly interpolated between neighbouring samples."""
    if tb < w_t[0] - 1e-9 or tc > w_t[-1] + 1e-9 or not tb < tc:
        raise ConfigError(f"window [{tb}, {tc}]: not covered by the weight samples [{w_t[0]}, {w_t[-1]}]")

    def at(t):
        k = int(np.clip(np.searchsorted(w_t, t), 1, len(w_t) - 1))
        a = (t - w_t[k - 1]) / (w_t[k] - w_t[k - 1])
        return (1 - a) * W[k - 1] + a * W[k]

    inner = (w_t > tb) & (w_t < tc)
    t = np.r_[tb, w_t[inner], tc]
    Wm = np.vstack([at(tb), W[inner], at(tc)])
    return np.trapezoid(Wm, t, axis=0) / (tc - tb)


def learn(cfg: dict, windows, backend="c", progress=False, weight_dt: float = 0.5):
    """Run the adaptive loop and return (W1_bar, W2_bar, result).

    The weights are sampled every ``weight_dt`` s (the integrator lands on those times)."""
    from .simulate import run

    if cfg["controller"]["kind"] != "adaptive":
        raise ConfigError("controller.kind: learning needs the adaptive controller")
    res = run(cfg, backend, progress=progress, sync_dt=weight_dt)
    if res.status != "ok":
        from .errors import DivergedError
        raise DivergedError(f"learning run diverged at t = {res.t_reached:.6g} s ({res.reason})")
    W1 = window_mean(res.w_t, res.W1, *windows[0])
    W2 = window_mean(res.w_t, res.W2, *windows[1])
    return W1, W2, res


__all__ = ["save", "load", "learn", "default_windows", "parse_window", "window_mean", "T_END"]
