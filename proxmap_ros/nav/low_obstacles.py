"""Low things on the floor where the robot drives: the episode families that test a filled strip.

A depth camera 0.5 m up sees the floor only from 0.5 m ahead, so a robot that has just turned on
the spot does not see a shoe 0.3 m in front of it now, though it may have seen it on the way
there. A fill that copies the floor beyond the strip into it (the nearest known cell) is nearly
always right in rooms whose floor is clear near the walkways, and that is why it looks fast.
These families put the exceptions in: shoes, toys, boxes and cables, 0.06-0.3 m high, placed

- beside the reference path (0.1-0.25 m from the robot's edge as it drives past), and
- in the blind strip after the reference path's turns on the spot (its near side 0.03-0.2 m
  from the turning robot's edge, in its new corridor or just beside it). In ``living-low`` only
  where the robot on the reference path saw it before the turn (the depth camera marks part of
  it occupied from one of the poses on the way there), so that a robot that remembers what it
  saw can avoid it; in ``living-low-blind`` wherever it fits, so that no forward camera sees it
  and the methods differ only in how fast they hit it (``Result.collision_speed``).

Anything up to 5 cm high is floor to the sensor models (``CollectionParams.floor_tolerance``) and
to the collision test alike: the robot's body clears 5 cm and hits everything above it up to 1 m
(``sim.freespace.obstacle_clearance``), so every obstacle here can be hit. An episode is kept
only if the navigation planner, with the whole room sensed, can still plan from every pose of the
reference way (``plannable``): obstacles test the methods, not the planner's 0.2 m cells.

Every draw comes from a generator seeded by (setting, seed, episode, attempt): the same
arguments give the same obstacles.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..core import grid as g
from ..core.transforms import se2_inverse_apply
from ..sim.freespace import obstacle_clearance
from ..sim.render import NO_NOISE, Renderer
from ..sim.world import World
from . import methods as M
from .params import NavParams
from .planner import CostWeights, MemoryMap, path_to
from .rooms import RoomNav, room_nav, room_nav_of, world_of


@dataclass(frozen=True)
class LowObstacleParams:
    """How many low obstacles, where and how big."""

    beside_spacing: tuple[float, float] = (0.3, 0.7)  # metres of path between two beside it
    # from the robot's edge to the obstacle [m]: close, yet clear of the planner's inflation
    # (0.05 m beyond the robot) for a robot a little off the path
    beside_gap: tuple[float, float] = (0.1, 0.25)
    # from the turning robot's edge to the near side of a strip obstacle [m]: inside the
    # camera's blind 0.5 m
    strip_gap: tuple[float, float] = (0.03, 0.2)
    strip_in_corridor: float = 0.5  # share of strip obstacles in the new corridor, not beside
    min_turn_deg: float = 20.0  # turns smaller than this keep the strip in view
    # of the goal and the start [m]: the episodes' own rule (the robot starts 0.3 m clear of
    # furniture); the blind family keeps only the robot's footprint clear at the start, since the
    # strip after its first turn is where the robot has seen nothing yet
    keep_clear: float = 0.5
    start_clear: float = 0.5
    visible_from: int = 8  # poses before a turn from which a strip obstacle must be seen
    # "seen": a strip obstacle only where the way there showed it; "hidden": a flat one (a
    # cable, a shoe lying across, a small toy) straight ahead, which the camera cannot see from
    # where the robot turned, whatever it saw before: every forward camera runs into it, and
    # what differs between methods is how fast
    strip: str = "seen"
    hidden_gap: tuple[float, float] = (0.02, 0.06)  # robot's edge to a hidden obstacle [m]


#: the settings of this family (living test rooms, rooms.SETTINGS) and how they place obstacles
LOW_SETTINGS = {
    "living-low": LowObstacleParams(),
    "living-low-blind": LowObstacleParams(strip="hidden", start_clear=0.22),
}


Primitive = tuple[float, ...]


@dataclass(frozen=True)
class LowObstacles:
    """Boxes (cx, cy, yaw, hx, hy, z0, z1) and cylinders (cx, cy, r, z0, z1) with their kinds."""

    boxes: tuple[Primitive, ...] = ()
    cylinders: tuple[Primitive, ...] = ()
    box_kinds: tuple[str, ...] = ()
    cylinder_kinds: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.boxes) + len(self.cylinders)

    def plus(self, other: "LowObstacles") -> "LowObstacles":
        return LowObstacles(
            self.boxes + other.boxes,
            self.cylinders + other.cylinders,
            self.box_kinds + other.box_kinds,
            self.cylinder_kinds + other.cylinder_kinds,
        )


def with_obstacles(world: World, extra: LowObstacles) -> World:
    """``world`` with the extra primitives (kinds prefixed "low_")."""
    if not len(extra):
        return world
    return dataclasses.replace(
        world,
        boxes=np.vstack([world.boxes, np.asarray(extra.boxes, dtype=np.float64).reshape(-1, 7)]),
        box_kinds=list(world.box_kinds) + [f"low_{k}" for k in extra.box_kinds],
        cylinders=np.vstack(
            [world.cylinders, np.asarray(extra.cylinders, dtype=np.float64).reshape(-1, 5)]
        ),
        cylinder_kinds=list(world.cylinder_kinds) + [f"low_{k}" for k in extra.cylinder_kinds],
    )


@dataclass(frozen=True)
class _Shape:
    """One low obstacle before it is placed: what it is, its sizes, and how far it reaches
    across the path (``across``) and in any direction (``radius``) from its centre."""

    kind: str
    dims: tuple[float, ...]  # box: yaw, hx, hy, height; cylinder: r, height
    across: float
    radius: float
    along: float = 0.0  # half extent along the heading it was drawn for (flat shapes)

    def at(self, x: float, y: float) -> LowObstacles:
        if self.kind == "toy":
            r, h = self.dims
            return LowObstacles(cylinders=((x, y, r, 0.0, h),), cylinder_kinds=(self.kind,))
        yaw, hx, hy, h = self.dims
        return LowObstacles(boxes=((x, y, yaw, hx, hy, 0.0, h),), box_kinds=(self.kind,))


def episode_room(domain: str, room: int, extra: LowObstacles, params: NavParams) -> RoomNav:
    """The room of an episode: the setting's world, with the episode's low obstacles if any
    (built once per episode and worker: the free-space maps must know them)."""
    if not len(extra):
        return room_nav(domain, room, params)
    return _low_room(
        domain,
        room,
        extra,
        params.robot_radius,
        params.weights.inflation,
        params.cell,
        params.map_resolution,
    )


@lru_cache(maxsize=4)
def _low_room(
    domain: str,
    room: int,
    extra: LowObstacles,
    robot_radius: float,
    inflation: float,
    cell: float,
    map_resolution: float,
) -> RoomNav:
    params = NavParams(
        cell=cell,
        map_resolution=map_resolution,
        robot_radius=robot_radius,
        weights=CostWeights(inflation=inflation),
    )
    return room_nav_of(with_obstacles(world_of(domain, room), extra), params)


def plannable(room: RoomNav, positions, goal, params: NavParams) -> bool:
    """Whether the navigation planner finds a way to ``goal`` from each of ``positions`` when
    it has sensed the whole room. The reference l_i drives on a 5 cm map of where the robot fits,
    the planner on 0.2 m cells that keep clear of what it saw: a low obstacle beside a narrow
    walkway can close it for the second while the first still passes, and a robot standing
    there can then not plan at all, whatever its method."""
    frame = room.frame
    fx, fy = frame.fine_centres()
    gap = obstacle_clearance(
        room.world,
        fx,
        fy,
        room.collect.max_obstacle_height,
        room.collect.floor_tolerance,
        cap=frame.resolution,
    )
    memory = MemoryMap(frame)
    # off the room's floor counts as an obstacle: no way of an episode leaves the room
    blocked = (gap <= 0.0) | ~room.world.inside_floor(fx, fy)
    memory.sensed = np.where(blocked, 1, -1).astype(np.int8)
    cost_map = memory.cost_map(params.weights, params.robot_radius)
    goal_cell = frame.cell_index(*goal)
    return all(path_to(cost_map, p, goal_cell) is not None for p in positions)


def _draw_shape(rng: np.random.Generator, heading: float, cable_ok: bool) -> _Shape:
    """A shoe, a toy, a box or (beside a path) a cable lying along ``heading``."""
    kind = int(rng.integers(4 if cable_ok else 3))
    yaw = float(rng.uniform(-math.pi, math.pi))
    if kind == 0:
        r = math.hypot(0.13, 0.045)
        return _Shape("shoe", (yaw, 0.13, 0.045, float(rng.uniform(0.08, 0.14))), r, r)
    if kind == 1:
        r = float(rng.uniform(0.04, 0.09))
        return _Shape("toy", (r, float(rng.uniform(0.06, 0.3))), r, r)
    if kind == 2:
        hx, hy = (float(v) for v in rng.uniform(0.08, 0.18, size=2))
        r = math.hypot(hx, hy)
        return _Shape("box", (yaw, hx, hy, float(rng.uniform(0.1, 0.3))), r, r)
    half, w = float(rng.uniform(0.25, 0.5)), float(rng.uniform(0.015, 0.025))
    return _Shape("cable", (heading, half, w, float(rng.uniform(0.06, 0.08))), w, half)


def _draw_flat(rng: np.random.Generator, heading: float) -> _Shape:
    """Something too flat for a camera 0.5 m up to see just in front of the robot, lying
    across ``heading``: a cable, a shoe on its side, a small toy (6-10 cm high)."""
    kind = int(rng.integers(3))
    h = float(rng.uniform(0.06, 0.1))
    across_yaw = heading + math.pi / 2
    if kind == 0:
        half, w = float(rng.uniform(0.2, 0.35)), float(rng.uniform(0.015, 0.025))
        return _Shape("cable", (across_yaw, half, w, h), half, half, along=w)
    if kind == 1:
        r = math.hypot(0.13, 0.045)
        return _Shape("shoe", (across_yaw, 0.13, 0.045, h), 0.13, r, along=0.045)
    r = float(rng.uniform(0.03, 0.05))
    return _Shape("toy", (r, h), r, r, along=r)


def _footprint_points(item: LowObstacles, step: float = 0.02) -> np.ndarray:
    """World points covering the obstacle's footprint (for the visibility check)."""
    pts = []
    for cx, cy, yaw, hx, hy, _, _ in item.boxes:
        u, v = np.meshgrid(np.arange(-hx, hx + 1e-9, step), np.arange(-hy, hy + 1e-9, step))
        c, s = math.cos(yaw), math.sin(yaw)
        pts.append(np.stack([cx + c * u - s * v, cy + s * u + c * v], axis=-1).reshape(-1, 2))
    for cx, cy, r, _, _ in item.cylinders:
        u, v = np.meshgrid(np.arange(-r, r + 1e-9, step), np.arange(-r, r + 1e-9, step))
        inside = u**2 + v**2 <= r**2
        pts.append(np.stack([cx + u[inside], cy + v[inside]], axis=-1))
    return np.vstack(pts)


