"""The governor's scale as nav2's speed limit: a percentage for ``controller_server``.

nav2's controllers (Regulated Pure Pursuit, DWB, MPPI) cap their speed by the last
``nav2_msgs/SpeedLimit`` on ``speed_limit``: with ``percentage`` true, ``speed_limit`` is a share
of the robot's maximum speed in (0, 100], and 0 means "no limit". So this output never sends 0:
a stop becomes ``min_percent``, and stopping for good belongs to nav2's collision_monitor (or to
the governor's ``cmd_vel`` output, with ``output: both``).

A controller replans with every new limit, so the limit goes out only when it changes by more
than ``deadband_percent``, at most every ``min_period_s``; a drop to the floor (a stop) goes out at
once, whatever the period. A ``heartbeat_s`` repeat lets a late controller catch up.
"""

from __future__ import annotations

from dataclasses import dataclass

from .params import Param, ParamTable, from_field

OUTPUTS = ("cmd_vel", "speed_limit", "both")


@dataclass(frozen=True)
class SpeedLimitSettings:
    """How the scale becomes a percentage (see the module doc)."""

    min_percent: float = 1.0
    deadband_percent: float = 2.0
    min_period_s: float = 0.1
    heartbeat_s: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.min_percent <= 100.0:
            raise ValueError("min_percent must lie in (0, 100]: 0 means 'no limit' to nav2")
        if self.deadband_percent < 0.0 or self.min_period_s < 0.0 or self.heartbeat_s <= 0.0:
            raise ValueError("deadband and period must be >= 0, heartbeat > 0")


def percent_of(scale: float, settings: SpeedLimitSettings) -> float:
    """The percentage for a scale in [0, 1]; never below ``min_percent``, never above 100."""
    if not scale == scale:  # NaN: fail towards the floor
        return settings.min_percent
    return min(100.0, max(settings.min_percent, 100.0 * float(scale)))


class SpeedLimitOutput:
    """Decides, per scale, whether a new limit goes out and which (``None``: nothing now)."""

    def __init__(self, settings: SpeedLimitSettings = SpeedLimitSettings()):
        self.settings = settings
        self.last_percent: float | None = None
        self.last_sent = -float("inf")

    def reset(self) -> None:
        """Forget what was sent (time jumped): the next scale goes out at once."""
        self.last_percent, self.last_sent = None, -float("inf")

    def step(self, now: float, scale: float) -> float | None:
        s = self.settings
        percent = percent_of(scale, s)
        last = self.last_percent
        due = (
            last is None
            or now - self.last_sent >= s.heartbeat_s
            or now < self.last_sent  # the clock went back
            or (percent <= s.min_percent < last)  # a stop goes out at once
            or (
                abs(percent - last) > s.deadband_percent and now - self.last_sent >= s.min_period_s
            )
        )
        if not due:
            return None
        self.last_percent, self.last_sent = percent, now
        return percent


def _row(path: str, name: str, description: str, **kw: float) -> Param:
    return from_field(SpeedLimitSettings, path, name, description, read_only=True, **kw)


#: The governor's nav2 output: which outputs, and how the scale becomes a percentage.
SPEED_LIMIT_PARAMETERS = ParamTable(
    (
        Param(
            "output",
            OUTPUTS[0],
            "what the governor publishes: cmd_vel (the scaled command), speed_limit (nav2's "
            "SpeedLimit percentage, which can slow but never stop) or both",
            choices=OUTPUTS,
            read_only=True,
        ),
        _row(
            "min_percent",
            "speed_limit.min_percent",
            "the percentage a stop becomes (0 would mean 'no limit' to nav2) [%]",
            min_value=0.1,
            max_value=100.0,
        ),
        _row(
            "deadband_percent",
            "speed_limit.deadband_percent",
            "a new limit goes out when it differs from the last by more than this [%]",
            min_value=0.0,
            max_value=50.0,
        ),
        _row(
            "min_period_s",
            "speed_limit.min_period",
            "limits go out at most this often, a drop to the floor at once [s]",
            min_value=0.0,
            max_value=10.0,
        ),
        _row(
            "heartbeat_s",
            "speed_limit.heartbeat",
            "the last limit again after this long, for a controller that restarted [s]",
            min_value=0.1,
            max_value=60.0,
        ),
    ),
    SpeedLimitSettings,
)
