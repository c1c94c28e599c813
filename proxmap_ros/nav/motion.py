"""The paper's motion rules: the robot's pose, clock and step budget, the goal test, and the
first contact of a move with the true world."""

from __future__ import annotations

import math

import numpy as np

from ..core import speed_law
from .params import NavParams

#: slack on the goal test: a waypoint on a cell centre one diagonal cell from the goal lies
#: exactly on the tolerance circle, and float rounding must not decide whether it counts
GOAL_SLACK = 1e-9


def wrap_angle(a: float) -> float:
    """``a`` in (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a))


def goal_reached(position, goal, tolerance: float) -> bool:
    """True when ``position`` (x, y, ...) is within ``tolerance`` of ``goal`` (x, y)."""
    return math.hypot(position[0] - goal[0], position[1] - goal[1]) <= tolerance + GOAL_SLACK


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

    def reached(self, goal) -> bool:
        return goal_reached(self.pose, goal, self.p.goal_tolerance)

    def heading_error(self, target) -> float:
        return wrap_angle(math.atan2(target[1] - self.y, target[0] - self.x) - self.yaw)

    def rotate(self, angle: float) -> None:
        self.yaw = wrap_angle(self.yaw + angle)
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


def speed_at(
    distance: float,
    limiter: speed_law.ScaleLimiter,
    target: float,
    immediate: bool,
    params: NavParams,
) -> float:
    """Speed [m/s] after ``distance`` metres of a move under the governor's ramp, as
    ``Motion.move`` would drive it (``limiter`` is left as it was): how hard a move that ends in
    a collision hits. A robot that slows where it cannot see bumps; one at full speed crashes."""
    ramp = speed_law.ScaleLimiter(limiter.limits, limiter.scale)
    left = max(distance, 0.0)
    v = params.max_speed * ramp.step(target, params.substep, immediate)
    while v > 0.0 and v * params.substep < left:
        left -= v * params.substep
        v = params.max_speed * ramp.step(target, params.substep, immediate)
    return v


def first_contact(points: np.ndarray, gap: np.ndarray) -> tuple[float, float] | None:
    """The first sample point of a move where the robot's disc overlaps an obstacle of the true
    world (``gap`` = clearance - radius < 0), or None."""
    hit = np.asarray(gap) < 0.0
    if not hit.any():
        return None
    k = int(np.argmax(hit))
    return (float(points[k, 0]), float(points[k, 1]))
