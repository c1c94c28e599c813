"""The nearest-known-cell fill: every unknown cell takes the class of the nearest known one.

It is the strongest non-learned completion in closed loop (docs/navigation.md): the blind strip a
forward camera leaves after a turn usually continues the floor it sees just beyond. It serves
as a baseline in ``proxmap evaluate`` and navigation, and, where a model abstains, as the second
half of the hybrid completion (``core.completion``). One implementation for all of them.

Pure numpy.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from . import grid as g

__all__ = ["nearest_known_fill"]

#: Rows per block of the column search: a (rows, W, W) float32 block stays in the CPU cache.
_ROWS_PER_BLOCK = 8


def nearest_known_fill(input_classes: ArrayLike) -> np.ndarray:
    """Every unknown cell takes the class of the nearest known cell (exact Euclidean distance).

    Two passes: per column the nearest known row above or below each cell, then per row the best
    column over all columns (O(H W^2), about 20-40 ms for 256 x 256 on one core). A grid with no
    known cell stays unknown. Ties go to the lower column, then the upper row. A (N, H, W) stack
    is filled grid by grid.
    """
    classes = np.asarray(input_classes).astype(np.int64)
    if classes.ndim == 3:
        return np.stack([nearest_known_fill(c) for c in classes])
    known = classes != g.UNKNOWN
    if not known.any() or known.all():
        return classes.copy()
    h, w = classes.shape
    rows = np.broadcast_to(np.arange(h)[:, None], (h, w))
    big = 10 * (h + w)
    # nearest known row at or above / at or below each cell, per column
    above = np.maximum.accumulate(np.where(known, rows, -big), axis=0)
    below = np.minimum.accumulate(np.where(known, rows, 2 * big)[::-1], axis=0)[::-1]
    nearest_row = np.where((rows - above) <= (below - rows), above, below)
    dy = np.abs(rows - nearest_row).astype(np.float32)
    dy[(nearest_row < 0) | (nearest_row >= h)] = np.inf
    cols = np.arange(w, dtype=np.float32)
    dx2 = (cols[:, None] - cols[None, :]) ** 2  # (j, j')
    dy2 = dy**2
    best = np.empty((h, w), dtype=np.int64)
    for r0 in range(0, h, _ROWS_PER_BLOCK):
        block = dx2[None, :, :] + dy2[r0 : r0 + _ROWS_PER_BLOCK, None, :]  # (rows, j, j')
        best[r0 : r0 + _ROWS_PER_BLOCK] = block.argmin(axis=2)
    src_row = np.take_along_axis(np.clip(nearest_row, 0, h - 1), best, axis=1)
    return np.where(known, classes, classes[src_row, best])
