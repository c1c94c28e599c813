"""Recent odometry poses, interpolated at any stamp: the governor relates a plan given in the
odometry frame to the robot at the grid's own stamp, not at the newest pose.
"""

from __future__ import annotations

import collections
import math

import numpy as np

Pose = tuple[float, float, float]


class OdometryHistory:
    """Recent odometry poses, so a path in the odometry frame is related at the grid's own
    stamp."""

    def __init__(self, maxlen: int = 200):
        self._stamps: collections.deque[int] = collections.deque(maxlen=maxlen)
        self._poses: collections.deque[Pose] = collections.deque(maxlen=maxlen)
        self.frame_id = ""

    def add(self, stamp_ns: int, frame_id: str, pose: Pose) -> None:
        if self._stamps and stamp_ns < self._stamps[-1]:  # time went back (bag loop, sim reset)
            self._stamps.clear()
            self._poses.clear()
        self.frame_id = frame_id
        self._stamps.append(stamp_ns)
        self._poses.append(pose)

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def latest_stamp_ns(self) -> int | None:
        """The stamp of the newest pose, None before the first."""
        return self._stamps[-1] if self._stamps else None

    def pose_at(self, stamp_ns: int) -> Pose:
        """Pose interpolated at ``stamp_ns``; the nearest end outside the recorded span."""
        stamps = np.fromiter(self._stamps, dtype=np.int64)
        k = int(np.searchsorted(stamps, stamp_ns))
        if k <= 0:
            return self._poses[0]
        if k >= len(stamps):
            return self._poses[-1]
        (x0, y0, a0), (x1, y1, a1) = self._poses[k - 1], self._poses[k]
        t = (stamp_ns - stamps[k - 1]) / max(1, stamps[k] - stamps[k - 1])
        da = math.atan2(math.sin(a1 - a0), math.cos(a1 - a0))
        return (x0 + t * (x1 - x0), y0 + t * (y1 - y0), a0 + t * da)
