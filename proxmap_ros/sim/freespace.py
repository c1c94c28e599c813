"""Where a robot of a given radius can be: the true free-space map of a world.

Used to place the data-collection poses (only where the robot could stand), by the navigation
experiments as the map of "all reachable positions" the paper's SCT reference paths use, and as
ground truth shipped next to the simulator bags.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .world import World


@dataclass
class FreeSpaceMap:
    """A boolean grid over the world: ``free[r, c]`` covers the cell whose centre is
    x = origin_x + (c + 0.5) * resolution, y = origin_y + (r + 0.5) * resolution (rows run along
    +y, columns along +x, as in the proximal grid). ``clearance`` is each cell centre's distance
    to the nearest obstacle footprint (m)."""

    free: np.ndarray
    clearance: np.ndarray
    resolution: float
    origin_x: float
    origin_y: float
    robot_radius: float

    def cell_of(self, x, y):
        c = np.floor((np.asarray(x, dtype=np.float64) - self.origin_x) / self.resolution).astype(
            np.int64
        )
        r = np.floor((np.asarray(y, dtype=np.float64) - self.origin_y) / self.resolution).astype(
            np.int64
        )
        return r, c

    def is_free(self, x, y) -> np.ndarray:
        """True where a robot centred at world (x, y) fits and is reachable; False outside."""
        r, c = self.cell_of(x, y)
        inside = (r >= 0) & (r < self.free.shape[0]) & (c >= 0) & (c < self.free.shape[1])
        out = np.zeros(np.shape(r), dtype=bool)
        out[inside] = self.free[r[inside], c[inside]]
        return out

    def cell_centers(self):
        rows, cols = self.free.shape
        xs = self.origin_x + (np.arange(cols) + 0.5) * self.resolution
        ys = self.origin_y + (np.arange(rows) + 0.5) * self.resolution
        return np.meshgrid(xs, ys)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """For an .npz next to a bag or a dataset."""
        return {
            "free": self.free,
            "clearance": self.clearance.astype(np.float32),
            "resolution": np.asarray(self.resolution, dtype=np.float64),
            "origin": np.array([self.origin_x, self.origin_y]),
            "robot_radius": np.asarray(self.robot_radius, dtype=np.float64),
        }


def obstacle_clearance(
    world: World,
    xs: np.ndarray,
    ys: np.ndarray,
    obstacle_height: float = 1.0,
    floor_tolerance: float = 0.05,
    cap: float = 1.0,
) -> np.ndarray:
    """Distance (m, capped at ``cap``) from grid points (meshgrid ``xs``, ``ys``) to the nearest
    footprint of anything the robot would hit: primitives reaching below ``obstacle_height`` and
    above ``floor_tolerance`` (the same height classes as the sensor models, so the map calls
    an obstacle what the maps call occupied)."""
    dist = np.full(xs.shape, cap, dtype=np.float64)
    x0, y0 = xs[0, 0], ys[0, 0]
    res = xs[0, 1] - xs[0, 0] if xs.shape[1] > 1 else 1.0
    rows, cols = xs.shape

    def window(cx, cy, reach):
        c0 = max(int(np.floor((cx - reach - x0) / res)), 0)
        c1 = min(int(np.ceil((cx + reach - x0) / res)) + 1, cols)
        r0 = max(int(np.floor((cy - reach - y0) / res)), 0)
        r1 = min(int(np.ceil((cy + reach - y0) / res)) + 1, rows)
        return slice(r0, r1), slice(c0, c1)

    for cx, cy, yaw, hx, hy, z0, z1 in world.boxes:
        if z0 >= obstacle_height or z1 <= floor_tolerance:
            continue
        sl = window(cx, cy, np.hypot(hx, hy) + cap)
        if sl[0].start >= sl[0].stop or sl[1].start >= sl[1].stop:
            continue
        dx = xs[sl] - cx
        dy = ys[sl] - cy
        c, s = np.cos(yaw), np.sin(yaw)
        lx = np.abs(c * dx + s * dy) - hx
        ly = np.abs(-s * dx + c * dy) - hy
        d = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))
        np.minimum(dist[sl], d, out=dist[sl])
    for cx, cy, r, z0, z1 in world.cylinders:
        if z0 >= obstacle_height or z1 <= floor_tolerance:
            continue
        sl = window(cx, cy, r + cap)
        if sl[0].start >= sl[0].stop or sl[1].start >= sl[1].stop:
            continue
        d = np.maximum(np.hypot(xs[sl] - cx, ys[sl] - cy) - r, 0.0)
        np.minimum(dist[sl], d, out=dist[sl])
    return dist


def largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 4-connected component of a boolean grid (flood fill by masked dilation;
    no scipy in the runtime)."""
    remaining = mask.copy()
    best = np.zeros_like(mask)
    best_size = 0
    while remaining.sum() > best_size:
        flat = int(np.argmax(remaining))
        comp = np.zeros_like(mask)
        comp.flat[flat] = True
        while True:
            grown = comp.copy()
            grown[1:, :] |= comp[:-1, :]
            grown[:-1, :] |= comp[1:, :]
            grown[:, 1:] |= comp[:, :-1]
            grown[:, :-1] |= comp[:, 1:]
            grown &= remaining
            if grown.sum() == comp.sum():
                break
            comp = grown
        size = int(comp.sum())
        if size > best_size:
            best, best_size = comp, size
        remaining &= ~comp
    return best


def free_space_map(
    world: World,
    robot_radius: float = 0.2,
    resolution: float = 0.05,
    obstacle_height: float = 1.0,
    floor_tolerance: float = 0.05,
) -> FreeSpaceMap:
    """All positions where a disc robot of ``robot_radius`` fits on the floor, keeping the
    largest connected region (the one the robot can actually drive around in)."""
    if robot_radius < 0 or resolution <= 0:
        raise ValueError("robot_radius must be >= 0 and resolution > 0")
    bx0, by0, bx1, by1 = world.bounds
    cols = int(np.ceil((bx1 - bx0) / resolution))
    rows = int(np.ceil((by1 - by0) / resolution))
    xs = bx0 + (np.arange(cols) + 0.5) * resolution
    ys = by0 + (np.arange(rows) + 0.5) * resolution
    gx, gy = np.meshgrid(xs, ys)
    clearance = obstacle_clearance(
        world, gx, gy, obstacle_height, floor_tolerance, cap=max(1.0, robot_radius + resolution)
    )
    inside = world.inside_floor(gx, gy)
    fits = inside & (clearance > robot_radius)
    return FreeSpaceMap(
        free=largest_component(fits),
        clearance=clearance.astype(np.float32),
        resolution=resolution,
        origin_x=bx0,
        origin_y=by0,
        robot_radius=robot_radius,
    )
