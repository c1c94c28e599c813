"""nav2 speed_limit output (core.speed_limit): never 0, in (0, 100], follows the scale."""

from __future__ import annotations

import math

import pytest

from proxmap_ros.core.speed_limit import SpeedLimitOutput, SpeedLimitSettings, percent_of


def test_percent_is_never_zero_and_never_above_100():
    s = SpeedLimitSettings()
    assert percent_of(0.0, s) == s.min_percent > 0.0
    assert percent_of(-1.0, s) == s.min_percent and percent_of(math.nan, s) == s.min_percent
    assert percent_of(0.5, s) == 50.0 and percent_of(1.7, s) == 100.0


def test_zero_min_percent_is_refused_because_nav2_reads_it_as_no_limit():
    with pytest.raises(ValueError, match="no limit"):
        SpeedLimitSettings(min_percent=0.0)


def test_deadband_period_heartbeat_and_an_immediate_stop():
    out = SpeedLimitOutput(
        SpeedLimitSettings(deadband_percent=2.0, min_period_s=0.1, heartbeat_s=1.0)
    )
    assert out.step(0.00, 0.80) == 80.0  # the first goes out
    assert out.step(0.05, 0.81) is None  # inside the deadband
    assert out.step(0.06, 0.50) is None  # a change, but within min_period_s
    assert out.step(0.12, 0.50) == 50.0  # now it goes out
    assert out.step(0.13, 0.00) == 1.0  # a stop does not wait for the period
    assert out.step(0.20, 0.00) is None
    assert out.step(1.14, 0.00) == 1.0  # heartbeat
    sent = [out.step(1.3 + 0.1 * k, 1.0) for k in range(3)]
    assert sent[0] == 100.0 and sent[1:] == [None, None]


def test_limits_follow_the_scale_over_a_ramp():
    out = SpeedLimitOutput()
    sent = [p for k in range(101) if (p := out.step(0.05 * k, k / 100)) is not None]
    assert all(0.0 < p <= 100.0 for p in sent) and sent == sorted(sent)
    assert sent[-1] >= 98.0


def test_time_going_back_sends_at_once():
    out = SpeedLimitOutput()
    assert out.step(10.0, 0.5) == 50.0
    assert out.step(2.0, 0.5) == 50.0
