"""What the speed governor may be told: ``GovernorSettings`` and the ROS parameters that fill it.

``GOVERNOR_PARAMETERS`` is the one table of the governor's parameters that reach its policy
(``core.governor``): name, type, default, range and meaning. A row for a field takes its default
from the dataclass, so each default is written once, here or in ``core.speed_law``. The node
declares the table, the docs (``docs/nodes/speed_governor.md``) are generated from it, and the
real-node runner forwards navigation settings through it (``ParamTable.values_of``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from . import speed_law
from .params import Param, ParamTable, from_field

NO_PLAN_BEHAVIOURS = ("min_scale", "stop", "unscaled")


@dataclass(frozen=True)
class GovernorSettings:
    """Everything the policy needs besides the law; seconds unless said otherwise."""

    law: speed_law.SpeedLawParams = field(default_factory=speed_law.SpeedLawParams)
    rates: speed_law.RateLimits = field(default_factory=speed_law.RateLimits)
    base_frame: str = "base_link"
    fallback_scale: float = 0.0
    no_plan_behavior: str = "min_scale"
    grid_timeout: float = 1.0
    plan_timeout: float = 5.0  # 0 = a plan never goes stale
    odom_timeout: float = 0.5
    cmd_vel_timeout: float = 0.5
    memory_time: float = speed_law.MEMORY_TIME_S
    stamp_tolerance: float = 0.25  # clock offset allowed between the grid's stamp and our clock
    scale_angular: bool = True  # the turn rate follows the scale too (always while blind)

    def __post_init__(self) -> None:
        if self.no_plan_behavior not in NO_PLAN_BEHAVIOURS:
            raise ValueError(
                f"no_plan_behavior is {self.no_plan_behavior!r}; it must be one of "
                f"{', '.join(NO_PLAN_BEHAVIOURS)}"
            )
        if not 0.0 <= self.fallback_scale <= 1.0:
            raise ValueError(f"fallback_scale {self.fallback_scale} is outside [0, 1]")
        for name in ("grid_timeout", "odom_timeout", "cmd_vel_timeout"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name} must be positive")
        for name in ("plan_timeout", "memory_time", "stamp_tolerance"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name} must be >= 0")


def _row(path: str, name: str, description: str, **kw: Any) -> Param:
    return from_field(GovernorSettings, path, name, description, **kw)


#: The governor's parameters that fill ``GovernorSettings``; all but ``base_frame_id`` may change
#: while the node runs (a refused combination is refused by the settings' own checks).
GOVERNOR_PARAMETERS = ParamTable(
    (
        _row(
            "base_frame",
            "base_frame_id",
            "robot frame: the grid's frame, and paths in it are used directly",
            read_only=True,
        ),
        _row(
            "law.lookahead",
            "lookahead_dist",
            "path length ahead of the robot that is checked [m]",
            min_value=0.1,
            max_value=50.0,
        ),
        _row(
            "law.robot_width",
            "robot_width",
            "width of the corridor swept along the path [m]",
            min_value=0.01,
            max_value=10.0,
        ),
        _row(
            "law.min_scale",
            "min_scale",
            "scale when the corridor's confidence is lowest (obstacles still stop)",
            min_value=0.0,
            max_value=1.0,
        ),
        _row(
            "law.full_speed_confidence",
            "full_speed_confidence",
            "P(free) from which the full commanded speed is allowed (default: the least sensed "
            "free cell, so a predicted free cell slows the robot in proportion to P(free))",
            min_value=0.01,
            max_value=1.0,
        ),
        _row(
            "law.unknown_confidence",
            "unknown_confidence",
            "P(free) assumed for unknown cells and cells outside the grid",
            min_value=0.0,
            max_value=1.0,
        ),
        _row(
            "law.aggregation",
            "confidence_aggregation",
            "how corridor cells combine: the minimum or a low percentile",
            choices=speed_law.AGGREGATIONS,
        ),
        _row(
            "law.percentile",
            "confidence_percentile",
            "percentile used when confidence_aggregation is percentile [%]",
            min_value=0.0,
            max_value=100.0,
        ),
        _row(
            "law.stop_distance",
            "stop_dist",
            "an occupied cell this close along the path stops the robot [m]",
            min_value=0.0,
            max_value=50.0,
        ),
        _row(
            "law.slowdown_distance",
            "slowdown_dist",
            "occupied cells closer than this slow the robot (a ramp from stop_dist); doubtful "
            "cells beyond it count less up to lookahead_dist [m]",
            min_value=0.01,
            max_value=50.0,
        ),
        _row(
            "law.occupied_confidence",
            "occupied_confidence",
            "P(free) at or below which a cell is an obstacle (default: the paper's occupied "
            "class)",
            min_value=0.0,
            max_value=1.0,
        ),
        _row(
            "law.sensed_memory_confidence",
            "sensed_memory_confidence",
            "a corridor cell the current grid only predicts free takes a remembered value of at "
            "least this (sensed free moments ago); 0 = off",
            min_value=0.0,
            max_value=1.0,
        ),
        _row(
            "law.sensed_only_distance",
            "sensed_only_distance",
            "within this arc length only cells sensed free (now or in the memory) carry full "
            "speed; a predicted free cell allows at most sensed_only_scale; 0 = off [m]",
            min_value=0.0,
            max_value=50.0,
        ),
        _row(
            "law.sensed_only_scale",
            "sensed_only_scale",
            "the most a cell only predicted free allows within sensed_only_distance (0: "
            "min_scale, as an unknown cell)",
            min_value=0.0,
            max_value=1.0,
        ),
        _row(
            "law.obstacle_min_cells",
            "obstacle_min_cells",
            "occupied corridor cells needed before they count as an obstacle",
            min_value=1,
            max_value=100000,
        ),
        _row(
            "rates.increase_rate",
            "max_scale_increase_rate",
            "fastest rise of the scale, an acceleration limit [1/s]",
            min_value=1e-3,
            max_value=1e3,
        ),
        _row(
            "rates.decrease_rate",
            "max_scale_decrease_rate",
            "fastest fall of the scale [1/s]; stops are immediate",
            min_value=1e-3,
            max_value=1e3,
        ),
        _row(
            "scale_angular",
            "scale_angular",
            "scale angular velocity too (false: keep the commanded turn rate, except while "
            "inputs are stale or the plan frame is unknown)",
        ),
        _row(
            "fallback_scale",
            "fallback_scale",
            "scale while an input is stale or a frame cannot be related",
            min_value=0.0,
            max_value=1.0,
        ),
        _row(
            "no_plan_behavior",
            "no_plan_behavior",
            "without a plan: drive at min_scale, stop, or pass commands unscaled",
            choices=NO_PLAN_BEHAVIOURS,
        ),
        _row(
            "grid_timeout",
            "grid_timeout",
            "a free-confidence grid older than this is stale [s]",
            min_value=0.01,
            max_value=3600.0,
        ),
        _row(
            "plan_timeout",
            "plan_timeout",
            "a plan older than this is stale [s]; 0 = a plan never goes stale",
            min_value=0.0,
            max_value=3600.0,
        ),
        _row(
            "odom_timeout",
            "odom_timeout",
            "odometry older than this is stale when it relates the plan [s]",
            min_value=0.01,
            max_value=3600.0,
        ),
        _row(
            "cmd_vel_timeout",
            "cmd_vel_timeout",
            "without cmd_vel_in for this long, one zero command is sent [s]",
            min_value=0.01,
            max_value=3600.0,
        ),
        _row(
            "memory_time",
            "memory_time",
            "unknown corridor cells take the newest known value from the grids of the last "
            "memory_time seconds of the robot's motion (standing still ages nothing), moved by "
            "odometry (the floor just ahead of a forward camera is seen only while the robot "
            "approaches it) [s]; 0 = off",
            min_value=0.0,
            max_value=60.0,
        ),
        _row(
            "stamp_tolerance",
            "stamp_tolerance",
            "clock offset allowed between a grid's header stamp and the node's clock: a grid "
            "stamped more than grid_timeout + this ago, or more than this in the future, is "
            "stale [s]",
            min_value=0.0,
            max_value=3600.0,
        ),
    ),
    GovernorSettings,
)
