"""The settings of a navigation episode: everything that decides its outcome besides the method
and the episode itself."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from ..core import speed_law
from ..core.completion import ConfidenceMapping
from ..sim.collect import CollectionParams
from .planner import CostWeights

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
    mapping: ConfidenceMapping = field(default_factory=ConfidenceMapping)
    models_dir: str = ""  # where the methods' model files are; "" = the package's models/
    # After a turn, drive to the waypoint the robot turned to while the straight way there is
    # still clear, rather than re-choosing it from the new view. Eq. 1 applied over time can flip
    # a cell seen occupied from one heading and free from the other between occupied and unknown
    # (max |c| x sign of a zero sum), and with it the path, so that the robot turns back and
    # forth until S_max; this breaks that livelock. On since the tables of 2026-12-20 (living
    # training rooms, 40 episodes: no failure left, SCT unchanged within 0.011 for every method;
    # docs/navigation.md).
    keep_turn_target: bool = True

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def with_params(params: NavParams, **changes: Any) -> NavParams:
    """``params`` with some fields (also ``weights.x``, ``law.x``, ``mapping.x``) replaced."""
    groups: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {}
    for key, value in changes.items():
        if "." in key:
            group, name = key.split(".", 1)
            groups.setdefault(group, {})[name] = value
        else:
            top[key] = value
    for group, values in groups.items():
        top[group] = replace(getattr(params, group), **values)
    return replace(params, **top)
