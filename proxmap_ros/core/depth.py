"""Depth image -> proximal-grid evidence counts (the paper's Data Collection, height-filtered).

Every valid pixel is back-projected with the pinhole intrinsics of CameraInfo K, moved into
``base_link`` with the camera's mounting pose, and classified by its height z above the floor
plane of ``base_link``: within ``floor_tolerance`` of z = 0 it is floor (free, -1); above
``max_obstacle_height`` it is ceiling or something the robot passes under (ignored); anything else
(including points below the floor, e.g. a drop) is an obstacle (+1). The paper separates floor and
ceiling by segmentation and notes that height filtering after re-projection can replace it; on a
robot only the height is available. Points are binned into the grid and each cell's total is
clipped to the count range afterwards, as in the paper.

Floor fill (``DepthCameraModel.floor_fill``, on by default). A camera samples the floor in image
rows, and beyond about 1-1.5 m two neighbouring rows land more than one 2 cm cell apart (at 4 m
from a 0.5 m high camera with 160 rows over 90 degrees, about 15 cells), so pure point counting
leaves the floor striped: free rows with unknown cells between them. But the camera saw that floor:
the rays between two neighbouring floor pixels hit the floor between their points (if anything
stood there, some pixel would have hit it). So the floor area enclosed by four neighbouring floor
pixels (a 2x2 block) is free too, which is the depth counterpart of the laser's visibility polygon.
A cell is filled only if its floor point does not lie behind the surface that the block's four
depths interpolate (bilinearly) to along the cell's ray: the bottom few centimetres of a wall lie
within the floor tolerance, and a block of them would otherwise "see" floor behind or inside the
wall. A flat floor's depth is convex across rows, so the interpolation never cuts real floor
short; over the crease where floor meets a wall it does, so up to one row spacing in front of a
wall may stay unknown, the safe side. Only cells that got no point at all are filled, with -1
each per image, so the fill never weakens or cancels a measured obstacle and a cell's free
evidence does not depend on how many pixels cover it. The floor is the plane z = 0 of
``base_link``; a block that straddles an obstacle edge has a non-floor corner and stays
unfilled. Which block of pixels covers which cell is a
property of the camera geometry alone (a homography of the floor plane), so it is cached with the
rays, and a frame costs a gather of four depths per cell (about 0.5 ms at 640x480). With
``floor_fill`` off the counting is exactly the paper's.

Range limits apply to the depth value (distance along the optical axis), which is what depth
sensors specify. The camera pose is that of its *body* frame (x forward, y left, z up, REP-103);
the optical frame (z forward, x right, y down) in which images are defined is applied here, so a
level forward-looking camera has roll = pitch = yaw = 0.

Per frame the cost is a handful of float32 array operations per pixel: the ray of every pixel,
already rotated into ``base_link`` and scaled to grid cells, and the depth interval in which its
point is kept (in range, under the height limit, inside the grid) or counts as floor, are cached
per (K, image size, model) in a ``core.cache.GeometryCache`` (bounded in bytes; the node passes
its own, with a rebuild budget): about 13 MB and 80-180 ms to build per 640x480 camera, and both
grow with the pixel count, which the node therefore limits. The binning is
``core.grid.accumulate``'s rule (sum per cell, then clip) done with one unweighted ``bincount``
over ``2 * cell + is_obstacle``, which is several times faster than a weighted bincount of 300k
points; a test checks the two agree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from .cache import MIB, GeometryCache
from .depth_image import check_camera_info as check_camera_info
from .depth_image import check_image_size as check_image_size
from .depth_image import check_intrinsics as check_intrinsics
from .depth_image import decode_depth_image as decode_depth_image
from .errors import InputRejected
from .floor_check import FLOOR_CHECK_FRAMES as FLOOR_CHECK_FRAMES
from .floor_check import FLOOR_CHECK_ROWS as FLOOR_CHECK_ROWS
from .floor_check import FloorCheck as FloorCheck
from .grid import PROXIMAL_GRID, GridGeometry, clip_counts
from .params import Param, ParamTable, from_field
from .transforms import BODY_FROM_OPTICAL, pose_matrix

# the image decoding and the mount check live in their own modules; their names stay importable
# from here, where the mapper's callers have always found them
__all__ = [
    "DEFAULT_CACHE",
    "DEPTH_PARAMETERS",
    "FLOOR_CHECK_FRAMES",
    "FLOOR_CHECK_ROWS",
    "DepthCameraModel",
    "FloorCheck",
    "check_camera_info",
    "check_image_size",
    "check_intrinsics",
    "decode_depth_image",
    "depth_to_counts",
    "depth_to_points",
    "floor_blocks",
    "lower_image_obstacle_share",
]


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
    floor_fill: bool = True  # free the floor between neighbouring floor pixels (module docstring)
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


def _row(path: str, name: str, description: str, **kw: Any) -> Param:
    return from_field(DepthCameraModel, path, name, description, read_only=True, **kw)


_TURNS = {"roll": "roll", "pitch": "pitch (positive looks down)", "yaw": "yaw"}

#: The occupancy_mapper's ``camera.*`` and ``depth.*`` parameters (``input: depth``) that fill
#: ``DepthCameraModel``; all fixed at start-up, since they shape the cached per-pixel rays. The
#: mount is the camera's body frame (x forward, y left, z up), not its optical frame.
DEPTH_PARAMETERS = ParamTable(
    (
        *(
            _row(
                a,
                f"camera.{a}",
                f"camera body frame origin in base_link, {a} [m]",
                min_value=-10.0,
                max_value=10.0,
            )
            for a in ("x", "y", "z")
        ),
        *(
            _row(
                a,
                f"camera.{a}",
                f"camera body frame (x forward, not optical) {text} in base_link [rad]",
                min_value=-math.pi,
                max_value=math.pi,
            )
            for a, text in _TURNS.items()
        ),
        _row(
            "floor_tolerance",
            "depth.floor_tolerance",
            "points within this height of the floor (z = 0 in base_link) are free floor [m]",
            min_value=0.0,
            max_value=1.0,
        ),
        _row(
            "max_obstacle_height",
            "depth.max_obstacle_height",
            "points higher than this are ignored (ceiling, things the robot passes under) [m]",
            min_value=0.0,
            max_value=10.0,
        ),
        _row(
            "min_range",
            "depth.min_range",
            "depth values below this are ignored [m]",
            min_value=0.0,
            max_value=100.0,
        ),
        _row(
            "max_range",
            "depth.max_range",
            "depth values above this are ignored [m]",
            min_value=0.0,
            max_value=100.0,
        ),
        _row(
            "floor_fill",
            "depth.floor_fill",
            "also free the floor between neighbouring floor pixels (the image samples the floor "
            "in rows that land several cells apart at range); false = floor points only, as the "
            "paper",
        ),
    ),
    DepthCameraModel,
)


@dataclass(frozen=True)
class _PixelRays:
    """What a frame needs per pixel, precomputed for one (K, image size, model); flat float32.

    A pixel's point moves along a fixed ray as its depth d grows, so every test on the point
    (range, height limit, inside the grid, floor band) is a test of d against an interval that
    is the same for every frame. Per frame only those comparisons and the cell index remain.
    """

    ray_x: np.ndarray  # base_link m per m of depth
    ray_y: np.ndarray
    ray_z: np.ndarray
    col_rate: np.ndarray  # grid columns per m of depth
    row_rate: np.ndarray  # grid rows per m of depth
    col0: float  # grid column of the camera centre
    row0: float
    # d in [keep_lo, keep_hi]: in range, not above the height limit, in the grid
    keep_lo: np.ndarray
    keep_hi: np.ndarray
    floor_lo: np.ndarray  # d in (floor_lo, floor_hi): |z| < floor_tolerance
    floor_hi: np.ndarray
    fill_cells: np.ndarray  # (F,) flat grid cells whose centre's floor point the camera frames
    fill_corners: np.ndarray  # (4, F) flat pixel indices of the 2x2 block of pixels around it
    # (4, F) a corner is floor (and in range) if its depth is in (fill_lo, fill_hi)
    fill_lo: np.ndarray
    fill_hi: np.ndarray
    # (F,) float32 depth value of the cell centre's floor point, less the slack
    fill_depth: np.ndarray
    fill_weights: np.ndarray  # (4, F) bilinear weights of the corners at the centre's image point


def _depth_interval(
    offset: np.ndarray, rate: np.ndarray, lower: float, upper: float
) -> tuple[np.ndarray, np.ndarray]:
    """Depths d with lower <= offset + rate * d <= upper (empty where rate = 0 and it fails)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (lower - offset) / rate
        b = (upper - offset) / rate
    lo = np.where(rate > 0, a, b)
    hi = np.where(rate > 0, b, a)
    flat = rate == 0
    inside = (offset >= lower) & (offset <= upper)
    lo = np.where(flat, np.where(inside, -np.inf, np.inf), lo)
    hi = np.where(flat, np.where(inside, np.inf, -np.inf), hi)
    return lo, hi


