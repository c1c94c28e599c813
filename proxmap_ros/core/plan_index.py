"""A plan of any length, cut down near the robot in time that hardly grows with its length.

``speed_law.prune_path`` starts the corridor at the plan's point nearest the robot; ``PlanIndex``
finds that point without measuring every segment of a long plan (benchmarks/bench_plan.py). Pure
numpy.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["PlanIndex", "segment_feet"]


def segment_feet(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The point of each segment a[k]-b[k] nearest the origin (the robot, in base_link)."""
    ab = b - a
    den = np.einsum("ij,ij->i", ab, ab)
    t = np.where(
        den > 0,
        np.clip(np.einsum("ij,ij->i", -a, ab) / np.where(den > 0, den, 1.0), 0.0, 1.0),
        0.0,
    )
    return np.asarray(a + t[:, None] * ab)


def _segment_distances(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Squared distance from point ``p`` to each segment a[k]-b[k], as ``prune_path`` measures
    it."""
    feet = segment_feet(a - p, b - p)
    return np.asarray(np.einsum("ij,ij->i", feet, feet))


class PlanIndex:
    """A plan of any length, cut down near the robot in time that hardly grows with its length.

    ``prune_path`` looks for the segment nearest the robot among all of them, at every velocity
    command, in time that grows with the plan (benchmarks/bench_plan.py). The plan only changes
    when a new one arrives, so this index is built once per plan (cumulative arc length, and a
    bounding box per chunk of ``CHUNK`` segments). ``window`` then measures only the chunks whose
    box is no farther than the nearest chunk's first vertex, finds the same nearest segment
    ``prune_path`` would (the first of the nearest, in plan order), and returns the plan from there
    to one lookahead beyond it: ``prune_path(window(p, L), L)`` equals ``prune_path(plan, L)`` for
    a robot at p.
    """

    CHUNK = 256

    def __init__(self, xy: ArrayLike):
        self.xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        n = len(self.xy)
        self._small = n <= 2 * self.CHUNK
        if self._small:
            return
        seg = np.hypot(*np.diff(self.xy, axis=0).T)
        self.cum = np.concatenate([[0.0], np.cumsum(seg)])
        self.starts = np.arange(0, n - 1, self.CHUNK)  # first segment of each chunk
        ends = np.minimum(self.starts + self.CHUNK, n - 1)  # last vertex of each chunk
        heads = self.xy[:-1]
        self.lo = np.minimum(np.minimum.reduceat(heads, self.starts, axis=0), self.xy[ends])
        self.hi = np.maximum(np.maximum.reduceat(heads, self.starts, axis=0), self.xy[ends])

    def __len__(self) -> int:
        return len(self.xy)

    def window(self, robot_xy: ArrayLike, lookahead: float) -> np.ndarray:
        """The part of the plan ``prune_path`` uses for a robot at ``robot_xy`` (plan frame)."""
        if self._small:
            return self.xy
        p = np.asarray(robot_xy, dtype=np.float64).reshape(2)
        gap = np.maximum(np.maximum(self.lo - p, p - self.hi), 0.0)
        lower = np.einsum("ij,ij->i", gap, gap)
        first = self.xy[self.starts] - p
        upper = np.einsum("ij,ij->i", first, first).min()
        n_seg = len(self.xy) - 1
        chunks = np.flatnonzero(lower <= upper)
        segs = (self.starts[chunks][:, None] + np.arange(self.CHUNK)[None, :]).ravel()
        segs = segs[segs < n_seg]
        k = int(segs[np.argmin(_segment_distances(self.xy[segs], self.xy[segs + 1], p))])
        end = int(np.searchsorted(self.cum, self.cum[k + 1] + lookahead, side="left"))
        return self.xy[k : min(end, len(self.xy) - 1) + 1]
