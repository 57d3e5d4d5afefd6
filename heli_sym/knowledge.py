"""Deterministic-learning knowledge (paper eqs. 55-60, docs/controller.md).

``W_bar_i = mean of W_i(t) over [tb_i, tc_i]`` (eq. 56), stored with everything needed to
reuse it safely. The file is HDF5 (format ``heli-sym knowledge``, version 2):

- datasets ``W1_bar``, ``W2_bar`` (one weight per node of each network, the product of its
  centre counts: ``cfg.networks.nodes``), ``lat1``, ``lat2`` (one row per input of the
  network): the lattices as [lo, centre spacing, Gaussian length] per input dimension;
- attributes ``format``, ``format_version``, ``config`` (JSON of the configuration it was
  learned on, plant parameters included), ``network_spec`` (JSON of the networks'
  specification: ``inputs1``, ``centres1``, ``inputs2``, ``centres2``), ``windows`` (JSON:
  [tb, tc] per network, s), ``heli_sym_version``, ``sha256`` (of the four datasets and the
  attributes above, so a truncated or altered file is detected).

A version-1 file (written before the networks were a specification) has ``q3_input`` in place
of ``network_spec``; it is read with the specification of its stored configuration as this
heli-sym upgrades it (``config.upgrade_stored``: today's default inputs and centres, with the
azimuth input ``q3_input`` named).

Loading checks the hash, that the stored specification is its configuration's, the weights'
and lattices' shapes, and that the controller's networks (inputs, centres) and lattice (ranges,
widths, units) are the ones the weights were learned on (a one-line DataError naming the
field otherwise); :func:`mismatch_warning` names the gains, plant constants and reference
fields that differ from those it was learned with (a warning: reusing knowledge on another
plant is the point of some studies). A learned run records the file's path, ``sha256`` and the
hash of the configuration it was learned with (``Knowledge.learned_config_hash``) in its
results.
"""

from __future__ import annotations

import hashlib
import json
import warnings
from pathlib import Path

import numpy as np

from dataclasses import dataclass

from .version import __version__
from .control.networks import NetworkSpec
from .errors import ConfigError, DataError, raise_for_status
from .io import atomic_path
from .model.reference import BREAKS, T_END

FORMAT = "heli-sym knowledge"
VERSION = 2
# the attributes covered by the content hash, per format version (1: before the networks were
# a specification, the azimuth input as q3_input)
_HASHED = {1: ("format", "format_version", "config", "q3_input", "windows", "heli_sym_version"),
           2: ("format", "format_version", "config", "network_spec", "windows", "heli_sym_version")}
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


class KnowledgeWarning(UserWarning):
    """Knowledge reused with other gains, plant constants or reference than it was learned with."""


def spec_json(spec: NetworkSpec) -> str:
    """The ``network_spec`` attribute: JSON of ``spec.to_dict()``, keys sorted."""
    return json.dumps(spec.to_dict(), sort_keys=True)


def _attrs(cfg, windows) -> dict:
    return {"format": FORMAT, "format_version": VERSION, "config": json.dumps(cfg.to_dict(), sort_keys=True),
            "network_spec": spec_json(cfg.networks),
            "windows": json.dumps([[float(v) for v in w] for w in windows]), "heli_sym_version": __version__}


def _check_shapes(where: str, spec: NetworkSpec, W1, W2, lattices) -> None:
    """DataError unless the weights and lattices have the shapes of ``spec``."""
    for n, (W, lat) in enumerate(zip((W1, W2), lattices)):
        if np.shape(W) != (spec.nodes[n],):
            raise DataError(f"{where}: W{n + 1} has shape {np.shape(W)}, network {n + 1} has "
                            f"{spec[n].nodes:,} nodes ({spec[n].describe()})")
        if np.shape(lat) != (spec.dims[n], 3):
            raise DataError(f"{where}: lat{n + 1} has shape {np.shape(lat)}, network {n + 1} has "
                            f"{spec.dims[n]} inputs")


def save(path: Path, W1: np.ndarray, W2: np.ndarray, cfg, windows) -> Path:
    """Write a knowledge file atomically (``cfg``: the Config the weights were learned with;
    DataError if the weights do not have its networks' sizes)."""
    import h5py

    inp = cfg.packed
    _check_shapes(f"knowledge file '{path}'", cfg.networks, W1, W2, (inp["lat1"], inp["lat2"]))
    attrs = _attrs(cfg, windows)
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


