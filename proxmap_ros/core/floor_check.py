"""The mapper's mount check: a floor that lands as obstacle means the camera is not mounted where
the parameters (or /tf_static) say.

A depth mount that is wrong although known (a camera 1.35 m up read as the default 0.5 m, level)
turns the floor into obstacles without any other sign; this watches the share of the lowest image
rows that does (``core.depth.lower_image_obstacle_share``) over a window of frames. Pure, no ROS.
"""

from __future__ import annotations

from collections import deque

#: the image rows the check looks at: the lowest quarter, which on any forward-looking camera
#: mounted as configured sees mostly floor
FLOOR_CHECK_ROWS = 0.25
#: warn when, averaged over FLOOR_CHECK_FRAMES frames, more than this share of those rows' kept
#: pixels count as obstacle. On the bundled simulator drive (correct mount) the mean over 10
#: frames is at most 0.08 (one frame 0.12); frames from a camera 1.35 m up and 15 degrees down
#: (real hand-held frames) read with the defaults give 0.93 (test/test_calibrate_depth.py checks
#: both)
FLOOR_CHECK_SHARE = 0.6
FLOOR_CHECK_FRAMES = 10


class FloorCheck:
    """The mapper's mount check over a window of frames (constants above); pure, no ROS."""

    def __init__(self, frames: int = FLOOR_CHECK_FRAMES, share: float = FLOOR_CHECK_SHARE):
        self.share = share
        self.recent: "deque[float]" = deque(maxlen=frames)

    def add(self, share: float, pixels: int) -> str | None:
        """Record one frame; the problem, worded for a warning, while the window's mean is over the
        bar."""
        if pixels:
            self.recent.append(share)
        if len(self.recent) < (self.recent.maxlen or 0):
            return None
        mean = sum(self.recent) / len(self.recent)
        if mean <= self.share:
            return None
        return (
            f"{100 * mean:.0f}% of the lowest {100 * FLOOR_CHECK_ROWS:.0f}% of the depth image "
            "lands as "
            f"obstacle over the last {len(self.recent)} frames: the floor is not where the camera "
            "mount "
            "(camera.z/pitch/roll or /tf_static) puts it; run 'proxmap calibrate-depth' on a bag "
            "of this camera"
        )

    def status(self) -> str:
        if not self.recent:
            return "no frames yet"
        mean = sum(self.recent) / len(self.recent)
        return (
            f"{100 * mean:.0f}% of the lower image is obstacle (last {len(self.recent)} frames; "
            "warns above "
            f"{100 * self.share:.0f}%)"
        )
