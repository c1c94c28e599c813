"""The speed governor's policy, without ROS: which scale each velocity command gets, and why.

``core.speed_law`` says how fast the robot may go given a free-confidence grid and a path. This
module decides whether the inputs may be believed at all and keeps the state between commands
(odometry history, grid memory, the rate limiter). Its rule is the collision monitor's: it fails
towards zero, never towards speed. An input that is missing, too old (by arrival and by its own
stamp), stamped in the future, or in a frame that cannot be related gives ``fallback_scale``
(0 by default) at once, and the reason says which input and why, so the node can log it.

The node turns messages into ``Governor.grid / plan / odom`` calls, each ``cmd_vel_in`` into
``Governor.command(now, ros_now_ns, twist)`` (which returns the command to send) and its stop
timer into ``Governor.check_input(now)``; tests drive the same object with plain numbers. The
node's parameters fill ``GovernorSettings`` through ``GOVERNOR_PARAMETERS``
(``core.governor_settings``, the one table of their names, defaults, ranges and meanings).

Two clocks, on purpose:

- ``now`` (seconds) times arrivals, timeouts and the ramp: the node passes ROS time under
  ``use_sim_time`` (a replayed bag's ``/clock``) and the monotonic clock otherwise, which no NTP
  step can move;
- ``ros_now_ns`` is the ROS clock the publishers stamp their headers with; a grid's stamp is
  checked against it, with ``stamp_tolerance`` for the clock offset between machines.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np

from . import speed_law
from .grid import GridGeometry
from .governor_settings import GOVERNOR_PARAMETERS as GOVERNOR_PARAMETERS
from .governor_settings import NO_PLAN_BEHAVIOURS as NO_PLAN_BEHAVIOURS
from .governor_settings import GovernorSettings as GovernorSettings
from .odometry import OdometryHistory
from .transforms import se2_apply, se2_inverse_apply

__all__ = [
    "GOVERNOR_PARAMETERS",
    "NO_PLAN_BEHAVIOURS",
    "Command",
    "FrameLookup",
    "Governor",
    "GovernorSettings",
    "InputStop",
    "OdometryHistory",
    "Step",
    "Twist",
    "ZERO",
    "scaled",
]

#: A lookup (frame, stamp_ns) -> pose (x, y, yaw) of that frame in base_link, or None: tf2 where
#: the node has it.
FrameLookup = Callable[[str, int], "tuple[float, float, float] | None"]


class Step(NamedTuple):
    """One command's verdict."""

    scale: float  # the applied (rate-limited) scale
    target: float  # what the policy asked for
    reason: str  # speed_law's reasons: ok, confidence, obstacle, no_path, stale, no_transform
    # inputs cannot be trusted: the turn rate is scaled too, whatever scale_angular says
    blind: bool
    detail: str  # which input and why, for the log ('' when the inputs are fine)


#: A velocity command: linear x, y, z, then angular x, y, z
Twist = tuple[float, float, float, float, float, float]
ZERO: Twist = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class Command(NamedTuple):
    """What goes out for one command in: the twist, its scale, and why."""

    twist: Twist
    scale: float
    step: Step | None  # the policy's verdict; None when the command was refused
    dropped: str  # why the command was replaced by zero ('' when it was not)
    detail: str


def scaled(twist: Twist, step: Step, scale_angular: bool) -> Twist:
    """The command scaled by ``step``; a blind robot (stale input, unknown frame) must not keep
    turning either, so the turn rate is scaled then whatever ``scale_angular`` says."""
    k = step.scale if scale_angular or step.blind else 1.0
    lx, ly, lz, ax, ay, az = twist
    s = step.scale
    return (s * lx, s * ly, s * lz, k * ax, k * ay, k * az)


class InputStop(NamedTuple):
    stopped: bool  # cmd_vel_in has just gone quiet: the ramp starts again from zero
    send_zero: bool  # the last command out moved the robot: send one zero, once


