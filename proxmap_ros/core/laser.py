"""LaserScan -> proximal-grid evidence counts.

Per beam whose reading is usable: the cells the beam crosses before the cell of its end point get
-1 (free), the end-point cell +1 (occupied). Readings follow REP-117: a finite reading inside
``[range_min, range_max]`` is a hit; ``+inf`` means "no return within range_max", which clears the
beam up to ``range_max`` without a hit (unless ``inf_clears`` is off, then it is ignored);
``-inf`` ("too close to measure"), NaN and finite readings outside the limits are ignored, as are
beams outside the optional field-of-view limit. Beam ``b`` points at ``angle_min + b *
angle_increment`` in the laser frame, whose pose in ``base_link`` is the model's (x, y, yaw).

A blinded laser is not an empty room (``LaserModel.min_returns``). By REP-117 a scan of nothing
but ``+inf`` clears its whole field of view, so a laser that is covered, dirty or failing (no
return at all) would make the robot's surroundings look like the freest place it has ever been, and
the speed governor would drive at its corridor-free speed. A scan with fewer than ``min_returns``
finite returns inside the range limits (and the field of view) is therefore refused as
``'no_returns'``: no grid is published for it, so downstream the grid goes stale and the robot
stops, which is the safe reading of "the sensor sees nothing". The deployed node uses
``DEPLOYED_MIN_RETURNS`` (1); the model's own default is 0 (REP-117 literally) because the
simulator's ray-cast laser is exact, and there a scan without a return really is open space.

Two ways to turn free space into cells (``LaserModel.mode``):

- ``'beams'``: only the cells a beam crosses are free, -1 per beam that crosses them. Exact per
  beam, but beams fan out: at 0.25 deg steps they are 2.2 cm apart at 5 m, at 0.5 deg 4.4 cm, i.e.
  more than a 2 cm cell, so free space at range is a moire of free and unknown cells.
- ``'polygon'`` (the default): the scan's visibility polygon is free. The wedge between two
  adjacent usable beams whose ranges differ by less than ``polygon_max_gap`` is free up to the
  nearer of the two ranges (a cell counts when all of it lies within that range, so the wedge never
  clears its own beams' hit cells); where ranges jump (an object's edge, a doorway) the wedge stays
  unknown and only the beams themselves clear their cells. Each cell gets at most -1 from the free
  area per scan, however many beams or wedges cover it, so a scan's free evidence does not depend
  on the beam density; hits still add +1 per beam. (A full 360 deg scan's wedge from its last
  beam back to its first is not filled; its two beams still clear their own cells.)

In both modes a cell that any beam of the scan hits gets only its hits, no free evidence from
the same scan: a cell on a wall also holds a sliver of space in front of the surface, and beams
at a slant cross that sliver on their way to the next cell of the wall. Counting those passes
would cancel the hits and leave unknown holes in walls.

Polygon is the default because the network is trained on camera-like maps whose free space is a
solid area (the paper's Fig. 1 visibility polygon); beam-mode moire at range would show it
"unknown" holes that the model would then learn to inpaint for no reason, and a planner would see
gaps in space the laser did observe. The simulator renders its laser data through this same
function with the same default, so training and deployment agree.

All per-geometry work (the exact traversal of every beam through the grid, each cell's wedge and
distance) is done once per scan geometry and cached; a scan then costs a few array comparisons.
The cache is a ``core.cache.GeometryCache`` (bounded in bytes; the node passes its own, with a
rebuild budget, and a limit on the beam count, since the tables grow with it: about 0.14 ms and
2.5 kB per beam on the paper's grid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .cache import MIB, GeometryCache
from .errors import InputRejected
from .grid import PROXIMAL_GRID, GridGeometry, clip_counts
from .params import Param, ParamTable, from_field
from .raycast import traverse_segments

MODES = ("polygon", "beams")

#: drivers disagree whether angle_max is the last beam's angle or one step past it (and rounding of
#: float32 angles moves the quotient by one), so a ranges array one longer or shorter is accepted.
RANGES_LENGTH_TOLERANCE = 1

#: the occupancy_mapper's default ``laser.min_returns``: a scan without a single finite return is
#: more likely a blinded or failed laser than a room with nothing within range_max (module doc)
DEPLOYED_MIN_RETURNS = 1


@dataclass(frozen=True)
class LaserModel:
    """Where the laser sits on the robot and how its readings become evidence."""

    x: float = 0.0  # laser origin in base_link, m
    y: float = 0.0
    yaw: float = 0.0  # rad, laser +x relative to base_link +x
    fov: float | None = None  # rad, centred on the laser's +x; None = use every beam
    inf_clears: bool = True  # REP-117 +inf = free up to range_max
    mode: str = "polygon"  # 'polygon' | 'beams', see the module docstring
    polygon_max_gap: float = 0.2  # m; adjacent beams closer than this bound a free wedge
    min_returns: int = 0  # scans with fewer finite returns are refused ('no_returns'); module doc
    geometry: GridGeometry = field(default=PROXIMAL_GRID)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"laser mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if not (self.polygon_max_gap >= 0.0):
            raise ValueError(f"polygon_max_gap must be >= 0, got {self.polygon_max_gap}")
        if self.fov is not None and not (0.0 < self.fov <= 2.0 * math.pi + 1e-9):
            raise ValueError(f"fov must be in (0, 2 pi] rad or None, got {self.fov}")
        if not all(math.isfinite(v) for v in (self.x, self.y, self.yaw)):
            raise ValueError("laser pose must be finite")
        if self.min_returns < 0:
            raise ValueError(f"min_returns must be >= 0, got {self.min_returns}")


def _row(path: str, name: str, description: str, **kw: Any) -> Param:
    return from_field(LaserModel, path, name, description, read_only=True, **kw)


#: The occupancy_mapper's ``laser.*`` parameters (``input: scan``) that fill ``LaserModel``; all
#: fixed at start-up, since they shape the cached per-geometry tables.
LASER_PARAMETERS = ParamTable(
    (
        _row(
            "x",
            "laser.x",
            "laser origin in base_link, x, where /tf_static does not know the scan's frame [m]",
            min_value=-10.0,
            max_value=10.0,
        ),
        _row("y", "laser.y", "laser origin in base_link, y [m]", min_value=-10.0, max_value=10.0),
        _row(
            "yaw",
            "laser.yaw",
            "laser heading in base_link [rad]",
            min_value=-math.pi,
            max_value=math.pi,
        ),
        _row(
            "fov",
            "laser.fov",
            "use only beams within this field of view, centred on the laser's +x [rad]; 0 = "
            "every beam. The chain launchers set the chain's (proxmap_ros/inputs.py: every "
            "beam; 1.5708 = the paper's 90 degree crop)",
            none_value=0.0,
            min_value=0.0,
            max_value=2 * math.pi,
        ),
        _row(
            "mode",
            "laser.mode",
            "free space: 'polygon' (visibility polygon, no gaps at range) or 'beams' (only the "
            "cells the beams cross)",
            choices=MODES,
        ),
        _row(
            "polygon_max_gap",
            "laser.polygon_max_gap",
            "adjacent beams whose ranges differ by less than this bound a free wedge [m]",
            min_value=0.0,
            max_value=100.0,
        ),
        _row(
            "inf_clears",
            "laser.inf_clears",
            "REP-117: a +inf reading (no return) clears the beam up to range_max",
        ),
        Param(
            "laser.min_returns",
            DEPLOYED_MIN_RETURNS,
            "scans with fewer finite returns (in range, in the fov) are refused as 'no_returns' "
            "instead of clearing the grid with their +inf readings: a laser that sees nothing "
            "is more likely blinded than in an empty room; 0 = REP-117 literally (an all-+inf "
            "scan frees the whole field of view)",
            min_value=0,
            max_value=100000,
            read_only=True,
            field="min_returns",
        ),
    ),
    LaserModel,
)


@dataclass(frozen=True)
class _BeamTables:
    """Everything about one scan geometry that does not depend on the readings."""

    cells: np.ndarray  # (B, L) int32 flat cell index (i * size + j) in visiting order, padded 0
    # (B, L) float32 m from the laser where the beam leaves the cell, padded inf
    t_exit: np.ndarray
    col_min_exit: np.ndarray  # (L,) float32 smallest t_exit of each column (for trimming)
    reach: float  # m; a beam longer than this has left the grid
    dir_x: np.ndarray  # (B,) float64 beam direction in base_link
    dir_y: np.ndarray
    in_fov: np.ndarray  # (B,) bool
    fan_cells: np.ndarray  # (K,) int32 flat index of cells whose centre lies between two beams
    fan_wedge: np.ndarray  # (K,) int32 wedge w = between beams w and w + 1
    fan_far: np.ndarray  # (K,) float32 m from the laser to the cell's farthest point (bound)


#: callers that pass no cache of their own (the simulator, tools) share this one
DEFAULT_CACHE = GeometryCache(max_bytes=256 * MIB, what="scan geometry")


def _beam_tables(
    angle_min: float, angle_increment: float, n_beams: int, model: LaserModel
) -> _BeamTables:
    geo = model.geometry
    res = geo.resolution
    size = geo.size
    angles = angle_min + angle_increment * np.arange(n_beams, dtype=np.float64)
    if model.fov is None:
        in_fov = np.ones(n_beams, dtype=bool)
    else:
        rel = np.angle(np.exp(1j * angles))  # wrapped to [-pi, pi]
        in_fov = np.abs(rel) <= 0.5 * model.fov + 1e-9
    heading = angles + model.yaw
    dir_x, dir_y = np.cos(heading), np.sin(heading)

    corners_x = np.array([geo.origin_x, geo.origin_x + geo.extent])
    corners_y = np.array([geo.origin_y, geo.origin_y + geo.extent])
    reach = float(
        np.hypot(np.abs(corners_x - model.x).max(), np.abs(corners_y - model.y).max()) + 2 * res
    )

    tr = traverse_segments(
        np.full(n_beams, model.x),
        np.full(n_beams, model.y),
        model.x + reach * dir_x,
        model.y + reach * dir_y,
        geo,
    )
    counts = np.diff(tr.start)
    width = max(int(counts.max(initial=0)), 1)
    col = np.arange(tr.segment.size) - tr.start[tr.segment]
    cells = np.zeros((n_beams, width), dtype=np.int32)
    t_exit = np.full((n_beams, width), np.inf, dtype=np.float32)
    cells[tr.segment, col] = tr.i * size + tr.j
    t_exit[tr.segment, col] = tr.t_exit * reach
    col_min_exit = t_exit.min(axis=0)

    # visibility-polygon wedges: each cell centre's bearing from the laser picks the wedge
    cx, cy = geo.cell_centers()
    dx, dy = (cx - model.x).ravel(), (cy - model.y).ravel()
    bearing = np.mod(np.arctan2(dy, dx) - model.yaw - angle_min, 2.0 * math.pi)
    wedge = np.floor(bearing / angle_increment).astype(np.int64)
    in_fan = wedge < n_beams - 1
    fan_cells = np.flatnonzero(in_fan).astype(np.int32)
    fan_far = (np.hypot(dx, dy) + res * math.sqrt(0.5))[in_fan].astype(np.float32)
    tables = _BeamTables(
        cells=cells,
        t_exit=t_exit,
        col_min_exit=col_min_exit,
        reach=reach,
        dir_x=dir_x,
        dir_y=dir_y,
        in_fov=in_fov,
        fan_cells=fan_cells,
        fan_wedge=wedge[in_fan].astype(np.int32),
        fan_far=fan_far,
    )
    for value in vars(tables).values():  # shared by every caller: read-only
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return tables


def _check_scan(
    n: int,
    angle_min: float,
    angle_max: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
) -> None:
    if not (math.isfinite(angle_increment) and angle_increment != 0.0):
        raise InputRejected(
            "angle_increment",
            f"angle_increment is {angle_increment}; it must be finite and non-zero",
        )
    if not (math.isfinite(angle_min) and math.isfinite(angle_max)):
        raise InputRejected(
            "angle_increment", f"angle_min/angle_max ({angle_min}, {angle_max}) must be finite"
        )
    if math.isnan(range_min) or math.isnan(range_max) or range_min < 0.0 or range_max <= range_min:
        raise InputRejected(
            "range_limits",
            f"range_min {range_min} / range_max {range_max} do not form a valid interval",
        )
    expected = round((angle_max - angle_min) / angle_increment) + 1
    if abs(n - expected) > RANGES_LENGTH_TOLERANCE:
        raise InputRejected(
            "ranges_length",
            f"{n} ranges, but the angles give {expected} beams "
            f"({angle_min:.4f} to {angle_max:.4f} by {angle_increment:.6f})",
        )


def scan_to_counts(
    ranges: ArrayLike,
    angle_min: float,
    angle_max: float,
    angle_increment: float,
    range_min: float,
    range_max: float,
    model: LaserModel = LaserModel(),
    *,
    cache: GeometryCache | None = None,
    max_beams: int | None = None,
) -> np.ndarray:
    """(size, size) int8 evidence counts of one LaserScan, clipped to the count range.

    Raises ``InputRejected``: ``'angle_increment'`` (zero or non-finite, or non-finite angle
    limits), ``'range_limits'`` (NaN, negative or empty range interval), ``'ranges_length'`` (more
    than one off the length the angles imply), ``'all_invalid'`` (no beam gives evidence) and
    ``'no_returns'`` (fewer than ``model.min_returns`` finite returns: a blinded laser),
    ``'too_many_beams'`` (more than ``max_beams``) and, from ``cache``, ``'geometry_churn'``.
    """
    r = np.asarray(ranges, dtype=np.float32).ravel()
    if max_beams is not None and r.size > max_beams:
        raise InputRejected(
            "too_many_beams",
            f"scan has {r.size} beams, more than the {max_beams} allowed "
            "(laser.max_beams); its tables would stall the node",
        )
    angle_min, angle_max, angle_increment = (
        float(angle_min),
        float(angle_max),
        float(angle_increment),
    )
    range_min, range_max = float(range_min), float(range_max)
    _check_scan(r.size, angle_min, angle_max, angle_increment, range_min, range_max)
    if angle_increment < 0.0:  # clockwise scanners: same beams, listed counter-clockwise
        angle_min = angle_min + (r.size - 1) * angle_increment
        angle_increment = -angle_increment
        r = r[::-1]
    key = (angle_min, angle_increment, r.size, model)
    tables = (cache if cache is not None else DEFAULT_CACHE).get(key, lambda: _beam_tables(*key))

    finite = np.isfinite(r)
    hit = finite & (r >= range_min) & (r <= range_max) & tables.in_fov
    usable = hit.copy()
    if model.inf_clears:
        usable |= (r == np.inf) & tables.in_fov
    if not usable.any():
        raise InputRejected(
            "all_invalid",
            f"none of the {r.size} beams has a usable reading "
            f"(NaN/-inf, outside [{range_min}, {range_max}] or outside the fov)",
        )
    returns = int(hit.sum())
    if returns < model.min_returns:
        raise InputRejected(
            "no_returns",
            f"{returns} of the {r.size} beams returned (at least {model.min_returns} "
            "needed, laser.min_returns): a laser that sees nothing at all is more "
            "likely blinded than in an empty room, so its +inf readings do not "
            "clear the grid",
        )
    clear_to = np.float32(min(range_max, tables.reach))
    # free-space length per beam; -1 gives nothing (every t_exit is >= 0)
    length = np.where(hit, r, np.where(usable, clear_to, np.float32(-1.0))).astype(np.float32)

    geo = model.geometry
    n_cells = geo.size * geo.size
    # columns whose every cell is left beyond the longest beam cannot be free
    width = int(np.searchsorted(tables.col_min_exit, length.max(), side="right"))
    free_cells = tables.cells[:, :width][tables.t_exit[:, :width] <= length[:, None]]

    hx = model.x + r[hit] * tables.dir_x[hit]
    hy = model.y + r[hit] * tables.dir_y[hit]
    hi, hj, inside = geo.world_to_cell(hx, hy)
    hits = np.bincount(hi[inside] * geo.size + hj[inside], minlength=n_cells)

    if model.mode == "beams":
        total = np.where(hits > 0, hits, -np.bincount(free_cells, minlength=n_cells))
    else:
        free = np.zeros(n_cells, dtype=bool)
        free[free_cells] = True
        close = (
            usable[:-1] & usable[1:] & (np.abs(length[:-1] - length[1:]) < model.polygon_max_gap)
        )
        limit = np.where(close, np.minimum(length[:-1], length[1:]), np.float32(-np.inf)).astype(
            np.float32
        )
        wedge_free = tables.fan_far < limit[tables.fan_wedge]
        free[tables.fan_cells[wedge_free]] = True
        total = np.where(hits > 0, hits, -free.astype(np.int64))
    return clip_counts(total.reshape(geo.shape))
