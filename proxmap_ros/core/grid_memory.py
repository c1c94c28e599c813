"""Recent free-confidence grids, so the speed law can recall what the robot saw moments ago.

A forward sensor cannot see the floor just ahead of the robot, so every single grid is unknown
there; ``GridMemory`` keeps the grids of the last seconds with the robot's odometry pose, and the
governor's law (``core.speed_law.evaluate``) recalls unknown corridor cells from them.
"""

from __future__ import annotations

import collections
import math
import numpy as np
from numpy.typing import ArrayLike

from .grid import GridGeometry
from .transforms import se2_apply, se2_inverse_apply

#: seconds of the robot's motion over which the governor recalls unknown corridor cells from past
#: grids: long enough for a 0.5 m high, 90 degree camera's 0.5 m blind floor at min_scale speed
#: (0.5 m / (0.2 x 0.5 m/s) = 5 s), with room to spare, since a shorter memory held the depth
#: robot at min_scale in closed loop (docs/navigation.md)
MEMORY_TIME_S = 10.0
#: Below both of these (odometry between two grids) the robot stands still, and standing still
#: ages nothing in the memory: a few mm/s of odometry jitter is still, a robot creeping at
#: min_scale (0.1 m/s) or turning on the spot is not.
STILL_SPEED_M_S = 0.02
STILL_TURN_RAD_S = 0.05

Pose = tuple[float, float, float]
#: (stamp_ns, the robot's odometry pose then, wire values, their geometry, the memory's motion
#: clock then [ns])
_Remembered = tuple[int, Pose, np.ndarray, GridGeometry, int]


def _pose(pose: ArrayLike) -> Pose:
    x, y, yaw = (float(v) for v in np.asarray(pose, dtype=np.float64).reshape(3))
    return (x, y, yaw)


class GridMemory:
    """Recent free-confidence grids, each with the odometry pose of the robot when it was made.

    A forward sensor cannot see the floor just ahead of the robot (a 0.5 m high depth camera with a
    90 degree field of view sees the floor from 0.5 m on), so every single grid is unknown there
    and the law alone would hold the robot at ``min_scale`` for ever. But the robot saw that floor
    a moment ago, while approaching it. ``recall`` looks a point up in the grids of the last
    ``horizon_s`` seconds, newest first, moved into the current pose by odometry. Something that
    has since stepped into the blind zone is in view above it (a leg, a box), so it shows as
    occupied in the current grid, which always wins; only cells the current grid does not know
    are recalled.

    The horizon counts the time the robot spent **moving** (or turning), not the clock: standing
    still, it learns nothing new about the floor its camera cannot see, so it forgets nothing
    either. With a clock-time horizon a robot that stopped for an obstacle that then lay in its
    blind strip forgot it after ``horizon_s`` of stopping and crept into it at ``min_scale``
    (living-low, episode 71: the Baseline hit a 6 cm cable at 0.10 m/s after 3 s of stops and the
    drive up to them). Now it stays stopped until it senses the cell again or moves: towards zero,
    not towards speed. An obstacle that leaves while the robot waits is seen leaving where the
    camera sees it; in the blind strip the robot waits for its planner to turn or move it.
    """

    def __init__(self, horizon_s: float = MEMORY_TIME_S, spacing_s: float = 0.1):
        self.horizon_ns = int(horizon_s * 1e9)
        # Kept grids are at least spacing_s apart, and only those within the horizon are kept, so
        # the memory spans its whole horizon at any grid rate (a fixed count of grids would span
        # less than a second at the rates a lock-step replay or a fast camera reaches) and holds
        # at most horizon / spacing + 1 grids.
        self.spacing_ns = int(spacing_s * 1e9)
        self._grids: collections.deque[_Remembered] = collections.deque()
        self._motion_ns = 0  # time spent moving, summed over the gaps between calls to add
        self._last: tuple[int, Pose] | None = None  # stamp and pose of the last call to add

    def __len__(self) -> int:
        return len(self._grids)

    def add(self, stamp_ns: int, pose: ArrayLike, wire: ArrayLike, geometry: GridGeometry) -> None:
        stamp_ns, pose = int(stamp_ns), _pose(pose)
        if self._last is not None and stamp_ns < self._last[0]:  # time went back (bag loop)
            self._grids.clear()
            self._last, self._motion_ns = None, 0
        self._motion_ns += self._moving_ns(stamp_ns, pose)
        self._last = (stamp_ns, pose)
        if self._grids and stamp_ns - self._grids[-1][0] < self.spacing_ns:
            return
        self._grids.append((stamp_ns, pose, np.asarray(wire), geometry, self._motion_ns))
        while self._motion_ns - self._grids[0][4] > self.horizon_ns:
            self._grids.popleft()

    def _moving_ns(self, stamp_ns: int, pose: Pose) -> int:
        """The time from the last call to add until ``stamp_ns`` if the robot moved or turned in
        it (faster than ``STILL_SPEED_M_S`` / ``STILL_TURN_RAD_S``), else 0."""
        if self._last is None or stamp_ns <= self._last[0]:
            return 0
        then, before = self._last
        dt = (stamp_ns - then) * 1e-9
        moved = math.hypot(pose[0] - before[0], pose[1] - before[1])
        turned = abs(math.remainder(pose[2] - before[2], 2.0 * math.pi))
        still = moved <= STILL_SPEED_M_S * dt and turned <= STILL_TURN_RAD_S * dt
        return 0 if still else stamp_ns - then

    def recall(
        self,
        x: ArrayLike,
        y: ArrayLike,
        pose: Pose,
        stamp_ns: int,
        at_least: float | None = None,
    ) -> np.ndarray:
        """P(free) in [0, 1] of base_link points (x, y) of a robot at odometry ``pose`` at
        ``stamp_ns``, from the newest remembered grid that knows each (within ``horizon_s`` of
        motion, counted up to ``stamp_ns`` and ``pose``); NaN where none does.
        With ``at_least``, only values of at least that count as known (the newest grid that
        sensed the cell free, say, rather than the newest that guessed it)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        out = np.full(x.shape, np.nan)
        if not len(self._grids) or x.size == 0:
            return out
        world = se2_apply(pose, np.stack([x, y], axis=-1))
        motion_now = self._motion_ns + self._moving_ns(int(stamp_ns), _pose(pose))
        for t, then, wire, geometry, motion in reversed(self._grids):
            if t > stamp_ns or motion_now - motion > self.horizon_ns:
                continue
            todo = np.isnan(out)
            if not todo.any():
                break
            local = se2_inverse_apply(then, world[todo])
            i, j, inside = geometry.world_to_cell(local[:, 0], local[:, 1])
            values = np.full(i.shape, -1, dtype=np.int16)
            values[inside] = wire[i[inside], j[inside]]
            known = values >= 0
            if at_least is not None:
                known &= values >= int(math.ceil(100.0 * at_least - 1e-9))
            idx = np.flatnonzero(todo)[known]
            out[idx] = np.minimum(values[known], 100) / 100.0
        return out
