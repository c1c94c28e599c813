"""Episodes and the closed loop of the paper's "Navigation Performance".

One step of an episode, as the paper describes it:

1. sense with the forward sensor and build the observed grid (``methods.sense``, the mapper's
   functions); 2. complete it with the method under test (``methods.complete``, the predictor's
   ``complete_counts``); 3. fuse both into the memory map with Eq. 1 and plan with Dijkstra on its
   0.2 m cost map (``planner``); 4. act: rotate to face the next waypoint if it is more than 1
   degree off, else move 20 cm towards it at the speed the speed governor's law allows
   (``core.speed_law.evaluate`` on the completed grid along the plan, with the node's
   ``GridMemory`` recall and ``ScaleLimiter`` ramp). Every move and rotation is one of the
   ``s_max`` steps. Success: within one diagonal cell of the goal. A move that would touch an
   obstacle of the true world ends the episode as a collision (a failure, counted separately).

SCT needs l_i, the time on the shortest path "on the map generated using all the reachable
positions": the same planner, motion rules and step budget on the true free-space map at full
speed (``reference_time``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache

import numpy as np

from ..core import speed_law
from ..core.grid import PROXIMAL_GRID
from ..core.transforms import se2_inverse_apply
from ..sim.collect import CollectionParams
from ..sim.freespace import FreeSpaceMap, free_space_map, obstacle_clearance
from ..sim.render import Renderer
from ..sim.world import World, make_cluttered_world, make_world, split_rooms, stable_seed
from . import methods as M
from .planner import (
    CostWeights,
    MapFrame,
    MemoryMap,
    segment_clear,
    shortest_path,
    truth_cost_map,
    waypoint,
)

#: setting -> (domain, split) of its rooms; "cluttered" is the one larger room of world.py
SETTINGS = {
    "living": ("living", "test"),
    "living-train": ("living", "train"),
    "cluttered": ("cluttered", "test"),
    "apartment": ("apartment", "test"),
}

#: the robot's own size: the simulator's data-collection robot (CollectionParams.robot_radius)
ROBOT_RADIUS = CollectionParams.robot_radius


#: the governor's memory (core.speed_law, chosen on the training rooms: docs/navigation.md)
MEMORY_TIME_S = speed_law.MEMORY_TIME_S


def default_law() -> speed_law.SpeedLawParams:
    """The node's law with the corridor as wide as this robot (0.4 m, the simulator's robot):
    the node's 0.6 m default would see the furniture beside every 0.5 m walkway as an obstacle
    on the plan and stop."""
    return speed_law.SpeedLawParams(robot_width=2 * ROBOT_RADIUS)


@dataclass(frozen=True)
class NavParams:
    """Everything that decides an episode's outcome besides the method and the episode."""

    cell: float = 0.2  # planner cell (paper: 0.2 m)
    map_resolution: float = 0.04  # memory map (5 x 5 per planner cell)
    step: float = 0.2  # metres per move (paper: 20 cm)
    heading_tolerance_deg: float = 1.0  # paper: move only within 1 degree of the waypoint
    max_speed: float = 0.5  # m/s at scale 1
    rotation_speed: float = 1.0  # rad/s; a rotation's time is |angle| / rotation_speed
    stall_time: float = 0.5  # s lost when the law says stop (obstacle within stop_dist)
    s_max: int = 100  # moves + rotations (paper: 100)
    goal_tolerance: float = 0.2 * math.sqrt(2.0)  # one diagonal cell
    robot_radius: float = ROBOT_RADIUS
    memory_time: float = MEMORY_TIME_S  # the governor's memory_time
    substep: float = 0.05  # s, integration of the scale ramp within a move
    weights: CostWeights = field(default_factory=CostWeights)
    law: speed_law.SpeedLawParams = field(default_factory=default_law)
    rates: speed_law.RateLimits = field(default_factory=speed_law.RateLimits)
    mapping: M.ConfidenceMapping = field(default_factory=M.ConfidenceMapping)
    models_dir: str = ""  # where the methods' model files are; "" = the package's models/
    # After a turn, drive to the waypoint the robot turned to while the straight way there is
    # still clear, rather than re-choosing it from the new view. Off in the tables of
    # docs/navigation.md (made before it existed): there 3-4 of 100 living episodes ended in a
    # turn-back-and-forth livelock for every method, because Eq. 1 applied over time flips a cell
    # seen occupied from one heading and free from the other between occupied and unknown
    # (max |c| x sign of a zero sum), and with it the path. Recommended on for the next run.
    keep_turn_target: bool = False

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Episode:
    index: int
    setting: str
    domain: str
    room: int
    start: tuple[float, float]
    yaw: float
    goal: tuple[float, float]
    seed: int
    reference_time: float
    reference_length: float


