"""Robustness sweeps on dask.distributed (the format is in docs/sweep.md)."""

from .core import *  # noqa: F401,F403
from .core import _BACKEND, execute, load_sweep, main, plan, run_task  # noqa: F401
