"""speed_governor: scales the controller's velocity command by free-cell confidence on the plan.

Sits between a controller (or nav2's velocity smoother) and the robot base: ``cmd_vel_in`` in,
``cmd_vel`` out, the scale chosen by ``core.speed_law`` from the predictor's free-confidence grid
and the plan. Every command in produces one command out; the node never invents motion: when the
input stops it publishes one zero and goes quiet, and a stale input stops the robot.
"""

from __future__ import annotations

import functools
import math
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import ROSClock
from rclpy.duration import Duration
from rclpy.time import Time
from std_msgs.msg import Float32

from ..core import speed_law as law
from ..core.errors import InputRejected
from ..core.governor import GOVERNOR_PARAMETERS, ZERO, Governor, Twist
from ..core.grid import MAX_GRID_CELLS
from ..core.params import Param, ParamTable, qos_rows
from ..core.path_cdr import read_path
from ..core.speed_limit import SPEED_LIMIT_PARAMETERS, SpeedLimitOutput
from ..core.stamps import stamp_ns
from ..core.time_jumps import StampJumpDetector
from ..core.transforms import planar_yaw
from ..ros.cmd_vel import CMD_VEL_TYPES
from ..ros.diagnostics import NodeDiagnostics, TopicMonitor
from ..ros.errors import StartupError
from ..ros.grid_msgs import check_grid_cells, grid_from_msg
from ..ros.lifecycle import ManagedNode
from ..ros.parameters import declare_table
from ..ros.qos import qos_profile
from ..ros.run import run_node

try:  # a full ROS 2 install relates any frames; the pip install relies on odometry alone
    import tf2_ros
except ImportError:  # pragma: no cover - depends on the installation
    tf2_ros = None

#: 200,000 poses: 10 km of plan at nav2's 5 cm spacing, a 16 MB message, read in milliseconds
#: (benchmarks/bench_plan.py); rclpy's own deserialisation takes seconds for half as many
MAX_PLAN_POSES = 200_000

#: The node's parameters: its own rows (message type, tf, input bounds, QoS) and the policy's
#: (``core.governor_settings.GOVERNOR_PARAMETERS``). Rows not read-only may change at run time.
PARAMETERS = (
    ParamTable(
        (
            Param(
                "cmd_vel_type",
                "twist",
                "message type of cmd_vel_in and cmd_vel (nav2 on Jazzy: twist unless "
                "enable_stamped_cmd_vel)",
                choices=tuple(CMD_VEL_TYPES),
                read_only=True,
            ),
            Param(
                "use_tf",
                True,
                "relate other path frames with tf2, where tf2_ros is installed",
                read_only=True,
            ),
            Param(
                "max_grid_cells",
                MAX_GRID_CELLS,
                "free-confidence grids with more cells (width x height) are refused as "
                "grid_too_large before any work (the grid memory keeps up to 31 of them)",
                min_value=64,
                max_value=1 << 26,
                read_only=True,
            ),
            Param(
                "max_plan_poses",
                MAX_PLAN_POSES,
                "plans with more poses are refused (plan_too_long), counted from the message "
                "bytes before any pose is read",
                min_value=1,
                max_value=10**8,
                read_only=True,
            ),
        )
    )
    + GOVERNOR_PARAMETERS
    + SPEED_LIMIT_PARAMETERS.detached()
    + ParamTable(
        (
            *qos_rows("cmd_vel_in", "reliable", 5),
            *qos_rows("plan", "reliable", 1),
            *qos_rows("free_confidence", "reliable", 1),
            *qos_rows("odom", "best_effort", 5),
            *qos_rows("cmd_vel", "reliable", 1),
            *qos_rows("speed_scale", "reliable", 1),
            # nav2's controller_server subscribes speed_limit with rclcpp's default QoS
            *qos_rows("speed_limit", "reliable", 10),
        )
    )
)
#: the published scale (and nav2's limit) goes out at least this often, commands or not [s]
SCALE_PERIOD_S = 0.1
#: how long the last words before exit may wait for the subscribers' acknowledgement [s]
EXIT_ACK_TIMEOUT_S = 0.5
#: what the node applies again at every parameter change
RUNTIME = tuple(p.name for p in PARAMETERS if not p.read_only)


