"""The robot's memory map, the 0.2 m cost map built from it, and Dijkstra on that cost map.

The paper: "the robot generates an occupancy map using the RGBD camera and maintains a global
occupancy map in its memory. A prediction network augments the occupancy map and the global map
is updated using the same method as for ground truth generation (Eq. 1). This global map is used
as the cost map for path planning with Dijkstra's algorithm ... The room is discretized into a
grid of square cells with sides of 0.2 m ... the sensed occupied and free areas are given
preference over the predicted counterparts in the maps, and the costs are accordingly weighted."

So the memory map keeps two evidence layers in the world frame, both updated with
``core.grid.fuse_views`` (Eq. 1): what the sensor saw (the observed grid's counts) and what the
method filled in (its predicted cells as counts). A sensed cell always overrides a predicted one.
The cost map samples both on 0.2 m cells: a cell whose centre is within the inflation radius of a
sensed obstacle is blocked, one near a predicted obstacle costs ``predicted_occupied``, and the
others cost the mean of their fine cells' weights (sensed free < predicted free < unknown), so the
planner prefers what was seen over what was guessed, and a guess over nothing.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from ..core.grid import PROXIMAL_GRID, GridGeometry, fuse_views
from ..core.transforms import se2_apply

SQRT2 = math.sqrt(2.0)
# 8-connected moves (di, dj, length in cells)
_MOVES = (
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (1, 1, SQRT2),
    (1, -1, SQRT2),
    (-1, 1, SQRT2),
    (-1, -1, SQRT2),
)


@dataclass(frozen=True)
class CostWeights:
    """Traversal cost per metre of each kind of cell (1 = sensed free floor).

    The defaults are what the training rooms chose (docs/navigation.md). ``inflation`` is the
    clearance kept from evidence of obstacles beyond the robot's radius; ``math.inf`` for
    ``predicted_occupied`` treats predicted obstacles like sensed ones.
    """

    sensed_free: float = 1.0
    predicted_free: float = 1.25
    unknown: float = 2.0
    predicted_occupied: float = 20.0
    inflation: float = 0.05

    def __post_init__(self) -> None:
        if not 0.0 < self.sensed_free <= self.predicted_free <= self.unknown:
            raise ValueError("weights must satisfy 0 < sensed_free <= predicted_free <= unknown")
        if not self.predicted_occupied >= self.unknown:
            raise ValueError("predicted_occupied must be at least the unknown weight")
        if self.inflation < 0.0:
            raise ValueError("inflation must be >= 0")


@dataclass
class CostMap:
    """Costs per metre of 0.2 m cells (inf = blocked) and the fine mask a straight segment must
    avoid (centres within the inflated radius of an obstacle)."""

    cost: np.ndarray  # (R, C) float64
    fine_blocked: np.ndarray  # (R * k, C * k) bool
    frame: "MapFrame"


@dataclass(frozen=True)
class MapFrame:
    """A world-aligned fine grid whose k x k blocks are the planner's cells (k odd, so a
    planner cell's centre is a fine cell's centre)."""

    origin_x: float
    origin_y: float
    rows: int  # planner cells
    cols: int
    cell: float = 0.2
    k: int = 5

    @classmethod
    def around(
        cls, bounds, cell: float = 0.2, resolution: float = 0.04, margin: float = 0.4
    ) -> "MapFrame":
        k = int(round(cell / resolution))
        if k < 1 or k % 2 == 0 or abs(k * resolution - cell) > 1e-9:
            raise ValueError(
                f"cell {cell} must be an odd multiple of the map resolution {resolution}"
            )
        bx0, by0, bx1, by1 = bounds
        x0 = math.floor((bx0 - margin) / cell) * cell
        y0 = math.floor((by0 - margin) / cell) * cell
        cols = int(math.ceil((bx1 + margin - x0) / cell))
        rows = int(math.ceil((by1 + margin - y0) / cell))
        return cls(x0, y0, rows, cols, cell, k)

    @property
    def resolution(self) -> float:
        return self.cell / self.k

    @property
    def fine_shape(self) -> tuple[int, int]:
        return (self.rows * self.k, self.cols * self.k)

    def cell_of(self, x, y):
        """Planner cell (r, c) of world points; may lie outside."""
        c = np.floor((np.asarray(x, dtype=np.float64) - self.origin_x) / self.cell).astype(
            np.int64
        )
        r = np.floor((np.asarray(y, dtype=np.float64) - self.origin_y) / self.cell).astype(
            np.int64
        )
        return r, c

    def cell_index(self, x: float, y: float) -> tuple[int, int]:
        """Planner cell (r, c) of one world point, as the planner's cell keys; may lie outside."""
        r, c = self.cell_of(x, y)
        return int(r), int(c)

    def centre(self, r, c):
        return (
            self.origin_x + (np.asarray(c) + 0.5) * self.cell,
            self.origin_y + (np.asarray(r) + 0.5) * self.cell,
        )

    def fine_of(self, x, y):
        res = self.resolution
        c = np.floor((np.asarray(x, dtype=np.float64) - self.origin_x) / res).astype(np.int64)
        r = np.floor((np.asarray(y, dtype=np.float64) - self.origin_y) / res).astype(np.int64)
        return r, c

    def fine_centres(self):
        res = self.resolution
        rows, cols = self.fine_shape
        return np.meshgrid(
            self.origin_x + (np.arange(cols) + 0.5) * res,
            self.origin_y + (np.arange(rows) + 0.5) * res,
        )

    def inside(self, r, c) -> np.ndarray:
        return (r >= 0) & (r < self.rows) & (c >= 0) & (c < self.cols)


