"""The weights' blocked layout in the driver, and the Kronecker split of each regressor.

``layout(m)`` decides how the driver stores the weights of the network over m inputs (which
inputs the factors A and B run over, the padded sizes); ``padded``, ``positions`` and
``node_order`` derive from it the sizes, the position of each matrix element and the canonical
node at each position (the driver's own indexing, driver.c, follows the same rule).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..control.closed_loop import ClosedLoop
from ..control.vectors import DIMS


@lru_cache(maxsize=1)
def _closed_loop() -> ClosedLoop:
    """The symbolic closed loop, built once per process (the layout reads its time inputs, the
    step its functions)."""
    return ClosedLoop()


@lru_cache(maxsize=None)
def layout(m: int) -> dict:
    """How the driver stores the weights of the network over m inputs, and the Kronecker split
    of its regressor S = A (x) B. A runs over the network's time inputs (``rdims``: those that
    depend on the reference alone, ``ClosedLoop.time_dims``) and the ``e`` inputs before them
    (``adims``, m // 2 inputs in all: 3^4 x 3^5 for W2 measured fastest), B over the rest
    (``ndims``).

    W is held as an ni x no matrix (a column per node of A's inputs, ni rounded up to ``st``,
    a multiple of 8 rows) in blocks of 16 rows, the last of 8 if st is not a multiple of 16:
    block b holds rows 16 b .. 16 b + h_b - 1 of all no columns (h_b = min(16, st - 16 b)),
    h_b consecutive doubles a column, so element (i, c) is at ``(i // 16) 16 no + h c + i % 16``
    with h the height of its block (the driver's passes over W, a block at a time across the
    columns, then read it in order; the last block of 8 spares 8 padding rows of the 16 a pass
    would otherwise move: W2 has 243 rows), in a 64-byte aligned buffer, the padding zero. Since
    the time inputs of every stage are known before the step, the driver contracts W over them
    for all stage times in one pass (docs/integration.md). A's inputs must be consecutive (both
    networks' are): the canonical node (first input slowest) ``(p no + c) post + q`` is then
    row ``i = p post + q`` of column c.
    """
    n = DIMS.index(m)
    rd = _closed_loop().time_dims(n)
    if not rd or list(rd) != list(range(rd[0], rd[0] + len(rd))):
        raise ValueError(f"network {n + 1}: its time inputs {rd} are not consecutive inputs")
    e = max(0, min(m // 2 - len(rd), rd[0]))
    ad = tuple(range(rd[0] - e, rd[-1] + 1))
    nd = tuple(j for j in range(m) if j not in ad)
    no, ni = 3 ** len(ad), 3 ** len(nd)
    return {"rdims": rd, "adims": ad, "ndims": nd, "no": no, "ni": ni, "nx": 3 ** e, "nr": 3 ** len(rd),
            "st": -(-ni // 8) * 8, "pre": 3 ** ad[0], "post": 3 ** (m - ad[-1] - 1)}


def padded(m: int) -> tuple[int, int, int]:
    """(no, ni, stride) of a network's weights in the driver's layout (``layout``)."""
    lay = layout(m)
    return lay["no"], lay["ni"], lay["st"]


def node_order(m: int) -> np.ndarray:
    """The canonical node index (first input slowest, as ``kron``) of each position of the
    driver's blocked layout (``layout``), -1 in the padding: W_layout = W[node_order] where >= 0."""
    lay = layout(m)
    no, ni, post = lay["no"], lay["ni"], lay["post"]
    out = np.full(no * lay["st"], -1, dtype=np.int64)
    i, c = np.arange(ni)[:, None], np.arange(no)[None, :]
    out[positions(m)[:ni]] = (i // post * no + c) * post + i % post
    return out


def positions(m: int) -> np.ndarray:
    """The position in the driver's blocked layout (``layout``) of each element (row i, column
    c) of the padded st x no weight matrix, as an st x no array."""
    lay = layout(m)
    i, c = np.arange(lay["st"])[:, None], np.arange(lay["no"])[None, :]
    height = np.minimum(16, lay["st"] - i // 16 * 16)
    return i // 16 * 16 * lay["no"] + height * c + i % 16
