"""The pieces of a continuous-time simulated robot (no rclpy): base, controller, planner.

``nodes/sim_robot.py`` wraps these in a node so that the three shipped nodes can drive a robot in
a simulator world: the node renders the sensor, the occupancy_mapper and predictor turn it into
grids, the sim robot plans on its memory of those grids (the offline runner's ``MemoryMap`` and
Dijkstra), its controller follows the paper's motion rule (turn on the spot until facing the next
waypoint, then drive straight), the speed governor scales the command, and the base integrates
what comes back under acceleration limits and reports a collision with the true world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core import grid as g
from .methods import predicted_counts
from .motion import first_contact, goal_reached, wrap_angle
from .params import NavParams
from .planner import MemoryMap, next_waypoint, path_to, plan_world
from .rooms import RoomNav


@dataclass(frozen=True)
class BaseLimits:
    max_speed: float = 0.5  # m/s
    max_angular_speed: float = 1.0  # rad/s
    max_linear_accel: float = 1.0  # m/s^2
    max_angular_accel: float = 3.0  # rad/s^2


class UnicycleBase:
    """A differential-drive base: (v, w) commands, followed under acceleration limits."""

    def __init__(self, pose, limits: BaseLimits = BaseLimits()):
        self.x, self.y, self.yaw = (float(v) for v in pose)
        self.v = self.w = 0.0
        self.limits = limits
        self.distance = 0.0

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.yaw)

    def step(self, v_cmd: float, w_cmd: float, dt: float) -> np.ndarray:
        """Advance ``dt`` seconds; returns the (x, y) samples passed (for collision checks)."""
        lim = self.limits
        v_cmd = float(np.clip(v_cmd, -lim.max_speed, lim.max_speed))
        w_cmd = float(np.clip(w_cmd, -lim.max_angular_speed, lim.max_angular_speed))
        self.v += float(
            np.clip(v_cmd - self.v, -lim.max_linear_accel * dt, lim.max_linear_accel * dt)
        )
        self.w += float(
            np.clip(w_cmd - self.w, -lim.max_angular_accel * dt, lim.max_angular_accel * dt)
        )
        n = 4
        pts = [(self.x, self.y)]
        for _ in range(n):
            self.yaw = wrap_angle(self.yaw + self.w * dt / n)
            self.x += self.v * dt / n * math.cos(self.yaw)
            self.y += self.v * dt / n * math.sin(self.yaw)
            pts.append((self.x, self.y))
        self.distance += abs(self.v) * dt
        return np.array(pts)


class Navigator:
    """Memory map + Dijkstra + the paper's motion rule, fed by grids as they arrive."""

    def __init__(
        self,
        room: RoomNav,
        goal,
        params: NavParams = NavParams(),
        turn_gain: float = 2.0,
        turn_in_place_deg: float = 10.0,
    ):
        self.room = room
        self.params = params
        self.memory = MemoryMap(room.frame)
        self.goal = np.asarray(goal, dtype=np.float64)
        self.goal_cell = room.frame.cell_index(*goal)
        self.path_world: np.ndarray | None = None
        self.turn_gain = turn_gain
        self.turn_in_place = math.radians(turn_in_place_deg)
        self.replans = 0

    def add_grids(
        self, pose, observed_wire: np.ndarray, predicted_wire: np.ndarray | None
    ) -> None:
        observed = g.decode_counts(observed_wire)
        pred = predicted_counts(observed, predicted_wire) if predicted_wire is not None else None
        self.memory.update(pose, observed, pred)

    def replan(self, pose) -> np.ndarray | None:
        """World polyline from the robot through the waypoint to the goal, or None."""
        cost_map = self.memory.cost_map(self.params.weights, self.params.robot_radius)
        path = path_to(cost_map, pose, self.goal_cell)
        self.replans += 1
        if path is None:
            self.path_world = None
            return None
        k, target = next_waypoint(cost_map, path, pose[:2], self.goal)
        self.path_world = plan_world(self.room.frame, path, k, pose[:2], target)
        return self.path_world

    def reached(self, pose) -> bool:
        return goal_reached(pose, self.goal, self.params.goal_tolerance)

    def command(self, pose) -> tuple[float, float]:
        """(v, w) towards the waypoint: turn on the spot while it is more than
        ``turn_in_place_deg`` off, else drive at full speed steering onto it (the governor scales
        this)."""
        if self.path_world is None or self.reached(pose):
            return 0.0, 0.0
        target = self.path_world[1]
        err = wrap_angle(math.atan2(target[1] - pose[1], target[0] - pose[0]) - pose[2])
        w = float(
            np.clip(self.turn_gain * err, -self.params.rotation_speed, self.params.rotation_speed)
        )
        if abs(err) > self.turn_in_place:
            return 0.0, w
        return self.params.max_speed, w


def collision(room: RoomNav, points: np.ndarray, radius: float):
    gap = room.clearance(points[:, 0], points[:, 1]) - radius
    return first_contact(points, gap), float(gap.min())
