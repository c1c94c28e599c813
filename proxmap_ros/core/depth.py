"""Depth image -> proximal-grid evidence counts (the paper's Data Collection, height-filtered).

Every valid pixel is back-projected with the pinhole intrinsics of CameraInfo K, moved into
``base_link`` with the camera's mounting pose, and classified by its height z above the floor
plane of ``base_link``: within ``floor_tolerance`` of z = 0 it is floor (free, -1); above
``max_obstacle_height`` it is ceiling or something the robot passes under (ignored); anything else
(including points below the floor, e.g. a drop) is an obstacle (+1). The paper separates floor and
ceiling by segmentation and notes that height filtering after re-projection can replace it; on a
robot only the height is available. Points are binned into the grid and each cell's total is
clipped to the count range afterwards, as in the paper.

Range limits apply to the depth value (distance along the optical axis), which is what depth
sensors specify. The camera pose is that of its *body* frame (x forward, y left, z up, REP-103);
the optical frame (z forward, x right, y down) in which images are defined is applied here, so a
level forward-looking camera has roll = pitch = yaw = 0.

Per frame the cost is a handful of float32 array operations per pixel: the ray of every pixel,
already rotated into ``base_link`` and scaled to grid cells, is cached per (K, image size, model).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np

from .errors import InputRejected
from .grid import PROXIMAL_GRID, GridGeometry, clip_counts
from .transforms import BODY_FROM_OPTICAL, pose_matrix

ENCODINGS = ("16UC1", "32FC1")

_MM_TO_M = np.float32(0.001)
# 16UC1 millimetres -> metres, 0 (no reading) -> NaN, as one table lookup
_MM_LUT = np.arange(65536, dtype=np.float32) * _MM_TO_M
_MM_LUT[0] = np.nan


def decode_depth_image(data, encoding: str, height: int, width: int, step: int,
                       is_bigendian: bool) -> np.ndarray:
    """A sensor_msgs/Image payload as (height, width) float32 metres, NaN where invalid.

    16UC1 is millimetres with 0 = no reading; 32FC1 is metres with NaN/inf = no reading (REP-118).
    ``step`` (bytes per row, may include padding) and the byte order are honoured.
    """
    if encoding not in ENCODINGS:
        raise InputRejected("encoding", f"depth encoding {encoding!r} is not supported "
                                        f"(use {' or '.join(ENCODINGS)})")
    bpp = 2 if encoding == "16UC1" else 4
    height, width, step = int(height), int(width), int(step)
    if height <= 0 or width <= 0:
        raise InputRejected("image_size", f"image is {width}x{height}")
    if step < width * bpp:
        raise InputRejected("image_size", f"step {step} is shorter than a row of {width} {encoding} pixels")
    buf = np.frombuffer(data, dtype=np.uint8) if not isinstance(data, np.ndarray) else data.reshape(-1).view(np.uint8)
    if buf.size < height * step:
        raise InputRejected("image_size", f"{buf.size} bytes of data for a {width}x{height} image "
                                          f"with step {step} (needs {height * step})")
    order = ">" if is_bigendian else "<"
    dtype = np.dtype(f"{order}u2" if bpp == 2 else f"{order}f4")
    pixels = np.ndarray((height, width), dtype=dtype, buffer=buf, offset=0, strides=(step, bpp))
    if bpp == 2:
        return _MM_LUT[pixels]
    depth = pixels.astype(np.float32)
    depth[~np.isfinite(depth)] = np.nan
    return depth


def check_camera_info(k, width: int, height: int, image_width: int, image_height: int):
    """(fx, fy, cx, cy) from CameraInfo K (row-major 3x3), checked against the image it serves.

    A CameraInfo whose width/height are 0 (unset by some drivers) is not checked for size.
    """
    k = np.asarray(k, dtype=np.float64).ravel()
    if k.size != 9 or not np.isfinite(k).all():
        raise InputRejected("camera_info", f"K must be 9 finite numbers, got {k.size} values")
    fx, fy, cx, cy = float(k[0]), float(k[4]), float(k[2]), float(k[5])
    if fx <= 0.0 or fy <= 0.0:
        raise InputRejected("camera_info", f"focal lengths fx={fx}, fy={fy} must be positive "
                                           "(an all-zero K means the camera is uncalibrated)")
    if (int(width), int(height)) != (0, 0) and (int(width), int(height)) != (int(image_width), int(image_height)):
        raise InputRejected("size_mismatch", f"CameraInfo is for {width}x{height} but the image is "
                                             f"{image_width}x{image_height}")
    return fx, fy, cx, cy


@dataclass(frozen=True)
class DepthCameraModel:
    """Camera mounting (body frame in base_link) and the height classes of its points."""

    x: float = 0.0  # m
    y: float = 0.0
    z: float = 0.5  # the paper's camera height
    roll: float = 0.0  # rad, body frame (x forward); optical convention applied inside
    pitch: float = 0.0
    yaw: float = 0.0
    floor_tolerance: float = 0.05  # m; |z| below this is floor
    max_obstacle_height: float = 1.0  # m; points above are ceiling / passable, ignored
    min_range: float = 0.1  # m, on the depth value
    max_range: float = 10.0
    geometry: GridGeometry = field(default=PROXIMAL_GRID)

    def __post_init__(self) -> None:
        if not (self.floor_tolerance >= 0.0 and self.max_obstacle_height > self.floor_tolerance):
            raise ValueError("need 0 <= floor_tolerance < max_obstacle_height")
        if not (0.0 <= self.min_range < self.max_range):
            raise ValueError("need 0 <= min_range < max_range")

    def base_from_optical(self) -> np.ndarray:
        """4x4 transform of optical-frame points into base_link."""
        t = pose_matrix(self.x, self.y, self.z, self.roll, self.pitch, self.yaw)
        t[:3, :3] = t[:3, :3] @ BODY_FROM_OPTICAL
        return t


@dataclass(frozen=True)
class _PixelRays:
    """Per pixel, a base_link point moves by these per metre of depth (float32, flat)."""

    ray_x: np.ndarray  # m per m of depth
    ray_y: np.ndarray
    ray_z: np.ndarray
    col_rate: np.ndarray  # grid columns per m of depth
    row_rate: np.ndarray  # grid rows per m of depth
    col0: float  # grid column of the camera centre
    row0: float


@functools.lru_cache(maxsize=8)
def _pixel_rays(fx: float, fy: float, cx: float, cy: float, height: int, width: int,
                model: DepthCameraModel) -> _PixelRays:
    u = np.arange(width, dtype=np.float64)
    v = np.arange(height, dtype=np.float64)
    a = np.broadcast_to((u - cx) / fx, (height, width)).ravel()
    b = np.broadcast_to(((v - cy) / fy)[:, None], (height, width)).ravel()
    rot = model.base_from_optical()[:3, :3]
    rays = rot[:, 0:1] * a + rot[:, 1:2] * b + rot[:, 2:3]  # optical (a, b, 1) per unit depth
    geo = model.geometry
    return _PixelRays(ray_x=rays[0].astype(np.float32), ray_y=rays[1].astype(np.float32),
                      ray_z=rays[2].astype(np.float32),
                      col_rate=(rays[0] / geo.resolution).astype(np.float32),
                      row_rate=(rays[1] / geo.resolution).astype(np.float32),
                      col0=(model.x - geo.origin_x) / geo.resolution,
                      row0=(model.y - geo.origin_y) / geo.resolution)


def _checked_depth(depth_m, fx, fy, cx, cy, model: DepthCameraModel):
    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.ndim != 2:
        raise InputRejected("image_size", f"depth must be a 2-D image, got shape {depth.shape}")
    if not (fx > 0.0 and fy > 0.0 and math.isfinite(fx) and math.isfinite(fy)
            and math.isfinite(cx) and math.isfinite(cy)):
        raise InputRejected("camera_info", f"bad intrinsics fx={fx} fy={fy} cx={cx} cy={cy}")
    rays = _pixel_rays(float(fx), float(fy), float(cx), float(cy), depth.shape[0], depth.shape[1], model)
    flat = depth.ravel()
    in_range = (flat >= model.min_range) & (flat <= model.max_range)  # NaN is never in range
    return flat, in_range, rays


def depth_to_points(depth_m, fx: float, fy: float, cx: float, cy: float,
                    model: DepthCameraModel = DepthCameraModel()) -> np.ndarray:
    """(N, 3) float32 base_link points of the pixels with a depth inside the range limits.

    Pixels are taken row by row; invalid and out-of-range pixels are left out.
    """
    flat, in_range, rays = _checked_depth(depth_m, fx, fy, cx, cy, model)
    d = flat[in_range]
    return np.stack([np.float32(model.x) + d * rays.ray_x[in_range],
                     np.float32(model.y) + d * rays.ray_y[in_range],
                     np.float32(model.z) + d * rays.ray_z[in_range]], axis=1)


def depth_to_counts(depth_m, fx: float, fy: float, cx: float, cy: float,
                    model: DepthCameraModel = DepthCameraModel()) -> np.ndarray:
    """(size, size) int8 evidence counts of one depth image in metres (NaN = invalid).

    Raises ``InputRejected('all_invalid')`` when no pixel has a finite depth at all (a blind or
    disconnected sensor); pixels that are merely out of range or outside the grid just add nothing.
    """
    flat, in_range, rays = _checked_depth(depth_m, fx, fy, cx, cy, model)
    # (the isfinite pass is only paid when no pixel is in range)
    if not in_range.any() and not np.isfinite(flat).any():
        raise InputRejected("all_invalid", f"none of the {flat.size} depth pixels is valid")
    geo = model.geometry
    size = geo.size
    z = np.float32(model.z) + flat * rays.ray_z
    col = np.float32(rays.col0) + flat * rays.col_rate
    row = np.float32(rays.row0) + flat * rays.row_rate
    keep = in_range & (z <= model.max_obstacle_height)
    keep &= (col >= 0) & (col < size) & (row >= 0) & (row < size)
    col, row, z = col[keep], row[keep], z[keep]
    # non-negative here, so truncation is floor; bin index 2 * cell + (1 if obstacle else 0)
    cell = row.astype(np.int32) * size + col.astype(np.int32)
    obstacle = np.abs(z) >= model.floor_tolerance
    tally = np.bincount(2 * cell + obstacle, minlength=2 * size * size).reshape(-1, 2)
    return clip_counts((tally[:, 1] - tally[:, 0]).reshape(geo.shape))
