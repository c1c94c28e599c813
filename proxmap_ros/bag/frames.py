"""Frames and poses read from the bag file itself: ``/tf_static``, ``/tf`` and odometry. No rclpy.

The offline bag tools need no ROS graph: rosbags' Jazzy typestore knows ``tf2_msgs``, so they
decode ``/tf`` and ``/tf_static`` straight from the file, and odometry the same way, so this
module works without rclpy (and without the generated tf2_msgs of a pip install).

- ``static_tree(bag)``: every ``tf2_msgs/msg/TFMessage`` on ``/tf_static`` as a ``StaticTree``.
- ``poses(bag, odom_frame, base_frame)``: the robot's planar trajectory (stamp, x, y, yaw) from
  the first ``nav_msgs/msg/Odometry`` topic, else from ``/tf`` (``odom -> base_link``, composed
  through ``/tf`` chains such as ``map -> odom -> base_link`` is not attempted: the motion ground
  truth only needs a smooth local trajectory, which odometry is).
- ``Trajectory.at(stamp)``: the pose interpolated at a sensor stamp, or None outside the
  recorded span (with a tolerance): a frame whose pose is unknown gets no motion ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.stamps import stamp_ns
from ..core.tf_tree import StaticTree, transforms_from_msg
from ..core.transforms import yaw_from_quaternion
from .io import BagError, BagReader, typestore

__all__ = ["TF_TYPE", "ODOM_TYPE", "Trajectory", "static_tree", "poses", "sensor_frame"]

TF_TYPE = "tf2_msgs/msg/TFMessage"
ODOM_TYPE = "nav_msgs/msg/Odometry"


def _decode(data: bytes, msgtype: str):
    try:
        return typestore().deserialize_cdr(data, msgtype)
    except Exception as err:  # noqa: BLE001 - rosbags raises assorted errors on bad CDR
        raise BagError(
            f"a {msgtype} message in the bag cannot be decoded: {type(err).__name__}: {err}"
        ) from err


def static_tree(bag: str | Path, topic: str = "/tf_static") -> StaticTree:
    """The bag's static transforms (an empty tree when the bag has no ``topic``)."""
    tree = StaticTree()
    with BagReader(bag) as reader:
        info = reader.topics.get(topic)
        if info is None or info.msgtype != TF_TYPE:
            return tree
        for m in reader.messages([topic]):
            for t in transforms_from_msg(_decode(m.data, TF_TYPE)):
                tree.add(t)
    return tree


def sensor_frame(bag: str | Path, topic: str) -> str | None:
    """``header.frame_id`` of the first message on ``topic`` (decoded with the typestore)."""
    with BagReader(bag) as reader:
        info = reader.topics.get(topic)
        if info is None:
            return None
        for m in reader.messages([topic]):
            return str(_decode(m.data, info.msgtype).header.frame_id)
    return None


@dataclass(frozen=True)
class Trajectory:
    """Planar robot poses by stamp, sorted; ``source`` says where they came from."""

    stamps_ns: np.ndarray  # (N,) int64
    xyyaw: np.ndarray  # (N, 3) float64, yaw unwrapped so interpolation never crosses +-pi
    source: str
    frame: str  # the odometry frame the poses are in
    max_gap_s: float = 1.0  # interpolate only between poses at most this far apart in time

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def at(self, stamp_ns: int) -> np.ndarray | None:
        """(x, y, yaw) at ``stamp_ns`` by linear interpolation; None outside the recorded span or
        across a gap longer than ``max_gap_s`` (the pose there is not known)."""
        s = self.stamps_ns
        if not len(s) or stamp_ns < s[0] or stamp_ns > s[-1]:
            return None
        k = int(np.searchsorted(s, stamp_ns))
        if k < len(s) and s[k] == stamp_ns:
            return self.xyyaw[k].copy()
        a, b = k - 1, k
        if (s[b] - s[a]) / 1e9 > self.max_gap_s:
            return None
        w = (stamp_ns - s[a]) / (s[b] - s[a])
        return (1 - w) * self.xyyaw[a] + w * self.xyyaw[b]


def _trajectory(stamps, xyyaw, source, frame, max_gap_s) -> Trajectory:
    order = np.argsort(np.asarray(stamps, dtype=np.int64), kind="stable")
    st = np.asarray(stamps, dtype=np.int64)[order]
    p = np.asarray(xyyaw, dtype=np.float64).reshape(-1, 3)[order]
    keep = np.concatenate([[True], np.diff(st) > 0]) if len(st) else np.zeros(0, bool)
    st, p = st[keep], p[keep]
    if len(p):
        p[:, 2] = np.unwrap(p[:, 2])
    return Trajectory(stamps_ns=st, xyyaw=p, source=source, frame=frame, max_gap_s=max_gap_s)


def poses(
    bag: str | Path,
    base_frame: str = "base_link",
    odom_topic: str | None = None,
    max_gap_s: float = 1.0,
) -> Trajectory:
    """The robot's trajectory from the bag's odometry (header stamps), else from ``/tf``.

    Raises ``BagError`` naming what the bag has when it holds neither.
    """
    with BagReader(bag) as reader:
        topics = reader.topics
        odom = (
            [odom_topic]
            if odom_topic
            else sorted(t for t, i in topics.items() if i.msgtype == ODOM_TYPE)
        )
        if odom_topic and (odom_topic not in topics or topics[odom_topic].msgtype != ODOM_TYPE):
            raise BagError(
                f"bag '{reader.path}' has no {ODOM_TYPE} topic '{odom_topic}' "
                f"(it has {', '.join(f'{t} ({i.msgtype})' for t, i in sorted(topics.items()))})"
            )
        stamps, values, frame = [], [], ""
        if odom:
            for m in reader.messages(odom[:1]):
                msg = _decode(m.data, ODOM_TYPE)
                p, q = msg.pose.pose.position, msg.pose.pose.orientation
                stamps.append(stamp_ns(msg.header.stamp))
                values.append((p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)))
                frame = msg.header.frame_id
            return _trajectory(stamps, values, f"odometry {odom[0]}", frame, max_gap_s)
        if "/tf" in topics and topics["/tf"].msgtype == TF_TYPE:
            for m in reader.messages(["/tf"]):
                msg = _decode(m.data, TF_TYPE)
                for ts in msg.transforms:
                    if ts.child_frame_id.lstrip("/") != base_frame:
                        continue
                    tr, q = ts.transform.translation, ts.transform.rotation
                    stamps.append(stamp_ns(ts.header.stamp))
                    values.append((tr.x, tr.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)))
                    frame = ts.header.frame_id
            if stamps:
                return _trajectory(
                    stamps, values, f"/tf ({frame} -> {base_frame})", frame, max_gap_s
                )
        raise BagError(
            f"bag '{reader.path}' has no odometry ({ODOM_TYPE}) and no /tf with {base_frame}: "
            f"the robot's motion is unknown (it has "
            f"{', '.join(f'{t} ({i.msgtype})' for t, i in sorted(topics.items()))})"
        )


def angle_diff(a: float, b: float) -> float:
    return math.atan2(math.sin(a - b), math.cos(a - b))
