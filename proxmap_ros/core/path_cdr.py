"""nav_msgs/Path positions straight from its CDR bytes, with the pose count checked first.

rclpy turns a Path into Python objects pose by pose, so a long plan would hold the speed
governor's only thread for seconds, with no cmd_vel out meanwhile. The governor needs only the
positions. It subscribes the plan raw (``raw=True``: the serialized
bytes), reads the pose count from the bytes before anything else, refuses a plan longer than it
allows, and reads the positions with numpy: a strided view when every pose's frame_id has the
same length (as every planner writes them), else a loop over the poses, which is still bounded
by the count limit.

The layout is the OMG CDR of the message (the encapsulation header names the byte order and
whether it is XCDR1, where 8-byte values align to 8, or plain XCDR2, where they align to 4;
offsets align relative to the end of that 4-byte header). Path is
``Header header; PoseStamped[] poses``; Header is ``int32 sec, uint32 nanosec, string frame_id``
(a uint32 length that counts the terminating NUL, then the characters); PoseStamped is a Header
and a Pose of seven float64 (position x, y, z, orientation x, y, z, w).
"""

from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

from .errors import InputRejected

__all__ = ["PathPositions", "read_path"]

# encapsulation id -> (numpy/struct byte order, largest alignment)
_ENCAPSULATIONS = {
    b"\x00\x00": (">", 8),
    b"\x00\x01": ("<", 8),  # CDR (XCDR1) BE / LE
    b"\x00\x06": (">", 4),
    b"\x00\x07": ("<", 4),
}  # plain XCDR2 BE / LE
_POSE_DOUBLES = 7
_MIN_POSE_BYTES = 12 + 1 + 8 * _POSE_DOUBLES  # stamp, length, a NUL, the pose (before padding)


class PathPositions(NamedTuple):
    frame_id: str
    stamp_ns: int
    xy: np.ndarray  # (N, 2) float64 positions of the poses, in the path's frame


def _malformed(why: str) -> InputRejected:
    return InputRejected("plan_malformed", f"the plan's serialized bytes are malformed: {why}")


def read_path(data: bytes, max_poses: int) -> PathPositions:
    """Frame, stamp and (N, 2) positions of a serialized nav_msgs/Path.

    Raises ``InputRejected``: ``'plan_too_long'`` (more than ``max_poses`` poses, found before
    any pose is read), ``'plan_encoding'`` (an encapsulation other than CDR / plain XCDR2) and
    ``'plan_malformed'`` (truncated, or lengths that do not fit the bytes).
    """
    buf = memoryview(data).cast("B")
    if len(buf) < 4 + 16:
        raise _malformed(f"{len(buf)} bytes")
    try:
        order, max_align = _ENCAPSULATIONS[bytes(buf[:2])]
    except KeyError:
        raise InputRejected(
            "plan_encoding",
            f"the plan's CDR encapsulation {bytes(buf[:2]).hex()} is not CDR or plain XCDR2",
        ) from None
    body = buf[4:]
    size = len(body)
    u32 = struct.Struct(order + "I")
    f64x2 = struct.Struct(order + "dd")

    def align(offset: int, n: int) -> int:
        n = min(n, max_align)
        return (offset + n - 1) // n * n

    def string_end(offset: int) -> int:
        """Offset after the string at ``offset`` (a uint32 length including the NUL, then
        chars)."""
        if offset + 4 > size:
            raise _malformed("a string runs past the end")
        length: int = u32.unpack_from(body, offset)[0]
        end = offset + 4 + length
        if length < 1 or end > size:
            raise _malformed(f"a string of {length} bytes does not fit")
        return end

    sec, nanosec = struct.unpack_from(order + "iI", body, 0)
    frame_end = string_end(8)
    frame_id = bytes(body[12 : frame_end - 1]).decode("utf-8", errors="replace")
    offset = align(frame_end, 4)
    if offset + 4 > size:
        raise _malformed("no pose count")
    count = u32.unpack_from(body, offset)[0]
    offset += 4
    if count > max_poses:
        raise InputRejected(
            "plan_too_long",
            f"the plan has {count} poses, more than the {max_poses} allowed (max_plan_poses)",
        )
    if count * _MIN_POSE_BYTES > size - offset:  # a forged count must not size an allocation
        raise _malformed(f"{count} poses cannot fit in {size - offset} bytes")
    xy = np.empty((count, 2), dtype=np.float64)

    def pose(offset: int) -> tuple[int, int]:
        """(offset after the pose at ``offset``, its frame_id's length field); checks the
        bounds."""
        offset = align(offset, 4)
        end = string_end(offset + 8)
        doubles = align(end, 8)
        if doubles + 8 * _POSE_DOUBLES > size:
            raise _malformed("a pose runs past the end")
        return doubles + 8 * _POSE_DOUBLES, end - offset - 12

    if count == 0:
        return PathPositions(frame_id, sec * 1_000_000_000 + nanosec, xy)
    offset, _ = pose(offset)
    xy[0] = f64x2.unpack_from(body, offset - 8 * _POSE_DOUBLES)
    if count > 1 and offset % max_align == 0:
        # every later pose starts aligned: with one frame_id length they sit at a fixed stride
        nxt, name_len = pose(offset)
        stride = nxt - offset
        rest = count - 1
        if offset + rest * stride <= size:
            lengths = np.ndarray(
                (rest,), dtype=order + "u4", buffer=body, offset=offset + 8, strides=(stride,)
            )
            if (lengths == name_len).all():
                first = nxt - 8 * _POSE_DOUBLES
                for col in (0, 1):
                    xy[1:, col] = np.ndarray(
                        (rest,),
                        dtype=order + "f8",
                        buffer=body,
                        offset=first + 8 * col,
                        strides=(stride,),
                    )
                return PathPositions(frame_id, sec * 1_000_000_000 + nanosec, xy)
    for k in range(1, count):  # frame_ids of differing lengths: pose by pose
        offset, _ = pose(offset)
        xy[k] = f64x2.unpack_from(body, offset - 8 * _POSE_DOUBLES)
    return PathPositions(frame_id, sec * 1_000_000_000 + nanosec, xy)
