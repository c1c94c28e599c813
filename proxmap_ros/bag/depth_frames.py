"""A depth bag's frames as grids with their poses: what the motion ground truth of a depth drive is
fused from. No rclpy.

The laser's counterpart is ``selfsup.bag_scans``; both return a ``BagScans``, so the motion truth,
the pairs and the scoring take either. Every image becomes counts with ``core.depth``'s
``depth_to_counts`` exactly as the occupancy_mapper makes them: the image and its intrinsics
decoded by ``core.depth_image.decode_depth_message`` (16UC1 millimetres or 32FC1 metres), with
the CameraInfo the mapper would match (the nearest in stamp within ``camera_info_tolerance_s``,
else the newest read so far; an image before any CameraInfo waits for the first, as in the
node), and the camera mount
from the bag's ``/tf_static`` through the mapper's ``MountResolver``, or from the ``camera.*``
values that ``proxmap calibrate-depth`` printed (``mount``), which then replace ``/tf_static`` as
``use_tf_static:=false`` does in the node. The input and the view of a depth frame are the same
grid: a camera has no crop for the chain to apply.
"""

from __future__ import annotations

import collections
import dataclasses
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..core.depth import DepthCameraModel, depth_to_counts
from ..core.depth_image import decode_depth_message
from ..core.errors import InputRejected
from ..core.grid import COUNT_DTYPE
from ..core.stamps import stamp_ns
from ..core.tf_tree import MountResolver
from .frames import Trajectory, poses, static_tree
from .io import BagError, BagReader, pick_topic, typestore
from .selfsup import BagScans, poses_at
from .visibility import depth_visibility, pack

__all__ = [
    "CAMERA_INFO_TOLERANCE_S",
    "IMAGE_TYPE",
    "INFO_TYPE",
    "MOUNT_KEYS",
    "bag_depth_frames",
    "depth_topics",
]

IMAGE_TYPE = "sensor_msgs/msg/Image"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
#: the occupancy_mapper's ``depth.camera_info_tolerance`` default [s]
CAMERA_INFO_TOLERANCE_S = 0.05
#: the CameraInfo messages the mapper keeps for matching by stamp (``CameraInfoMatcher``)
_INFOS_KEPT = 20
#: the camera pose fields a ``mount`` may set (``proxmap calibrate-depth`` gives z, pitch, roll)
MOUNT_KEYS = ("x", "y", "z", "roll", "pitch", "yaw")


def depth_topics(
    topics: dict, path, image: str | None = None, info: str | None = None
) -> tuple[str, str]:
    """(image topic, CameraInfo topic) of a depth bag by ``io.pick_topic``'s rule (the named
    ones, else ``/depth/image_raw`` and ``/depth/camera_info``, else the CameraInfo beside the
    image topic, else the bag's first of each type), the rule ``proxmap demo`` replays with."""
    where = f"bag '{path}'"
    image_t = pick_topic(topics, IMAGE_TYPE, where, image, "/depth/image_raw")
    return image_t, pick_topic(topics, INFO_TYPE, where, info, "/depth/camera_info", image_t)


class _InfoMatcher:
    """The occupancy_mapper's CameraInfo rule (``nodes.occupancy_mapper.CameraInfoMatcher``) on
    decoded messages: the nearest in stamp within the tolerance, else the newest."""

    def __init__(self, tolerance_s: float) -> None:
        self.tolerance_ns = int(tolerance_s * 1e9)
        self.infos: collections.deque[Any] = collections.deque(maxlen=_INFOS_KEPT)

    def match(self, t_ns: int):
        nearest = min(self.infos, key=lambda i: abs(stamp_ns(i.header.stamp) - t_ns))
        if abs(stamp_ns(nearest.header.stamp) - t_ns) <= self.tolerance_ns:
            return nearest
        return self.infos[-1]


