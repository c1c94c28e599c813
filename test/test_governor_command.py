"""The governor's command rules without ROS: what goes out for each command in, and the one zero
owed when the input stops. The node only turns messages into these calls."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proxmap_ros.core import speed_law as law
from proxmap_ros.core.governor import ZERO, Governor, GovernorSettings, Step, scaled
from proxmap_ros.core.grid import PROXIMAL_GRID as G

SEC = 1_000_000_000
T0 = 1000.0
ROS0 = 1_700_000_000 * SEC
TURN = (0.5, 0.0, 0.0, 0.0, 0.0, 1.0)


def fed(**settings) -> Governor:
    """A governor with a free lane ahead and a slow ramp, so the scale is between 0 and 1."""
    gov = Governor(GovernorSettings(rates=law.RateLimits(0.5, 2.0), **settings))
    gov.grid(T0, ROS0, np.full(G.shape, 100, dtype=np.int8), G)
    xy = np.stack([np.linspace(0.0, 4.0, 81), np.zeros(81)], axis=1)
    gov.plan(T0, "base_link", xy)
    return gov


def ramped(gov: Governor, steps: int = 4) -> None:
    for k in range(steps):
        gov.command(T0 + 0.1 * k, ROS0 + k * SEC // 10, TURN)


@pytest.mark.parametrize("scale_angular", [True, False])
def test_the_turn_rate_follows_the_scale_unless_told_not_to(scale_angular):
    gov = fed(scale_angular=scale_angular)
    ramped(gov)
    command = gov.command(T0 + 0.4, ROS0 + 4 * SEC // 10, TURN)
    assert command.step is not None and 0.0 < command.scale < 1.0
    assert command.twist[0] == pytest.approx(command.scale * 0.5)
    assert command.twist[5] == pytest.approx(command.scale if scale_angular else 1.0)
    assert (command.dropped, command.detail) == ("", "")


def test_a_blind_governor_stops_the_turn_as_well():
    gov = fed(scale_angular=False)
    ramped(gov)
    command = gov.command(T0 + 5.0, ROS0 + 5 * SEC, TURN)  # the grid is stale by now
    assert command.step is not None and command.step.blind
    assert command.twist == ZERO and command.scale == 0.0


def test_scaled_keeps_every_component_in_its_place():
    twist = (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert scaled(twist, Step(0.5, 0.5, law.OK, False, ""), True) == (
        0.5,
        1.0,
        1.5,
        2.0,
        2.5,
        3.0,
    )
    assert scaled(twist, Step(0.5, 0.5, law.OK, False, ""), False)[3:] == (4.0, 5.0, 6.0)
    assert scaled(twist, Step(0.0, 0.0, law.STALE, True, "x"), False) == ZERO


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_nonfinite_command_becomes_zero_without_a_step(bad):
    gov = fed()
    command = gov.command(T0, ROS0, (0.5, 0.0, 0.0, 0.0, 0.0, bad))
    assert command.twist == ZERO and command.scale == 0.0 and command.step is None
    assert command.dropped == "nonfinite_cmd_vel" and "NaN or infinite" in command.detail
    assert gov.nonfinite == 1
    assert gov.last_step is None and "cmd_vel_in" not in gov.received  # no step was taken


def test_a_failing_policy_stops_the_robot_not_the_caller(monkeypatch):
    gov = fed()

    def broken(*args, **kwargs):
        raise RuntimeError("a bug")

    monkeypatch.setattr(gov, "decide", broken)
    command = gov.command(T0, ROS0, TURN)
    assert command.twist == ZERO and command.step is None
    assert command.dropped == "internal_error" and "a bug" in command.detail


def test_one_zero_is_owed_when_the_input_stops_after_motion():
    gov = fed(cmd_vel_timeout=0.5)
    ramped(gov)
    command = gov.command(T0 + 0.4, ROS0 + 4 * SEC // 10, TURN)
    gov.sent(command.twist)
    assert gov.check_input(T0 + 0.8) == (False, False)  # not quiet for long enough yet
    assert gov.check_input(T0 + 1.0) == (True, True)  # quiet: one zero goes out
    gov.sent(ZERO)
    assert gov.check_input(T0 + 2.0) == (False, False)  # once only
    assert gov.limiter.scale == 0.0  # and the ramp starts again from standstill


def test_no_zero_is_owed_when_the_last_command_out_was_zero():
    gov = fed(cmd_vel_timeout=0.5)
    gov.command(T0, ROS0, TURN)  # the first command starts the ramp at zero
    gov.sent(ZERO)
    assert gov.check_input(T0 + 1.0) == (True, False)
