"""The speed governor's policy without ROS: stepped with plain numbers, so every rule that makes
it fail towards zero is checked exactly and fast. The node tests keep only what needs messages."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_msgs.msg import OccupancyGrid

from proxmap_ros.core import speed_law as law
from proxmap_ros.core.errors import InputRejected
from proxmap_ros.core.governor import Governor, GovernorSettings
from proxmap_ros.core.grid import PROXIMAL_GRID as G
from proxmap_ros.core.transforms import planar_yaw, quaternion_from_yaw, se2_apply
from proxmap_ros.ros.grid_msgs import grid_from_msg, grid_msg

SEC = 1_000_000_000
T0 = 1000.0  # the governor's clock [s]
ROS0 = 1_700_000_000 * SEC  # the publishers' clock [ns]
FAST = GovernorSettings(
    rates=law.RateLimits(1000.0, 1000.0),
    grid_timeout=0.6,
    odom_timeout=0.6,
    cmd_vel_timeout=0.4,
    stamp_tolerance=0.25,
)


def straight(length: float = 4.0) -> np.ndarray:
    return np.stack([np.linspace(0.0, length, 81), np.zeros(81)], axis=1)


def free_grid(value: int = 100) -> np.ndarray:
    return np.full(G.shape, value, dtype=np.int8)


def fed(settings: GovernorSettings = FAST, plan_frame: str = "base_link") -> Governor:
    gov = Governor(settings)
    gov.grid(T0, ROS0, free_grid(), G)
    gov.plan(T0, plan_frame, straight())
    return gov


def test_fresh_inputs_give_the_law_and_missing_ones_give_the_fallback():
    gov = Governor(FAST)
    step = gov.step(T0, ROS0)
    assert (step.scale, step.reason, step.blind) == (0.0, law.STALE, True)
    assert "no free-confidence grid" in step.detail
    gov = fed()
    step = gov.step(T0 + 0.1, ROS0 + SEC // 10)
    assert (step.target, step.reason, step.detail) == (1.0, law.OK, "")
    assert step.scale == 0.0  # the first command starts the ramp from standstill


@pytest.mark.parametrize(
    "arrival_age, stamp_age, ok",
    [
        (0.5, 0.5, True),
        (0.7, 0.0, False),  # arrived too long ago
        (0.1, 0.84, True),  # stamped within grid_timeout + stamp_tolerance
        (0.1, 0.86, False),  # a backlog after a stall: sensor data too old
        (0.1, 30.0, False),
        (0.1, -0.24, True),  # a little in the future: clock offset between machines
        (0.1, -0.26, False),
        (0.1, -3600.0, False),
    ],
)
def test_a_grid_is_as_old_as_its_stamp_and_its_arrival(arrival_age, stamp_age, ok):
    gov = fed()
    step = gov.step(T0 + arrival_age, ROS0 + int(stamp_age * SEC))
    assert (step.reason == law.OK) == ok, step
    assert step.target == (1.0 if ok else 0.0)
    if not ok:
        assert step.blind and step.detail


def test_a_clock_that_jumps_back_makes_inputs_stale():
    gov = fed()
    assert gov.step(T0 - 5.0, ROS0).reason == law.STALE


@pytest.mark.parametrize(
    "behaviour, scale", [("min_scale", 0.2), ("stop", 0.0), ("unscaled", 1.0)]
)
def test_no_plan_behaviours(behaviour, scale):
    gov = Governor(GovernorSettings(rates=FAST.rates, no_plan_behavior=behaviour))
    gov.grid(T0, ROS0, free_grid(), G)
    step = gov.step(T0, ROS0)
    assert step.reason == law.NO_PATH and step.target == scale


def test_settings_refuse_unknown_choices_and_bad_numbers():
    for bad in (
        {"no_plan_behavior": "bogus"},
        {"fallback_scale": 1.5},
        {"grid_timeout": 0.0},
        {"stamp_tolerance": -1.0},
    ):
        with pytest.raises(ValueError):
            GovernorSettings(**bad)


def test_plan_in_odom_needs_fresh_odometry_and_unknown_frames_fall_back():
    gov = fed(plan_frame="odom")
    assert gov.step(T0, ROS0).reason == law.NO_TRANSFORM  # no odometry yet
    pose = (2.0, 1.0, math.pi / 2)
    gov.odom(T0, ROS0, "odom", pose)
    gov.plan(T0, "odom", se2_apply(pose, straight()))
    assert gov.step(T0 + 0.1, ROS0).reason == law.OK
    step = gov.step(T0 + 1.0, ROS0)  # odometry 1 s old, grid too: stale either way
    assert step.reason == law.STALE and step.scale == 0.0
    gov = fed(plan_frame="map")
    step = gov.step(T0, ROS0)
    assert step.reason == law.NO_TRANSFORM and "tf2 is not available" in step.detail
    step = gov.step(T0, ROS0, lookup=lambda frame, stamp: (0.0, 0.0, 0.0))
    assert step.reason == law.OK


def test_the_ramp_limits_rises_but_never_delays_a_stop():
    gov = fed(GovernorSettings(rates=law.RateLimits(increase_rate=0.5, decrease_rate=2.0)))
    gov.grid(T0, ROS0, free_grid(), G)
    assert gov.step(T0, ROS0).scale == 0.0  # first command: from standstill
    assert gov.step(T0 + 0.1, ROS0).scale == pytest.approx(0.05)
    assert gov.step(T0 + 0.2, ROS0).scale == pytest.approx(0.10)
    assert gov.step(T0 + 2.0, ROS0).scale == 0.0  # stale: at once


def test_input_stopped_is_reported_once_and_resets_the_ramp():
    gov = fed()
    gov.step(T0, ROS0)
    assert not gov.input_stopped(T0 + 0.3)
    assert gov.input_stopped(T0 + 0.5)
    assert not gov.input_stopped(T0 + 0.6)
    assert gov.limiter.scale == 0.0


@pytest.mark.parametrize(
    "q, yaw",
    [
        (quaternion_from_yaw(0.7), 0.7),
        ((0.0, 0.0, 0.72, 0.72), math.pi / 2),  # 2% long: normalised
    ],
)
def test_planar_yaw_normalises_slightly_off_quaternions(q, yaw):
    assert planar_yaw(*q) == pytest.approx(yaw)


@pytest.mark.parametrize("q", [(0, 0, 0.5, 0.5), (0, 0, 2, 2), (0, 0, 0, 0), (0, 0, math.nan, 1)])
def test_planar_yaw_refuses_what_is_not_a_rotation(q):
    with pytest.raises(ValueError, match="norm"):
        planar_yaw(*q)


def test_grid_messages_with_values_or_origins_out_of_range_are_refused():
    wire = free_grid(50)
    header = grid_msg(wire, G, OccupancyGrid().header).header
    assert grid_from_msg(grid_msg(wire, G, header))[0].shape == G.shape
    for value in (-2, 101, 127, -128):
        bad = wire.copy()
        bad[3, 4] = value
        with pytest.raises(InputRejected) as err:
            grid_from_msg(grid_msg(bad, G, header))
        assert err.value.reason == "grid_values"
    for origin in (math.nan, math.inf):
        msg = grid_msg(wire, G, header)
        msg.info.origin.position.x = origin
        with pytest.raises(InputRejected) as err:
            grid_from_msg(msg)
        assert err.value.reason == "grid_origin"


def test_a_100k_pose_plan_in_the_odometry_frame_is_windowed_to_the_same_decision():
    """Only the part of a long plan near the robot is transformed and swept; the decision is the
    one the whole plan gives."""
    n = 100_000
    # 5 km in odom
    plan = np.stack([np.arange(n) * 0.05, 0.3 * np.sin(np.arange(n) * 0.01)], axis=1)
    wire = free_grid()
    x, y = G.cell_centers()
    wire[(np.abs(x - 0.7) < 0.05) & (np.abs(y) < 0.3)] = 0  # an obstacle 0.7 m ahead
    gov = Governor(FAST)
    pose = (2000.0, 0.3 * math.sin(400.0), 0.0)  # 2 km along
    gov.odom(T0, ROS0, "odom", pose)
    gov.grid(T0, ROS0, wire, G)
    gov.plan(T0, "odom", plan)
    target, reason, _, _ = gov.decide(T0 + 0.01, ROS0)
    whole = law.evaluate(wire, G, plan - pose[:2], FAST.law)  # yaw 0: base_link is odom shifted
    assert (target, reason) == (whole.target, whole.reason) and target < 0.7
