"""Exact grid traversal of many line segments at once (Amanatides & Woo, 1987).

A beam's free-space evidence is only right if the beam touches every cell it crosses exactly
once: a skipped cell leaves a hole in the free area, a cell visited twice gets double evidence
from one reading. Sampling points along the beam can do neither reliably, so cells are found by
walking the grid lines the segment crosses.

The walk is vectorised over segments: one Python iteration per traversal *step*, each advancing
every unfinished segment by one cell. Each segment knows from its end cell how many steps it
takes (``|di| + |dj|``), and a segment whose column (row) is already final can only step in the
other axis, so rounding can never overshoot the end cell or revisit a cell. When the segment
passes exactly through a grid corner the row step is taken first, which adds the corner-touching
cell: the path stays 4-connected.

Segments are clipped to the grid first; only cells inside it are reported. The laser model calls
this once per scan geometry and caches the result, so its cost does not matter per scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .grid import PROXIMAL_GRID, GridGeometry


@dataclass(frozen=True)
class Traversal:
    """Cells visited by a batch of segments, grouped by segment in visiting order.

    The cells of segment ``s`` are entries ``start[s]:start[s + 1]`` of the per-cell arrays.
    ``t_enter``/``t_exit`` are the segment parameter (0 at the start point, 1 at the end point)
    where the segment enters and leaves the cell, clipped to the part of the segment inside the
    grid, so a cell's stretch of the segment is ``[t_enter, t_exit]``.
    """

    segment: np.ndarray  # (M,) int64
    i: np.ndarray  # (M,) int64 row (along +y)
    j: np.ndarray  # (M,) int64 column (along +x)
    t_enter: np.ndarray  # (M,) float64
    t_exit: np.ndarray  # (M,) float64
    start: np.ndarray  # (S + 1,) int64 offsets into the per-cell arrays

    def cells_of(self, s: int) -> np.ndarray:
        """(n, 2) array of (i, j) of segment ``s``, in visiting order."""
        lo, hi = self.start[s], self.start[s + 1]
        return np.stack([self.i[lo:hi], self.j[lo:hi]], axis=1)


def _clip_to_box(
    p0: np.ndarray, d: np.ndarray, size: int, t_lo: np.ndarray, t_hi: np.ndarray
) -> None:
    """Liang-Barsky: narrow [t_lo, t_hi] to the part of p0 + t d with 0 <= p < size, in place."""
    moving = d != 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (0.0 - p0) / d
        tb = (size - p0) / d
    t_near = np.where(moving, np.minimum(ta, tb), -np.inf)
    t_far = np.where(moving, np.maximum(ta, tb), np.inf)
    # a segment parallel to this axis is either inside the slab for all t or for none
    outside = ~moving & ((p0 < 0.0) | (p0 >= size))
    t_near[outside] = np.inf
    t_far[outside] = -np.inf
    np.maximum(t_lo, t_near, out=t_lo)
    np.minimum(t_hi, t_far, out=t_hi)


def traverse_cells(
    u0: ArrayLike, v0: ArrayLike, u1: ArrayLike, v1: ArrayLike, size: int
) -> Traversal:
    """Cells of a ``size`` x ``size`` grid crossed by segments given in cell units.

    ``u`` is the column coordinate (cell j spans u in [j, j + 1)), ``v`` the row coordinate.
    """
    u0, v0, u1, v1 = (
        np.atleast_1d(np.asarray(a, dtype=np.float64)).ravel() for a in (u0, v0, u1, v1)
    )
    n_seg = u0.size
    du = u1 - u0
    dv = v1 - v0

    t_lo = np.zeros(n_seg)
    t_hi = np.ones(n_seg)
    _clip_to_box(u0, du, size, t_lo, t_hi)
    _clip_to_box(v0, dv, size, t_lo, t_hi)
    # a zero-length segment inside the grid still occupies its cell
    enters = (t_lo < t_hi) | ((t_lo == t_hi) & (du == 0.0) & (dv == 0.0))
    t_lo[~enters] = 0.0  # keeps the arithmetic below finite; these segments get no cells
    t_hi[~enters] = 0.0

    last = size - 1
    cu = np.clip(np.floor(u0 + t_lo * du), 0, last).astype(np.int64)
    cv = np.clip(np.floor(v0 + t_lo * dv), 0, last).astype(np.int64)
    cu_end = np.clip(np.floor(u0 + t_hi * du), 0, last).astype(np.int64)
    cv_end = np.clip(np.floor(v0 + t_hi * dv), 0, last).astype(np.int64)
    rem_u = np.abs(cu_end - cu)
    rem_v = np.abs(cv_end - cv)
    n_cells = np.where(enters, rem_u + rem_v + 1, 0)

    start = np.zeros(n_seg + 1, dtype=np.int64)
    np.cumsum(n_cells, out=start[1:])
    total = int(start[-1])
    seg_out = np.repeat(np.arange(n_seg, dtype=np.int64), n_cells)
    i_out = np.empty(total, dtype=np.int64)
    j_out = np.empty(total, dtype=np.int64)
    t_in_out = np.empty(total, dtype=np.float64)

    first = start[:-1][enters]
    i_out[first] = cv[enters]
    j_out[first] = cu[enters]
    t_in_out[first] = t_lo[enters]

    # state of the segments that still have steps to take
    live = np.flatnonzero(enters & (n_cells > 1))
    step_u = np.sign(du[live]).astype(np.int64)
    step_v = np.sign(dv[live]).astype(np.int64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_du = 1.0 / np.abs(du[live])
        inv_dv = 1.0 / np.abs(dv[live])
        # parameter of the first vertical / horizontal grid line crossed
        t_max_u = np.where(
            step_u > 0, (cu[live] + 1 - u0[live]) * inv_du, (u0[live] - cu[live]) * inv_du
        )
        t_max_v = np.where(
            step_v > 0, (cv[live] + 1 - v0[live]) * inv_dv, (v0[live] - cv[live]) * inv_dv
        )
    t_max_u[step_u == 0] = np.inf
    t_max_v[step_v == 0] = np.inf
    inv_du[step_u == 0] = np.inf
    inv_dv[step_v == 0] = np.inf
    cu_l, cv_l = cu[live], cv[live]
    ru, rv = rem_u[live], rem_v[live]
    pos = start[live]  # where this segment's latest cell was written

    while live.size:
        along_u = (ru > 0) & ((t_max_u < t_max_v) | (rv == 0))
        along_v = ~along_u
        t_cross = np.where(along_u, t_max_u, t_max_v)
        cu_l = cu_l + np.where(along_u, step_u, 0)
        cv_l = cv_l + np.where(along_v, step_v, 0)
        t_max_u = t_max_u + np.where(along_u, inv_du, 0.0)
        t_max_v = t_max_v + np.where(along_v, inv_dv, 0.0)
        ru = ru - along_u
        rv = rv - along_v
        pos = pos + 1
        i_out[pos] = cv_l
        j_out[pos] = cu_l
        t_in_out[pos] = t_cross
        going = (ru + rv) > 0
        if not going.all():
            live, step_u, step_v, inv_du, inv_dv = (
                a[going] for a in (live, step_u, step_v, inv_du, inv_dv)
            )
            t_max_u, t_max_v, cu_l, cv_l, ru, rv, pos = (
                a[going] for a in (t_max_u, t_max_v, cu_l, cv_l, ru, rv, pos)
            )

    # a cell is left where the next one is entered; the last one where the segment leaves the grid
    t_out_out = np.empty(total, dtype=np.float64)
    if total:
        t_out_out[:-1] = t_in_out[1:]
        t_out_out[start[1:][enters] - 1] = t_hi[enters]
        # rounding at a crossing can put it a hair outside the clipped interval
        np.clip(t_in_out, t_lo[seg_out], t_hi[seg_out], out=t_in_out)
        np.clip(t_out_out, t_in_out, t_hi[seg_out], out=t_out_out)
    return Traversal(
        segment=seg_out, i=i_out, j=j_out, t_enter=t_in_out, t_exit=t_out_out, start=start
    )


def traverse_segments(
    x0: ArrayLike,
    y0: ArrayLike,
    x1: ArrayLike,
    y1: ArrayLike,
    geometry: GridGeometry = PROXIMAL_GRID,
) -> Traversal:
    """Cells of ``geometry`` crossed by base_link segments (x0, y0) -> (x1, y1)."""
    res = geometry.resolution
    return traverse_cells(
        (np.asarray(x0, dtype=np.float64) - geometry.origin_x) / res,
        (np.asarray(y0, dtype=np.float64) - geometry.origin_y) / res,
        (np.asarray(x1, dtype=np.float64) - geometry.origin_x) / res,
        (np.asarray(y1, dtype=np.float64) - geometry.origin_y) / res,
        geometry.size,
    )
