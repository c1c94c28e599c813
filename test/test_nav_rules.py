"""The rules navigation and the governor share, each in one place: the goal test, the waypoint on
a one-cell path, the plan polyline, and the stop that skips the ramp."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proxmap_ros.core import speed_law
from proxmap_ros.nav.motion import goal_reached
from proxmap_ros.nav.planner import CostMap, MapFrame, next_waypoint, path_to, plan_world


def _open_map(rows: int = 6, cols: int = 6) -> CostMap:
    frame = MapFrame(0.0, 0.0, rows, cols)
    return CostMap(np.ones((rows, cols)), np.zeros(frame.fine_shape, dtype=bool), frame)


@pytest.mark.parametrize(
    "distance, reached",
    [(0.0, True), (0.2 * math.sqrt(2.0), True), (0.2 * math.sqrt(2.0) + 1e-6, False)],
)
def test_the_goal_counts_as_reached_up_to_the_tolerance(distance, reached):
    tolerance = 0.2 * math.sqrt(2.0)
    assert goal_reached((1.0 + distance, 2.0, 0.3), (1.0, 2.0), tolerance) is reached


def test_a_waypoint_one_diagonal_cell_away_reaches_the_goal_despite_rounding():
    frame = MapFrame(0.0, 0.0, 4, 4)
    (gx,), (gy,) = frame.centre(np.array([1]), np.array([1]))
    (wx,), (wy,) = frame.centre(np.array([2]), np.array([2]))
    assert goal_reached((wx, wy), (gx, gy), 0.2 * math.sqrt(2.0))


def test_on_a_one_cell_path_the_waypoint_is_the_goal_itself():
    cost_map = _open_map()
    goal = (0.55, 0.45)
    path = path_to(cost_map, (0.5, 0.5), cost_map.frame.cell_index(*goal))
    assert path == [(2, 2)]
    index, target = next_waypoint(cost_map, path, (0.5, 0.5), goal)
    assert index == 0 and np.allclose(target, goal)
    plan = plan_world(cost_map.frame, path, index, (0.5, 0.5), target)
    assert np.allclose(plan, [(0.5, 0.5), goal])


def test_the_plan_runs_from_the_robot_through_its_target_along_the_remaining_cells():
    cost_map = _open_map()
    path = path_to(cost_map, (0.1, 0.1), (0, 4))
    assert path is not None and path[0] == (0, 0) and path[-1] == (0, 4)
    index, target = next_waypoint(cost_map, path, (0.1, 0.1), (0.9, 0.1))
    assert index == len(path) - 1  # the straight way to the last cell is clear
    plan = plan_world(cost_map.frame, path, 1, (0.1, 0.1), (0.3, 0.12))
    assert np.allclose(plan[:2], [(0.1, 0.1), (0.3, 0.12)])
    assert np.allclose(plan[2:, 0], [0.5, 0.7, 0.9]) and np.allclose(plan[2:, 1], 0.1)


def test_no_path_from_off_the_map():
    cost_map = _open_map()
    assert path_to(cost_map, (-0.5, 0.1), (0, 4)) is None


def _decision(target: float, reason: str) -> speed_law.SpeedDecision:
    return speed_law.SpeedDecision(target, reason, 0.5, 0.3, 10, 1.0)


@pytest.mark.parametrize(
    "target, reason, at_once",
    [
        (0.0, speed_law.OBSTACLE, True),
        (0.2, speed_law.OBSTACLE, False),  # a slow-down for an obstacle farther away ramps
        (0.0, speed_law.CONFIDENCE, False),
        (1.0, speed_law.OK, False),
    ],
)
def test_only_a_stop_for_a_near_obstacle_skips_the_ramp(target, reason, at_once):
    assert speed_law.stops_at_once(_decision(target, reason)) is at_once