class SpeedGovernor(ManagedNode):
    """cmd_vel_in x speed law -> cmd_vel. Constructible in-process for composition like every node
    of the package: ``SpeedGovernor(parameter_overrides={'min_scale': 0.3}, context=ctx)``."""

    NODE_NAME = "speed_governor"

    # state kept current while a managed governor is inactive, so that it is right on activation
    LIFECYCLE_OPEN_TOPICS = ("plan", "proxmap/free_confidence", "odom")

    def setup(self) -> None:
        """Parameters, the speed policy, publishers, subscriptions and the stop timer.

        Run by the configure transition (``ros.lifecycle.ManagedNode``).
        """
        self.diag = NodeDiagnostics(self)
        self.monitors = {  # the predictor skips grids when behind: no loss from their stamps
            "free_confidence": TopicMonitor(self, self.diag, "free_confidence", counts_loss=False),
            "odom": TopicMonitor(self, self.diag, "odom"),
        }
        self.declared = declare_table(self, PARAMETERS)
        self.cmd_vel_type = self.declared["cmd_vel_type"]
        self.use_tf = self.declared["use_tf"]
        self.max_grid_cells = self.declared["max_grid_cells"]
        self.max_plan_poses = self.declared["max_plan_poses"]
        try:
            self._apply(self.declared)
        except ValueError as err:
            raise StartupError(str(err)) from err
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.base_frame = self.settings.base_frame
        self.msg_type = CMD_VEL_TYPES[self.cmd_vel_type]

        self.governor = Governor(self.settings)
        self.limiter = self.governor.limiter
        self.last_out_frame = ""
        self.reason = law.STALE
        self.detail = "waiting for inputs"
        self.target = 0.0

        self.tf_buffer = None
        if tf2_ros is not None and self.use_tf:
            self.tf_buffer = tf2_ros.Buffer()
            self.tf_listener = tf2_ros.TransformListener(self.tf_buffer, self)

        def qos(endpoint: str):
            return qos_profile(self.declared, endpoint)

        self.output = self.declared["output"]
        self.cmd_pub = None
        if self.output in ("cmd_vel", "both"):
            self.cmd_pub = self.create_publisher(self.msg_type, "cmd_vel", qos("cmd_vel"))
            self.create_subscription(
                self.msg_type, "cmd_vel_in", self.on_cmd_vel, qos("cmd_vel_in")
            )
        self.limit_pub = None
        self.limit_out = SpeedLimitOutput(SPEED_LIMIT_PARAMETERS.settings(self.declared))
        if self.output in ("speed_limit", "both"):
            try:
                from nav2_msgs.msg import SpeedLimit
            except ImportError as err:
                raise StartupError(
                    f"output {self.output} needs nav2_msgs (scripts/setup_env.sh builds its "
                    "SpeedLimit message on a pip install)"
                ) from err
            self.limit_pub = self.create_publisher(SpeedLimit, "speed_limit", qos("speed_limit"))
        self.scale_pub = self.create_publisher(Float32, "proxmap/speed_scale", qos("speed_scale"))
        self.last_scale_out = -math.inf
        self.stamp_jumps = {"free_confidence": StampJumpDetector(), "odom": StampJumpDetector()}
        # raw: the pose count is read from the bytes and limited before any pose is (core.path_cdr)
        self.create_subscription(Path, "plan", self.on_plan, qos("plan"), raw=True)
        self.create_subscription(
            OccupancyGrid, "proxmap/free_confidence", self.on_grid, qos("free_confidence")
        )
        self.create_subscription(Odometry, "odom", self.on_odom, qos("odom"))
        if self.cmd_pub is not None:
            self.create_timer(0.05, self.check_input_stopped)
        self.create_timer(SCALE_PERIOD_S, self.on_scale_timer)

        self.diag.values.update(
            {
                "scale": lambda: f"{self.limiter.scale:.3f}",
                "target_scale": lambda: f"{self.target:.3f}",
                "reason": lambda: self.reason,
                "confidence": lambda: (
                    f"{self.decision.confidence:.3f}" if self.decision else "n/a"
                ),
                "obstacle_distance_m": lambda: (
                    f"{self.decision.obstacle_distance:.2f}" if self.decision else "n/a"
                ),
                "why": lambda: self.detail or "inputs fresh",
                "nonfinite_cmd_vel": lambda: str(self.governor.nonfinite),
                "tf": "available" if self.tf_buffer is not None else "not used",
            }
        )
        for name in ("cmd_vel_in", "plan", "free_confidence", "odom"):
            self.diag.values[f"age.{name}_s"] = functools.partial(self._age_text, name)
        self.diag.set_status(DiagnosticStatus.WARN, "waiting for inputs")
        self.get_logger().info(
            f"governing {self.output} ({self.cmd_vel_type}); lookahead "
            f"{self.settings.law.lookahead} m, "
            f"stop {self.settings.law.stop_distance} m, min_scale {self.settings.law.min_scale}, "
            "tf "
            f"{'on' if self.tf_buffer is not None else 'off (odometry only)'}"
        )

    # --- parameters ------------------------------------------------------------------------

    def _apply(self, values: dict) -> None:
        """The policy's settings from ROS values; ValueError, naming ROS parameters, if refused."""
        settings = PARAMETERS.settings(values)
        self.declared = dict(values)
        self.values = {name: values[name] for name in RUNTIME}
        self.settings = settings
        if hasattr(self, "governor"):
            self.governor.configure(settings)

    def _on_set_parameters(self, params) -> SetParametersResult:
        values = dict(self.declared)
        for p in params:
            if p.name in self.values:
                values[p.name] = p.value
        try:
            self._apply(values)
        except ValueError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    # --- inputs ----------------------------------------------------------------------------

    def _now(self) -> float:
        """Seconds on the clock every timeout and ramp runs on: ROS time under ``use_sim_time``
        (a replayed bag's ``/clock``, so a lock-step or slowed replay keeps the robot's timing),
        else the monotonic clock, which no NTP step can move."""
        clock = self.get_clock()
        if isinstance(clock, ROSClock) and clock.ros_time_is_active:
            return clock.now().nanoseconds * 1e-9
        return time.monotonic()

    def _ros_now_ns(self) -> int:
        """The clock publishers stamp headers with (ROS time, simulated under use_sim_time)."""
        return self.get_clock().now().nanoseconds

    def _touch(self) -> None:
        self.diag.input_rate.tick()

    def _age_text(self, name: str) -> str:
        age = self.governor.age(name, self._now())
        return "never" if math.isinf(age) else f"{age:.2f}"

    @property
    def decision(self) -> law.SpeedDecision | None:
        return self.governor.decision

    def _stamp_jumped(self, stream: str, stamp) -> None:
        """A stream's stamps went back although our clock did not: time jumped all the same."""
        delta = self.stamp_jumps[stream].observe(stamp_ns(stamp))
        if delta is not None:
            self._time_jumped(delta)

    def on_grid(self, msg: OccupancyGrid) -> None:
        self._stamp_jumped("free_confidence", msg.header.stamp)
        self.monitors["free_confidence"].on_message(msg.header.stamp)
        if msg.header.frame_id != self.base_frame:
            self.diag.drop(
                "grid_frame",
                f"free-confidence grid is in '{msg.header.frame_id}', expected "
                f"'{self.base_frame}' (base_frame_id)",
            )
            return
        try:
            check_grid_cells(msg, self.max_grid_cells)
            wire, geometry = grid_from_msg(msg)
        except InputRejected as err:
            self.diag.reject(err)
            return
        self.governor.grid(
            self._now(), Time.from_msg(msg.header.stamp).nanoseconds, wire, geometry
        )
        self._touch()

    def on_plan(self, data: bytes) -> None:
        """A serialized nav_msgs/Path (the subscription is raw): only its positions are read."""
        try:
            plan = read_path(data, self.max_plan_poses)
        except InputRejected as err:
            self.diag.reject(err)
            return
        if not np.isfinite(plan.xy).all():
            self.diag.drop("plan_nonfinite", "plan has NaN or infinite positions")
            return
        self.governor.plan(self._now(), plan.frame_id, plan.xy)
        self._touch()

    def on_odom(self, msg: Odometry) -> None:
        self._stamp_jumped("odom", msg.header.stamp)
        self.monitors["odom"].on_message(msg.header.stamp)
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        if not all(math.isfinite(v) for v in (p.x, p.y)):
            self.diag.drop("odom_nonfinite", "odometry pose has NaN or infinite values")
            return
        try:
            yaw = planar_yaw(q.x, q.y, q.z, q.w)
        except ValueError as err:
            self.diag.drop("odom_quaternion", f"odometry {err}")
            return
        if msg.child_frame_id and msg.child_frame_id != self.base_frame:
            self.diag.drop(
                "odom_child_frame",
                f"odometry child_frame_id is '{msg.child_frame_id}', not "
                f"'{self.base_frame}' (base_frame_id): it is not the robot's pose",
            )
            return
        self.governor.odom(
            self._now(),
            Time.from_msg(msg.header.stamp).nanoseconds,
            msg.header.frame_id,
            (p.x, p.y, yaw),
        )
        self._touch()

    def _lookup(self, frame: str, stamp_ns: int) -> tuple[float, float, float] | None:
        """tf2's pose of ``frame`` in base_link at ``stamp_ns`` (else the latest), or None."""
        assert self.tf_buffer is not None  # only handed to the governor when tf2 is there
        for stamp in (Time(nanoseconds=stamp_ns), Time()):
            try:
                t = self.tf_buffer.lookup_transform(self.base_frame, frame, stamp)
            except tf2_ros.TransformException:
                continue
            tr, q = t.transform.translation, t.transform.rotation
            try:
                return (tr.x, tr.y, planar_yaw(q.x, q.y, q.z, q.w))
            except ValueError:
                return None
        return None

    def on_cmd_vel(self, msg) -> None:
        started = time.perf_counter()
        self._touch()
        t = msg.twist if isinstance(msg, TwistStamped) else msg
        twist = (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z)
        lookup = self._lookup if self.tf_buffer is not None else None
        command = self.governor.command(self._now(), self._ros_now_ns(), twist, lookup)
        step = command.step
        if step is None:
            self.diag.drop(command.dropped, f"{command.detail}; sending zero")
            self._publish(self._message(ZERO, msg), 0.0)
            return
        self.target, self.reason, self.detail = step.target, step.reason, step.detail
        if step.detail:
            self.diag.warn_throttled(
                f"reason.{step.reason}",
                f"scale {step.scale:.2f} ({step.reason}): {step.detail}",
                error=step.reason == law.NO_TRANSFORM,
            )
        self._publish(self._message(command.twist, msg), command.scale)
        self.diag.latency.add(time.perf_counter() - started)
        self._update_status()

    def _message(self, twist: Twist, like=None):
        """A cmd_vel message of the node's type; a stamped one keeps ``like``'s header."""
        out = self.msg_type()
        if isinstance(out, TwistStamped):
            if like is not None:
                out.header = like.header
            else:
                out.header.stamp = self.get_clock().now().to_msg()
                out.header.frame_id = self.last_out_frame
        o = out.twist if isinstance(out, TwistStamped) else out
        o.linear.x, o.linear.y, o.linear.z, o.angular.x, o.angular.y, o.angular.z = twist
        return out

    def _publish(self, out, scale: float) -> None:
        if isinstance(out, TwistStamped):
            self.last_out_frame = out.header.frame_id
        t = out.twist if isinstance(out, TwistStamped) else out
        self.governor.sent(
            (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z)
        )
        if self.cmd_pub is not None:
            self.cmd_pub.publish(out)
        self._publish_scale(scale)
        self.diag.output_rate.tick()

    def _publish_scale(self, scale: float) -> None:
        """The scale on proxmap/speed_scale, and as nav2's speed limit where that is an output."""
        self.last_scale_out = self._now()
        self.scale_pub.publish(Float32(data=float(scale)))
        if self.limit_pub is not None:
            percent = self.limit_out.step(self.last_scale_out, scale)
            if percent is not None:
                self._publish_limit(percent)

    def _publish_limit(self, percent: float) -> None:
        assert self.limit_pub is not None  # only called with a speed-limit output
        msg: Any = self.limit_pub.msg_type()  # type: ignore[operator]  # rclpy types it object
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.base_frame
        msg.percentage = True
        msg.speed_limit = float(percent)
        self.limit_pub.publish(msg)

    def on_scale_timer(self) -> None:
        """The scale at least every SCALE_PERIOD_S, commands or not: a dashboard tells an idle
        governor from a dead one. With a speed-limit output the policy runs here (there may be
        no command); with commands alone the applied scale is repeated, so an idle ramp stays
        where the input stop put it."""
        now = self._now()
        if 0.0 <= now - self.last_scale_out < 0.5 * SCALE_PERIOD_S:
            return  # a command just published it
        if self.limit_pub is None:
            self._publish_scale(self.limiter.scale)
            return
        lookup = self._lookup if self.tf_buffer is not None else None
        try:
            step = self.governor.tick(now, self._ros_now_ns(), lookup)
        except Exception as err:  # noqa: BLE001 - a failing policy limits to the floor
            self.diag.warn_throttled("internal_error", f"the speed policy failed ({err!r})")
            self._publish_scale(0.0)
            return
        self.target, self.reason, self.detail = step.target, step.reason, step.detail
        self._publish_scale(step.scale)
        self._update_status()

    def before_exit(self) -> None:
        """The process ends: a zero command and the floor as nav2's limit, acknowledged. A base
        keeps its last command (unless it times out) and nav2 its last limit."""
        if self.cmd_pub is not None:
            self.cmd_pub.publish(self._message(ZERO))
        if self.limit_pub is not None:
            self._publish_limit(self.limit_out.settings.min_percent)
        for pub in (self.cmd_pub, self.limit_pub):
            if pub is not None:
                pub.wait_for_all_acked(Duration(seconds=EXIT_ACK_TIMEOUT_S))

    def on_time_jump(self, delta_s: float) -> None:
        """Odometry, grid memory, ramp and input ages are from another timeline: start empty."""
        self.governor.forget()
        self.limiter = self.governor.limiter
        self.limit_out.reset()
        self.last_scale_out = -math.inf
        for detector in self.stamp_jumps.values():
            detector.reset()

    # --- managed (lifecycle) node: ros.lifecycle.ManagedNode calls these while inactive ---

    def on_inactive_message(self, topic: str, msg) -> None:
        """Not active: each command in is answered with a zero (the governor passes zero)."""
        if isinstance(msg, self.msg_type) and topic == "cmd_vel_in":
            self._publish(self._message(ZERO, msg), 0.0)

    def on_deactivated(self) -> None:
        """Deactivated: stop the robot now rather than at the next command."""
        self._publish(self._message(ZERO), 0.0)
        self.diag.set_status(DiagnosticStatus.WARN, "inactive: passing zero")

    def check_input_stopped(self) -> None:
        """The input went quiet: stop the robot once (``Governor.check_input``)."""
        stop = self.governor.check_input(self._now())
        if not stop.stopped:
            return
        if stop.send_zero:
            self._publish(self._message(ZERO), 0.0)
        self.diag.set_status(DiagnosticStatus.OK, "idle: no cmd_vel_in")

    def _update_status(self) -> None:
        levels = {
            law.OK: DiagnosticStatus.OK,
            law.CONFIDENCE: DiagnosticStatus.OK,
            law.OBSTACLE: DiagnosticStatus.WARN,
            law.NO_PATH: DiagnosticStatus.WARN,
            law.STALE: DiagnosticStatus.WARN,
            law.NO_TRANSFORM: DiagnosticStatus.ERROR,
        }
        self.diag.set_status(
            levels.get(self.reason, DiagnosticStatus.WARN),
            f"scale {self.limiter.scale:.2f} ({self.reason})",
        )


def main(args=None) -> int:
    return run_node(SpeedGovernor, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
