"""The offline runner's robot, driven through the real nodes: ``navigate --ros`` (paper motion).

``nav.episode.run_episode`` drives the robot of the paper's closed loop: sense, complete, plan,
then turn on the spot or move 20 cm at the speed the governor's law allows. Its ``Chain`` says
who senses, completes and governs. ``PaperRobot`` is a chain that asks the three shipped nodes,
so that the loop, the planner, the motion and the episode's clock stay the offline runner's own
and what differs is only what the nodes compute:

- ``perceive``: /clock and odom at the step's time, then the sensor frame the offline runner
  renders (the same image or scan, from the same random stream; depth as 32FC1 metres, without
  the millimetre rounding of a 16UC1 driver), and it waits for the mapper's observed grid and
  the predictor's predicted and free-confidence grids of that frame;
- ``speed_target``: the plan, then one command at full speed on ``cmd_vel_in``; the governor's
  answer, over full speed, is the move's target.

The robot sends one command per move, so the governor's ramp, which shapes a stream of commands,
is told to pass its target at once (``paper_governor_settings``): the move itself is ramped by
the loop, as offline (``Motion.move``, the same ``ScaleLimiter`` and rates). The governor's
input timeouts are stretched for the same reason: the robot senses between moves only.

The nodes run on their own threads (``ros_runner``); a chain call blocks the episode's thread
until the nodes have answered. ``governor_has`` (from ``ros_runner``, which holds the governor
node) tells when the governor has taken in the step's clock, grid, odometry and plan, so that
its answer is to this step's inputs, whatever order the executors ran their callbacks in.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from typing import Callable

import numpy as np
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, LaserScan

from ..core import grid as g
from ..core import speed_law
from ..core.governor import GovernorSettings
from ..core.stamps import set_stamp, stamp_ns
from ..nav import methods as M
from ..nav.params import NavParams
from ..nav.rooms import RoomNav
from ..ros.grid_msgs import grid_from_msg
from ..ros.qos import STATIC_TF_QOS
from ..sim.simbags import (
    BASE_FRAME,
    camera_info_msg,
    image_msg,
    mount_msg,
    odometry_msg,
    path_msg,
    scan_msg,
    set_header,
)

#: the episode's time 0 on the nodes' /clock [ns]: room before it for the priming command, whose
#: answer sets the governor's ramp clock (its first command ramps over no time at all)
CLOCK_OFFSET_NS = 1_000_000_000
#: the governor's ramp in paper motion: the fastest the node's parameters allow [1/s]; with the
#: time between two moves (0.4 s at least) it reaches any target at once
PASS_THROUGH_RATE = 1e3
#: the governor's input timeouts in paper motion [s]: longer than any move, turn or stall
LONG_TIMEOUT_S = 3600.0
#: sensor frames per second, for the scan's scan_time (the loop senses once per step)
SCAN_RATE_HZ = 10.0

GovernorHas = Callable[[int, "np.ndarray | None"], bool]


def paper_governor_settings(settings: GovernorSettings) -> GovernorSettings:
    """``settings`` for a governor answering one command per move (module doc): the ramp passes
    its target at once, and no input goes stale between moves."""
    return dataclasses.replace(
        settings,
        rates=speed_law.RateLimits(PASS_THROUGH_RATE, PASS_THROUGH_RATE),
        grid_timeout=LONG_TIMEOUT_S,
        odom_timeout=LONG_TIMEOUT_S,
        plan_timeout=LONG_TIMEOUT_S,
        cmd_vel_timeout=LONG_TIMEOUT_S,
    )


class ChainTimeout(RuntimeError):
    """The nodes did not answer within the wait: the episode ends there."""


class PaperRobot(Node):
    """The offline runner's robot in a ROS graph; a ``nav.episode.Chain`` (module doc)."""

    def __init__(
        self,
        room: RoomNav,
        sensor: str,
        params: NavParams,
        *,
        context=None,
        governor_has: GovernorHas | None = None,
        wait_timeout: float = 30.0,
    ):
        super().__init__("paper_robot", context=context)
        if sensor not in ("depth", "laser"):
            raise ValueError(f"the paper robot carries a depth camera or a laser, not {sensor!r}")
        self.room, self.sensor, self.params = room, sensor, params
        self.noise = room.collect.sensor_noise(room.world)
        self.governor_has = governor_has or (lambda stamp, plan: True)
        self.wait_timeout = wait_timeout
        self.changed = threading.Condition()
        self.observed: dict[int, np.ndarray] = {}
        self.predicted: dict[int, np.ndarray] = {}
        self.confidence: set[int] = set()
        self.answers: dict[int, float] = {}

        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.odom_pub = self.create_publisher(Odometry, "odom", 10)
        self.plan_pub = self.create_publisher(Path, "plan", 1)
        self.cmd_pub = self.create_publisher(TwistStamped, "cmd_vel_in", 5)
        if sensor == "laser":
            self.scan_pub = self.create_publisher(LaserScan, "scan", 5)
        else:
            self.image_pub = self.create_publisher(Image, "depth/image_raw", 5)
            self.info_pub = self.create_publisher(CameraInfo, "depth/camera_info", 5)
        self._publish_mount()
        self.create_subscription(OccupancyGrid, "proxmap/observed", self._grid("observed"), 5)
        self.create_subscription(OccupancyGrid, "proxmap/predicted", self._grid("predicted"), 5)
        self.create_subscription(
            OccupancyGrid, "proxmap/free_confidence", self._grid("confidence"), 5
        )
        self.create_subscription(TwistStamped, "cmd_vel", self._on_cmd_vel, 5)

    # --- what comes back ---------------------------------------------------------------------

    def _grid(self, which: str):
        def on_grid(msg: OccupancyGrid) -> None:
            stamp = stamp_ns(msg.header.stamp)
            with self.changed:
                if which == "confidence":
                    self.confidence.add(stamp)
                else:
                    getattr(self, which)[stamp] = grid_from_msg(msg)[0]
                self.changed.notify_all()

        return on_grid

    def _on_cmd_vel(self, msg: TwistStamped) -> None:
        with self.changed:
            self.answers[stamp_ns(msg.header.stamp)] = float(msg.twist.linear.x)
            self.changed.notify_all()

    def _wait(self, ready: Callable[[], bool], what: str) -> None:
        deadline = time.monotonic() + self.wait_timeout
        with self.changed:
            while not ready():
                left = deadline - time.monotonic()
                if left <= 0.0:
                    raise ChainTimeout(
                        f"the nodes did not answer in {self.wait_timeout} s: {what}"
                    )
                # the governor's state changes on its own thread, without notifying: poll too
                self.changed.wait(timeout=min(left, 0.002))

    # --- what goes out -----------------------------------------------------------------------

    def _publish_mount(self) -> None:
        """/tf_static with the sensor's mount, as robot_state_publisher sends it, where tf2_msgs
        is installed (without it the mapper's default mount is this robot's)."""
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            return
        self.tf_static_pub = self.create_publisher(TFMessage, "/tf_static", STATIC_TF_QOS)
        collect = self.room.collect
        mount = mount_msg(
            collect.camera_z, collect.laser().height, "scan" if self.sensor == "laser" else "depth"
        )
        self.tf_static_pub.publish(TFMessage(transforms=[mount]))

    def _tick_clock(self, t_ns: int) -> None:
        clock = Clock()
        set_stamp(clock.clock, t_ns)
        self.clock_pub.publish(clock)
        self._wait(lambda: self.governor_has(t_ns, None), f"the governor's clock at {t_ns} ns")

    def _command(self, t_ns: int) -> float:
        """One command at full speed stamped just after ``t_ns`` (no clock reading can equal
        it); returns the governor's answer [m/s]."""
        stamp = t_ns + 1
        cmd = TwistStamped()
        set_header(cmd.header, stamp, BASE_FRAME)
        cmd.twist.linear.x = float(self.params.max_speed)
        self.cmd_pub.publish(cmd)
        self._wait(lambda: stamp in self.answers, f"the governor's answer to {stamp} ns")
        with self.changed:
            return self.answers.pop(stamp)

    def prime(self) -> None:
        """Before the episode: one command, so that the governor's ramp has a last step (its
        first command ever ramps over no time and answers 0 whatever the inputs)."""
        self._tick_clock(CLOCK_OFFSET_NS // 2)
        self._command(CLOCK_OFFSET_NS // 2)

    # --- the chain (nav.episode.Chain) --------------------------------------------------------

    def perceive(
        self, pose, stamp_ns: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        t = CLOCK_OFFSET_NS + stamp_ns
        self._tick_clock(t)
        self.odom_pub.publish(odometry_msg(t, pose, (0.0, 0.0)))
        collect = self.room.collect
        reading = M.render(self.room.renderer, pose, self.sensor, collect, self.noise, rng)
        if self.sensor == "laser":
            self.scan_pub.publish(scan_msg(t, reading, collect.laser(), SCAN_RATE_HZ))
        else:
            self.info_pub.publish(camera_info_msg(t, collect.camera()))
            self.image_pub.publish(image_msg(t, np.asarray(reading, np.float32)))
        self._wait(
            lambda: t in self.observed and t in self.predicted and t in self.confidence,
            f"the grids of the frame at {t} ns",
        )
        with self.changed:
            observed, predicted = self.observed.pop(t), self.predicted.pop(t)
            self.confidence.discard(t)
        return g.decode_counts(observed), predicted

    def speed_target(self, pose, stamp_ns: int, plan: np.ndarray) -> tuple[float, bool]:
        t = CLOCK_OFFSET_NS + stamp_ns
        xy = np.asarray(plan, dtype=np.float64)
        self.plan_pub.publish(path_msg(t, xy[:, 0], xy[:, 1], np.zeros(len(xy))))
        self._wait(lambda: self.governor_has(t, xy), f"the governor's inputs at {t} ns")
        target = max(0.0, self._command(t)) / self.params.max_speed
        # a zero answer is a stop; every stop the law makes is for a sensed obstacle (or stale
        # input) and skips the ramp, as speed_law.stops_at_once says offline
        return target, target <= 0.0


def governor_inputs_at(governor_node) -> GovernorHas:
    """``governor_has`` for a ``SpeedGovernor`` node in this process: its clock has reached the
    stamp, and (with a plan) its grid and odometry are those of the stamp and its plan is it."""

    def has(t_ns: int, plan: np.ndarray | None) -> bool:
        if governor_node.get_clock().now().nanoseconds < t_ns:
            return False
        if plan is None:
            return True
        gov = governor_node.governor
        return (
            gov.grid_stamp_ns == t_ns
            and gov.odometry.latest_stamp_ns == t_ns
            and gov.plan_xy is not None
            and gov.plan_xy.shape == plan.shape
            and bool(np.array_equal(gov.plan_xy, plan))
        )

    return has


__all__ = [
    "CLOCK_OFFSET_NS",
    "ChainTimeout",
    "PaperRobot",
    "governor_inputs_at",
    "paper_governor_settings",
]