# floor fill: a cell's floor point may lie this far (m, in depth) behind the surface that the
# block's pixels interpolate to; 16UC1 depth is rounded to 1 mm, and a flat floor's depth is
# convex across rows, so the interpolated surface never lies in front of the real floor
_FILL_DEPTH_SLACK = 0.005

# a point this close (in cells) to the grid's far edges is dropped, so that float32 rounding can
# never put a kept point into column/row ``size`` (which would wrap into the next row)
_EDGE_MARGIN = 1e-3


#: callers that pass no cache of their own (the simulator, tools) share this one
DEFAULT_CACHE = GeometryCache(max_bytes=256 * MIB, what="camera geometry")


def _pixel_rays(
    fx: float, fy: float, cx: float, cy: float, height: int, width: int, model: DepthCameraModel
) -> _PixelRays:
    u = np.arange(width, dtype=np.float64)
    v = np.arange(height, dtype=np.float64)
    a = np.broadcast_to((u - cx) / fx, (height, width)).ravel()
    b = np.broadcast_to(((v - cy) / fy)[:, None], (height, width)).ravel()
    rot = model.base_from_optical()[:3, :3]
    rays = rot[:, 0:1] * a + rot[:, 1:2] * b + rot[:, 2:3]  # optical (a, b, 1) per unit depth
    geo = model.geometry
    col0 = (model.x - geo.origin_x) / geo.resolution
    row0 = (model.y - geo.origin_y) / geo.resolution
    col_rate = rays[0] / geo.resolution
    row_rate = rays[1] / geo.resolution
    n = rays.shape[1]
    lo = np.full(n, model.min_range)
    hi = np.full(n, model.max_range)
    for offset, rate, lower, upper in (
        (model.z, rays[2], -np.inf, model.max_obstacle_height),
        (col0, col_rate, 0.0, geo.size - _EDGE_MARGIN),
        (row0, row_rate, 0.0, geo.size - _EDGE_MARGIN),
    ):
        l, h = _depth_interval(np.full(n, offset), rate, lower, upper)
        np.maximum(lo, l, out=lo)
        np.minimum(hi, h, out=hi)
    floor_lo, floor_hi = _depth_interval(
        np.full(n, model.z), rays[2], -model.floor_tolerance, model.floor_tolerance
    )
    fill_cells, fill_corners, fill_depth, fill_weights = floor_blocks(
        fx, fy, cx, cy, height, width, model
    )
    # floor band and range limits folded into one open interval per corner
    below = np.nextafter(np.float32(model.min_range), np.float32(-np.inf))
    above = np.nextafter(np.float32(model.max_range), np.float32(np.inf))
    fill_lo = np.maximum(floor_lo.astype(np.float32)[fill_corners], below)
    fill_hi = np.minimum(floor_hi.astype(np.float32)[fill_corners], above)
    f32 = np.float32
    return _frozen(
        _PixelRays(
            ray_x=rays[0].astype(f32),
            ray_y=rays[1].astype(f32),
            ray_z=rays[2].astype(f32),
            col_rate=col_rate.astype(f32),
            row_rate=row_rate.astype(f32),
            col0=col0,
            row0=row0,
            keep_lo=lo.astype(f32),
            keep_hi=hi.astype(f32),
            floor_lo=floor_lo.astype(f32),
            floor_hi=floor_hi.astype(f32),
            fill_cells=fill_cells,
            fill_corners=fill_corners,
            fill_lo=fill_lo,
            fill_hi=fill_hi,
            fill_depth=fill_depth,
            fill_weights=fill_weights,
        )
    )