@dataclass
class Result:
    method: str
    episode: int
    success: bool
    collision: bool
    time: float
    steps: int
    moves: int
    rotations: int
    stalls: int
    no_path: int
    length: float
    reference_time: float
    sct: float
    mean_speed: float
    mean_clearance: float  # gap between the robot's edge and the nearest obstacle [m] (capped)
    min_clearance: float
    collision_at: tuple[float, float] | None
    trajectory: list = field(default_factory=list)  # (x, y, yaw, speed m/s of the move into it)


# --- worlds -------------------------------------------------------------------------------------


#: Navigation runs in the version-1 living rooms, the ones its tables were measured in: version 2's
#: denser clutter (more obstacles for the prediction datasets) leaves many rooms without a start
#: and goal that the episode rules accept (0.3 m clear of furniture, 2 m apart, connected).
NAV_WORLD_VERSION = 1


def world_of(domain: str, room: int) -> World:
    if domain == "cluttered":
        return make_cluttered_world(room)
    return make_world(domain, room, version=NAV_WORLD_VERSION)


def setting_rooms(setting: str) -> tuple[str, tuple[int, ...]]:
    if setting not in SETTINGS:
        raise ValueError(f"unknown setting {setting!r} (choose from {', '.join(SETTINGS)})")
    domain, split = SETTINGS[setting]
    if domain == "cluttered":
        return domain, (0,)
    return domain, split_rooms(domain, split)


@dataclass
class RoomNav:
    """Per world: renderer, true free space (robot-sized, for collisions and clearance), the
    reachable map at the planner's inflation (for l_i and episode sampling), oracle raster."""

    world: World
    renderer: Renderer
    truth_free: FreeSpaceMap
    reachable: FreeSpaceMap
    frame: MapFrame
    collect: CollectionParams
    _truth: M.TruthRaster | None = None

    def truth(self) -> M.TruthRaster:
        if self._truth is None:
            self._truth = M.TruthRaster.of(self.world, self.collect)
        return self._truth

    def clearance(self, x, y) -> np.ndarray:
        """Bilinear distance (m, capped) from robot centres to the nearest obstacle footprint."""
        f = self.truth_free
        gx = (np.asarray(x, dtype=np.float64) - f.origin_x) / f.resolution - 0.5
        gy = (np.asarray(y, dtype=np.float64) - f.origin_y) / f.resolution - 0.5
        rows, cols = f.clearance.shape
        c0 = np.clip(np.floor(gx).astype(np.int64), 0, cols - 2)
        r0 = np.clip(np.floor(gy).astype(np.int64), 0, rows - 2)
        tx = np.clip(gx - c0, 0.0, 1.0)
        ty = np.clip(gy - r0, 0.0, 1.0)
        d = f.clearance.astype(np.float64)
        out = (
            (1 - tx) * (1 - ty) * d[r0, c0]
            + tx * (1 - ty) * d[r0, c0 + 1]
            + (1 - tx) * ty * d[r0 + 1, c0]
            + tx * ty * d[r0 + 1, c0 + 1]
        )
        # off the room's floor (a doorway, the hall beyond) the map says nothing: measure the
        # footprints there directly (walls are boxes, so a wall still counts)
        off = (
            ~self.world.inside_floor(x, y)
            | (gx < 0)
            | (gy < 0)
            | (gx > cols - 1)
            | (gy > rows - 1)
        )
        if np.any(off):
            out = np.array(out, dtype=np.float64, copy=True)
            xs, ys = np.broadcast_to(x, out.shape), np.broadcast_to(y, out.shape)
            for k in zip(*np.nonzero(off)) if out.ndim else [()]:
                out[k] = obstacle_clearance(
                    self.world,
                    np.array([[xs[k]]]),
                    np.array([[ys[k]]]),
                    self.collect.max_obstacle_height,
                    self.collect.floor_tolerance,
                    cap=float(d.max()),
                )[0, 0]
        return out


def room_nav(domain: str, room: int, params: NavParams = NavParams()) -> RoomNav:
    return _room_nav(
        domain,
        room,
        params.robot_radius,
        params.weights.inflation,
        params.cell,
        params.map_resolution,
    )


