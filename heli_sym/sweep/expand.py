"""Expansion of a sweep into assignments, one list of (target, value, relative deviation) per
run: the Cartesian product of a grid's axes, or the seeded draws of a Monte Carlo sweep."""

from __future__ import annotations

import itertools
import math

from ..errors import ConfigError
from .spec import Param, Sweep, in_file

MAX_RUNS = 1_000_000
Assignment = tuple  # (Target, value, relative deviation or None)


def _cast(nominal, v):
    """Keep an integer field an integer."""
    if isinstance(nominal, int) and not isinstance(nominal, bool):
        return int(round(v))
    return float(v)


def _linspace(lo: float, hi: float, num: int) -> list[float]:
    if num == 1:
        return [0.5 * (lo + hi)]
    return [lo + (hi - lo) * i / (num - 1) for i in range(num)]


def _grid_axis(p: Param) -> list[list[Assignment]]:
    if p.values is not None:
        return [[(p.targets[0], v, None)] for v in p.values]
    out = []
    for x in _linspace(p.lo, p.hi, p.num):
        if p.relative:
            out.append([(t, _cast(n, n * (1 + x)), x) for t, n in zip(p.targets, p.nominal)])
        else:
            out.append([(p.targets[0], _cast(p.nominal[0], x), None)])
    return out


def _draw(rng, p: Param) -> float:
    if p.distribution == "uniform":
        return float(rng.uniform(p.lo, p.hi))
    mean, std = 0.5 * (p.lo + p.hi), p.std if p.std is not None else (p.hi - p.lo) / 4
    for _ in range(10_000):   # truncated to [lo, hi] by rejection
        x = float(rng.normal(mean, std))
        if p.lo <= x <= p.hi:
            return x
    return min(max(x, p.lo), p.hi)


def _mc_sample(rng, p: Param) -> list[Assignment]:
    if p.values is not None:
        return [(p.targets[0], p.values[int(rng.integers(len(p.values)))], None)]
    out = []
    size = float(rng.uniform(0.0, 1.0)) if p.scaled else 1.0
    for t, n in zip(p.targets, p.nominal):
        x = size * _draw(rng, p)
        out.append((t, _cast(n, n * (1 + x)), x) if p.relative else (t, _cast(n, x), None))
    return out


def _grid(sweep: Sweep) -> list[list[Assignment]]:
    axes = [_grid_axis(p) for p in sweep.params]
    n = math.prod(len(a) for a in axes)
    if n > MAX_RUNS:
        raise ConfigError(in_file(sweep.path, f"the grid has {n} runs (more than {MAX_RUNS})"))
    return [sum(combo, []) for combo in itertools.product(*axes)]


def _monte_carlo(sweep: Sweep) -> list[list[Assignment]]:
    import numpy as np

    crossed = [_grid_axis(p) for p in sweep.params if p.cross]
    n = sweep.samples * math.prod(len(a) for a in crossed)
    if n > MAX_RUNS:
        raise ConfigError(in_file(sweep.path, f"samples x crossed values give {n} runs (more than {MAX_RUNS})"))
    out = []
    for s in range(sweep.samples):
        rng = np.random.default_rng([sweep.seed, s])
        drawn = sum((_mc_sample(rng, p) for p in sweep.params if not p.cross), [])
        for combo in itertools.product(*crossed):
            out.append(drawn + sum(combo, []))
    return out


def assignments(sweep: Sweep) -> list[list[Assignment]]:
    """The runs of a sweep as lists of (target, value, relative) in plan order.

    Grid: the Cartesian product of the axes, first parameter slowest. Monte Carlo: sample s
    draws every non-crossed parameter in file order from ``numpy.random.default_rng([seed, s])``
    (so adding samples keeps the earlier ones), then is combined with every point of the
    crossed parameters.
    """
    return _grid(sweep) if sweep.mode == "grid" else _monte_carlo(sweep)
