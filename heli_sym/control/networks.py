"""The two networks as a specification: which signals each takes and how many lattice centres
per input (``[network]`` of the configuration, docs/configuration.md).

A :class:`NetworkSpec` is all that sizes the closed loop: the symbolic controller, the generated
C (its kernels and weight layout), the NumPy oracle, the knowledge and results files. It is
hashable, so everything built from it is cached per specification; numeric values (ranges,
widths, gains) are not part of it and never change the generated code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..model.signals import OUTPUT_SIGNALS, SIGNALS
from .vectors import N_XP


@dataclass(frozen=True)
class Network:
    """One network: its inputs (signal names, in lattice order; model.signals.SIGNALS) and the
    number of lattice centres on each input.

    Examples
    --------
    >>> from heli_sym import Network
    >>> net = Network(("q1", "dq1", "q1d"), (3, 3, 5))
    >>> net.nodes, net.nphi, net.offsets
    (45, 11, (0, 3, 6))
    >>> net.describe()
    '3 inputs, 3 x 3 x 5 = 45 nodes'
    """

    inputs: tuple[str, ...]
    centres: tuple[int, ...]

    def __post_init__(self):
        if len(self.inputs) != len(self.centres):
            raise ValueError(f"{len(self.inputs)} inputs but {len(self.centres)} centre counts")

    @property
    def m(self) -> int:
        """Number of inputs (lattice dimensions)."""
        return len(self.inputs)

    @property
    def nodes(self) -> int:
        """Number of Gaussian nodes = weights (the product of the centre counts)."""
        return math.prod(self.centres)

    @property
    def nphi(self) -> int:
        """Number of one-dimensional Gaussians (the sum of the centre counts): the length of
        the per-input Gaussian vector ``phi`` the kernels pass around."""
        return sum(self.centres)

    @property
    def offsets(self) -> tuple[int, ...]:
        """Where input j's Gaussians start in ``phi``."""
        out, k = [], 0
        for c in self.centres:
            out.append(k)
            k += c
        return tuple(out)

    def describe(self) -> str:
        """``'7 inputs, 3^7 = 2,187 nodes'`` or ``'2 inputs, 5 x 3 = 15 nodes'``."""
        c = self.centres
        lat = f"{c[0]}^{len(c)}" if len(set(c)) == 1 else " x ".join(map(str, c))
        return f"{self.m} inputs, {lat} = {self.nodes:,} nodes"


@dataclass(frozen=True)
class NetworkSpec:
    """The two networks of the controller (network 1: altitude channel, network 2: yaw): a
    configuration's ``[network]`` inputs and centres (``Config.networks``). It sizes the closed
    loop's state and everything generated for it; equal specifications share one library.

    Examples
    --------
    >>> from heli_sym import load_config
    >>> spec = load_config("sincos").networks
    >>> spec.nodes, spec.n_state
    ((2187, 59049), 61243)
    >>> spec[1].inputs[6:8]
    ('cos_psi', 'sin_psi')
    >>> spec.difference(load_config().networks)
    'network.inputs2'
    """

    net1: Network
    net2: Network

    @property
    def nets(self) -> tuple[Network, Network]:
        return (self.net1, self.net2)

    def __getitem__(self, n: int) -> Network:
        return self.nets[n]

    @property
    def dims(self) -> tuple[int, int]:
        """Inputs per network."""
        return (self.net1.m, self.net2.m)

    @property
    def nodes(self) -> tuple[int, int]:
        """Weights per network."""
        return (self.net1.nodes, self.net2.nodes)

    @property
    def n_state(self) -> int:
        """Length of the closed-loop state ``x = [xp (N_XP), W1, W2]``."""
        return N_XP + sum(self.nodes)

    def weights(self, n: int) -> slice:
        """Where network n's weights sit in the state x."""
        start = N_XP + sum(self.nodes[:n])
        return slice(start, start + self.nodes[n])

    def to_dict(self) -> dict:
        """``{"inputs1": [...], "centres1": [...], "inputs2": ..., "centres2": ...}`` (as stored in
        knowledge and results files; centres always one per input)."""
        out = {}
        for n, net in enumerate(self.nets, start=1):
            out[f"inputs{n}"] = list(net.inputs)
            out[f"centres{n}"] = list(net.centres)
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "NetworkSpec":
        """The inverse of :meth:`to_dict` (centres as one integer or one per input)."""
        nets = []
        for n in (1, 2):
            inputs = tuple(d[f"inputs{n}"])
            c = d[f"centres{n}"]
            nets.append(Network(inputs, tuple(int(v) for v in c) if isinstance(c, (list, tuple))
                                else (int(c),) * len(inputs)))
        return cls(*nets)

    def difference(self, other: "NetworkSpec") -> str | None:
        """The first field in which ``other`` differs, as ``'network.inputs2'``, or None."""
        a, b = self.to_dict(), other.to_dict()
        for k in a:
            if a[k] != b[k]:
                return f"network.{k}"
        return None

    def tag(self) -> str:
        """A short stable identifier for file names and C symbols (12 hex digits)."""
        import hashlib
        import json

        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:12]


def check_inputs(field: str, inputs, network: int) -> tuple[str, ...]:
    """The validated input list of a network (``ValueError`` with a message naming the field:
    not a list of names, an unknown signal, a signal listed twice, an algebraic loop)."""
    if not isinstance(inputs, (list, tuple)) or not inputs or not all(isinstance(v, str) for v in inputs):
        raise ValueError(f"{field}: must be a non-empty list of signal names (known: {', '.join(SIGNALS)})")
    for v in inputs:
        if v not in SIGNALS:
            raise ValueError(f"{field}: unknown signal {v!r} (known: {', '.join(SIGNALS)}; "
                             f"heli-sym config signals lists them)")
    seen = set()
    for v in inputs:
        if v in seen:
            raise ValueError(f"{field}: signal {v!r} listed twice")
        seen.add(v)
    if network == 1:
        loop = [v for v in inputs if v in OUTPUT_SIGNALS]
        if loop:
            raise ValueError(f"{field}: network 1 cannot take {loop[0]!r}: it depends on network 1's own output "
                             f"(an algebraic loop); network 2 may take it")
    return tuple(inputs)


__all__ = ["Network", "NetworkSpec", "check_inputs"]