@lru_cache(maxsize=4)
def _room_nav(
    domain: str,
    room: int,
    robot_radius: float,
    inflation: float,
    cell: float,
    map_resolution: float,
) -> RoomNav:
    return room_nav_of(
        world_of(domain, room),
        NavParams(
            cell=cell,
            map_resolution=map_resolution,
            robot_radius=robot_radius,
            weights=CostWeights(inflation=inflation),
        ),
    )


def room_nav_of(world: World, params: NavParams = NavParams()) -> RoomNav:
    """A RoomNav for any world (tests use hand-made ones)."""
    robot_radius, inflation = params.robot_radius, params.weights.inflation
    cell, map_resolution = params.cell, params.map_resolution
    collect = CollectionParams()
    truth_free = free_space_map(
        world, robot_radius, 0.05, collect.max_obstacle_height, collect.floor_tolerance
    )
    reachable = free_space_map(
        world, robot_radius + inflation, 0.05, collect.max_obstacle_height, collect.floor_tolerance
    )
    frame = MapFrame.around(world.bounds, cell, map_resolution)
    return RoomNav(world, Renderer(world), truth_free, reachable, frame, collect)


# --- the loop -----------------------------------------------------------------------------------


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class Motion:
    """The robot's pose, clock and step budget under the paper's motion rules."""

    def __init__(self, start, yaw: float, params: NavParams):
        self.x, self.y = float(start[0]), float(start[1])
        self.yaw = float(yaw)
        self.p = params
        self.time = 0.0
        self.steps = self.moves = self.rotations = self.stalls = self.no_path = 0
        self.length = 0.0

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)

    def heading_error(self, target) -> float:
        return _wrap(math.atan2(target[1] - self.y, target[0] - self.x) - self.yaw)

    def rotate(self, angle: float) -> None:
        self.yaw = _wrap(self.yaw + angle)
        self.time += abs(angle) / self.p.rotation_speed
        self.steps += 1
        self.rotations += 1

    def move_plan(self, target) -> tuple[np.ndarray, float]:
        """Sample points of the next move towards ``target`` (at most one step) and its length."""
        d = math.hypot(target[0] - self.x, target[1] - self.y)
        length = min(self.p.step, d)
        n = max(2, int(math.ceil(length / 0.02)) + 1)
        t = np.linspace(0.0, length, n)
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.stack([self.x + c * t, self.y + s * t], axis=1), length

    def move(
        self, length: float, limiter: speed_law.ScaleLimiter | None, target: float, immediate: bool
    ) -> float:
        """Drive ``length`` metres straight ahead; returns the time taken. With a limiter the
        speed is max_speed x the limiter's scale as it ramps towards ``target`` (the node's ramp),
        without one at full speed."""
        if limiter is None:
            dt = length / self.p.max_speed
        else:
            dt, left = 0.0, length
            while left > 1e-12:
                scale = limiter.step(target, self.p.substep, immediate)
                v = self.p.max_speed * scale
                if v * self.p.substep >= left:
                    dt += left / v
                    break
                left -= v * self.p.substep
                dt += self.p.substep
        self.x += math.cos(self.yaw) * length
        self.y += math.sin(self.yaw) * length
        self.time += dt
        self.length += length
        self.steps += 1
        self.moves += 1
        return dt


def _path_world(frame: MapFrame, path, wp_index: int, position) -> np.ndarray:
    cells = np.array(path[wp_index:])
    xs, ys = frame.centre(cells[:, 0], cells[:, 1])
    return np.vstack([np.asarray(position, dtype=np.float64)[None, :], np.stack([xs, ys], axis=1)])


def first_contact(points: np.ndarray, gap: np.ndarray) -> tuple[float, float] | None:
    """The first sample point of a move where the robot's disc overlaps an obstacle of the true
    world (``gap`` = clearance - radius < 0), or None."""
    hit = np.asarray(gap) < 0.0
    if not hit.any():
        return None
    k = int(np.argmax(hit))
    return (float(points[k, 0]), float(points[k, 1]))


