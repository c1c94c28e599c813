"""A stereo depth camera as a RealSense D4xx or an OAK-D delivers its depth, for simulator bags.

The renderer's depth is exact; a real camera's is not, and the bag tools (motion truth, seen
masks, scoring) must meet what the real one gives. ``StereoDepth.apply`` turns an exact image into
one with, in this order:

- **range noise** growing with the square of the distance, sigma = ``sigma0 + sigma2 d^2`` (stereo
  matching errs by a fraction of a pixel of disparity, and depth goes as 1 / disparity: about
  1 cm at 2 m and 9 cm at 6 m with the defaults, between a D435's and a D455's RMS error);
- **disparity quantisation**: the disparity ``f B / d`` is rounded to steps of ``subpixel`` pixels
  (``focal_baseline`` = f B in pixel metres), so the depth steps coarsen with range (4 cm at 3 m,
  15 cm at 6 m); the 1 mm steps of 16UC1 come after, in ``simbags.depth_to_mm``;
- **no reading** outside the valid range ``min_range``-``max_range`` (0.3-6 m), on the far side of
  every depth edge (``edge_px`` pixels where a neighbour is more than ``edge_jump`` of the depth
  nearer: the strip one imager sees and the other does not), on most pixels (``dark_dropout``) of
  a share of the world's surfaces (``dark_share`` of its primitives, chosen once per world: dark
  or shiny furniture and wall panels that the projector's pattern does not texture), and on a
  few scattered pixels (``speckle``).

The floor keeps its readings (it is the surface every indoor robot's camera is tuned for). Every
draw comes from the generator the caller passes, and the dark surfaces from (seed, room), so a
bag is the same bytes on every run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.transforms import BODY_FROM_OPTICAL, pose_matrix
from .render import CameraSpec
from .world import World

__all__ = ["DEPTH_SENSORS", "StereoDepth", "dark_surfaces", "surface_ids"]

#: ``SimBagSettings.depth_sensor`` values: the renderer's exact depth, or ``StereoDepth()``
DEPTH_SENSORS = ("ideal", "realistic")

_FLOOR = -1  # surface id of floor hits
_NONE = -2  # ceiling, nothing, or no primitive within the tolerance
_SURFACE_TOLERANCE = 0.01  # m: a hit point this close to a footprint lies on it
_FLOOR_HEIGHT = 0.01  # m: hits below this are floor


@dataclass(frozen=True)
class StereoDepth:
    """What the camera does to an exact depth image (module doc); the defaults are a RealSense
    D4xx / OAK-D class camera."""

    min_range: float = 0.3  # m, valid depth
    max_range: float = 6.0
    sigma0: float = 0.001  # m
    sigma2: float = 0.0025  # m per m^2
    focal_baseline: float = 30.0  # f [px] * B [m] of the disparity quantisation
    subpixel: float = 0.125  # disparity step [px]
    edge_jump: float = 0.2  # a neighbour nearer by this fraction of the depth makes an edge
    edge_px: int = 1  # pixels without reading on the far side of an edge
    dark_share: float = 0.15  # share of the world's primitives that are dark or shiny
    dark_dropout: float = 0.7  # share of their pixels without a reading
    speckle: float = 0.005  # share of all pixels without a reading

    def __post_init__(self) -> None:
        if not 0.0 < self.min_range < self.max_range:
            raise ValueError("need 0 < min_range < max_range")
        for name in ("dark_share", "dark_dropout", "speckle"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1]")
        if not (self.focal_baseline > 0 and self.subpixel > 0 and self.edge_px >= 0):
            raise ValueError("focal_baseline and subpixel must be positive, edge_px >= 0")

    def apply(
        self, depth: np.ndarray, surfaces: np.ndarray, dark: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """(H, W) float32 depth [m], NaN = no reading, from the exact ``depth`` (NaN/inf = no
        hit). ``surfaces`` (H, W) the surface id of each pixel (``surface_ids``), ``dark`` the
        bool per primitive of ``dark_surfaces``."""
        exact = np.asarray(depth, dtype=np.float64)
        hit = np.isfinite(exact) & (exact > 0)
        d = np.where(hit, exact, np.nan)
        noisy = d + rng.standard_normal(d.shape) * (self.sigma0 + self.sigma2 * d * d)
        with np.errstate(divide="ignore", invalid="ignore"):
            disparity = np.round(self.focal_baseline / noisy / self.subpixel) * self.subpixel
            out = self.focal_baseline / disparity
        out[~(disparity > 0)] = np.nan
        lost = ~((out >= self.min_range) & (out <= self.max_range))
        lost |= _far_side_of_edges(np.where(hit, exact, np.inf), self.edge_jump, self.edge_px)
        on_dark = np.zeros(d.shape, bool)
        prim = surfaces >= 0
        on_dark[prim] = dark[surfaces[prim]]
        lost |= on_dark & (rng.random(d.shape) < self.dark_dropout)
        lost |= rng.random(d.shape) < self.speckle
        out[lost] = np.nan
        return out.astype(np.float32)


def _far_side_of_edges(depth: np.ndarray, jump: float, width: int) -> np.ndarray:
    """Pixels within ``width`` of a nearer neighbour (along a row or a column) whose depth is
    less than (1 - jump) of theirs: the background side of a depth edge."""
    lost = np.zeros(depth.shape, bool)
    if width <= 0:
        return lost
    with np.errstate(invalid="ignore"):
        for axis in (0, 1):
            for step in (1, -1):
                near = np.roll(depth, step, axis=axis)
                edge = near < (1.0 - jump) * depth
                # np.roll wraps: the first row/column (step 1) or last (step -1) has no neighbour
                index = [slice(None)] * 2
                index[axis] = slice(0, 1) if step == 1 else slice(-1, None)
                edge[tuple(index)] = False
                spread = edge.copy()
                for k in range(1, width):
                    spread |= np.roll(edge, step * k, axis=axis)
                lost |= spread
    return lost


def dark_surfaces(world: World, share: float, seed: int) -> np.ndarray:
    """(boxes + cylinders,) bool: the primitives that are dark or shiny, drawn once per (seed,
    room) so that every frame of a drive loses the same surfaces."""
    n = len(world.boxes) + len(world.cylinders)
    rng = np.random.default_rng([seed, world.room_id, 0xDA7C])
    return rng.random(n) < share


def surface_ids(
    world: World, robot_pose, camera_pose, spec: CameraSpec, depth: np.ndarray
) -> np.ndarray:
    """(H, W) int: for each pixel of an exact ``depth`` image, the index of the primitive its
    hit point lies on (boxes first, then cylinders; as ``Renderer.depth_image``'s camera),
    ``-1`` on the floor, ``-2`` where it hit nothing else (the ceiling, no hit)."""
    px, py, pyaw = robot_pose
    world_cam = pose_matrix(px, py, 0.0, 0.0, 0.0, pyaw) @ pose_matrix(*camera_pose)
    rot = world_cam[:3, :3] @ BODY_FROM_OPTICAL
    fx, fy, cx, cy = spec.intrinsics()
    u, v = np.meshgrid(np.arange(spec.width), np.arange(spec.height))
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones(u.shape)], axis=-1) @ rot.T
    d = np.asarray(depth, dtype=np.float64)
    ok = np.isfinite(d)
    points = world_cam[:3, 3] + rays * np.where(ok, d, 0.0)[..., None]
    ids = np.full(d.shape, _NONE, dtype=np.int64)
    ids[ok & (points[..., 2] < _FLOOR_HEIGHT)] = _FLOOR
    todo = ok & (points[..., 2] >= _FLOOR_HEIGHT)
    p = points[todo]
    if not len(p):
        return ids
    # each primitive tests only the points within its bounding circle's x-span (points sorted
    # by x): a room's walls and furniture each cover a small part of the image
    order = np.argsort(p[:, 0], kind="stable")
    px_sorted = p[order, 0]
    tol = _SURFACE_TOLERANCE
    found = np.full(len(p), _NONE, dtype=np.int64)
    prims = [(k, b[0], b[1], math.hypot(b[3], b[4])) for k, b in enumerate(world.boxes)]
    prims += [(len(world.boxes) + k, c[0], c[1], c[2]) for k, c in enumerate(world.cylinders)]
    for k, cx0, cy0, radius in prims:
        lo, hi = np.searchsorted(px_sorted, [cx0 - radius - tol, cx0 + radius + tol])
        if hi <= lo:
            continue
        idx = order[lo:hi]
        idx = idx[found[idx] == _NONE]  # the first primitive a point lies on keeps it
        q = p[idx]
        if k < len(world.boxes):
            _, _, yaw, hx, hy, z0, z1 = world.boxes[k]
            dx, dy = q[:, 0] - cx0, q[:, 1] - cy0
            cos, sin = math.cos(yaw), math.sin(yaw)
            on = (np.abs(cos * dx + sin * dy) <= hx + tol) & (
                np.abs(cos * dy - sin * dx) <= hy + tol
            )
        else:
            _, _, _, z0, z1 = world.cylinders[k - len(world.boxes)]
            on = np.hypot(q[:, 0] - cx0, q[:, 1] - cy0) <= radius + tol
        on &= (q[:, 2] >= z0 - tol) & (q[:, 2] <= z1 + tol)
        found[idx[on]] = k
    ids[todo] = found
    return ids
