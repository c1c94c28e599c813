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
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..core import speed_law
from ..core.grid import PROXIMAL_GRID
from ..core.transforms import se2_inverse_apply
from ..sim.world import stable_seed
from . import methods as M
from .low_obstacles import (
    LOW_SETTINGS,
    LowObstacles,
    episode_room,
    place_low_obstacles,
    plannable,
)
from .motion import Motion, first_contact, speed_at
from .params import NavParams, with_params
from .planner import (
    MemoryMap,
    next_waypoint,
    path_to,
    plan_world,
    segment_clear,
    shortest_path,
    truth_cost_map,
)
from .rooms import SETTINGS, RoomNav, room_nav, room_nav_of, setting_rooms

#: what callers take from here; the settings, rooms and motion rules have modules of their own
__all__ = [
    "SETTINGS",
    "Episode",
    "Motion",
    "NavParams",
    "Result",
    "RoomNav",
    "first_contact",
    "make_episodes",
    "reference_run",
    "room_nav",
    "room_nav_of",
    "run_episode",
    "with_params",
]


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
    #: low things on the floor added to the room for this episode (``nav.low_obstacles``)
    obstacles: LowObstacles = LowObstacles()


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
    collision_speed: float = 0.0  # m/s at the contact (0 without a collision)


# --- the chain ----------------------------------------------------------------------------------