def run_episode(
    method_name: str,
    ep: Episode,
    params: NavParams = NavParams(),
    keep_trajectory: bool = True,
    room: RoomNav | None = None,
) -> Result:
    """Drive one episode with one method; deterministic in (method, episode, params)."""
    m = M.method(method_name)
    room = room_nav(ep.domain, ep.room, params) if room is None else room
    frame = room.frame
    memory_map = MemoryMap(frame)
    grid_memory = speed_law.GridMemory(horizon_s=params.memory_time)
    limiter = speed_law.ScaleLimiter(params.rates, 0.0)
    noise = room.collect.sensor_noise(room.world)
    truth = room.truth() if m.fill == "oracle" else None
    motion = Motion(ep.start, ep.yaw, params)
    goal = np.array(ep.goal)
    goal_cell = tuple(int(v) for v in frame.cell_of(*ep.goal))
    trajectory = [(motion.x, motion.y, motion.yaw, 0.0)]
    speeds_time = 0.0
    collision_at = None
    clearances = [float(room.clearance(motion.x, motion.y))]

    def done() -> bool:
        return math.hypot(motion.x - goal[0], motion.y - goal[1]) <= params.goal_tolerance + 1e-9

    tolerance = math.radians(params.heading_tolerance_deg)
    turned_to = None

    while not done() and motion.steps < params.s_max:
        rng = np.random.default_rng([ep.seed, motion.steps])
        pose = motion.pose
        observed = M.sense(room.renderer, pose, m.sensor, room.collect, noise, rng)
        predicted_wire, confidence = M.complete(
            m, observed, params.mapping, pose, truth, params.models_dir
        )
        memory_map.update(
            pose,
            observed,
            M.predicted_counts(observed, predicted_wire) if m.fill != "none" else None,
        )
        stamp = int(round(motion.time * 1e9))
        grid_memory.add(stamp, pose, confidence, PROXIMAL_GRID)
        cost_map = memory_map.cost_map(params.weights, params.robot_radius)
        start_cell = tuple(int(v) for v in frame.cell_of(motion.x, motion.y))
        path = (
            shortest_path(cost_map.cost, start_cell, goal_cell)
            if frame.inside(*start_cell)
            else None
        )
        if path is None:
            motion.no_path += 1
            motion.rotate(math.pi / 2)  # look around: the way may be behind the robot
            trajectory.append((motion.x, motion.y, motion.yaw, 0.0))
            continue
        if len(path) == 1:
            wp_index, target = 0, goal
        else:
            wp_index, target = waypoint(cost_map, path, (motion.x, motion.y))
        if (
            params.keep_turn_target
            and turned_to is not None
            and abs(motion.heading_error(turned_to)) <= tolerance
            and segment_clear(cost_map, (motion.x, motion.y), turned_to, math.inf)
        ):
            target = turned_to
            wp_index = min(
                range(len(path)), key=lambda k: math.dist(frame.centre(*path[k]), turned_to)
            )
        turned_to = None
        error = motion.heading_error(target)
        if abs(error) > tolerance:
            motion.rotate(error)
            turned_to = np.asarray(target, dtype=np.float64)
            trajectory.append((motion.x, motion.y, motion.yaw, 0.0))
            continue
        plan = _path_world(frame, path, wp_index, (motion.x, motion.y))
        plan[1] = target
        local_plan = se2_inverse_apply(pose, plan)
        decision = speed_law.evaluate(
            confidence,
            PROXIMAL_GRID,
            local_plan,
            params.law,
            recall=lambda x, y, **kw: grid_memory.recall(x, y, pose, stamp, **kw),
        )
        immediate = decision.reason == speed_law.OBSTACLE and decision.target == 0.0
        if decision.target <= 0.0:
            limiter.step(0.0, params.stall_time, True)
            motion.time += params.stall_time
            motion.steps += 1
            motion.stalls += 1
            continue
        points, length = motion.move_plan(target)
        gap = room.clearance(points[:, 0], points[:, 1]) - params.robot_radius
        collision_at = first_contact(points, gap)
        if collision_at is not None:
            motion.steps += 1
            break
        dt = motion.move(length, limiter, decision.target, immediate)
        speeds_time += length
        clearances.extend(gap[1:].tolist())
        trajectory.append((motion.x, motion.y, motion.yaw, length / dt if dt > 0 else 0.0))
    success = collision_at is None and done()
    sct = ep.reference_time / max(motion.time, ep.reference_time) if success else 0.0
    gaps = np.array(clearances)
    return Result(
        method=method_name,
        episode=ep.index,
        success=bool(success),
        collision=collision_at is not None,
        time=motion.time,
        steps=motion.steps,
        moves=motion.moves,
        rotations=motion.rotations,
        stalls=motion.stalls,
        no_path=motion.no_path,
        length=motion.length,
        reference_time=ep.reference_time,
        sct=float(sct),
        mean_speed=motion.length / motion.time if motion.time > 0 else 0.0,
        mean_clearance=float(np.mean(gaps)),
        min_clearance=float(np.min(gaps)),
        collision_at=collision_at,
        trajectory=trajectory if keep_trajectory else [],
    )


