"""Rigid transforms in the REP-103 convention (x forward, y left, z up; yaw about +z).

Small and explicit on purpose: there is no tf2 in a pip install, so the nodes relate frames with
these functions and the latest ``nav_msgs/Odometry``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike


def rotation_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """3x3 rotation R = Rz(yaw) Ry(pitch) Rx(roll) (fixed-axis roll, then pitch, then yaw)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def pose_matrix(
    x: float = 0.0,
    y: float = 0.0,
    z: float = 0.0,
    roll: float = 0.0,
    pitch: float = 0.0,
    yaw: float = 0.0,
) -> np.ndarray:
    """4x4 homogeneous transform of a frame placed at (x, y, z) with the given roll/pitch/yaw."""
    t = np.eye(4)
    t[:3, :3] = rotation_rpy(roll, pitch, yaw)
    t[:3, 3] = (x, y, z)
    return t


# camera_link (x forward, y left, z up) -> optical frame (z forward, x right, y down), REP-103
OPTICAL_FROM_BODY = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
BODY_FROM_OPTICAL = OPTICAL_FROM_BODY.T


#: How far from unit length a quaternion may be and still be read (after normalising): float32
#: drivers and integrators drift a little; anything further off is a bug, not a heading.
QUATERNION_NORM_TOLERANCE = 0.1


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Yaw of a unit quaternion (x, y, z, w); ``planar_yaw`` checks and normalises first."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def planar_yaw(
    x: float, y: float, z: float, w: float, tolerance: float = QUATERNION_NORM_TOLERANCE
) -> float:
    """Yaw of a quaternion from a message, normalised; ValueError if it is not a rotation.

    REP-103 orientations are unit quaternions. The yaw formula is only right for unit ones
    ((0, 0, 0.5, 0.5) would read 45 degrees instead of 90), so a slightly-off quaternion is
    normalised, and one whose norm is non-finite, zero or off by more than ``tolerance`` is refused
    rather than guessed: a heading that is wrong turns every path the governor checks.
    """
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or abs(n - 1.0) > tolerance:
        raise ValueError(
            f"orientation ({x:.6g}, {y:.6g}, {z:.6g}, {w:.6g}) has norm {n:.6g}, "
            f"not 1 (tolerance {tolerance})"
        )
    return yaw_from_quaternion(x / n, y / n, z / n, w / n)


def quaternion_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation about +z."""
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


def se2_inverse_apply(pose_xyyaw: tuple[float, float, float], points_xy: ArrayLike) -> np.ndarray:
    """Express world points (N, 2) in the frame of a planar pose (x, y, yaw) given in that
    world."""
    px, py, yaw = pose_xyyaw
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(points_xy, dtype=np.float64) - (px, py)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def se2_apply(pose_xyyaw: tuple[float, float, float], points_xy: ArrayLike) -> np.ndarray:
    """Map points (N, 2) given in the frame of a planar pose into the pose's parent frame."""
    px, py, yaw = pose_xyyaw
    c, s = math.cos(yaw), math.sin(yaw)
    p = np.asarray(points_xy, dtype=np.float64)
    return np.stack(
        [px + c * p[..., 0] - s * p[..., 1], py + s * p[..., 0] + c * p[..., 1]], axis=-1
    )