def load(path: Path, cfg=None) -> "Knowledge":
    """Read and verify a knowledge file; check it fits the networks and lattice of ``cfg`` if given.

    Raises ConfigError (no such file) or DataError (corrupt, truncated, altered, wrong format,
    or learned on networks or a lattice that do not match the controller's: exit status 6)."""
    import h5py

    path = Path(path)
    if not path.exists():
        raise ConfigError(f"knowledge file '{path}': not found")
    if path.is_dir():
        raise ConfigError(f"knowledge file '{path}': is a directory (give the .h5 file heli-sym learn wrote)")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise DataError(f"knowledge file '{path}': not a heli-sym knowledge file")
            version = int(f.attrs.get("format_version", -1))
            if version not in _HASHED:
                raise DataError(f"knowledge file '{path}': format version {f.attrs.get('format_version')} "
                                f"is not supported (this heli-sym reads {', '.join(map(str, _HASHED))})")
            d = {k: f[k][()] for k in ("W1_bar", "W2_bar", "lat1", "lat2")}
            attrs = {k: (f.attrs[k].item() if hasattr(f.attrs[k], "item") else f.attrs[k]) for k in _HASHED[version]}
            digest = f.attrs["sha256"]
    except (OSError, KeyError, ValueError) as exc:
        raise DataError(f"knowledge file '{path}': corrupt or truncated ({exc.__class__.__name__})") from None
    attrs["format_version"] = int(attrs["format_version"])
    if _digest(d["W1_bar"], d["W2_bar"], d["lat1"], d["lat2"], attrs) != digest:
        raise DataError(f"knowledge file '{path}': content hash mismatch (altered or damaged)")
    from .config import Config, config_hash, upgrade_stored

    try:
        stored = json.loads(attrs["config"])
        learned_with = Config.from_dict(upgrade_stored(stored))
    except (ConfigError, ValueError) as exc:
        raise DataError(f"knowledge file '{path}': its configuration cannot be read by this heli-sym ({exc})") from None
    where = f"knowledge file '{path}'"
    if version == 1:
        if stored.get("network", {}).get("q3_input") != attrs["q3_input"]:
            raise DataError(f"{where}: its q3_input attribute contradicts its configuration")
    else:
        try:
            spec = NetworkSpec.from_dict(json.loads(attrs["network_spec"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"{where}: its network_spec attribute cannot be read ({exc.__class__.__name__})") from None
        field = learned_with.networks.difference(spec)
        if field is not None:
            raise DataError(f"{where}: its network_spec attribute contradicts its configuration ({field})")
    _check_shapes(where, learned_with.networks, d["W1_bar"], d["W2_bar"], (d["lat1"], d["lat2"]))
    kn = Knowledge(W1=d["W1_bar"], W2=d["W2_bar"], config=learned_with,
                   windows=[tuple(w) for w in json.loads(attrs["windows"])], path=str(path),
                   lattices=(d["lat1"], d["lat2"]), sha256=str(digest),
                   learned_config_hash=config_hash(stored))
    if cfg is not None:
        check_fits(kn, cfg)
    return kn


def _shown(v) -> str:
    return json.dumps(v) if isinstance(v, (list, tuple)) else str(v)


def check_fits(kn: "Knowledge", cfg) -> None:
    """DataError (exit 6), one line naming the field, unless ``kn`` was learned on the networks
    and lattice of the Config ``cfg``: the same inputs and centres (``network.inputs1``, ...,
    :meth:`NetworkSpec.difference`), then the same ranges, widths and units."""
    where = f"knowledge file '{kn.path}'" if kn.path else "knowledge"
    mine, theirs = kn.spec, cfg.networks
    field = theirs.difference(mine)
    if field is not None:
        key = field.split(".", 1)[1]
        raise DataError(f"{where}: learned with other networks: {field} = {_shown(mine.to_dict()[key])}, "
                        f"the controller has {_shown(theirs.to_dict()[key])}")
    _check_shapes(where, theirs, kn.W1, kn.W2, kn.lattices)
    for n, (mine, theirs) in enumerate(zip(kn.lattices, cfg.lattices), start=1):
        bad = ~np.isclose(mine, theirs, rtol=1e-12, atol=0)
        if bad.any():
            j = int(np.argmax(bad.any(axis=1)))
            what = "width" if not bad[j, :2].any() else "range"
            field = f"network.width{n}" if what == "width" else f"network.ranges{n}"
            raise DataError(f"{where}: learned on another lattice (network {n}, "
                            f"input {j}: its {what} differs from the controller's {field})")


_WARN_SECTIONS = ("controller", "plant", "reference")
_WARN_MAX = 5


def differences(kn: "Knowledge", cfg) -> list[tuple[str, object, object]]:
    """``(field, learned value, value now)`` for each gain (the controller section but its
    ``kind``), plant constant and reference field of ``cfg`` that differs from the configuration
    ``kn`` was learned with."""
    mine, now = kn.config.to_dict(), cfg.to_dict()
    out = []
    for sec in _WARN_SECTIONS:
        for k, v in now[sec].items():
            if sec == "controller" and k == "kind":
                continue
            old = mine[sec].get(k)
            if old != v:
                out.append((f"{sec}.{k}", old, v))
    return out


def mismatch_warning(kn: "Knowledge", cfg) -> str | None:
    """One line naming the fields of :func:`differences` (at most five, then "and N more"), or None."""
    diff = differences(kn, cfg)
    if not diff:
        return None
    fmt = lambda v: f"{v:g}" if isinstance(v, float) else repr(v) if isinstance(v, str) else str(v)  # noqa: E731
    shown = [f"{k} = {fmt(a)} (now {fmt(b)})" for k, a, b in diff[:_WARN_MAX]]
    more = f" and {len(diff) - _WARN_MAX} more" if len(diff) > _WARN_MAX else ""
    name = kn.path if kn.path else "the knowledge"
    return f"{name} was learned with {', '.join(shown)}{more}"


def warn_mismatch(kn: "Knowledge", cfg) -> str | None:
    """Issue :func:`mismatch_warning` as a :class:`KnowledgeWarning` (if any); return it."""
    msg = mismatch_warning(kn, cfg)
    if msg:
        warnings.warn(msg, KnowledgeWarning, stacklevel=3)
    return msg


def window_mean(w_t: np.ndarray, W: np.ndarray, tb: float, tc: float) -> np.ndarray:
    """Time mean of sampled weights over [tb, tc] (s): trapezoidal over the samples, with
    the end points linearly interpolated between neighbouring samples (:class:`WindowMean` fed
    the whole history)."""
    m = WindowMean(tb, tc)
    for t, w in zip(w_t, W):
        m.add(t, w)
    return m.mean()


class WindowMean:
    """The time mean of a piecewise-linear signal over ``[tb, tc]`` (s), from samples given one
    at a time: the integral of :func:`window_mean`, accumulated, so that a learning run of any
    length holds two weight vectors, not their history."""

    def __init__(self, tb: float, tc: float):
        if not tb < tc:
            raise ConfigError(f"window [{tb}, {tc}]: empty")
        self.tb, self.tc = float(tb), float(tc)
        self.prev: tuple[float, np.ndarray] | None = None
        self.acc: np.ndarray | None = None
        self.covered = [np.inf, -np.inf]

    def add(self, t: float, W: np.ndarray) -> None:
        """One sample ``W(t)``; times increase."""
        if self.prev is not None:
            t0, W0 = self.prev
            a, b = max(t0, self.tb), min(t, self.tc)
            if b > a and t > t0:
                at = lambda s: W0 + (W - W0) * ((s - t0) / (t - t0))  # noqa: E731
                part = 0.5 * (b - a) * (at(a) + at(b))
                self.acc = part if self.acc is None else self.acc + part
        self.covered = [min(self.covered[0], t), max(self.covered[1], t)]
        self.prev = (float(t), np.array(W, dtype=float, copy=True))

    def mean(self) -> np.ndarray:
        """The mean over the window; ConfigError if the samples do not cover it."""
        lo, hi = self.covered
        if self.tb < lo - 1e-9 or self.tc > hi + 1e-9 or self.acc is None:
            raise ConfigError(f"window [{self.tb}, {self.tc}]: not covered by the weight samples [{lo}, {hi}]")
        return self.acc / (self.tc - self.tb)


def _window_sink(windows):
    """A run sink that keeps no samples: it feeds each weight sample to one :class:`WindowMean`
    per network and returns a Result without arrays (its status and counters only)."""
    from .control.vectors import AUX, N_XP
    from .sim.results import MemorySink

    class _Sink(MemorySink):
        def open(self, info):
            super().open(info)
            self.means = (WindowMean(*windows[0]), WindowMean(*windows[1]))

        def chunk(self, t, xp, y, aux, weights=None):
            if weights is not None:
                wt, W1, W2 = weights
                self.means[0].add(wt, W1)
                self.means[1].add(wt, W2)

        def close(self, end):
            self.rows = [(np.zeros(0), np.zeros((0, N_XP)), np.zeros((0, 2)), np.zeros((0, len(AUX))))]
            return super().close(end)

    return _Sink()


def learn(cfg, windows=None, backend="c", progress=False, weight_dt: float = 0.5):
    """Run the adaptive loop of the Config ``cfg`` and average its weights (eq. 56).

    ``windows``: ``[(tb, tc), (tb, tc)]`` in s for W1 and W2 (default :func:`default_windows`).
    The weights are sampled every ``weight_dt`` s (the integrator lands on those times).
    Returns ``(Knowledge, Result)``, the Result without samples (the run is held in constant
    memory: each weight sample is averaged as it comes); DivergedError (exit 3) if the run diverges, StepError
    (exit 7) if its step budget runs out or its step size underflows."""
    from .sim.run import run

    if cfg.controller.kind != "adaptive":
        raise ConfigError("controller.kind: learning needs the adaptive controller")
    windows = default_windows(cfg.simulation.t_final) if windows is None else windows
    sink = _window_sink(windows)  # constant memory: the weights are averaged as they come
    res = run(cfg, backend, progress=progress, sync_dt=weight_dt, sink=sink)
    raise_for_status(res.status, res.t_reached, res.reason, "learning run")
    W1, W2 = (m.mean() for m in sink.means)
    return Knowledge(W1=W1, W2=W2, config=cfg, windows=[tuple(w) for w in windows]), res


@dataclass
class Knowledge:
    """Stored deterministic-learning knowledge: the mean weights ``W1``, ``W2`` (eq. 56, 1) of
    the configuration ``config`` over ``windows`` (``[(tb, tc)]`` per network, s).

    Reused by ``heli_sym.simulate(cfg.replace({"controller.kind": "learned"}), knowledge=k)``
    (eq. 60). The file (HDF5) carries the lattices and a content hash (see this module's
    docstring); :meth:`load` refuses a damaged file or one learned on another lattice.

    Examples
    --------
    >>> import numpy as np, tempfile, pathlib
    >>> from heli_sym import Knowledge, load_config
    >>> cfg = load_config()
    >>> n1, n2 = cfg.networks.nodes
    >>> k = Knowledge(np.zeros(n1), np.ones(n2), cfg, [(10.0, 78.0), (42.0, 78.0)])
    >>> path = k.save(pathlib.Path(tempfile.mkdtemp()) / "k.h5")
    >>> float(Knowledge.load(path, cfg).W2.mean())
    1.0
    >>> Knowledge.load(path, load_config("sincos"))
    Traceback (most recent call last):
    ...
    heli_sym.errors.DataError: knowledge file '...k.h5': learned with other networks: network.inputs2 = [...], the controller has [...]
    """

    W1: np.ndarray
    W2: np.ndarray
    config: object  # heli_sym.config.Config
    windows: list
    path: str | None = None
    lattices: tuple | None = None  # (lat1, lat2) it was learned on; default the config's
    sha256: str | None = None      # the file's content hash (that save() writes; default computed)
    learned_config_hash: str | None = None  # hash of the configuration it was learned with

    def __post_init__(self):
        if self.lattices is None:
            self.lattices = self.config.lattices
        if self.learned_config_hash is None:
            self.learned_config_hash = self.config.hash
        if self.sha256 is None:
            self.sha256 = _digest(self.W1, self.W2, *self.lattices, _attrs(self.config, self.windows))

    @property
    def spec(self) -> NetworkSpec:
        """The networks' specification the weights were learned with (their sizes, the
        ``network_spec`` attribute of the file)."""
        return self.config.networks

    def save(self, path: Path | str) -> Path:
        """Write the knowledge file atomically; returns its path."""
        out = save(Path(path), self.W1, self.W2, self.config, self.windows)
        self.path = str(out)
        self.sha256 = self._file_sha(out)
        return out

    @staticmethod
    def _file_sha(path: Path) -> str:
        import h5py

        with h5py.File(path, "r") as f:
            return str(f.attrs["sha256"])

    @classmethod
    def load(cls, path: Path | str, config=None) -> "Knowledge":
        """Read and verify a knowledge file; with ``config``, check that its networks and lattice
        fit (ConfigError if missing, DataError, exit 6, if corrupt or learned on other networks
        or another lattice)."""
        return load(Path(path), config)


__all__ = ["Knowledge", "KnowledgeWarning", "check_fits", "differences", "mismatch_warning", "warn_mismatch", "save", "load", "learn", "default_windows", "parse_window", "window_mean", "T_END"]
