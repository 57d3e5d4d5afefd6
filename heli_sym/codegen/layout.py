"""The weights' blocked layout in the driver, and the Kronecker split of each regressor.

``layout(spec, n)`` decides how the driver stores the weights of network n of a specification
(which inputs the factors A and B run over, the padded sizes); ``padded``, ``positions`` and
``node_order`` derive from it the sizes, the position of each matrix element and the canonical
node at each position (the driver's own indexing, driver.c, follows the same rule from the
strides in the generated header).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from ..control.closed_loop import closed_loop
from ..control.networks import NetworkSpec


def _extra_inputs(centres: tuple[int, ...], rdims: tuple[int, ...]) -> tuple[int, ...]:
    """A's inputs besides the time inputs: the rule that balances the factors. Inputs nearest
    the time inputs first, one at a time while A stays no larger than B (no <= ni): the two
    contractions of a step then cost about the same, and A's per-column factors stay few.
    (3^4 x 3^5 for the default W2, measured fastest of its splits, docs/integration.md.) A
    network without time inputs keeps A empty: its W is contracted over nothing."""
    if not rdims:
        return ()
    rest = [j for j in range(len(centres)) if j not in rdims]
    rest.sort(key=lambda j: (min(abs(j - r) for r in rdims), j))
    chosen: list[int] = []
    no = math.prod(centres[j] for j in rdims)
    ni = math.prod(centres[j] for j in rest)
    for j in rest:
        if no * centres[j] > ni // centres[j]:
            break
        chosen.append(j)
        no, ni = no * centres[j], ni // centres[j]
    return tuple(sorted(chosen))


@lru_cache(maxsize=None)
def layout(spec: NetworkSpec, n: int) -> dict:
    """How the driver stores the weights of network n (0, 1) of ``spec``, and the Kronecker split
    of its regressor S = A (x) B. A runs over ``adims``: the extra inputs ``xdims`` (slowest,
    ``_extra_inputs``) then the network's time inputs ``rdims`` (those that depend on the
    reference alone, ``ClosedLoop.time_dims``); B over the rest (``ndims``), each in input order,
    the first slowest. ``no``, ``ni``: the sizes of A and B; ``nx``, ``nr``: of A's extra and
    time parts (A's column x nr + r).

    W is held as an ni x no matrix (a column per node of A's inputs, ni rounded up to ``st``,
    a multiple of 8 rows) in blocks of 16 rows, the last of 8 if st is not a multiple of 16:
    block b holds rows 16 b .. 16 b + h_b - 1 of all no columns (h_b = min(16, st - 16 b)),
    h_b consecutive doubles a column, so element (i, c) is at ``(i // 16) 16 no + h c + i % 16``
    with h the height of its block (the driver's passes over W, a block at a time across the
    columns, then read it in order), in a 64-byte aligned buffer, the padding zero. Since
    the time inputs of every stage are known before the step, the driver contracts W over them
    for all stage times in one pass (docs/integration.md). The canonical node (first input
    slowest) with digits d_j sits at row sum_j d_j sb_j, column sum_j d_j sa_j (``sa``, ``sb``:
    the strides, zero for the inputs of the other factor).
    """
    net = spec[n]
    cen = net.centres
    rd = closed_loop(spec).time_dims(n)
    xd = _extra_inputs(cen, rd)
    ad = (*xd, *rd)
    nd = tuple(j for j in range(net.m) if j not in ad)
    sa, sb = [0] * net.m, [0] * net.m
    for dims, stride in ((ad, sa), (nd, sb)):
        k = 1
        for j in reversed(dims):
            stride[j] = k
            k *= cen[j]
    no, ni = math.prod(cen[j] for j in ad), math.prod(cen[j] for j in nd)
    return {"rdims": rd, "xdims": xd, "adims": ad, "ndims": nd, "no": no, "ni": ni,
            "nx": math.prod(cen[j] for j in xd), "nr": math.prod(cen[j] for j in rd),
            "st": -(-ni // 8) * 8, "sa": tuple(sa), "sb": tuple(sb)}


def padded(spec: NetworkSpec, n: int) -> tuple[int, int, int]:
    """(no, ni, stride) of network n's weights in the driver's layout (``layout``)."""
    lay = layout(spec, n)
    return lay["no"], lay["ni"], lay["st"]


def node_order(spec: NetworkSpec, n: int) -> np.ndarray:
    """The canonical node index (first input slowest, as ``kron``) of each position of the
    driver's blocked layout (``layout``), -1 in the padding: W_layout = W[node_order] where >= 0."""
    lay = layout(spec, n)
    cen = spec[n].centres
    digits = np.array(np.unravel_index(np.arange(spec[n].nodes), cen))   # (m, N)
    rows, cols = np.asarray(lay["sb"]) @ digits, np.asarray(lay["sa"]) @ digits
    out = np.full(lay["no"] * lay["st"], -1, dtype=np.int64)
    out[positions(spec, n)[rows, cols]] = np.arange(spec[n].nodes)
    return out


def positions(spec: NetworkSpec, n: int) -> np.ndarray:
    """The position in the driver's blocked layout (``layout``) of each element (row i, column
    c) of the padded st x no weight matrix, as an st x no array."""
    lay = layout(spec, n)
    i, c = np.arange(lay["st"])[:, None], np.arange(lay["no"])[None, :]
    height = np.minimum(16, lay["st"] - i // 16 * 16)
    return i // 16 * 16 * lay["no"] + height * c + i % 16
