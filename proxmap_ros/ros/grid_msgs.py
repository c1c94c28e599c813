"""nav_msgs/OccupancyGrid to and from the core's wire arrays, with the checks that refuse a bad
grid whole.
"""

from __future__ import annotations

import numpy as np
from nav_msgs.msg import OccupancyGrid

from ..core.errors import InputRejected
from ..core.grid import WIRE_UNKNOWN, GridGeometry


def grid_msg(wire: np.ndarray, geometry: GridGeometry, header) -> OccupancyGrid:
    """An OccupancyGrid with ``wire`` values (int8, grid convention) and the given header."""
    msg = OccupancyGrid()
    msg.header = header
    msg.info.map_load_time = header.stamp
    msg.info.resolution = float(geometry.resolution)
    msg.info.width = geometry.size
    msg.info.height = geometry.size
    msg.info.origin.position.x = float(geometry.origin_x)
    msg.info.origin.position.y = float(geometry.origin_y)
    msg.info.origin.orientation.w = 1.0
    # array.array('b') from bytes is the fast path rclpy accepts without per-element checks
    import array

    msg.data = array.array("b", np.ascontiguousarray(wire, dtype=np.int8).tobytes())
    return msg


def check_grid_cells(msg: OccupancyGrid, max_cells: int) -> None:
    """Refuse a grid larger than ``max_cells`` (``grid_too_large``) before any of its data is
    read."""
    cells = int(msg.info.width) * int(msg.info.height)
    if cells > max_cells:
        raise InputRejected(
            "grid_too_large",
            f"grid is {msg.info.width}x{msg.info.height} = {cells} cells, "
            f"more than the {max_cells} allowed (max_grid_cells)",
        )


def grid_from_msg(msg: OccupancyGrid) -> tuple[np.ndarray, GridGeometry]:
    """(wire values (H, W) int8, geometry) of a square, axis-aligned grid, else InputRejected."""
    info = msg.info
    if info.width != info.height or info.width == 0:
        raise InputRejected(
            "grid_shape",
            f"grid is {info.width}x{info.height}; a non-empty square grid is required",
        )
    if len(msg.data) != info.width * info.height:
        raise InputRejected(
            "grid_shape",
            f"grid data has {len(msg.data)} cells, header says {info.width}x{info.height}",
        )
    q = info.origin.orientation
    origin = info.origin.position
    # finiteness first: NaN compares false, so a NaN orientation would pass the rotation test
    if not all(np.isfinite(v) for v in (origin.x, origin.y, origin.z, q.x, q.y, q.z, q.w)):
        raise InputRejected(
            "grid_origin",
            f"grid origin ({origin.x}, {origin.y}, {origin.z}) or its orientation is not finite",
        )
    if abs(q.x) > 1e-6 or abs(q.y) > 1e-6 or abs(q.z) > 1e-6:
        raise InputRejected(
            "grid_rotated", "grid origin is rotated; only axis-aligned grids are supported"
        )
    if not (info.resolution > 0 and np.isfinite(info.resolution)):
        raise InputRejected(
            "grid_resolution", f"grid resolution {info.resolution} is not positive"
        )
    geometry = GridGeometry(
        size=int(info.width),
        resolution=float(info.resolution),
        origin_x=float(origin.x),
        origin_y=float(origin.y),
    )
    wire = np.frombuffer(np.asarray(msg.data, dtype=np.int8).tobytes(), dtype=np.int8)
    low, high = int(wire.min()), int(wire.max())
    if low < WIRE_UNKNOWN or high > 100:
        # OccupancyGrid values are -1 or 0..100; anything else would wrap or read as certainty
        # downstream (a free confidence of 102, an occupancy of -27), so the grid is refused whole
        raise InputRejected(
            "grid_values",
            f"grid holds values in [{low}, {high}]; OccupancyGrid cells "
            "must be -1 (unknown) or 0..100",
        )
    return wire.reshape(geometry.shape), geometry
