"""A depth camera's mount from the floor it sees: RANSAC plane fit -> height, pitch and roll. Pure
numpy.

A wrong mount is silent in the counts: frames from a camera held higher and pitched further down
than the defaults (0.5 m, level) say put the floor below the grid's floor plane, so it all counts
as obstacle. The floor itself says where the camera is: in the
optical frame it is a plane ``n . p + d = 0``; with ``n`` the floor's up normal, ``d`` is the
camera's height above it and ``n`` fixes pitch and roll (yaw, x and y are not observable from a
floor and stay as they are).

Conventions are ``core.transforms``' and ``core.depth``'s: the camera body frame (x forward, y
left, z up) is placed in ``base_link`` by R = Rz(yaw) Ry(pitch) Rx(roll), positive pitch looks
down, and the floor is base_link's z = 0. The up normal in the body frame is then
``u = R^T e_z = (-sin p, sin r cos p, cos r cos p)``, so ``pitch = asin(-u_x)`` and
``roll = atan2(u_y, u_z)``.

Which plane is the floor: the one with the most inliers among the planes below the camera whose
up normal lies within ``max_tilt`` of the image's up direction (optical -y). That assumes a camera
mounted roughly upright (|pitch|, |roll| < 60 degrees by default), which every forward-looking
navigation camera is; it keeps a large wall in front of the camera from being taken for the floor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .transforms import BODY_FROM_OPTICAL

__all__ = ["FloorFit", "optical_points", "fit_floor", "mount_from_floor", "combine_fits"]


@dataclass(frozen=True)
class FloorFit:
    """One frame's floor plane in the optical frame and the mount it implies."""

    normal: tuple[float, float, float]  # unit up normal of the floor, optical frame
    height: float  # m, camera above the floor
    pitch: float  # rad, positive looks down
    roll: float  # rad
    inliers: int
    points: int  # points the fit was drawn from

    @property
    def inlier_fraction(self) -> float:
        return self.inliers / self.points if self.points else 0.0


def optical_points(
    depth_m: ArrayLike,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    min_range: float = 0.1,
    max_range: float = 10.0,
    stride: int = 4,
) -> np.ndarray:
    """(N, 3) float64 optical-frame points of every ``stride``-th pixel (rows and columns) with a
    depth in range; a 640x480 frame at stride 4 gives at most 19200 points."""
    depth = np.asarray(depth_m, dtype=np.float64)[::stride, ::stride]
    pixel = np.indices(depth.shape, dtype=np.float64) * stride  # (row, column) of each pixel kept
    v, u = pixel[0], pixel[1]
    ok = np.isfinite(depth) & (depth >= min_range) & (depth <= max_range)
    z = depth[ok]
    return np.stack([(u[ok] - cx) / fx * z, (v[ok] - cy) / fy * z, z], axis=1)


def mount_from_floor(normal_optical: ArrayLike, height: float) -> tuple[float, float, float]:
    """(height, pitch, roll) of the camera body frame from the floor's up normal (optical
    frame)."""
    u = BODY_FROM_OPTICAL @ (
        np.asarray(normal_optical, dtype=np.float64) / np.linalg.norm(normal_optical)
    )
    pitch = math.asin(float(np.clip(-u[0], -1.0, 1.0)))
    roll = math.atan2(float(u[1]), float(u[2]))
    return float(height), pitch, roll


def fit_floor(
    points: np.ndarray,
    rng: np.random.Generator,
    iterations: int = 200,
    inlier_m: float = 0.02,
    max_tilt: float = math.radians(60.0),
    min_inliers: int = 200,
) -> FloorFit | None:
    """RANSAC over ``points`` (optical frame), then a least-squares refit on the inliers.

    Returns None when no admissible plane (module doc) has ``min_inliers`` inliers.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    if n < max(3, min_inliers):
        return None
    image_up = np.array([0.0, -1.0, 0.0])  # optical -y
    cos_tilt = math.cos(max_tilt)
    best, best_count = None, min_inliers - 1
    samples = rng.integers(0, n, (iterations, 3))
    a, b, c = pts[samples[:, 0]], pts[samples[:, 1]], pts[samples[:, 2]]
    normals = np.cross(b - a, c - a)
    norm = np.linalg.norm(normals, axis=1)
    good = norm > 1e-9
    normals[good] /= norm[good, None]
    # orient each normal towards the camera (the origin): then d > 0 is the camera's height
    d = -(normals * a).sum(axis=1)
    flip = d < 0
    normals[flip] *= -1
    d[flip] *= -1
    good &= normals @ image_up >= cos_tilt
    for k in np.flatnonzero(good):
        count = int((np.abs(pts @ normals[k] + d[k]) <= inlier_m).sum())
        if count > best_count:
            best, best_count = k, count
    if best is None:
        return None
    inliers = pts[np.abs(pts @ normals[best] + d[best]) <= inlier_m]
    centre = inliers.mean(axis=0)
    normal = np.linalg.svd(inliers - centre, full_matrices=False)[2][-1]
    if normal @ centre > 0:  # towards the camera
        normal = -normal
    height = float(-(normal @ centre))
    if height <= 0 or normal @ image_up < cos_tilt:
        return None
    count = int((np.abs(pts @ normal + height) <= inlier_m).sum())
    h, pitch, roll = mount_from_floor(normal, height)
    return FloorFit(
        normal=(float(normal[0]), float(normal[1]), float(normal[2])),
        height=h,
        pitch=pitch,
        roll=roll,
        inliers=count,
        points=n,
    )


def combine_fits(fits: list[FloorFit], min_inlier_fraction: float = 0.2) -> dict[str, float]:
    """The mount over many frames: the median height, pitch and roll of the frames whose floor
    holds at least ``min_inlier_fraction`` of their points (a frame looking at a wall close up has
    little floor), with the spread (median absolute deviation) of each."""
    used = [f for f in fits if f.inlier_fraction >= min_inlier_fraction]
    out: dict[str, float] = {"frames_fitted": len(fits), "frames_used": len(used)}
    if not used:
        return out
    for name in ("height", "pitch", "roll"):
        v = np.array([getattr(f, name) for f in used])
        med = float(np.median(v))
        out[name] = med
        out[f"{name}_mad"] = float(np.median(np.abs(v - med)))
    out["inlier_fraction"] = float(np.median([f.inlier_fraction for f in used]))
    return out