def reference_run(
    room: RoomNav, start, yaw: float, goal, params: NavParams = NavParams()
) -> tuple[bool, float, float, int]:
    """(reached, time, length, steps) of the paper's l_i: the same planner and motion rules on
    the map of all reachable positions, at full speed, sensing nothing."""
    frame = room.frame
    cost_map = truth_cost_map(frame, room.reachable.is_free)
    motion = Motion(start, yaw, params)
    goal_cell = tuple(int(v) for v in frame.cell_of(*goal))
    while math.hypot(motion.x - goal[0], motion.y - goal[1]) > params.goal_tolerance + 1e-9:
        if motion.steps >= params.s_max:
            return False, motion.time, motion.length, motion.steps
        start_cell = tuple(int(v) for v in frame.cell_of(motion.x, motion.y))
        path = shortest_path(cost_map.cost, start_cell, goal_cell)
        if path is None:
            return False, motion.time, motion.length, motion.steps
        wp_index, target = (
            (0, np.asarray(goal))
            if len(path) == 1
            else waypoint(cost_map, path, (motion.x, motion.y))
        )
        error = motion.heading_error(target)
        if abs(error) > math.radians(params.heading_tolerance_deg):
            motion.rotate(error)
            continue
        _, length = motion.move_plan(target)
        motion.move(length, None, 1.0, False)
    return True, motion.time, motion.length, motion.steps


# --- episode sampling ---------------------------------------------------------------------------


def make_episodes(
    setting: str,
    n: int,
    seed: int = 0,
    params: NavParams = NavParams(),
    min_distance: float = 2.0,
    clearance: float = 0.3,
) -> list[Episode]:
    """``n`` episodes of a setting, rooms taken in turn; episode i depends only on (setting,
    seed, i): a random start and goal on planner-cell centres where the robot stands ``clearance``
    clear of obstacles, at least ``min_distance`` apart in a straight line, connected, and
    reachable by the reference run in at most half the step budget; a random initial yaw."""
    domain, rooms = setting_rooms(setting)
    episodes = []
    for i in range(n):
        room_id = rooms[i % len(rooms)]
        room = room_nav(domain, room_id, params)
        frame = room.frame
        rows, cols = np.indices((frame.rows, frame.cols))
        cx, cy = frame.centre(rows, cols)
        ok = room.reachable.is_free(cx, cy) & (
            room.clearance(cx, cy) >= params.robot_radius + clearance
        )
        candidates = np.stack([cx[ok], cy[ok]], axis=1)
        rng = np.random.default_rng(stable_seed("nav-episode", setting, seed, i))
        for _ in range(200):
            a, b = rng.choice(len(candidates), size=2, replace=False)
            start, goal = candidates[a], candidates[b]
            yaw = float(rng.uniform(-math.pi, math.pi))
            if math.hypot(*(goal - start)) < min_distance:
                continue
            reached, t, length, steps = reference_run(room, start, yaw, goal, params)
            if reached and steps <= params.s_max // 2:
                episodes.append(
                    Episode(
                        i,
                        setting,
                        domain,
                        int(room_id),
                        (float(start[0]), float(start[1])),
                        yaw,
                        (float(goal[0]), float(goal[1])),
                        stable_seed("nav-sense", setting, seed, i),
                        float(t),
                        float(length),
                    )
                )
                break
        else:
            raise RuntimeError(f"no episode found for {setting} room {room_id} (index {i})")
    return episodes


def with_params(params: NavParams, **changes) -> NavParams:
    """``params`` with some fields (also ``weights.x``, ``law.x``, ``mapping.x``) replaced."""
    groups: dict[str, dict] = {}
    top = {}
    for key, value in changes.items():
        if "." in key:
            group, name = key.split(".", 1)
            groups.setdefault(group, {})[name] = value
        else:
            top[key] = value
    for group, values in groups.items():
        top[group] = replace(getattr(params, group), **values)
    return replace(params, **top)