class Chain(Protocol):
    """What the three nodes do for the robot at each step: sense and complete the grid (the
    occupancy_mapper and the predictor), and say how fast the plan may be driven (the speed
    governor's law and memory). ``OfflineChain`` calls their functions in this process;
    ``nodes.paper_robot`` sends the same steps through the real nodes."""

    def perceive(
        self, pose, stamp_ns: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """(observed counts, predicted wire) of the frame sensed at ``pose`` at ``stamp_ns``."""
        ...

    def speed_target(self, pose, stamp_ns: int, plan: np.ndarray) -> tuple[float, bool]:
        """(target scale, stop at once) for the world polyline ``plan`` from ``pose``, on the
        frame last perceived."""
        ...


class OfflineChain:
    """The nodes' functions in process: ``methods.sense`` (the mapper's), ``methods.complete``
    (the predictor's ``complete_counts``) and ``core.speed_law.evaluate`` with the governor's
    ``GridMemory`` recall."""

    def __init__(self, m: M.Method, room: RoomNav, params: NavParams):
        self.m, self.room, self.params = m, room, params
        self.noise = room.collect.sensor_noise(room.world)
        self.truth = room.truth() if m.fill == "oracle" else None
        self.grid_memory = speed_law.GridMemory(horizon_s=params.memory_time)
        self.confidence: np.ndarray | None = None

    def perceive(
        self, pose, stamp_ns: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        room, m, params = self.room, self.m, self.params
        observed = M.sense(room.renderer, pose, m.sensor, room.collect, self.noise, rng)
        predicted_wire, self.confidence = M.complete(
            m, observed, params.mapping, pose, self.truth, params.models_dir
        )
        self.grid_memory.add(stamp_ns, pose, self.confidence, PROXIMAL_GRID)
        return observed, predicted_wire

    def speed_target(self, pose, stamp_ns: int, plan: np.ndarray) -> tuple[float, bool]:
        assert self.confidence is not None  # perceive ran first
        memory = self.grid_memory

        def recall(x: np.ndarray, y: np.ndarray, at_least: float | None = None) -> np.ndarray:
            return memory.recall(x, y, pose, stamp_ns, at_least=at_least)

        local_plan = se2_inverse_apply(pose, plan)
        decision = speed_law.evaluate(
            self.confidence, PROXIMAL_GRID, local_plan, self.params.law, recall
        )
        return decision.target, speed_law.stops_at_once(decision)


# --- the loop -----------------------------------------------------------------------------------


def run_episode(
    method_name: str,
    ep: Episode,
    params: NavParams = NavParams(),
    keep_trajectory: bool = True,
    room: RoomNav | None = None,
    chain: Chain | None = None,
) -> Result:
    """Drive one episode with one method; deterministic in (method, episode, params). ``chain``
    (default ``OfflineChain``) senses, completes and governs: the paper robot of
    ``nodes.paper_robot`` passes one that asks the real nodes."""
    m = M.method(method_name)
    room = episode_room(ep.domain, ep.room, ep.obstacles, params) if room is None else room
    frame = room.frame
    chain = OfflineChain(m, room, params) if chain is None else chain
    memory_map = MemoryMap(frame)
    limiter = speed_law.ScaleLimiter(params.rates, 0.0)
    motion = Motion(ep.start, ep.yaw, params)
    goal = np.array(ep.goal)
    goal_cell = frame.cell_index(*ep.goal)
    trajectory = [(motion.x, motion.y, motion.yaw, 0.0)]
    collision_at = None
    collision_speed = 0.0
    clearances = [float(room.clearance(motion.x, motion.y))]

    tolerance = math.radians(params.heading_tolerance_deg)
    turned_to = None

    while not motion.reached(goal) and motion.steps < params.s_max:
        rng = np.random.default_rng([ep.seed, motion.steps])
        pose = motion.pose
        stamp = int(round(motion.time * 1e9))
        observed, predicted_wire = chain.perceive(pose, stamp, rng)
        memory_map.update(
            pose,
            observed,
            M.predicted_counts(observed, predicted_wire) if m.fill != "none" else None,
        )
        cost_map = memory_map.cost_map(params.weights, params.robot_radius)
        path = path_to(cost_map, motion.pose, goal_cell)
        if path is None:
            motion.no_path += 1
            motion.rotate(math.pi / 2)  # look around: the way may be behind the robot
            trajectory.append((motion.x, motion.y, motion.yaw, 0.0))
            continue
        wp_index, target = next_waypoint(cost_map, path, (motion.x, motion.y), goal)
        if (
            params.keep_turn_target
            and turned_to is not None
            and abs(motion.heading_error(turned_to)) <= tolerance
            and segment_clear(cost_map, (motion.x, motion.y), turned_to, math.inf)
        ):
            target = kept = turned_to
            wp_index = min(range(len(path)), key=lambda k: math.dist(frame.centre(*path[k]), kept))
        turned_to = None
        error = motion.heading_error(target)
        if abs(error) > tolerance:
            motion.rotate(error)
            turned_to = np.asarray(target, dtype=np.float64)
            trajectory.append((motion.x, motion.y, motion.yaw, 0.0))
            continue
        plan = plan_world(frame, path, wp_index, (motion.x, motion.y), target)
        speed, immediate = chain.speed_target(pose, stamp, plan)
        if speed <= 0.0:
            limiter.step(0.0, params.stall_time, True)
            motion.time += params.stall_time
            motion.steps += 1
            motion.stalls += 1
            continue
        points, length = motion.move_plan(target)
        gap = room.clearance(points[:, 0], points[:, 1]) - params.robot_radius
        collision_at = first_contact(points, gap)
        if collision_at is not None:
            reach = math.dist(points[0], collision_at)
            collision_speed = speed_at(reach, limiter, speed, immediate, params)
            motion.steps += 1
            break
        dt = motion.move(length, limiter, speed, immediate)
        clearances.extend(gap[1:].tolist())
        trajectory.append((motion.x, motion.y, motion.yaw, length / dt if dt > 0 else 0.0))
    success = collision_at is None and motion.reached(goal)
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
        collision_speed=float(collision_speed),
    )


def reference_run(
    room: RoomNav,
    start,
    yaw: float,
    goal,
    params: NavParams = NavParams(),
    trace: list | None = None,
) -> tuple[bool, float, float, int]:
    """(reached, time, length, steps) of the paper's l_i: the same planner and motion rules on
    the map of all reachable positions, at full speed, sensing nothing. ``trace``, if given,
    receives ("start" | "rotate" | "move", pose after it) per step: the way the low-obstacle
    family puts things beside and after the turns of."""
    frame = room.frame
    cost_map = truth_cost_map(frame, room.reachable.is_free)
    motion = Motion(start, yaw, params)
    goal_cell = frame.cell_index(*goal)
    if trace is not None:
        trace.append(("start", motion.pose))
    while not motion.reached(goal):
        if motion.steps >= params.s_max:
            return False, motion.time, motion.length, motion.steps
        start_cell = frame.cell_index(motion.x, motion.y)
        path = shortest_path(cost_map.cost, start_cell, goal_cell)
        if path is None:
            return False, motion.time, motion.length, motion.steps
        _, target = next_waypoint(cost_map, path, (motion.x, motion.y), goal)
        error = motion.heading_error(target)
        if abs(error) > math.radians(params.heading_tolerance_deg):
            motion.rotate(error)
            if trace is not None:
                trace.append(("rotate", motion.pose))
            continue
        _, length = motion.move_plan(target)
        motion.move(length, None, 1.0, False)
        if trace is not None:
            trace.append(("move", motion.pose))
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
    reachable by the reference run in at most half the step budget; a random initial yaw. In a
    low-obstacle setting (``LOW_SETTINGS``) the episode's room gets low obstacles along its
    reference way, and the reference is run again in that room (l_i goes round them)."""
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
        for attempt in range(200):
            a, b = rng.choice(len(candidates), size=2, replace=False)
            start, goal = candidates[a], candidates[b]
            yaw = float(rng.uniform(-math.pi, math.pi))
            if math.hypot(*(goal - start)) < min_distance:
                continue
            trace: list | None = [] if setting in LOW_SETTINGS else None
            reached, t, length, steps = reference_run(room, start, yaw, goal, params, trace)
            extra = LowObstacles()
            if reached and trace is not None:
                extra = place_low_obstacles(
                    room,
                    trace,
                    start,
                    goal,
                    params.robot_radius,
                    np.random.default_rng(stable_seed("nav-low", setting, seed, i, attempt)),
                    LOW_SETTINGS[setting],
                )
                low_room = episode_room(domain, int(room_id), extra, params)
                low_trace: list = []
                reached, t, length, steps = reference_run(
                    low_room, start, yaw, goal, params, low_trace
                )
                reached = reached and plannable(low_room, [p for _, p in low_trace], goal, params)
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
                        extra,
                    )
                )
                break
        else:
            raise RuntimeError(f"no episode found for {setting} room {room_id} (index {i})")
    return episodes