def floor_blocks(
    fx: float, fy: float, cx: float, cy: float, height: int, width: int, model: DepthCameraModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For floor fill: each grid cell whose centre, on the floor, the image frames, its block's
    four
    pixels, the depth value of its floor point and the corners' bilinear weights at its image
    point.

    The centre (x, y, 0) is projected into the image; pixel centres sit at integer (u, v), so the
    block of pixels (v0, u0), (v0, u0 + 1), (v0 + 1, u0), (v0 + 1, u0 + 1) with u0 = floor(u) and
    v0 = floor(v) encloses it. Cells whose floor point is behind the camera, outside the image's
    pixel centres or outside the depth range limits get no block.
    """
    if not model.floor_fill or height < 2 or width < 2:
        return (
            np.zeros(0, np.int64),
            np.zeros((4, 0), np.int64),
            np.zeros(0, np.float32),
            np.zeros((4, 0), np.float32),
        )
    geo = model.geometry
    xs, ys = geo.cell_centers()
    base = model.base_from_optical()
    rot, origin = base[:3, :3], base[:3, 3]
    points = np.stack(
        [xs.ravel() - origin[0], ys.ravel() - origin[1], np.full(xs.size, -origin[2])]
    )
    opt = rot.T @ points  # optical frame: z is the depth value
    z = opt[2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = fx * opt[0] / z + cx
        v = fy * opt[1] / z + cy
    ok = (z >= model.min_range) & (z <= model.max_range)
    ok &= (u >= 0.0) & (u < width - 1) & (v >= 0.0) & (v < height - 1)
    cells = np.flatnonzero(ok)
    u0, v0 = np.floor(u[ok]), np.floor(v[ok])
    top_left = v0.astype(np.int64) * width + u0.astype(np.int64)
    corners = top_left + np.array([0, 1, width, width + 1])[:, None]
    fu, fv = u[ok] - u0, v[ok] - v0
    weights = np.stack([(1 - fu) * (1 - fv), fu * (1 - fv), (1 - fu) * fv, fu * fv]).astype(
        np.float32
    )
    return cells, corners, (z[ok] - _FILL_DEPTH_SLACK).astype(np.float32), weights


_T = TypeVar("_T")


def _frozen(tables: _T) -> _T:
    """Make a cached table's arrays read-only: every caller shares them."""
    for value in vars(tables).values():
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return tables


def _checked_depth(
    depth_m: ArrayLike,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    model: DepthCameraModel,
    cache: GeometryCache | None = None,
) -> tuple[np.ndarray, _PixelRays]:
    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.ndim != 2:
        raise InputRejected("image_size", f"depth must be a 2-D image, got shape {depth.shape}")
    if not (
        fx > 0.0
        and fy > 0.0
        and math.isfinite(fx)
        and math.isfinite(fy)
        and math.isfinite(cx)
        and math.isfinite(cy)
    ):
        raise InputRejected("camera_info", f"bad intrinsics fx={fx} fy={fy} cx={cx} cy={cy}")
    key = (float(fx), float(fy), float(cx), float(cy), depth.shape[0], depth.shape[1], model)
    rays: _PixelRays = (cache if cache is not None else DEFAULT_CACHE).get(
        key, lambda: _pixel_rays(*key)
    )
    return depth.ravel(), rays


def depth_to_points(
    depth_m: ArrayLike,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    model: DepthCameraModel = DepthCameraModel(),
    *,
    cache: GeometryCache | None = None,
) -> np.ndarray:
    """(N, 3) float32 base_link points of the pixels with a depth inside the range limits.

    Pixels are taken row by row; invalid and out-of-range pixels are left out (the height limit
    and the grid are not applied: these are all the points the camera measured).
    """
    flat, rays = _checked_depth(depth_m, fx, fy, cx, cy, model, cache)
    in_range = (flat >= model.min_range) & (flat <= model.max_range)  # NaN is never in range
    d = flat[in_range]
    return np.stack(
        [
            np.float32(model.x) + d * rays.ray_x[in_range],
            np.float32(model.y) + d * rays.ray_y[in_range],
            np.float32(model.z) + d * rays.ray_z[in_range],
        ],
        axis=1,
    )


def depth_to_counts(
    depth_m: ArrayLike,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    model: DepthCameraModel = DepthCameraModel(),
    *,
    cache: GeometryCache | None = None,
) -> np.ndarray:
    """(size, size) int8 evidence counts of one depth image in metres (NaN = invalid).

    Raises ``InputRejected('all_invalid')`` when no pixel has a finite depth at all (a blind or
    disconnected sensor); pixels that are merely out of range or outside the grid just add nothing.
    ``cache`` may also refuse a new camera geometry (``'geometry_churn'``).
    """
    flat, rays = _checked_depth(depth_m, fx, fy, cx, cy, model, cache)
    keep = flat >= rays.keep_lo  # NaN compares false: invalid pixels drop out here
    keep &= flat <= rays.keep_hi
    if not keep.any() and not np.isfinite(flat).any():
        raise InputRejected("all_invalid", f"none of the {flat.size} depth pixels is valid")
    d = flat[keep]
    size = model.geometry.size
    # kept points lie inside the grid, so truncation is floor; bin = 2 * cell + (1 if obstacle)
    col = d * rays.col_rate[keep]
    col += np.float32(rays.col0)
    row = d * rays.row_rate[keep]
    row += np.float32(rays.row0)
    index = row.astype(np.int32)
    index *= 2 * size
    index += 2 * col.astype(np.int32)
    index += (d <= rays.floor_lo[keep]) | (d >= rays.floor_hi[keep])
    tally = np.bincount(index, minlength=2 * size * size).reshape(-1, 2)
    net = tally[:, 1] - tally[:, 0]
    if rays.fill_cells.size:
        corner_depth = flat[rays.fill_corners]  # (4, F); NaN fails every comparison
        floor = (corner_depth > rays.fill_lo) & (corner_depth < rays.fill_hi)
        seen = floor.all(axis=0)
        # the cell's floor point must not lie behind the surface the four pixels see
        surface = (corner_depth * rays.fill_weights).sum(axis=0)
        seen &= rays.fill_depth <= surface
        cells = rays.fill_cells[seen]
        untouched = cells[(tally[cells, 0] == 0) & (tally[cells, 1] == 0)]
        net[untouched] = -1
    return clip_counts(net.reshape(model.geometry.shape))


def lower_image_obstacle_share(
    depth_m: ArrayLike,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    model: DepthCameraModel = DepthCameraModel(),
    *,
    cache: GeometryCache | None = None,
    rows: float = FLOOR_CHECK_ROWS,
) -> tuple[float, int]:
    """(share, pixels): of the pixels in the lowest ``rows`` of the image that ``depth_to_counts``
    keeps, the share it counts as obstacle (outside the floor band). A floor read through a wrong
    mount lies above or below the grid's floor plane and lands here as obstacle: the sign of a
    wrong ``camera.*`` or ``/tf_static`` mount. Uses the same cached rays as the counting."""
    flat, rays = _checked_depth(depth_m, fx, fy, cx, cy, model, cache)
    height, width = np.shape(depth_m)
    start = int(round(height * (1.0 - rows))) * width
    d = flat[start:]
    keep = (d >= rays.keep_lo[start:]) & (d <= rays.keep_hi[start:])
    kept = int(keep.sum())
    if not kept:
        return 0.0, 0
    obstacle = keep & ((d <= rays.floor_lo[start:]) | (d >= rays.floor_hi[start:]))
    return float(obstacle.sum()) / kept, kept