def _seen(renderer: Renderer, collect, item: LowObstacles, poses) -> bool:
    """Whether the depth camera marks part of ``item`` occupied from one of ``poses``."""
    points = _footprint_points(item)
    for pose in poses:
        counts = M.sense(renderer, pose, "depth", collect, NO_NOISE, np.random.default_rng(0))
        local = se2_inverse_apply(pose, points)
        i, j, inside = g.PROXIMAL_GRID.world_to_cell(local[:, 0], local[:, 1])
        if inside.any() and (counts[i[inside], j[inside]] > 0).any():
            return True
    return False


def _fits(room: RoomNav, x: float, y: float, radius: float, keep: list, clear_of) -> bool:
    """On the room's floor, clear of its furniture and of the obstacles placed so far, and
    ``clear_of`` (point, distance) pairs respected."""
    if not room.world.inside_floor(x, y) or room.clearance(x, y) < radius + 0.03:
        return False
    if any(math.hypot(x - kx, y - ky) < radius + kr + 0.05 for kx, ky, kr in keep):
        return False
    return all(math.hypot(x - px, y - py) >= d + radius for (px, py), d in clear_of)


def place_low_obstacles(
    room: RoomNav,
    trace: list[tuple[str, tuple[float, float, float]]],
    start,
    goal,
    robot_radius: float,
    rng: np.random.Generator,
    params: LowObstacleParams = LowObstacleParams(),
) -> LowObstacles:
    """Low obstacles beside the reference ``trace`` and in the strip after its turns.

    ``trace`` is the reference run's steps in order, ("move" | "rotate", pose after the step),
    beginning with ("start", start pose).
    """
    placed = LowObstacles()
    keep: list[tuple[float, float, float]] = []
    clear = [(tuple(start), params.start_clear), (tuple(goal), params.keep_clear)]
    poses = [p for _, p in trace]
    # beside the path, every beside_spacing metres of it, alternating sides at random
    travelled, next_at = 0.0, float(rng.uniform(*params.beside_spacing))
    for k in range(1, len(trace)):
        if trace[k][0] != "move":
            continue
        (x0, y0, yaw), (x1, y1, _) = poses[k - 1], poses[k]
        length = math.hypot(x1 - x0, y1 - y0)
        while travelled + length >= next_at:
            t = (next_at - travelled) / max(length, 1e-9)
            next_at += float(rng.uniform(*params.beside_spacing))
            side = 1.0 if rng.random() < 0.5 else -1.0
            gap = float(rng.uniform(*params.beside_gap))
            px, py = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
            shape = _draw_shape(rng, yaw, cable_ok=True)
            for sign in (side, -side):  # the other side where furniture leaves no room
                off = sign * (robot_radius + gap + shape.across)
                cx, cy = px - math.sin(yaw) * off, py + math.cos(yaw) * off
                if _fits(room, cx, cy, shape.radius, keep, clear):
                    placed = placed.plus(shape.at(cx, cy))
                    keep.append((cx, cy, shape.radius))
                    break
        travelled += length
    # in the strip after each turn on the spot, where the way there showed it
    for k in range(1, len(trace)):
        if trace[k][0] != "rotate":
            continue
        (x, y, before), (_, _, after) = poses[k - 1], poses[k]
        turn = math.atan2(math.sin(after - before), math.cos(after - before))
        if abs(turn) < math.radians(params.min_turn_deg):
            continue
        if params.strip == "hidden":
            shape = _draw_flat(rng, after)
            ahead = robot_radius + float(rng.uniform(*params.hidden_gap)) + shape.along
            lateral = float(rng.uniform(-0.1, 0.1))
        else:
            shape = _draw_shape(rng, after, cable_ok=False)
            ahead = robot_radius + float(rng.uniform(*params.strip_gap)) + shape.radius
            if rng.random() < params.strip_in_corridor:
                lateral = float(rng.uniform(-0.1, 0.1))
            else:
                lateral = (1.0 if rng.random() < 0.5 else -1.0) * (
                    robot_radius + shape.across + float(rng.uniform(0.03, 0.15))
                )
        c, s = math.cos(after), math.sin(after)
        cx, cy = x + c * ahead - s * lateral, y + s * ahead + c * lateral
        stand = [((x, y), robot_radius + 0.02)]  # not under the robot where it turns
        if not _fits(room, cx, cy, shape.radius, keep, clear + stand):
            continue
        item = shape.at(cx, cy)
        renderer = Renderer(with_obstacles(room.world, placed.plus(item)))
        if params.strip == "hidden":
            # out of sight from where the robot stands after the turn
            ok = not _seen(renderer, room.collect, item, [poses[k]])
        else:
            ok = _seen(renderer, room.collect, item, poses[max(0, k - params.visible_from) : k])
        if ok:
            placed = placed.plus(item)
            keep.append((cx, cy, shape.radius))
    return placed
