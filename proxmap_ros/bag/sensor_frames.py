"""Which sensor a bag holds, and its frames as grids whichever it is: what ``bag-dataset`` and
``bag-eval`` start from. No rclpy.

A bag is a laser bag when it has a LaserScan topic and a depth bag when it has an Image and a
CameraInfo topic (the occupancy_mapper's two inputs); a bag with both is taken as a laser bag
unless the caller asks for depth, and a bag with neither is one error naming what it has. The
laser's frames come from ``selfsup.bag_scans``, the camera's from ``depth_frames``; both give a
``BagScans``, and the motion ground truth (``motion_truth``) is the same for both except for the
views from behind that a forward camera needs (``truth_settings``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..inputs import PROFILES
from .depth_frames import IMAGE_TYPE, INFO_TYPE, bag_depth_frames, depth_topics
from .frames import Trajectory, poses
from .io import BagError, BagReader, header_stamp_ns, topic_listing
from .motion_truth import MotionTruthSettings
from .selfsup import DEFAULT_FOV, SCAN_TYPE, BagScans, bag_scans, coverage_error, scan_topic

__all__ = [
    "SENSORS",
    "DEPTH_TRUTH",
    "detect_sensor",
    "bag_frames",
    "preflight_frames",
    "truth_settings",
]

SENSORS = tuple(PROFILES)  # the chain's inputs: "scan", "depth"
_NOUN = {"scan": "scan", "depth": "image"}  # what one frame of each is, in messages

#: the motion truth of a depth drive: a camera 0.5 m up sees no floor in its first half metre,
#: which the frames from up to a metre behind saw (also those from before a turn on the spot:
#: issue 16's path views); 16 views, as 10 ahead and 5 behind at 0.2 m leave room for lateral ones;
#: the other views' evidence up to 3 m (what costmaps trust a RealSense to): on the realistic
#: simulator camera (``sim.depth_sensor``) 98.7% of the obstacles the truth adds to the input lie
#: within 4 cm of a true surface, against 95.0% with 4 m and 92.4% with no limit
#: (docs/real_bags.md#depth-bags)
DEPTH_TRUTH = MotionTruthSettings(behind_m=1.0, max_views=16, view_range_m=3.0)


def detect_sensor(topics: dict, path, wanted: str | None = None) -> str:
    """'scan' or 'depth' for a bag with ``topics`` (module doc); ``wanted`` insists on one.
    Raises ``BagError`` (one line, naming what the bag has) when the input is not there."""
    types = {i.msgtype for i in topics.values()}
    has = {"scan": SCAN_TYPE in types, "depth": {IMAGE_TYPE, INFO_TYPE} <= types}
    if wanted is not None:
        if wanted not in SENSORS:
            raise BagError(f"input must be one of {', '.join(SENSORS)}, got {wanted!r}")
        if not has[wanted]:
            need = SCAN_TYPE if wanted == "scan" else f"{IMAGE_TYPE} and a {INFO_TYPE}"
            raise BagError(f"bag '{path}' has no {need} topic (it has {topic_listing(topics)})")
        return wanted
    if has["scan"]:
        return "scan"
    if has["depth"]:
        return "depth"
    raise BagError(
        f"bag '{path}' has neither a {SCAN_TYPE} topic nor a {IMAGE_TYPE} with a {INFO_TYPE} "
        f"topic (it has {topic_listing(topics)}); the motion ground truth is built from one of "
        "them"
    )


def truth_settings(sensor: str, **values: Any) -> MotionTruthSettings:
    """The motion truth settings for ``sensor`` with the given fields replaced (``ahead_m``,
    ``lateral_m``, ...): the laser's defaults, or ``DEPTH_TRUTH`` for a camera."""
    base = DEPTH_TRUTH if sensor == "depth" else MotionTruthSettings()
    return dataclasses.replace(base, **values)


def _sensor_topic(bag: Path, topics: dict, sensor: str, topic: str | None) -> str:
    if sensor == "depth":
        return depth_topics(topics, bag, topic)[0]
    return scan_topic(topics, topic, bag)


def preflight_frames(
    bag: str | Path, sensor: str | None = None, topic: str | None = None
) -> tuple[str, str, Trajectory]:
    """(sensor, its topic, the trajectory) of ``bag``, checked before any work is spent on it:
    reads only header stamps, so a tool fails in a second, not after a replay. Raises
    ``BagError``: no input (``detect_sensor``), no odometry or ``/tf``, or poses that cover none
    of the frames (both spans named)."""
    bag = Path(bag)
    if not bag.exists():
        raise BagError(f"bag '{bag}' does not exist")
    with BagReader(bag) as reader:
        topics = reader.topics
        sensor = detect_sensor(topics, bag, sensor)
        topic = _sensor_topic(bag, topics, sensor, topic)
        trajectory = poses(bag)
        stamps = np.array(
            [header_stamp_ns(m.data) for m in reader.messages([topic])], dtype=np.int64
        )
    if not len(stamps):
        raise BagError(f"bag '{bag}': {topic} has no messages")
    if not any(trajectory.at(int(s)) is not None for s in stamps):
        raise BagError(coverage_error(bag, trajectory, stamps, topic, _NOUN[sensor]))
    return sensor, topic, trajectory


def bag_frames(
    bag: str | Path,
    sensor: str | None = None,
    topic: str | None = None,
    *,
    fov: float | None = DEFAULT_FOV,
    mount: Mapping[str, float] | None = None,
    progress=None,
    limit: int | None = None,
    visibility: bool = False,
) -> tuple[str, BagScans]:
    """(sensor, frames) of a laser or depth bag (module doc). ``fov`` is the laser input's field
    of view; ``mount`` a camera mount that replaces ``/tf_static`` (``depth_frames``)."""
    bag = Path(bag)
    with BagReader(bag) as reader:
        sensor = detect_sensor(reader.topics, bag, sensor)
    if sensor == "depth":
        frames = bag_depth_frames(
            bag, topic, mount=mount, progress=progress, limit=limit, visibility=visibility
        )
    else:
        if mount:
            raise BagError("a camera mount applies to depth bags only")
        frames = bag_scans(bag, topic, fov, progress=progress, limit=limit, visibility=visibility)
    return sensor, frames
