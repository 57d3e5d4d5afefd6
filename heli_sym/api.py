"""The public Python API's verbs: simulate, learn and analyze.

The nouns live where they are made: :class:`~heli_sym.config.Config` in :mod:`heli_sym.config`,
:class:`~heli_sym.model.plant.Plant`, :func:`~heli_sym.model.derivations.derive` and
:func:`~heli_sym.model.analysis.linearize` in :mod:`heli_sym.model`,
:class:`~heli_sym.sim.results.Result` in :mod:`heli_sym.sim`, :class:`~heli_sym.knowledge.Knowledge`
in :mod:`heli_sym.knowledge`. The command line does its work through these functions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .config import Config, load_config
from .errors import ConfigError
from .model.plant import Plant


def _config(config) -> Config:
    if isinstance(config, Config):
        return config
    if isinstance(config, (str, Path)):
        return load_config(config)
    raise ConfigError(f"config: expected a heli_sym.Config or a configuration name or file, got {type(config).__name__}")


def simulate(config, t_final: float | None = None, backend: str = "c", knowledge=None, progress: bool = False,
             out: Path | str | None = None, rate: float | None = None):
    """Integrate the closed loop of a configuration.

    Parameters
    ----------
    config : Config or str
        The configuration (or a name or TOML file for :func:`load_config`). Its
        ``controller.kind`` chooses the controller.
    t_final : float, optional
        End time (s); default ``config.simulation.t_final``.
    backend : {"c", "numpy"}
        ``"c"``: the generated closed loop, compiled once and cached; ``"numpy"``: the independent
        plain implementation (no compiler needed, about 200x slower).
    knowledge : Knowledge, optional
        Stored weights ``W_bar`` for ``controller.kind = "learned"`` (required there, refused
        otherwise); checked against the configuration's networks and lattice (a DataError naming
        the field, e.g. ``network.inputs2``, if they differ), and
        a :class:`~heli_sym.knowledge.KnowledgeWarning` names the gains, plant constants and
        reference fields it was learned with that differ. Its path and ``sha256`` are recorded
        in the result (``summary["knowledge"]``).
    progress : bool
        A progress bar on a terminal.
    out : path, optional
        Stream the run to ``out/results.h5`` and ``out/summary.json`` as it goes, in memory
        independent of its length (docs/results.md), instead of keeping it in memory.
    rate : float, optional
        Sample rate (Hz) of a sampled-data run: the exported controller (docs/embedded.md) sampled
        at ``rate``, its inputs held on the plant between samples (``backend`` is then not
        used). Default: the continuous-time closed loop. A rate ten times below the estimated
        minimum is refused (ConfigError naming it).

    Returns
    -------
    Result or StreamedRun
        Without ``out``: the run in memory, a :class:`Result`. With ``out``: a
        :class:`~heli_sym.sim.results.StreamedRun` (``status``, ``t_reached``, ``summary``;
        ``load()`` reads the whole :class:`Result` back). ``status`` is ``"ok"``, ``"diverged"``,
        ``"step_underflow"`` or ``"step_budget"`` (such a run is returned, not raised).

    Examples
    --------
    >>> import heli_sym
    >>> res = heli_sym.simulate(heli_sym.load_config(), t_final=0.05, backend="numpy")
    >>> res.status, float(res.t[-1])
    ('ok', 0.05)
    >>> round(float(res.signals["q"][0, 0]), 2)
    -0.15
    """
    from .knowledge import check_fits, warn_mismatch
    from .sim.results import FileSink
    from .sim.run import make_backend, run

    cfg = _config(config)
    if t_final is not None and not (np.isfinite(t_final) and t_final > 0):
        raise ConfigError(f"t_final: must be a positive number of seconds, got {t_final!r}")
    if cfg.controller.kind == "learned":
        if knowledge is None:
            raise ConfigError("knowledge: required by controller.kind = 'learned' (a Knowledge from heli_sym.learn)")
        check_fits(knowledge, cfg)
        warn_mismatch(knowledge, cfg)
    elif knowledge is not None:
        raise ConfigError("knowledge: only used with controller.kind = 'learned'")
    sink = FileSink(out) if out is not None else None
    if rate is not None:
        from .embedded.controller import check_rate
        from .embedded.sampled import run_sampled

        check_rate(cfg, rate)
        return run_sampled(cfg, rate, t_final=t_final, knowledge=knowledge, progress=progress, sink=sink)
    return run(cfg, make_backend(backend, cfg.networks), t_final=t_final, knowledge=knowledge, progress=progress, sink=sink)


def learn(config, window: tuple[float, float] | list | None = None, backend: str = "c", progress: bool = False):
    """Run the adaptive loop and store the time mean of its weights (eq. 56).

    Parameters
    ----------
    config : Config or str
        An adaptive configuration; ``simulation.t_final`` is the length of the learning run (s).
    window : (tb, tc), optional
        The averaging window (s) for both networks; default the last whole period of each
        network's reference (62.8 s for W1, 36 s for W2).
    backend : {"c", "numpy"}
        As for :func:`simulate`.
    progress : bool
        A progress bar on a terminal.

    Returns
    -------
    Knowledge
        ``W1``, ``W2``, the configuration and the windows; ``.save(path)`` writes the file.

    Raises
    ------
    DivergedError
        The learning run diverged (exit status 3).
    StepError
        The learning run's step budget ran out or its step size underflowed (exit status 7).

    Examples
    --------
    >>> import heli_sym
    >>> cfg = heli_sym.load_config(overrides={"simulation.t_final": 0.2})
    >>> k = heli_sym.learn(cfg, window=(0.1, 0.2), backend="numpy")
    >>> k.W1.shape == (cfg.networks.nodes[0],), k.windows
    (True, [(0.1, 0.2), (0.1, 0.2)])
    """
    from .knowledge import default_windows, learn as learn_run

    cfg = _config(config)
    if window is None:
        windows = default_windows(cfg.simulation.t_final)
    else:
        tb, tc = (float(v) for v in window)
        if not 0 <= tb < tc <= cfg.simulation.t_final:
            raise ConfigError(f"window ({tb:g}, {tc:g}): need 0 <= tb < tc <= t_final ({cfg.simulation.t_final:g})")
        windows = [(tb, tc), (tb, tc)]
    kn, _res = learn_run(cfg, windows, backend, progress=progress)
    return kn


class Analysis:
    """The derivations, checks and linearization of one plant, as ``heli-sym analyze`` reports them.

    Built by :func:`analyze`. ``to_dict()`` is the JSON document of ``analyze --json``;
    ``write_report(dir)`` writes ``DIR/report.md`` with its two figures. ``details`` holds the
    raw results (the equilibrium, the eigenvalue, the linearization's poles and zeros).

    Parameters
    ----------
    plant : Plant
        The analysed plant.
    details : dict
        What :func:`heli_sym.model.analysis.analyze` returned for it.

    Examples
    --------
    >>> import tempfile
    >>> import heli_sym
    >>> ana = heli_sym.analyze(heli_sym.Plant({"m23": 0.11}))
    >>> sorted(ana.to_dict())[:3]
    ['d_variant', 'decomposition', 'equilibrium']
    >>> ana.write_report(tempfile.mkdtemp()).name
    'report.md'
    """

    def __init__(self, plant: Plant, details: dict):
        self.plant = plant
        self.details = details

    def to_dict(self) -> dict:
        """The ``analyze --json`` document (equilibrium, zero dynamics, linearization, properties)."""
        from .model.analysis import summary_json

        return summary_json(self.details)

    def write_report(self, out: Path | str) -> Path:
        """Write ``DIR/report.md``, ``DIR/pole_zero.png`` and ``DIR/zero_dynamics.png``; returns the report's path."""
        from .reports.analysis import write_report

        return write_report(self.details, Path(out))

    def write_json(self, path: Path | str) -> Path:
        """Write :meth:`to_dict` as JSON, atomically."""
        from .reports.analysis import write_json

        return write_json(self.details, Path(path))


def analyze(config_or_plant=None, dq3_start: float = -120.0) -> Analysis:
    """Derive and check the plant: Properties 1-2, the decomposition, the zero dynamics and its
    equilibrium, and the hover linearization with its poles, zeros and minimum-phase verdict.

    Parameters
    ----------
    config_or_plant : Config, Plant or str, optional
        A configuration (its plant section is used), a :class:`Plant`, or a configuration name;
        default the printed Vario plant.
    dq3_start : float
        Rotor speed (rad/s) where the equilibrium rootfinder starts.

    Returns
    -------
    Analysis

    Examples
    --------
    >>> import heli_sym
    >>> doc = heli_sym.analyze().to_dict()
    >>> round(doc["equilibrium"]["dq3"], 3), doc["linearization"]["minimum_phase"]
    (-124.711, True)
    """
    from .model.analysis import analyze as analyze_model

    if not np.isfinite(dq3_start):
        raise ConfigError(f"dq3_start: must be a finite rotor speed in rad/s, got {dq3_start!r}")
    if isinstance(config_or_plant, Plant):
        plant = config_or_plant
    else:
        plant = Plant.from_config(_config(config_or_plant if config_or_plant is not None else "default"))
    return Analysis(plant, analyze_model(plant.model, plant.pvec, dq3_start=dq3_start))