def dilate(mask: np.ndarray, radius_cells: float) -> np.ndarray:
    """Cells within ``radius_cells`` (centre to centre) of a True cell (a disc, no scipy)."""
    r = int(math.floor(radius_cells))
    if r <= 0 or not mask.any():
        return mask.copy()
    h, w = mask.shape
    padded = np.zeros((h + 2 * r, w + 2 * r), dtype=bool)
    padded[r : r + h, r : r + w] = mask
    out = np.zeros_like(mask)
    for di in range(-r, r + 1):
        span = int(math.floor(math.sqrt(max(radius_cells**2 - di * di, 0.0))))
        for dj in range(-span, span + 1):
            out |= padded[r + di : r + di + h, r + dj : r + dj + w]
    return out


class MemoryMap:
    """The robot's global map: sensed and predicted counts on the fine world grid (Eq. 1)."""

    def __init__(self, frame: MapFrame, geometry: GridGeometry = PROXIMAL_GRID):
        self.frame = frame
        self.geometry = geometry
        self.sensed = np.zeros(frame.fine_shape, dtype=np.int8)
        self.predicted = np.zeros(frame.fine_shape, dtype=np.int8)
        x, y = geometry.cell_centers()
        self._local = np.stack([x.ravel(), y.ravel()], axis=1)

    def project(self, counts: np.ndarray, pose) -> np.ndarray:
        """A local count grid at ``pose`` as counts on the fine world grid: each world cell
        takes the Eq. 1 fusion of the local cells whose centres fall in it (0 where none)."""
        flat = np.asarray(counts).ravel()
        nz = np.flatnonzero(flat)
        out = np.zeros(self.frame.fine_shape, dtype=np.int8)
        if nz.size == 0:
            return out
        world = se2_apply(pose, self._local[nz])
        r, c = self.frame.fine_of(world[:, 0], world[:, 1])
        rows, cols = self.frame.fine_shape
        ok = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        idx = r[ok] * cols + c[ok]
        v = flat[nz][ok].astype(np.int32)
        total = np.bincount(idx, weights=v, minlength=rows * cols)
        strongest = np.zeros(rows * cols, dtype=np.int32)
        np.maximum.at(strongest, idx, np.abs(v))
        return (strongest * np.sign(total)).astype(np.int8).reshape(rows, cols)

    def update(
        self, pose, observed_counts: np.ndarray, predicted_counts: np.ndarray | None = None
    ) -> None:
        self.sensed = fuse_views(self.sensed, self.project(observed_counts, pose))
        if predicted_counts is not None:
            self.predicted = fuse_views(self.predicted, self.project(predicted_counts, pose))

    def cost_map(self, weights: CostWeights, robot_radius: float) -> CostMap:
        f = self.frame
        sensed_occ = self.sensed > 0
        unsensed = self.sensed == 0
        pred_occ = unsensed & (self.predicted > 0)
        radius = (robot_radius + weights.inflation) / f.resolution
        near_sensed = dilate(sensed_occ, radius)
        near_pred = dilate(pred_occ, radius)
        w = np.full(f.fine_shape, weights.unknown)
        w[self.sensed < 0] = weights.sensed_free
        w[unsensed & (self.predicted < 0)] = weights.predicted_free
        k = f.k
        cost = w.reshape(f.rows, k, f.cols, k).mean(axis=(1, 3))
        centre = (slice(k // 2, None, k), slice(k // 2, None, k))
        cost = np.where(near_pred[centre], np.maximum(cost, weights.predicted_occupied), cost)
        cost[near_sensed[centre]] = math.inf
        fine_blocked = near_sensed | (
            near_pred if math.isinf(weights.predicted_occupied) else False
        )
        return CostMap(cost, fine_blocked, f)


def truth_cost_map(frame: MapFrame, is_free) -> CostMap:
    """The map of all reachable positions (the paper's reference for l_i): cost 1 where a robot
    fits (``is_free(x, y)``, e.g. ``FreeSpaceMap.is_free``), blocked elsewhere."""
    fx, fy = frame.fine_centres()
    fine_free = is_free(fx, fy)
    cx, cy = frame.centre(*np.indices((frame.rows, frame.cols)))
    cost = np.where(is_free(cx, cy), 1.0, math.inf)
    return CostMap(cost, ~fine_free, frame)


def dijkstra(
    cost: np.ndarray, goal: tuple[int, int], start: tuple[int, int] | None = None
) -> np.ndarray:
    """Cost-to-go from every cell to ``goal`` on the 8-connected grid (edge = length in cells x
    the mean cost of its two cells; no diagonal past a blocked cell). Stops once ``start`` is
    settled. The goal and start cells are entered whatever their cost (a robot already standing
    in an inflated cell must still be able to leave it)."""
    rows, cols = cost.shape
    c = cost.copy()
    for cell in (goal, start):
        if cell is not None and not math.isfinite(c[cell]):
            c[cell] = max(
                1.0, float(np.nanmax(np.where(np.isfinite(cost), cost, np.nan), initial=1.0))
            )
    dist = np.full(cost.shape, math.inf)
    dist[goal] = 0.0
    heap = [(0.0, goal[0], goal[1])]
    cl = c.tolist()
    dl = dist.tolist()
    done = [[False] * cols for _ in range(rows)]
    while heap:
        d, i, j = heapq.heappop(heap)
        if done[i][j]:
            continue
        done[i][j] = True
        if start is not None and (i, j) == start:
            break
        ci = cl[i][j]
        for di, dj, length in _MOVES:
            ni, nj = i + di, j + dj
            if not (0 <= ni < rows and 0 <= nj < cols) or done[ni][nj]:
                continue
            cn = cl[ni][nj]
            if cn == math.inf:
                continue
            if di and dj and (cl[i][nj] == math.inf or cl[ni][j] == math.inf):
                continue
            nd = d + length * 0.5 * (ci + cn)
            if nd < dl[ni][nj]:
                dl[ni][nj] = nd
                heapq.heappush(heap, (nd, ni, nj))
    return np.array(dl)


def shortest_path(
    cost: np.ndarray, start: tuple[int, int], goal: tuple[int, int]
) -> list[tuple[int, int]] | None:
    """Cells from ``start`` to ``goal`` (both included) of least cost, or None if unreachable."""
    dist = dijkstra(cost, goal, start)
    if not math.isfinite(dist[start]):
        return None
    rows, cols = cost.shape
    path = [start]
    i, j = start
    seen = {start}
    while (i, j) != goal:
        best, nxt = math.inf, None
        for di, dj, length in _MOVES:
            ni, nj = i + di, j + dj
            if not (0 <= ni < rows and 0 <= nj < cols) or (ni, nj) in seen:
                continue
            if not math.isfinite(dist[ni, nj]):
                continue
            if di and dj and (not math.isfinite(cost[i, nj]) or not math.isfinite(cost[ni, j])):
                continue
            # the step cost as dijkstra counted it (start/goal cells may have been opened up)
            ci = cost[i, j] if math.isfinite(cost[i, j]) else 1.0
            cn = cost[ni, nj] if math.isfinite(cost[ni, nj]) else 1.0
            total = dist[ni, nj] + length * 0.5 * (ci + cn)
            if total < best - 1e-12:
                best, nxt = total, (ni, nj)
        if nxt is None:
            return None
        i, j = nxt
        seen.add(nxt)
        path.append(nxt)
    return path


def segment_clear(cost_map: CostMap, a, b, max_cost: float, step: float | None = None) -> bool:
    """True if the straight move a -> b keeps out of the inflated obstacles and crosses no
    planner cell dearer than ``max_cost`` (so a shortcut never cuts through what the path
    avoided)."""
    f = cost_map.frame
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    length = float(np.hypot(*(b - a)))
    step = f.resolution / 2.0 if step is None else step
    n = max(2, int(math.ceil(length / step)) + 1)
    t = np.linspace(0.0, 1.0, n)[1:]  # the start may lie in an inflated cell; leaving is allowed
    pts = a + t[:, None] * (b - a)
    r, c = f.fine_of(pts[:, 0], pts[:, 1])
    rows, cols = f.fine_shape
    if ((r < 0) | (r >= rows) | (c < 0) | (c >= cols)).any():
        return False
    if cost_map.fine_blocked[r, c].any():
        return False
    cr, cc = f.cell_of(pts[:, 0], pts[:, 1])
    return bool((cost_map.cost[cr, cc] <= max_cost + 1e-9).all())


def waypoint(cost_map: CostMap, path: list[tuple[int, int]], position) -> tuple[int, np.ndarray]:
    """The farthest cell of ``path`` the robot at ``position`` can drive to in a straight line
    (index into ``path``, world centre). Straight lines stop the 8-connected zig-zag from costing
    a rotation every cell; they never cut through blocked or dearer cells than the path's own."""
    f = cost_map.frame
    centres = np.stack(
        f.centre(np.array([p[0] for p in path]), np.array([p[1] for p in path])), axis=1
    )
    costs = np.array([cost_map.cost[p] for p in path])
    costs = np.where(np.isfinite(costs), costs, 0.0)
    running = np.maximum.accumulate(costs)
    pos = np.asarray(position, dtype=np.float64)
    for idx in range(len(path) - 1, 0, -1):
        if segment_clear(cost_map, pos, centres[idx], running[idx]):
            return idx, centres[idx]
    first = 1 if len(path) > 1 else 0
    return first, centres[first]


def next_waypoint(
    cost_map: CostMap, path: list[tuple[int, int]], position, goal
) -> tuple[int, np.ndarray]:
    """``waypoint``, except on a path of one cell (the robot is in the goal's cell): then the goal
    itself, so that the robot still closes the last part of a cell."""
    if len(path) == 1:
        return 0, np.asarray(goal, dtype=np.float64)
    return waypoint(cost_map, path, position)


def path_to(
    cost_map: CostMap, position, goal_cell: tuple[int, int]
) -> list[tuple[int, int]] | None:
    """``shortest_path`` from the cell at ``position``, or None when that lies off the map."""
    start = cost_map.frame.cell_index(position[0], position[1])
    if not cost_map.frame.inside(*start):
        return None
    return shortest_path(cost_map.cost, start, goal_cell)


def plan_world(
    frame: MapFrame, path: list[tuple[int, int]], index: int, position, target
) -> np.ndarray:
    """The plan as a world polyline: the robot's ``position``, the ``target`` it drives to (in
    place of the centre of ``path[index]``), then the centres of the cells after it."""
    cells = np.array(path[index:])
    xs, ys = frame.centre(cells[:, 0], cells[:, 1])
    points = np.stack([xs, ys], axis=1)
    points[0] = target
    return np.vstack([np.asarray(position, dtype=np.float64)[None, :], points])
