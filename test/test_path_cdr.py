"""core.path_cdr: a Path's positions from its serialized bytes, checked against rclpy's own
serializer; the pose count is read and limited before any pose."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.serialization import serialize_message

from proxmap_ros.core.errors import InputRejected
from proxmap_ros.core.path_cdr import read_path


def make_path(xy, frame="odom", pose_frames=None, stamp=(12, 345)) -> Path:
    path = Path()
    path.header.frame_id = frame
    path.header.stamp.sec, path.header.stamp.nanosec = stamp
    for k, (x, y) in enumerate(xy):
        p = PoseStamped()
        p.header.frame_id = pose_frames[k] if pose_frames else frame
        p.pose.position.x, p.pose.position.y, p.pose.position.z = float(x), float(y), 7.0
        p.pose.orientation.z, p.pose.orientation.w = 0.6, 0.8
        path.poses.append(p)
    return path


@pytest.mark.parametrize("frame", ["", "m", "map", "odom", "base_link", "a_frame_of_17_chr"])
@pytest.mark.parametrize("n", [0, 1, 2, 7])
def test_positions_match_rclpys_serialization_for_every_padding(frame, n):
    xy = np.random.default_rng(n).normal(size=(n, 2)) * 100
    got = read_path(serialize_message(make_path(xy, frame)), max_poses=100)
    assert got.frame_id == frame and got.stamp_ns == 12 * 10**9 + 345
    np.testing.assert_array_equal(got.xy, xy.reshape(-1, 2))


def test_poses_with_frame_ids_of_differing_lengths_are_read_one_by_one():
    xy = np.arange(10.0).reshape(5, 2)
    frames = ["odom", "map", "", "a_long_frame_name", "odom"]
    got = read_path(serialize_message(make_path(xy, "odom", frames)), max_poses=5)
    np.testing.assert_array_equal(got.xy, xy)


def test_the_pose_count_is_limited_before_any_pose_is_read():
    data = serialize_message(make_path(np.zeros((50, 2))))
    with pytest.raises(InputRejected) as err:
        read_path(data, max_poses=49)
    assert err.value.reason == "plan_too_long" and "max_plan_poses" in err.value.detail
    # a forged count far beyond the bytes is malformed, and allocates nothing
    forged = bytearray(data)
    offset = 4 + 12 + 8  # encapsulation, stamp, length, "odom\0" padded to 8
    assert struct.unpack_from("<I", forged, offset)[0] == 50
    struct.pack_into("<I", forged, offset, 4_000_000_000)
    with pytest.raises(InputRejected) as err:
        read_path(bytes(forged), max_poses=2**32)
    assert err.value.reason == "plan_malformed"


@pytest.mark.parametrize("cut", [3, 19, 30, 100, -1])
def test_truncated_bytes_are_malformed_not_a_crash(cut):
    data = serialize_message(make_path(np.ones((3, 2))))
    with pytest.raises(InputRejected) as err:
        read_path(data[:cut], max_poses=10)
    assert err.value.reason == "plan_malformed"


def test_big_endian_and_unknown_encapsulations():
    # a hand-made big-endian CDR Path with frame "m" and two poses (1, 2), (3, 4)
    body = struct.pack(">iII2s", 1, 2, 2, b"m\0") + b"\0\0" + struct.pack(">I", 2)
    for x, y in ((1.0, 2.0), (3.0, 4.0)):
        body += struct.pack(">iII2s", 0, 0, 2, b"m\0")
        body += b"\0" * (-len(body) % 8)  # doubles align to 8: 6 bytes of padding, then 2
        body += struct.pack(">7d", x, y, 0.0, 0.0, 0.0, 0.0, 1.0)
    got = read_path(b"\x00\x00\x00\x00" + body, max_poses=10)
    assert got.frame_id == "m" and got.stamp_ns == 10**9 + 2
    np.testing.assert_array_equal(got.xy, [[1.0, 2.0], [3.0, 4.0]])
    with pytest.raises(InputRejected) as err:
        read_path(b"\x00\x0a\x00\x00" + body, max_poses=10)
    assert err.value.reason == "plan_encoding"


def test_a_100k_pose_plan_is_read_exactly():
    """(How fast: benchmarks/bench_plan.py.) The bytes: rclpy's for a one-pose path, then 99,999
    fixed-stride poses made with numpy (building 100,000 PoseStamped in Python takes seconds)."""
    n = 100_000
    xy = np.stack([np.arange(n) * 0.05, np.sin(np.arange(n))], axis=1)
    data = bytearray(serialize_message(make_path(xy[:1], "odom")))
    offset = 4 + 12 + 8  # encapsulation, stamp, length, "odom\0" padded to 8
    struct.pack_into("<I", data, offset, n)
    record = np.dtype(
        [("stamp", "<u4", 2), ("len", "<u4"), ("frame", "S5"), ("pad", "S7"), ("pose", "<f8", 7)]
    )
    rest = np.zeros(n - 1, dtype=record)
    rest["len"], rest["frame"], rest["pose"][:, :2] = 5, b"odom", xy[1:]
    np.testing.assert_array_equal(read_path(bytes(data) + rest.tobytes(), max_poses=n).xy, xy)
