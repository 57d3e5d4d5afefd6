"""The one validated configuration object: plant, controller, lattices, reference, initial
state and simulation settings.

:func:`load_config` reads a named configuration or a TOML file (merged over ``default``),
applies overrides and validates everything once into a :class:`Config`: typed, immutable
sections (``cfg.controller.k1``, ``cfg.simulation.t_final``) and the quantities derived from
them, computed once here and nowhere else (``packed``, ``lattices``, ``tolerances``,
``initial_state``, ``breakpoints``). See docs/configuration.md for every field.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import tomllib
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .control.networks import NetworkSpec, check_inputs
from .control.vectors import AUX, CTRL, N_XP
from .errors import ConfigError
from .model.plant import D_VARIANTS, PARAMETERS, validate_parameters
from .model.reference import BREAKS

from .configs import DIR as CONFIG_DIR
from .configs import names as _config_names

NAMED = _config_names()

# section -> field -> (type, check, description). Types: float, int, str, list.
_POS = ("positive", lambda v: v > 0)
# bytes a run needs per network weight (the memory guard network.max_weight_mb): the state, its
# tolerances and final copy, the driver's blocked copy and contractions, and the NumPy backend's
# four stage increments and two stage points, with room for the weight history's buffers
WEIGHT_BYTES = 128
_NONNEG = ("non-negative", lambda v: v >= 0)
SCHEMA: dict[str, dict[str, tuple]] = {
    "controller": {
        "kind": (str, ("one of adaptive, learned, model-based", lambda v: v in ("adaptive", "learned", "model-based")),
                 "controller: adaptive (eqs. 25, 43), learned (eq. 60), model-based (docs/controller.md)"),
        "k1": (float, _POS, "feedback gain of tau1 (Remark 3: > 1/2)"),
        "k2": (float, _POS, "feedback gain of tau2 (Remark 3: > 1/2)"),
        "gamma1": (float, _POS, "filtered-error slope of s1 (1/s)"),
        "gamma2": (float, _POS, "filtered-error slope of s2 (1/s)"),
        "Gamma1": (float, _POS, "adaptation gain of W1 (scalar times identity)"),
        "Gamma2": (float, _POS, "adaptation gain of W2"),
        "sigma1": (float, _NONNEG, "sigma-modification leakage of W1"),
        "sigma2": (float, _NONNEG, "sigma-modification leakage of W2"),
        "f1U": (float, _POS, "bound f1U of |f1| used by the robust term"),
        "f2U": (float, _POS, "bound f2U of |f2| used by the robust term"),
        "omega1": (float, _POS, "smoothing omega1 of the robust term tanh"),
        "omega2": (float, _POS, "smoothing omega2 of the robust term tanh"),
        "r11": (float, _POS, "switching inner radius of network 1 (half-widths)"),
        "r12": (float, _POS, "switching outer radius of network 1 (half-widths)"),
        "r21": (float, _POS, "switching inner radius of network 2 (half-widths)"),
        "r22": (float, _POS, "switching outer radius of network 2 (half-widths)"),
        "weight_law": (str, ("'stable' or 'printed'", lambda v: v in ("stable", "printed")),
                       "sign of the weight law: stable W' = Gamma(s v S - sigma W) or the printed opposite"),
        "remark3_strict": (bool, ("true or false", lambda v: True),
                           "enforce Remark 3 (k_i > 1/2); false allows the gain study below it"),
        "model_error": (float, ("in (-1, 1)", lambda v: -1 < v < 1), "model-based controller: relative error of its nominal model (+ on inertias, gravity, friction; - on input gains)"),
    },
    "network": {
        "inputs1": (list, ("a list of signal names", None),
                    "inputs of network 1 in lattice order (signals: heli-sym config signals; not tau1)"),
        "inputs2": (list, ("a list of signal names", None), "inputs of network 2 in lattice order"),
        "centres1": (list, ("an integer >= 2, or one per input", None),
                     "lattice centres per input of network 1 (one number for all inputs, or a list)"),
        "centres2": (list, ("an integer >= 2, or one per input", None), "lattice centres per input of network 2"),
        "width1": (float, _POS, "Gaussian width of network 1"),
        "width2": (float, _POS, "Gaussian width of network 2"),
        "width_units": (str, ("'lattice' or 'raw'", lambda v: v in ("lattice", "raw")),
                        "lattice: width in units of the centre spacing; raw: in the input's own units (as printed)"),
        "ranges1": (list, ("one [lo, hi] pair per input", None), "lattice ranges of network 1's inputs"),
        "ranges2": (list, ("one [lo, hi] pair per input", None), "lattice ranges of network 2's inputs"),
        "max_weight_mb": (float, _POS, f"memory guard: the largest memory, MB, the weights may need in a run "
                          f"({WEIGHT_BYTES} B per weight: state, tolerances, the driver's copies, the NumPy "
                          f"backend's stage vectors)"),
    },
    "filter": {
        "tau_f": (float, _POS, "time constant of the q3'' derivative filter (s)"),
    },
    "reference": {
        "variant": (str, ("'paper' or 'smoothed'", lambda v: v in ("paper", "smoothed")),
                    "eq. 63 as printed, or with its jumps at t = 12, 30, 48, 66 s smoothed"),
        "q2d_shape": (str, ("'paper' or 'periodic'", lambda v: v in ("paper", "periodic")),
                      "q2d as printed (two 36 s patterns, zero from 66 s), or periodic: 0.255 (1 - cos(0.2 (t - 6))) rad"),
        "q2d_scale": (float, ("finite", lambda v: True), "scale factor on q2d (similar trajectory)"),
        "q1d_phase": (float, ("finite", lambda v: True), "phase shift (rad) of the cosine of q1d"),
        "smooth_width": (float, _POS, "smoothing time of the 'smoothed' variant (s)"),
    },
    "initial": {
        "q": (list, ("3 numbers", None), "q(0) = [q1 (m), q2 (rad), q3 (rad)]"),
        "dq": (list, ("3 numbers", None), "q'(0) (m/s, rad/s, rad/s)"),
    },
    "simulation": {
        "t_final": (float, _POS, "end time (s)"),
        "rtol": (float, _POS, "relative tolerance of the step-size control (plant states)"),
        "atol": (float, _POS, "absolute tolerance of the step-size control on the plant states"),
        "atol_dq": (float, _POS, "absolute tolerance on the velocities q1', q2' (m/s, rad/s); 1e-8 where the learned "
                               "weights are the result (docs/integration.md#tolerances-and-the-learned-weights)"),
        "atol_w": (float, _POS, "absolute tolerance on the network weights (their error is controlled in absolute terms)"),
        "h_max": (float, _POS, "largest step (s)"),
        "h0": (float, _POS, "first step (s)"),
        "log_dt": (float, _POS, "sample interval of the logged time series (s)"),
        "weight_log_dt": (float, _POS, "sample interval of the logged weight history (s)"),
        "max_abs_q1": (float, _POS, "divergence bound on |q1| (m)"),
        "max_abs_q2": (float, _POS, "divergence bound on |q2| (rad)"),
        "max_abs_dq3": (float, _POS, "divergence bound on |q3'| (rad/s)"),
        "max_abs_w": (float, _POS, "divergence bound on any network weight, checked every weight_log_dt (default runs stay near 1e-5)"),
        "max_steps_per_s": (int, _NONNEG, "step budget in accepted steps per simulated second (0: none): by time t "
                            "a run may take ceil(max_steps_per_s t) + 1000 steps, else it stops with status "
                            "step_budget (exit 7)"),
        "max_log_mb_per_s": (float, _POS, "bound on the rate a run writes, MB per simulated second: 8 B x "
                             f"{1 + N_XP + len(AUX)} logged columns / log_dt + 8 B x (the weights + 1) / "
                             "weight_log_dt (the default logging writes about 0.2)"),
    },
}


def _load_toml(path: Path, what: str = "configuration file") -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{what} '{path}': not found") from None
    except IsADirectoryError:
        raise ConfigError(f"{what} '{path}': cannot be read (is a directory)") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{what} '{path}': not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{what} '{path}': not valid TOML (not UTF-8 text)") from None
    except OSError as exc:
        raise ConfigError(f"{what} '{path}': cannot be read ({exc.strerror or exc.__class__.__name__})") from None


def _merge(base: dict, over: dict, where: str = "") -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v, f"{where}{k}.")
        else:
            out[k] = v
    return out


def _check_number(name: str, v: Any, typ) -> float | int:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{name}: not a number ({v!r})")
    if not math.isfinite(float(v)):
        raise ConfigError(f"{name}: not finite ({v!r})")
    if typ is int:
        if float(v) != int(v):
            raise ConfigError(f"{name}: not an integer ({v!r})")
        return int(v)
    return float(v)


def _check_centres(name: str, v: Any, n: int) -> list[int]:
    """Centres per input: one integer >= 2 for all n inputs, or a list of n."""
    vals = v if isinstance(v, list) else [v] * n
    if isinstance(v, list) and len(v) != n:
        raise ConfigError(f"{name}: {len(v)} centre counts for {n} inputs (give one number for all, or one per input)")
    out = []
    for j, c in enumerate(vals):
        where = f"{name}[{j}]" if isinstance(v, list) else name
        c = _check_number(where, c, int)
        if c < 2:
            raise ConfigError(f"{where}: a lattice needs at least 2 centres per input, got {c}")
        out.append(c)
    return out


def _check_pairs(name: str, v: Any, n: int, per: str = "") -> list[list[float]]:
    if not isinstance(v, list) or len(v) != n:
        got = f" (got {len(v)} for {n} inputs)" if isinstance(v, list) and per else ""
        raise ConfigError(f"{name}: must be a list of {n} [lo, hi] pairs{', one per ' + per if per else ''}{got}")
    out = []
    for j, pair in enumerate(v):
        if not isinstance(pair, list) or len(pair) != 2:
            raise ConfigError(f"{name}[{j}]: must be a [lo, hi] pair")
        lo, hi = (_check_number(f"{name}[{j}]", x, float) for x in pair)
        if not lo < hi:
            raise ConfigError(f"{name}[{j}]: empty range (lo {lo} >= hi {hi})")
        out.append([lo, hi])
    return out


def validate(raw: dict) -> dict:
    """Check every section and field; return a normalized configuration dict.

    Raises ConfigError with the dotted field name and the reason.
    """
    cfg: dict[str, Any] = {}
    for sec in raw:
        if sec not in SCHEMA and sec not in ("plant", "name"):
            raise ConfigError(f"{sec}: unknown section (known: plant, {', '.join(SCHEMA)})")
    cfg["name"] = str(raw.get("name", "custom"))
    if not isinstance(raw.get("plant", {}), dict):
        raise ConfigError("plant: must be a table")
    plant = dict(raw.get("plant", {}))
    d_variant = plant.pop("d_variant", "christoffel")
    if d_variant not in D_VARIANTS:
        raise ConfigError(f"plant.d_variant: must be one of {D_VARIANTS}, got {d_variant!r}")
    cfg["plant"] = validate_parameters(plant, where="plant.") | {"d_variant": d_variant}
    for sec, fields in SCHEMA.items():
        given = raw.get(sec, {})
        if not isinstance(given, dict):
            raise ConfigError(f"{sec}: must be a table")
        if sec == "network" and "q3_input" in given:
            raise ConfigError("network.q3_input: replaced by network.inputs2, which names the azimuth input itself: "
                              "'cos_psi' for the phase cos(2 m22_k q3) (q3_input = 'phase'), 'q3' for the raw "
                              "azimuth (q3_input = 'raw'); docs/configuration.md")
        if sec == "simulation" and "max_steps" in given:
            raise ConfigError("simulation.max_steps: replaced by simulation.max_steps_per_s (accepted steps per "
                              "simulated second, 0 for no budget; docs/configuration.md)")
        for k in given:
            if k not in fields:
                raise ConfigError(f"{sec}.{k}: unknown field (known: {', '.join(fields)})")
        out = {}
        for k, (typ, (why, ok), _desc) in fields.items():
            name = f"{sec}.{k}"
            if k not in given:
                raise ConfigError(f"{name}: missing")
            v = given[k]
            if typ in (float, int):
                v = _check_number(name, v, typ)
            elif typ is str:
                if not isinstance(v, str):
                    raise ConfigError(f"{name}: must be a string ({why})")
            elif typ is bool:
                if not isinstance(v, bool):
                    raise ConfigError(f"{name}: must be true or false")
            elif k in ("inputs1", "inputs2"):
                try:
                    v = list(check_inputs(name, v, int(k[-1])))
                except ValueError as exc:
                    raise ConfigError(str(exc)) from None
            elif k in ("centres1", "centres2"):
                v = _check_centres(name, v, len(out[f"inputs{k[-1]}"]))
            elif k in ("ranges1", "ranges2"):
                v = _check_pairs(name, v, len(out[f"inputs{k[-1]}"]), "input")
            elif k in ("q", "dq"):
                if not isinstance(v, list) or len(v) != 3:
                    raise ConfigError(f"{name}: must be a list of 3 numbers")
                v = [_check_number(f"{name}[{j}]", x, float) for j, x in enumerate(v)]
            if ok is not None and not ok(v):
                raise ConfigError(f"{name}: must be {why}, got {v!r}")
            out[k] = v
        cfg[sec] = out
    _check_relations(cfg)
    return cfg


def _check_relations(cfg: dict) -> None:
    c = cfg["controller"]
    for i in (1, 2):
        if not c[f"r{i}1"] < c[f"r{i}2"]:
            raise ConfigError(f"controller.r{i}1: must be below controller.r{i}2 "
                              f"(got {c[f'r{i}1']} >= {c[f'r{i}2']}; the printed '>' is a typo, docs/deviations.md)")
        if c["remark3_strict"] and not c[f"k{i}"] > 0.5:
            raise ConfigError(f"controller.k{i}: Remark 3 needs k{i} > 1/2 (got {c[f'k{i}']}); "
                              "set controller.remark3_strict=false to study lower gains")
    spec = NetworkSpec.from_dict(cfg["network"])
    nw = sum(spec.nodes)
    need_mb = nw * WEIGHT_BYTES / 1e6
    if need_mb > cfg["network"]["max_weight_mb"]:
        raise ConfigError(f"network: the lattices have {spec.nodes[0]:,} + {spec.nodes[1]:,} = {nw:,} weights, which "
                          f"need about {need_mb:,.0f} MB in a run ({WEIGHT_BYTES} B per weight), above "
                          f"network.max_weight_mb = {cfg['network']['max_weight_mb']:g}; use fewer centres or inputs, "
                          f"or raise the guard")
    s = cfg["simulation"]
    if s["h0"] > s["h_max"]:
        raise ConfigError(f"simulation.h0: must not exceed simulation.h_max ({s['h0']} > {s['h_max']})")
    rows, weights = log_rates(s["log_dt"], s["weight_log_dt"], nw)
    if rows + weights > s["max_log_mb_per_s"] * 1e6:
        field = "simulation.log_dt" if rows >= weights else "simulation.weight_log_dt"
        raise ConfigError(f"{field}: the run would write {(rows + weights) / 1e6:.3g} MB per simulated second "
                          f"({rows / 1e6:.3g} for the samples every log_dt = {s['log_dt']:g} s, {weights / 1e6:.3g} "
                          f"for the weights every weight_log_dt = {s['weight_log_dt']:g} s), above "
                          f"simulation.max_log_mb_per_s = {s['max_log_mb_per_s']:g}")


LOGGED_COLUMNS = 1 + N_XP + len(AUX)   # t, the plant state and the logged signals of results.h5


def log_rates(log_dt: float, weight_log_dt: float, n_weights: int) -> tuple[float, float]:
    """Bytes per simulated second a run writes: ``(samples, weight history)`` (8 B per number:
    LOGGED_COLUMNS per sample every ``log_dt`` s, the ``n_weights`` weights and their time
    every ``weight_log_dt`` s)."""
    return 8.0 * LOGGED_COLUMNS / log_dt, 8.0 * (n_weights + 1) / weight_log_dt


def upgrade_stored(raw: dict) -> dict:
    """A configuration stored by an earlier heli-sym (in a results or knowledge file), brought to
    this schema: ``simulation.max_steps`` (a fixed budget) becomes no budget, ``network.q3_input``
    becomes the azimuth input of ``network.inputs2``, fields added since take their defaults. Only for reading stored files; a configuration given by a user that sets
    ``simulation.max_steps`` is refused."""
    out = copy.deepcopy(raw)
    net = out.get("network")
    if isinstance(net, dict) and "q3_input" in net:
        # before the networks were a specification: today's inputs, q3 as the phase or raw
        mode = net.pop("q3_input")
        if "inputs2" not in net:
            base_in = _load_toml(CONFIG_DIR / "default.toml")["network"]["inputs2"]
            net["inputs2"] = [("q3" if mode == "raw" else "cos_psi") if v == "cos_psi" else v for v in base_in]
    sim = out.get("simulation")
    if isinstance(sim, dict) and "max_steps" in sim:
        sim.pop("max_steps")
        sim.setdefault("max_steps_per_s", 0)
    base = _load_toml(CONFIG_DIR / "default.toml")
    for sec, fields in SCHEMA.items():
        if isinstance(out.get(sec), dict):
            for k in fields:
                if k not in out[sec] and k in base.get(sec, {}):
                    out[sec][k] = base[sec][k]
    return out


def parse_set(items: list[str]) -> dict:
    """Turn ``["section.field=value", ...]`` into a nested override dict (values as TOML)."""
    over: dict[str, Any] = {}
    for item in items or []:
        if "=" not in item:
            raise ConfigError(f"--set {item}: expected section.field=value")
        key, val = item.split("=", 1)
        key = key.strip()
        parts = key.split(".")
        if len(parts) != 2 or not all(parts):
            raise ConfigError(f"--set {key}: expected section.field (for example plant.m11)")
        try:
            value = tomllib.loads(f"v = {val}")["v"]
        except tomllib.TOMLDecodeError:
            value = val  # a bare word: let validation say whether a string fits
        over.setdefault(parts[0], {})[parts[1]] = value
    return over


def _dotted(over: dict) -> dict:
    """``{"controller.k1": 2.0}`` (dotted keys) or nested tables, as a nested dict."""
    out: dict[str, Any] = {}
    for key, val in over.items():
        if isinstance(key, str) and "." in key:
            sec, _, field = key.partition(".")
            if not sec or not field or "." in field:
                raise ConfigError(f"{key}: expected section.field (for example controller.k1)")
            out.setdefault(sec, {})[field] = val
        elif isinstance(val, dict):
            out[key] = _merge(out.get(key, {}), val)
        else:
            out[key] = val
    return out


def _raw_of(name_or_path: str | Path) -> dict:
    """The unvalidated configuration: a named one, or a file merged over 'default'."""
    base = _load_toml(CONFIG_DIR / "default.toml")
    name = str(name_or_path or "default")
    if name in NAMED:
        return _merge(base, _load_toml(CONFIG_DIR / f"{name}.toml")) if name != "default" else base
    given = _load_toml(Path(name))
    raw = _merge(base, given)
    raw["name"] = given.get("name", Path(name).stem)  # the file's own name, not default's
    return raw


def load_config(name_or_path: str | Path = "default", overrides: dict | list[str] | None = None, *,
                sets: list[str] | None = None) -> "Config":
    """Load, override and validate a configuration.

    Parameters
    ----------
    name_or_path : str or Path
        ``"default"``, ``"printed"``, or a TOML file, merged over ``default`` so that it needs
        only the fields it changes.
    overrides : dict or list of str, optional
        Field values applied after the file: ``{"controller.k1": 2.0}`` (dotted keys), nested
        tables ``{"controller": {"k1": 2.0}}``, or strings ``["controller.k1=2.0"]`` as on the
        command line (values in TOML syntax).
    sets : list of str, optional
        More ``section.field=value`` strings, applied last (the CLI's ``--set``).

    Returns
    -------
    Config
        The validated, immutable configuration; units as in docs/configuration.md.

    Raises
    ------
    ConfigError
        A missing file, bad TOML, an unknown field or a value out of range (exit status 2);
        the message names the field.

    Examples
    --------
    >>> from heli_sym import load_config
    >>> cfg = load_config("default", {"controller.k1": 2.0})
    >>> cfg.controller.k1, cfg.simulation.t_final
    (2.0, 78.0)
    """
    raw = _raw_of(name_or_path)
    if isinstance(overrides, (list, tuple)):
        raw = _merge(raw, parse_set(list(overrides)))
    elif overrides:
        raw = _merge(raw, _dotted(overrides))
    return Config.from_dict(_merge(raw, parse_set(sets or [])))


# --- the typed, immutable configuration ---------------------------------------------------------
_PY_TYPE = {float: float, int: int, str: str, bool: bool, list: tuple}


def _freeze(v):
    return tuple(_freeze(x) for x in v) if isinstance(v, list) else v


def _thaw(v):
    return [_thaw(x) for x in v] if isinstance(v, tuple) else v


def _section_class(sec: str, fields: dict) -> type:
    cls = dataclasses.make_dataclass(
        sec.capitalize() + "Section", [(k, _PY_TYPE[spec[0]]) for k, spec in fields.items()], frozen=True,
        namespace={"__doc__": f"The validated ``[{sec}]`` table; fields and units in docs/configuration.md."})
    cls.__module__ = __name__
    return cls


SECTIONS = {sec: _section_class(sec, fields) for sec, fields in SCHEMA.items()}
PlantSection = _section_class("plant", {k: (float, None, "") for k in PARAMETERS} | {"d_variant": (str, None, "")})
globals().update({cls.__name__: cls for cls in SECTIONS.values()})

MODEL_ERROR_SIGNS = {"m11": 1, "m22_0": 1, "m23": 1, "m33": 1, "g1": 1, "g3": 1, "h1": 1, "h3": 1,
                     "c11": -1, "c22": -1, "c31_1": -1, "c31_0": -1}


def lattice(ranges, centres, width: float, units: str) -> np.ndarray:
    """Per-dimension ``[lo, spacing, Gaussian length]`` for ``centres[j]`` centres evenly over
    range j (the first at lo, the last at hi).

    ``units='lattice'``: the Gaussian ``exp(-((z - c) / (width * spacing))^2)``, i.e. width
    measured in centre spacings on normalized inputs. ``units='raw'``: ``exp(-((z - c) / width)^2)``
    as printed (eq. 8 with the paper's width 1 in each input's own units). Units of the inputs.
    """
    out = []
    for (lo, hi), c in zip(ranges, centres, strict=True):
        sp_ = (hi - lo) / (c - 1)
        out.append([lo, sp_, width * sp_ if units == "lattice" else width])
    return np.array(out, dtype=float).reshape(-1, 3)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True)
class Config:
    """A validated configuration: typed, immutable sections and what is derived from them.

    Built by :func:`load_config` (or :meth:`from_dict`); never edited in place: use
    :meth:`replace`. Sections: ``plant`` (parameters by name and ``d_variant``), ``controller``,
    ``network``, ``filter``, ``reference``, ``initial``, ``simulation``; lists are tuples.

    Examples
    --------
    >>> from heli_sym import load_config
    >>> cfg = load_config()
    >>> cfg.plant.m11, cfg.network.ranges1[2]
    (7.5, (-165.0, -85.0))
    >>> cfg.replace({"controller.k1": 2.0}).controller.k1
    2.0
    >>> len(cfg.hash)
    64
    """

    name: str
    plant: Any
    controller: Any
    network: Any
    filter: Any
    reference: Any
    initial: Any
    simulation: Any

    @classmethod
    def from_dict(cls, raw: dict) -> "Config":
        """Validate a nested dict (as :meth:`to_dict` returns, or a TOML document's tables)."""
        d = validate(raw)
        secs = {sec: SECTIONS[sec](**{k: _freeze(v) for k, v in d[sec].items()}) for sec in SCHEMA}
        return cls(name=d["name"], plant=PlantSection(**d["plant"]), **secs)

    def to_dict(self) -> dict:
        """The configuration as a plain nested dict (JSON- and TOML-ready; lists, not tuples)."""
        out: dict[str, Any] = {"name": self.name}
        for sec in ("plant", *SCHEMA):
            out[sec] = {f.name: _thaw(getattr(getattr(self, sec), f.name))
                        for f in dataclasses.fields(getattr(self, sec))}
        return out

    @cached_property
    def hash(self) -> str:
        """SHA-256 (hex) of the canonical configuration, without its display name."""
        return config_hash(self.to_dict())

    def replace(self, changes: dict | list[str]) -> "Config":
        """A new validated Config with ``changes`` applied (the forms of ``load_config``'s
        ``overrides``: ``{"controller.k1": 2.0}``, nested tables or ``"a.b=v"`` strings)."""
        over = parse_set(list(changes)) if isinstance(changes, (list, tuple)) else _dotted(changes)
        return Config.from_dict(_merge(self.to_dict(), over))

    def to_toml(self) -> str:
        """The configuration as TOML (``heli-sym config show``)."""
        return to_toml(self.to_dict())

    # --- derived quantities, computed once ------------------------------------------------------
    @property
    def params(self) -> dict[str, float]:
        """The true plant's parameters by name (units in heli_sym.model.plant.PARAMETERS)."""
        return {k: getattr(self.plant, k) for k in PARAMETERS}

    @cached_property
    def plant_vector(self) -> np.ndarray:
        """Plant parameters in the order of ``PARAMETERS``."""
        return _readonly(np.array([getattr(self.plant, k) for k in PARAMETERS], dtype=float))

    @cached_property
    def networks(self) -> NetworkSpec:
        """The networks' specification (inputs and centres): what sizes the closed loop, the
        generated C and the weight vectors."""
        return NetworkSpec.from_dict(dataclasses.asdict(self.network))

    @cached_property
    def lattices(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lat1, lat2)``: per input of each network ``[lo, centre spacing, Gaussian length]``
        in the input's units (see :func:`lattice`)."""
        n = self.network
        return tuple(_readonly(lattice(r, c, w, n.width_units))
                     for r, c, w in ((n.ranges1, n.centres1, n.width1), (n.ranges2, n.centres2, n.width2)))

    @cached_property
    def packed(self) -> dict[str, np.ndarray]:
        """The numeric inputs of the generated functions: ``pp`` (true plant, order PARAMETERS),
        ``pc`` (controller scalars, order ``control.vectors.CTRL``), ``lat1``, ``lat2`` and ``pm``
        (the model-based controller's nominal plant). Read-only arrays."""
        c, ref = self.controller, self.reference
        pp = self.plant_vector.copy()
        pm = pp.copy()
        # The model-based controller's nominal model: inertias and the gravity/friction terms
        # off by +model_error, the input gains by -model_error (a uniform scaling of all
        # constants would leave f_i unchanged: f_i is homogeneous of degree 0 in them).
        for k, sgn in MODEL_ERROR_SIGNS.items():
            pm[list(PARAMETERS).index(k)] *= 1 + sgn * c.model_error
        vals = {k: getattr(c, k) for k in CTRL if hasattr(c, k)}
        vals |= {
            "wsign": 1.0 if c.weight_law == "stable" else -1.0,
            "adapt": 1.0 if c.kind == "adaptive" else 0.0,
            "model_based": 1.0 if c.kind == "model-based" else 0.0,
            "tau_f": self.filter.tau_f, "q2d_scale": ref.q2d_scale, "q1d_phase": ref.q1d_phase,
            "smooth": 1.0 if ref.variant == "smoothed" else 0.0, "smooth_width": ref.smooth_width,
            "q2d_periodic": 1.0 if ref.q2d_shape == "periodic" else 0.0,
            "phase_freq": 2 * PARAMETERS["m22_k"][0],  # nominal rotor geometry, known to the designer
            "d_printed": 1.0 if self.plant.d_variant == "printed" else 0.0,
        }
        lat1, lat2 = self.lattices
        return {"pp": _readonly(pp), "pc": _readonly(np.array([float(vals[k]) for k in CTRL])),
                "lat1": lat1, "lat2": lat2, "pm": _readonly(pm)}

    @cached_property
    def initial_state(self) -> np.ndarray:
        """Plant state at t = 0: q (m, rad, rad), q' (m/s, rad/s, rad/s), and the filter state at
        q3'(0) (rad/s), so that the filtered q3''(0) is 0."""
        q, dq = self.initial.q, self.initial.dq
        return _readonly(np.array([*q, *dq, dq[2]], dtype=float))

    @cached_property
    def tolerances(self) -> np.ndarray:
        """Absolute tolerance per state of ``x = [xp, W1, W2]``: atol on q, q3' and the filter,
        atol_dq on q1', q2' (the yaw rate carries a 1030 rad/s azimuth ripple whose integral on
        q2 is below 1e-7 rad), atol_w on the weights."""
        sim = self.simulation
        a = np.full(self.networks.n_state, sim.atol_w)
        a[:N_XP] = sim.atol
        a[3:5] = sim.atol_dq
        return _readonly(a)

    def breakpoints(self, t_final: float | None = None) -> list[float]:
        """Times (s) before ``t_final`` the integrator must land on: the reference's non-smooth
        points (none for the smoothed reference)."""
        tf = self.simulation.t_final if t_final is None else t_final
        return [] if self.reference.variant == "smoothed" else [b for b in BREAKS if b < tf]


def canonical_json(cfg: dict) -> str:
    """Stable JSON text of a configuration (sorted keys), the input of its hash."""
    return json.dumps(cfg, sort_keys=True, separators=(",", ":"))


def config_hash(cfg: dict) -> str:
    """SHA-256 of the canonical configuration, without its display name."""
    body = {k: v for k, v in cfg.items() if k != "name"}
    return hashlib.sha256(canonical_json(body).encode()).hexdigest()


def to_toml(cfg: dict) -> str:
    """Render a configuration as TOML (for ``config show``)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)

    lines = [f"name = {json.dumps(cfg['name'])}", ""]
    for sec in ("plant", *SCHEMA):
        lines.append(f"[{sec}]")
        lines += [f"{k} = {val(v)}" for k, v in cfg[sec].items()]
        lines.append("")
    return "\n".join(lines)


def schema_markdown() -> str:
    """The field table of docs/configuration.md, generated from SCHEMA and default.toml."""
    d = load_config("default").to_dict()
    lines = ["| field | default | constraint | meaning |", "|---|---|---|---|"]
    for sec, fields in SCHEMA.items():
        for k, (_typ, (why, _ok), desc) in fields.items():
            v = d[sec][k]
            shown = json.dumps(v) if not isinstance(v, float) else f"{v:g}"
            if isinstance(v, list) and len(shown) > 40:
                shown = "(see default.toml)"
            lines.append(f"| `{sec}.{k}` | `{shown}` | {why} | {desc} |")
    return "\n".join(lines) + "\n"


__all__ = ["Config", "load_config", "validate", "parse_set", "config_hash", "to_toml", "lattice"]
