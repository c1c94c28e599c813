"""What a laser scan could have seen: its visibility region on the proximal grid. No rclpy.

The motion ground truth (``bag.motion_truth``) leaves a cell unknown for two different reasons.
Either no view could have seen it (behind the robot, outside every view's field of view, beyond
the range, or behind the first return of each beam), and then "unknown" is the truth a model
should learn; or some view saw it and still holds no decisive evidence (views that disagree,
the ring of cells a wall's polygon does not quite clear, an object's edge between two beams),
and then the truth simply does not say. Fine-tuning that learns "unknown" from the second kind
learns to leave unknown what it should fill; fine-tuning that ignores both never learns
"unknown" at all. This module draws the line between them.

A cell counts as seen by a scan when its centre lies in the wedge between two adjacent beams of
which at least one gave a usable reading (a hit inside the range limits, or ``+inf`` that clears
to ``range_max``, as in ``core.laser``), no farther from the laser than the longer of the two
readings (plus half a cell diagonal, so the cell holding a return is seen). The longer reading,
not the shorter: at an object's edge part of the wedge is seen to the far wall, and only cells
that no beam of the wedge reached are surely unseen. Cells with any evidence in the scan's
counts are seen too (the caller ORs them in), which covers the beams themselves.

A depth camera's view (``depth_visibility``) follows the same idea with pixels for beams: a cell
is seen when the floor point of its centre lies in the camera's frustum (between the image's
pixel centres, its depth value within the range limits) and at least one pixel of the 2 x 2
block around its image point (``core.depth.floor_blocks``, the floor fill's blocks) read a depth
no nearer than that point, less a slack for the range noise of real sensors (``_DEPTH_SLACK_*``):
the ray reached the floor there, so anything standing on the cell would have been seen. A block
whose readings are all nearer has an object in front (behind the first return); a block with no
reading at all (beyond the range, a dark surface, an edge) says nothing. The strip of floor below
the image (about the first half metre in front of a camera 0.5 m up) is not seen.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from numpy.typing import ArrayLike

from ..core.depth import DepthCameraModel, floor_blocks
from ..core.laser import LaserModel

__all__ = ["scan_visibility", "depth_visibility", "pack", "unpack"]

# a block's reading counts as reaching a floor point this much nearer than it [m, m per m]: the
# range noise of a RealSense or OAK-D grows with the distance (1-2% at a few metres); too little
# slack calls the floor behind every noisy reading unseen, too much calls cells just behind an
# object seen (the safe side: those cells are only left out of the loss)
_DEPTH_SLACK_M = 0.005  # beside the floor fill's own 5 mm
_DEPTH_SLACK_PER_M = 0.02


@functools.lru_cache(maxsize=16)
def _polar(
    angle_min: float, angle_increment: float, n_beams: int, model: LaserModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cells, wedge, distance): the flat index of every cell whose centre lies between two
    beams, the wedge it lies in (between beams w and w + 1) and its centre's distance from the
    laser; made once per scan geometry."""
    geo = model.geometry
    cx, cy = geo.cell_centers()
    dx, dy = (cx - model.x).ravel(), (cy - model.y).ravel()
    bearing = np.mod(np.arctan2(dy, dx) - model.yaw - angle_min, 2.0 * math.pi)
    wedge = np.floor(bearing / angle_increment).astype(np.int64)
    inside = wedge < n_beams - 1
    cells = np.flatnonzero(inside)
    out = (cells, wedge[inside], np.hypot(dx, dy)[inside].astype(np.float32))
    for a in out:
        a.flags.writeable = False
    return out


def scan_visibility(
    ranges,
    angle_min: float,
    angle_max: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
    model: LaserModel = LaserModel(),
) -> np.ndarray:
    """(size, size) bool: the cells this scan could have seen (module doc), with the same
    reading rules, field of view and mount as ``core.laser.scan_to_counts``. The scan's
    geometry is assumed valid (``scan_to_counts`` accepted it)."""
    r = np.asarray(ranges, dtype=np.float32).ravel()
    inc = float(angle_increment)
    a0 = float(angle_min)
    if inc < 0.0:  # clockwise scanners: the same beams, listed counter-clockwise
        a0, inc, r = a0 + (r.size - 1) * inc, -inc, r[::-1]
    geo = model.geometry
    seen = np.zeros(geo.size * geo.size, dtype=bool)
    if r.size < 2:
        return seen.reshape(geo.shape)
    angles = a0 + inc * np.arange(r.size)
    if model.fov is None:
        in_fov = np.ones(r.size, dtype=bool)
    else:
        in_fov = np.abs(np.angle(np.exp(1j * angles))) <= 0.5 * model.fov + 1e-9
    hit = np.isfinite(r) & (r >= range_min) & (r <= range_max) & in_fov
    clears = (r == np.inf) & in_fov & model.inf_clears
    length = np.where(hit, r, np.where(clears, np.float32(range_max), np.float32(-1.0)))
    reach = np.maximum(length[:-1], length[1:]) + np.float32(geo.resolution * math.sqrt(0.5))
    reach[(length[:-1] < 0) & (length[1:] < 0)] = -1.0  # no usable beam on either side
    cells, wedge, dist = _polar(a0, inc, int(r.size), model)
    seen[cells[dist <= reach[wedge]]] = True
    return seen.reshape(geo.shape)


@functools.lru_cache(maxsize=8)
def _depth_blocks(
    fx: float, fy: float, cx: float, cy: float, height: int, width: int, model: DepthCameraModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cells, corners, reach): the cells whose floor point the image frames, the flat pixel
    indices of their blocks (4, F) and the depth a reading must reach; once per geometry."""
    full = dataclasses.replace(model, floor_fill=True)
    cells, corners, fill_depth, _ = floor_blocks(fx, fy, cx, cy, height, width, full)
    # fill_depth is the floor point's depth less the floor fill's own slack (5 mm)
    reach = (fill_depth * (1.0 - _DEPTH_SLACK_PER_M) - _DEPTH_SLACK_M).astype(np.float32)
    out = (cells, corners, reach)
    for a in out:
        a.flags.writeable = False
    return out


def depth_visibility(
    depth_m: ArrayLike,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    model: DepthCameraModel = DepthCameraModel(),
) -> np.ndarray:
    """(size, size) bool: the cells this depth image could have seen (module doc), with the
    mount, range limits and grid of ``core.depth.depth_to_counts``; ``depth_m`` in metres, NaN
    where invalid, already accepted by ``depth_to_counts``."""
    depth = np.asarray(depth_m, dtype=np.float32)
    height, width = depth.shape
    cells, corners, reach = _depth_blocks(
        float(fx), float(fy), float(cx), float(cy), int(height), int(width), model
    )
    geo = model.geometry
    seen = np.zeros(geo.size * geo.size, dtype=bool)
    if cells.size:
        readings = depth.ravel()[corners]  # (4, F); NaN compares false
        valid = readings <= np.float32(model.max_range)
        seen[cells[((readings >= reach) & valid).any(axis=0)]] = True
    return seen.reshape(geo.shape)


def pack(mask: np.ndarray) -> np.ndarray:
    """A bool (..., H, W) mask as (..., H, W / 8) uint8 bits (what the pairs store)."""
    return np.packbits(np.asarray(mask, dtype=bool), axis=-1)


def unpack(bits: np.ndarray, width: int) -> np.ndarray:
    """The inverse of ``pack`` for grids ``width`` cells wide."""
    return np.unpackbits(np.asarray(bits, dtype=np.uint8), axis=-1, count=width).astype(bool)
