"""The bags' scripted drive: a long collision-free path through a room, driven at constant
speed."""

from __future__ import annotations

import heapq
import math

import numpy as np

from .freespace import FreeSpaceMap


def plan_path(free: FreeSpaceMap, clearance: float) -> np.ndarray:
    """A long collision-free drive between two cells far apart along the floor (the ends of a
    double sweep from the roomiest cell), shortest on the cells with at least ``clearance`` (or
    the most the room offers), then smoothed. Returns (N, 2) world points."""
    clear = free.clearance
    need = clearance
    while True:
        ok = free.free & (clear >= need)
        if ok.sum() > 50 or need <= free.robot_radius + 1e-6:
            break
        need = max(free.robot_radius, need - 0.05)
    roomiest = np.unravel_index(int(np.argmax(np.where(ok, clear, -1.0))), ok.shape)
    # two sweeps: the cell farthest from the roomiest one, then the cell farthest from that
    dist, _ = _dijkstra(ok, roomiest)
    start = np.unravel_index(int(np.argmax(np.where(np.isfinite(dist), dist, -1.0))), ok.shape)
    dist, parent = _dijkstra(ok, start)
    far = np.unravel_index(int(np.argmax(np.where(np.isfinite(dist), dist, -1.0))), ok.shape)
    route = [far]
    while route[-1] != start:
        route.append(parent[route[-1]])
    cells = np.array(route[::-1], dtype=np.float64)
    xy = np.stack(
        [
            free.origin_x + (cells[:, 1] + 0.5) * free.resolution,
            free.origin_y + (cells[:, 0] + 0.5) * free.resolution,
        ],
        axis=1,
    )
    # smooth (moving average over ~0.5 m), keeping only versions that stay on free cells
    for window in (21, 11, 5, 1):
        if window == 1:
            return xy
        pad = np.pad(xy, ((window // 2, window // 2), (0, 0)), mode="edge")
        kernel = np.ones(window) / window
        smooth = np.stack([np.convolve(pad[:, k], kernel, mode="valid") for k in (0, 1)], axis=1)
        if free.is_free(smooth[:, 0], smooth[:, 1]).all():
            return smooth
    return xy


def _dijkstra(ok: np.ndarray, start):
    rows, cols = ok.shape
    dist = np.full(ok.shape, np.inf)
    dist[start] = 0.0
    parent = {}
    heap = [(0.0, start)]
    steps = [
        (-1, 0, 1.0),
        (1, 0, 1.0),
        (0, -1, 1.0),
        (0, 1, 1.0),
        (-1, -1, math.sqrt(2)),
        (-1, 1, math.sqrt(2)),
        (1, -1, math.sqrt(2)),
        (1, 1, math.sqrt(2)),
    ]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr, dc, w in steps:
            rr, cc = r + dr, c + dc
            if 0 <= rr < rows and 0 <= cc < cols and ok[rr, cc] and d + w < dist[rr, cc]:
                dist[rr, cc] = d + w
                parent[(rr, cc)] = (r, c)
                heapq.heappush(heap, (d + w, (rr, cc)))
    return dist, parent


class PathDrive:
    """Constant speed along a polyline; heading along the path (smoothed), twist by difference."""

    def __init__(self, points: np.ndarray, speed: float):
        seg = np.hypot(*np.diff(points, axis=0).T)
        keep = np.r_[True, seg > 1e-9]
        self.points = points[keep]
        self.s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(self.points, axis=0).T))]
        self.length = float(self.s[-1])
        self.speed = speed
        tangents = np.gradient(self.points, self.s, axis=0)
        self.heading = np.unwrap(np.arctan2(tangents[:, 1], tangents[:, 0]))

    def pose(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = np.clip(np.asarray(t, dtype=np.float64) * self.speed, 0.0, self.length)
        x = np.interp(s, self.s, self.points[:, 0])
        y = np.interp(s, self.s, self.points[:, 1])
        yaw = np.interp(s, self.s, self.heading)
        return x, y, yaw

    def twist(self, t: float, dt: float = 0.05) -> tuple[float, float]:
        x0, y0, a0 = self.pose(t)
        x1, y1, a1 = self.pose(t + dt)
        return float(np.hypot(x1 - x0, y1 - y0) / dt), float((a1 - a0) / dt)