def bag_depth_frames(
    bag: str | Path,
    image_topic: str | None = None,
    info_topic: str | None = None,
    camera: DepthCameraModel = DepthCameraModel(),
    mount: Mapping[str, float] | None = None,
    base_frame: str = "base_link",
    progress=None,
    limit: int | None = None,
    visibility: bool = False,
    camera_info_tolerance_s: float = CAMERA_INFO_TOLERANCE_S,
) -> BagScans:
    """Counts and poses of every image of a depth bag (module doc); ``visibility``: also each
    frame's visibility (``bag.visibility.depth_visibility``). ``progress(1)`` per image read.

    ``mount``: camera pose values (keys of ``MOUNT_KEYS``, e.g. calibrate-depth's z, pitch, roll)
    that replace ``/tf_static``. Raises ``BagError`` when the bag has no usable image, no
    odometry/``/tf``, or odometry that covers none of the image stamps.
    """
    bag = Path(bag)
    with BagReader(bag) as reader:
        topics = reader.topics
    image_t, info_t = depth_topics(topics, bag, image_topic, info_topic)
    trajectory: Trajectory = poses(bag, base_frame=base_frame)
    if mount:
        bad = sorted(set(mount) - set(MOUNT_KEYS))
        if bad:
            raise BagError(f"camera mount keys {bad} are not among {', '.join(MOUNT_KEYS)}")
        values: dict[str, Any] = {k: float(v) for k, v in mount.items()}
        camera = dataclasses.replace(camera, **values)
    defaults = not mount and all(
        getattr(camera, k) == getattr(DepthCameraModel(), k) for k in MOUNT_KEYS
    )
    resolver = MountResolver(base_frame, camera, "camera", defaults)
    if not mount:  # calibrate-depth's values stand in for /tf_static (use_tf_static:=false)
        resolver.add(static_tree(bag).transforms())
    store = typestore()
    infos = _InfoMatcher(camera_info_tolerance_s)
    stamps: list[int] = []
    counts: list[np.ndarray] = []
    seen: list[np.ndarray] = []
    dropped: dict[str, int] = {}
    mount_text = "parameters (calibrate-depth)" if mount else "none"
    waiting = None  # an image before any CameraInfo, as the node holds it

    def refuse(reason: str) -> None:
        dropped[reason] = dropped.get(reason, 0) + 1

    def add(img) -> None:
        nonlocal mount_text
        t_ns = stamp_ns(img.header.stamp)
        info = infos.match(t_ns)
        m = resolver.resolve(img.header.frame_id)
        if not mount:
            mount_text = m.source + (f" ({m.problem})" if m.problem else "")
        try:
            depth, (fx, fy, cx, cy) = decode_depth_message(img, info)
            view = depth_to_counts(depth, fx, fy, cx, cy, m.model)
        except InputRejected as err:
            refuse(err.reason)
            return
        stamps.append(t_ns)
        counts.append(view)
        if visibility:
            seen.append(pack(depth_visibility(depth, fx, fy, cx, cy, m.model) | (view != 0)))

    with BagReader(bag) as reader:
        for msg in reader.messages([image_t, info_t]):
            if limit is not None and len(stamps) >= limit:
                break
            decoded = store.deserialize_cdr(msg.data, msg.msgtype)
            if msg.topic == info_t:
                infos.infos.append(decoded)
                if waiting is not None:
                    held, waiting = waiting, None
                    near = abs(stamp_ns(held.header.stamp) - stamp_ns(decoded.header.stamp))
                    if near <= infos.tolerance_ns:
                        add(held)
                    else:
                        refuse("camera_info_missing")
                continue
            if progress is not None:
                progress(1)
            if not infos.infos:
                if waiting is not None:
                    refuse("camera_info_missing")
                waiting = decoded
                continue
            add(decoded)
    if waiting is not None:
        refuse("camera_info_missing")
    if not stamps:
        raise BagError(
            f"bag '{bag}': no usable depth image on {image_t}"
            + (f" (refused: {dropped})" if dropped else "")
        )
    st = np.asarray(stamps, dtype=np.int64)
    p, known = poses_at(bag, trajectory, st, image_t, "image")
    grids = np.stack(counts).astype(COUNT_DTYPE)
    return BagScans(
        bag=bag,
        topic=image_t,
        stamps_ns=st,
        inputs=grids,
        views=grids,  # the same array: the camera's input is its whole view
        poses=p,
        known=known,
        mount=mount_text,
        trajectory_source=trajectory.source,
        dropped=dropped,
        visibility=np.stack(seen) if visibility else None,
    )