class Governor:
    """The policy's state: latest inputs, odometry, grid memory, the limiter; see the module
    doc."""

    def __init__(self, settings: GovernorSettings = GovernorSettings()):
        self.settings = settings
        self.owes_zero = False  # the last command out was not zero
        self.nonfinite = 0  # commands in with NaN or infinite components
        self.forget()

    def forget(self) -> None:
        """Drop every input, the odometry, the grid memory and the ramp: time jumped.

        After a jump back, arrival times and stamps lie in the future of the new clock, so a
        plan or grid from before would pass for fresh for as long as the jump, and nothing newer
        could replace the odometry. Starting empty fails towards zero (every input is missing)
        and drives again as soon as fresh inputs arrive. What the robot was last told (the owed
        zero) is kept: it is about the wire, not about time.
        """
        settings = self.settings
        self.limiter = speed_law.ScaleLimiter(settings.rates)
        self.odometry = OdometryHistory()
        self.memory = speed_law.GridMemory(horizon_s=settings.memory_time)
        self.grid_wire: np.ndarray | None = None
        self.grid_geometry: GridGeometry | None = None
        self.grid_stamp_ns = 0
        self.plan_xy: np.ndarray | None = None
        self.plan_index: speed_law.PlanIndex | None = None
        self.plan_frame = ""
        self.received: dict[str, float] = {}  # input -> arrival time on the ``now`` clock
        self.last_step: float | None = None
        self.hearing_commands = False  # a command arrived since the input last went quiet
        self.decision: speed_law.SpeedDecision | None = None

    def configure(self, settings: GovernorSettings) -> None:
        """New settings at run time; the state (inputs, memory, applied scale) is kept."""
        self.settings = settings
        self.limiter.limits = settings.rates
        self.memory.horizon_ns = int(settings.memory_time * 1e9)

    # --- inputs (already validated by the node: finite, in range, in the right frame) ---

    def grid(self, now: float, stamp_ns: int, wire: np.ndarray, geometry: GridGeometry) -> None:
        self.grid_wire, self.grid_geometry, self.grid_stamp_ns = wire, geometry, int(stamp_ns)
        if self.settings.memory_time > 0.0 and len(self.odometry):
            self.memory.add(
                self.grid_stamp_ns, self.odometry.pose_at(self.grid_stamp_ns), wire, geometry
            )
        self.received["free_confidence"] = now

    def plan(self, now: float, frame: str, xy: np.ndarray) -> None:
        self.plan_xy, self.plan_frame = np.asarray(xy, dtype=np.float64).reshape(-1, 2), frame
        # indexed once per plan, so that each command's work does not grow with the plan's length
        self.plan_index = speed_law.PlanIndex(self.plan_xy)
        self.received["plan"] = now

    def odom(
        self, now: float, stamp_ns: int, frame: str, pose: tuple[float, float, float]
    ) -> None:
        self.odometry.add(int(stamp_ns), frame, pose)
        self.received["odom"] = now

    def age(self, name: str, now: float) -> float:
        """Seconds since ``name`` arrived; never, or a clock that jumped back (a replay started
        over), is infinitely old: stale until the input arrives again."""
        t = self.received.get(name)
        if t is None:
            return math.inf
        age = now - t
        return math.inf if age < 0.0 else age

    # --- the decision ---

    def _grid_problem(self, now: float, ros_now_ns: int) -> str:
        """Why the grid cannot be used now ('' if it can)."""
        s = self.settings
        if self.grid_wire is None:
            return "no free-confidence grid has arrived"
        age = self.age("free_confidence", now)
        if age > s.grid_timeout:
            return (
                f"the last free-confidence grid arrived {age:.2f} s ago (grid_timeout "
                f"{s.grid_timeout} s)"
                if math.isfinite(age)
                else "the clock jumped back since the last free-confidence grid"
            )
        stamp_age = (ros_now_ns - self.grid_stamp_ns) * 1e-9
        if stamp_age > s.grid_timeout + s.stamp_tolerance:
            return (
                f"the free-confidence grid is stamped {stamp_age:.2f} s ago (grid_timeout "
                f"{s.grid_timeout} s "
                f"+ stamp_tolerance {s.stamp_tolerance} s): its sensor data is old"
            )
        if -stamp_age > s.stamp_tolerance:
            return (
                f"the free-confidence grid is stamped {-stamp_age:.2f} s in the future "
                "(stamp_tolerance "
                f"{s.stamp_tolerance} s): the clocks disagree"
            )
        return ""

    def _path_in_base(
        self, now: float, lookup: FrameLookup | None
    ) -> tuple[np.ndarray | None, str, str]:
        """(plan in base_link at the grid's stamp, reason, detail); None when it cannot be had."""
        s, frame = self.settings, self.plan_frame
        assert self.plan_index is not None
        lookahead = s.law.lookahead
        if frame == s.base_frame:
            return self.plan_index.window((0.0, 0.0), lookahead), speed_law.OK, ""
        if len(self.odometry) and frame == self.odometry.frame_id:
            age = self.age("odom", now)
            if age > s.odom_timeout:
                return (
                    None,
                    speed_law.STALE,
                    f"odometry is {age:.2f} s old (odom_timeout {s.odom_timeout} s)",
                )
            robot_in_odom = self.odometry.pose_at(self.grid_stamp_ns)
            window = self.plan_index.window(robot_in_odom[:2], lookahead)
            return se2_inverse_apply(robot_in_odom, window), speed_law.OK, ""
        if lookup is not None and frame:
            frame_in_base = lookup(frame, self.grid_stamp_ns)
            # the plan frame's pose in base_link: the robot is at -R^T t there
            if frame_in_base is not None:
                robot = se2_inverse_apply(frame_in_base, np.zeros((1, 2)))[0]
                return (
                    se2_apply(frame_in_base, self.plan_index.window(robot, lookahead)),
                    speed_law.OK,
                    "",
                )
        odom = (
            f"nor the odometry frame '{self.odometry.frame_id}'"
            if len(self.odometry)
            else "and no odometry has arrived to relate it"
        )
        via = "tf has no transform" if lookup is not None else "tf2 is not available"
        return (
            None,
            speed_law.NO_TRANSFORM,
            (
                f"cannot relate plan frame '{frame}' to "
                f"'{s.base_frame}': it is not '{s.base_frame}' {odom}, "
                f"and {via}"
            ),
        )

    def decide(
        self, now: float, ros_now_ns: int, lookup: FrameLookup | None = None
    ) -> tuple[float, str, bool, str]:
        """(target scale, reason, immediate, detail) from the current inputs."""
        s = self.settings
        self.decision = None
        problem = self._grid_problem(now, ros_now_ns)
        if problem:
            return s.fallback_scale, speed_law.STALE, True, problem
        if self.plan_xy is None or len(self.plan_xy) == 0:
            if s.no_plan_behavior == "stop":
                return 0.0, speed_law.NO_PATH, True, ""
            return (
                (1.0 if s.no_plan_behavior == "unscaled" else s.law.min_scale),
                speed_law.NO_PATH,
                False,
                "",
            )
        plan_age = self.age("plan", now)
        if s.plan_timeout > 0 and plan_age > s.plan_timeout:
            return (
                s.fallback_scale,
                speed_law.STALE,
                True,
                f"the plan is {plan_age:.2f} s old (plan_timeout {s.plan_timeout} s)",
            )
        path, why, detail = self._path_in_base(now, lookup)
        if path is None:
            return s.fallback_scale, why, True, detail
        recall: speed_law.Recall | None = None
        if len(self.memory) and self.age("odom", now) <= s.odom_timeout:
            pose, stamp = self.odometry.pose_at(self.grid_stamp_ns), self.grid_stamp_ns

            def remembered(
                x: np.ndarray, y: np.ndarray, at_least: float | None = None
            ) -> np.ndarray:
                return self.memory.recall(x, y, pose, stamp, at_least)

            recall = remembered
        assert self.grid_wire is not None and self.grid_geometry is not None
        self.decision = speed_law.evaluate(
            self.grid_wire, self.grid_geometry, path, s.law, recall=recall
        )
        d = self.decision
        return d.target, d.reason, speed_law.stops_at_once(d), ""

    def step(self, now: float, ros_now_ns: int, lookup: FrameLookup | None = None) -> Step:
        """The scale for one velocity command arriving at ``now``."""
        self.received["cmd_vel_in"] = now
        self.hearing_commands = True
        return self.tick(now, ros_now_ns, lookup)

    def tick(self, now: float, ros_now_ns: int, lookup: FrameLookup | None = None) -> Step:
        """The scale at ``now`` with no command (a timer: the published scale, nav2's speed
        limit); the ramp advances as for a command, the input is not marked as heard."""
        dt = (
            0.0
            if self.last_step is None
            else min(max(now - self.last_step, 0.0), self.settings.cmd_vel_timeout)
        )
        self.last_step = now
        target, reason, immediate, detail = self.decide(now, ros_now_ns, lookup)
        scale = self.limiter.step(target, dt, immediate)
        return Step(
            scale, target, reason, reason in (speed_law.STALE, speed_law.NO_TRANSFORM), detail
        )

    def command(
        self, now: float, ros_now_ns: int, twist: Twist, lookup: FrameLookup | None = None
    ) -> Command:
        """The command to send for ``twist`` arriving at ``now``.

        A command with NaN or infinite components becomes zero without a step (the base would do
        anything with it), and so does every command while the policy itself fails: a bug must
        stop the robot, not the node.
        """
        if not all(math.isfinite(c) for c in twist):
            self.nonfinite += 1
            return Command(
                ZERO, 0.0, None, "nonfinite_cmd_vel", "cmd_vel_in has NaN or infinite components"
            )
        try:
            step = self.step(now, ros_now_ns, lookup)
        except Exception as err:  # noqa: BLE001 - see the docstring
            return Command(ZERO, 0.0, None, "internal_error", f"the speed policy failed ({err!r})")
        return Command(scaled(twist, step, self.settings.scale_angular), step.scale, step, "", "")

    def sent(self, twist: Twist) -> None:
        """A command went out (any, including the zeros of an inactive node)."""
        self.owes_zero = any(c != 0.0 for c in twist)

    def input_stopped(self, now: float) -> bool:
        """True once when cmd_vel_in has gone quiet for cmd_vel_timeout: the ramp starts again
        from zero."""
        if (
            not self.hearing_commands
            or self.age("cmd_vel_in", now) <= self.settings.cmd_vel_timeout
        ):
            return False
        self.hearing_commands = False  # once per silence, also while a timer ticks the ramp
        self.limiter.reset(0.0)
        self.last_step = None
        return True

    def check_input(self, now: float) -> InputStop:
        """The stop timer's question: has the input gone quiet, and is one zero owed for it?

        The governor never invents motion: when the input stops it sends one zero (if the last
        command moved the robot) and goes quiet, never repeating an old command.
        """
        stopped = self.input_stopped(now)
        return InputStop(stopped, stopped and self.owes_zero)
