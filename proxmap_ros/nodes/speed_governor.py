"""speed_governor: scales the controller's velocity command by free-cell confidence on the plan.

Sits between a controller (or nav2's velocity smoother) and the robot base: ``cmd_vel_in`` in,
``cmd_vel`` out, the scale chosen by ``core.speed_law`` from the predictor's free-confidence grid
and the plan. Every command in produces one command out; the node never invents motion: when the
input stops it publishes one zero and goes quiet, and a stale input stops the robot.
"""

from __future__ import annotations

import math
import re
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.time import Time
from std_msgs.msg import Float32

from ..core import speed_law as law
from ..core.errors import InputRejected
from ..core.governor import NO_PLAN_BEHAVIOURS, Governor, GovernorSettings
from ..core.grid import MAX_GRID_CELLS
from ..core.path_cdr import read_path
from ..core.transforms import planar_yaw
from ..ros.cmd_vel import CMD_VEL_TYPES
from ..ros.diagnostics import NodeDiagnostics, TopicMonitor
from ..ros.errors import StartupError
from ..ros.grid_msgs import check_grid_cells, grid_from_msg
from ..ros.lifecycle import ManagedNode
from ..ros.parameters import declare, refuse_runtime_changes
from ..ros.qos import declare_qos
from ..ros.run import run_node

try:  # a full ROS 2 install relates any frames; the pip install relies on odometry alone
    import tf2_ros
except ImportError:  # pragma: no cover - depends on the installation
    tf2_ros = None

#: 200,000 poses: 10 km of plan at nav2's 5 cm spacing, a 16 MB message; read in milliseconds
#: (benchmarks/bench_plan.py), where rclpy's own deserialisation took 3 s for 100,000
MAX_PLAN_POSES = 200_000
QOS_ENDPOINTS = ("cmd_vel_in", "plan", "free_confidence", "odom", "cmd_vel", "speed_scale")

# ROS parameter -> SpeedLawParams field (metres, P(free) in [0, 1])
_LAW_PARAMETERS = {
    "lookahead_dist": "lookahead",
    "robot_width": "robot_width",
    "min_scale": "min_scale",
    "full_speed_confidence": "full_speed_confidence",
    "unknown_confidence": "unknown_confidence",
    "confidence_aggregation": "aggregation",
    "confidence_percentile": "percentile",
    "stop_dist": "stop_distance",
    "slowdown_dist": "slowdown_distance",
    "occupied_confidence": "occupied_confidence",
    "obstacle_min_cells": "obstacle_min_cells",
    "sensed_memory_confidence": "sensed_memory_confidence",
}
_RATE_PARAMETERS = {
    "max_scale_increase_rate": "increase_rate",
    "max_scale_decrease_rate": "decrease_rate",
}
# ROS parameter -> GovernorSettings field (same names)
_POLICY_PARAMETERS = (
    "fallback_scale",
    "no_plan_behavior",
    "grid_timeout",
    "plan_timeout",
    "odom_timeout",
    "cmd_vel_timeout",
    "memory_time",
    "stamp_tolerance",
)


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
        self.monitors = {
            name: TopicMonitor(self, self.diag, name) for name in ("free_confidence", "odom")
        }
        self._declare_parameters()
        self.msg_type = CMD_VEL_TYPES[self.cmd_vel_type]

        self.governor = Governor(self.settings)
        self.limiter = self.governor.limiter
        self.stop_pending = False  # a non-zero command went out; owe one zero when the input stops
        self.last_out_frame = ""
        self.reason = law.STALE
        self.detail = "waiting for inputs"
        self.target = 0.0
        self.nonfinite = 0

        self.tf_buffer = None
        if tf2_ros is not None and self.use_tf:
            self.tf_buffer = tf2_ros.Buffer()
            self.tf_listener = tf2_ros.TransformListener(self.tf_buffer, self)

        qos_cmd_in = declare_qos(self, "cmd_vel_in", "reliable", 5)
        qos_plan = declare_qos(self, "plan", "reliable", 1)
        qos_grid = declare_qos(self, "free_confidence", "reliable", 1)
        qos_odom = declare_qos(self, "odom", "best_effort", 5)
        qos_cmd_out = declare_qos(self, "cmd_vel", "reliable", 1)
        qos_scale = declare_qos(self, "speed_scale", "reliable", 1)
        refuse_runtime_changes(
            self,
            [
                f"qos.{endpoint}.{field}"
                for endpoint in QOS_ENDPOINTS
                for field in ("reliability", "depth", "durability")
            ],
        )
        self.cmd_pub = self.create_publisher(self.msg_type, "cmd_vel", qos_cmd_out)
        self.scale_pub = self.create_publisher(Float32, "proxmap/speed_scale", qos_scale)
        self.create_subscription(self.msg_type, "cmd_vel_in", self.on_cmd_vel, qos_cmd_in)
        # raw: the pose count is read from the bytes and limited before any pose is (core.path_cdr)
        self.create_subscription(Path, "plan", self.on_plan, qos_plan, raw=True)
        self.create_subscription(OccupancyGrid, "proxmap/free_confidence", self.on_grid, qos_grid)
        self.create_subscription(Odometry, "odom", self.on_odom, qos_odom)
        self.create_timer(0.05, self.check_input_stopped)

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
                "nonfinite_cmd_vel": lambda: str(self.nonfinite),
                "tf": "available" if self.tf_buffer is not None else "not used",
            }
        )
        for name in ("cmd_vel_in", "plan", "free_confidence", "odom"):
            self.diag.values[f"age.{name}_s"] = lambda n=name: self._age_text(n)
        self.diag.set_status(DiagnosticStatus.WARN, "waiting for inputs")
        self.get_logger().info(
            f"governing {self.cmd_vel_type} cmd_vel_in -> cmd_vel; lookahead "
            f"{self.settings.law.lookahead} m, "
            f"stop {self.settings.law.stop_distance} m, min_scale {self.settings.law.min_scale}, "
            "tf "
            f"{'on' if self.tf_buffer is not None else 'off (odometry only)'}"
        )

    # --- parameters ------------------------------------------------------------------------

    def _declare_parameters(self) -> None:
        d = law.SpeedLawParams()
        r = law.RateLimits()
        self.cmd_vel_type = declare(
            self,
            "cmd_vel_type",
            "twist",
            "message type of cmd_vel_in and cmd_vel (nav2 on Jazzy: twist unless "
            "enable_stamped_cmd_vel)",
            choices=CMD_VEL_TYPES,
            read_only=True,
        )
        self.base_frame = declare(
            self,
            "base_frame_id",
            "base_link",
            "robot frame: the grid's frame, and paths in it are used directly",
            read_only=True,
        )
        self.use_tf = declare(
            self,
            "use_tf",
            True,
            "relate other path frames with tf2 where tf2_ros is installed",
            read_only=True,
        )
        self.max_grid_cells = declare(
            self,
            "max_grid_cells",
            MAX_GRID_CELLS,
            "free-confidence grids with more cells (width x height) are refused as "
            "grid_too_large before any work (the grid memory keeps up to 31 of them)",
            min_value=64,
            max_value=1 << 26,
            read_only=True,
        )
        self.max_plan_poses = declare(
            self,
            "max_plan_poses",
            MAX_PLAN_POSES,
            "plans with more poses are refused (plan_too_long), counted from the "
            "message bytes before any pose is read",
            min_value=1,
            max_value=10**8,
            read_only=True,
        )
        values = {
            "lookahead_dist": declare(
                self,
                "lookahead_dist",
                d.lookahead,
                "path length ahead of the robot that is checked [m]",
                min_value=0.1,
                max_value=50.0,
            ),
            "robot_width": declare(
                self,
                "robot_width",
                d.robot_width,
                "width of the corridor swept along the path [m]",
                min_value=0.01,
                max_value=10.0,
            ),
            "min_scale": declare(
                self,
                "min_scale",
                d.min_scale,
                "scale when the corridor's confidence is lowest (obstacles still stop)",
                min_value=0.0,
                max_value=1.0,
            ),
            "full_speed_confidence": declare(
                self,
                "full_speed_confidence",
                d.full_speed_confidence,
                "P(free) from which the full commanded speed is allowed",
                min_value=0.01,
                max_value=1.0,
            ),
            "unknown_confidence": declare(
                self,
                "unknown_confidence",
                d.unknown_confidence,
                "P(free) assumed for unknown cells and cells outside the grid",
                min_value=0.0,
                max_value=1.0,
            ),
            "confidence_aggregation": declare(
                self,
                "confidence_aggregation",
                d.aggregation,
                "how corridor cells combine: the minimum or a low percentile",
                choices=law.AGGREGATIONS,
            ),
            "confidence_percentile": declare(
                self,
                "confidence_percentile",
                d.percentile,
                "percentile used when confidence_aggregation is percentile [%]",
                min_value=0.0,
                max_value=100.0,
            ),
            "stop_dist": declare(
                self,
                "stop_dist",
                d.stop_distance,
                "an occupied cell this close along the path stops the robot [m]",
                min_value=0.0,
                max_value=50.0,
            ),
            "slowdown_dist": declare(
                self,
                "slowdown_dist",
                d.slowdown_distance,
                "occupied cells closer than this slow the robot; doubtful cells "
                "beyond it count less up to lookahead_dist [m]",
                min_value=0.01,
                max_value=50.0,
            ),
            "occupied_confidence": declare(
                self,
                "occupied_confidence",
                float(d.occupied_confidence),
                "P(free) at or below which a cell is an obstacle (default: the "
                "paper's occupied class)",
                min_value=0.0,
                max_value=1.0,
            ),
            "sensed_memory_confidence": declare(
                self,
                "sensed_memory_confidence",
                float(d.sensed_memory_confidence),
                "a corridor cell only predicted free takes a remembered value of "
                "at least this (sensed free moments ago); 0 = off",
                min_value=0.0,
                max_value=1.0,
            ),
            "obstacle_min_cells": declare(
                self,
                "obstacle_min_cells",
                d.obstacle_min_cells,
                "occupied corridor cells needed before they count as an obstacle",
                min_value=1,
                max_value=100000,
            ),
            "max_scale_increase_rate": declare(
                self,
                "max_scale_increase_rate",
                r.increase_rate,
                "fastest rise of the scale [1/s]",
                min_value=1e-3,
                max_value=1e3,
            ),
            "max_scale_decrease_rate": declare(
                self,
                "max_scale_decrease_rate",
                r.decrease_rate,
                "fastest fall of the scale [1/s]; stops are immediate",
                min_value=1e-3,
                max_value=1e3,
            ),
            "scale_angular": declare(
                self,
                "scale_angular",
                True,
                "scale angular velocity too (false: keep the commanded turn rate, except when "
                "inputs are stale or the plan frame is unknown)",
            ),
            "fallback_scale": declare(
                self,
                "fallback_scale",
                0.0,
                "scale while an input is stale or a frame cannot be related",
                min_value=0.0,
                max_value=1.0,
            ),
            "no_plan_behavior": declare(
                self,
                "no_plan_behavior",
                "min_scale",
                "without a plan: drive at min_scale, stop, or pass commands unscaled",
                choices=NO_PLAN_BEHAVIOURS,
            ),
            "grid_timeout": declare(
                self,
                "grid_timeout",
                1.0,
                "free-confidence grid older than this is stale [s]",
                min_value=0.01,
                max_value=3600.0,
            ),
            "plan_timeout": declare(
                self,
                "plan_timeout",
                5.0,
                "plan older than this is stale [s]; 0 = a plan never goes stale",
                min_value=0.0,
                max_value=3600.0,
            ),
            "odom_timeout": declare(
                self,
                "odom_timeout",
                0.5,
                "odometry older than this is stale when it relates the plan [s]",
                min_value=0.01,
                max_value=3600.0,
            ),
            "memory_time": declare(
                self,
                "memory_time",
                law.MEMORY_TIME_S,
                "unknown corridor cells take the newest known value from the grids of the "
                "last memory_time seconds, moved by odometry (the floor just ahead of a "
                "forward camera is seen only while the robot approaches it) [s]; 0 = off",
                min_value=0.0,
                max_value=60.0,
            ),
            "cmd_vel_timeout": declare(
                self,
                "cmd_vel_timeout",
                0.5,
                "without cmd_vel_in for this long, one zero command is sent [s]",
                min_value=0.01,
                max_value=3600.0,
            ),
            "stamp_tolerance": declare(
                self,
                "stamp_tolerance",
                GovernorSettings.stamp_tolerance,
                "clock offset allowed between a grid's header stamp and this node's "
                "clock: a grid stamped more than grid_timeout + this ago, or more than "
                "this in the future, is stale [s]",
                min_value=0.0,
                max_value=3600.0,
            ),
        }
        try:
            self._apply(values)
        except ValueError as err:
            raise StartupError(str(err)) from err
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _apply(self, values: dict) -> None:
        """Build the policy's settings from ROS values; ValueError (naming ROS parameters) if
        refused."""
        try:
            new_law = law.SpeedLawParams(
                **{field: values[p] for p, field in _LAW_PARAMETERS.items()}
            )
            new_rates = law.RateLimits(
                **{field: values[p] for p, field in _RATE_PARAMETERS.items()}
            )
            settings = GovernorSettings(
                law=new_law,
                rates=new_rates,
                base_frame=self.base_frame,
                **{p: values[p] for p in _POLICY_PARAMETERS},
            )
        except ValueError as err:
            text = str(err)
            for ros_name, field in (
                ("stop_dist", "stop_distance"),
                ("slowdown_dist", "slowdown_distance"),
                ("lookahead_dist", "lookahead"),
            ):
                text = re.sub(rf"\b{field}\b", ros_name, text)
            raise ValueError(text) from err
        self.values = dict(values)
        self.settings = settings
        if hasattr(self, "governor"):
            self.governor.configure(settings)

    def _on_set_parameters(self, params) -> SetParametersResult:
        values = dict(self.values)
        for p in params:
            if p.name in values:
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
        if clock.ros_time_is_active:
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

    def on_grid(self, msg: OccupancyGrid) -> None:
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

    def _lookup(self, frame: str, stamp_ns: int):
        """tf2's pose of ``frame`` in base_link at ``stamp_ns`` (else the latest), or None."""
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
        twist = msg.twist if isinstance(msg, TwistStamped) else msg
        components = (
            twist.linear.x,
            twist.linear.y,
            twist.linear.z,
            twist.angular.x,
            twist.angular.y,
            twist.angular.z,
        )
        if not all(math.isfinite(c) for c in components):
            self.nonfinite += 1
            self.diag.drop(
                "nonfinite_cmd_vel", "cmd_vel_in has NaN or infinite components; sending zero"
            )
            self._publish(self._zero(msg), 0.0)
            return
        try:
            step = self.governor.step(
                self._now(),
                self._ros_now_ns(),
                self._lookup if self.tf_buffer is not None else None,
            )
        except Exception as err:  # noqa: BLE001 - a bug must stop the robot, not the node
            self.diag.drop("internal_error", f"the speed policy failed ({err!r}); sending zero")
            self._publish(self._zero(msg), 0.0)
            return
        self.target, self.reason, self.detail = step.target, step.reason, step.detail
        if step.detail:
            self.diag.warn_throttled(
                f"reason.{step.reason}",
                f"scale {step.scale:.2f} ({step.reason}): {step.detail}",
                error=step.reason == law.NO_TRANSFORM,
            )
        scale = step.scale
        out = self.msg_type()
        if isinstance(msg, TwistStamped):
            out.header = msg.header
        o = out.twist if isinstance(out, TwistStamped) else out
        o.linear.x, o.linear.y, o.linear.z = (
            scale * twist.linear.x,
            scale * twist.linear.y,
            scale * twist.linear.z,
        )
        # a blind robot (stale input, unknown frame) must not keep turning either
        k = scale if self.values["scale_angular"] or step.blind else 1.0
        o.angular.x, o.angular.y, o.angular.z = (
            k * twist.angular.x,
            k * twist.angular.y,
            k * twist.angular.z,
        )
        self._publish(out, scale)
        self.diag.latency.add(time.perf_counter() - started)
        self._update_status()

    def _zero(self, like=None):
        out = self.msg_type()
        if isinstance(out, TwistStamped):
            if like is not None:
                out.header = like.header
            else:
                out.header.stamp = self.get_clock().now().to_msg()
                out.header.frame_id = self.last_out_frame
        return out

    def _publish(self, out, scale: float) -> None:
        if isinstance(out, TwistStamped):
            self.last_out_frame = out.header.frame_id
        t = out.twist if isinstance(out, TwistStamped) else out
        self.stop_pending = any(
            c != 0.0
            for c in (t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z)
        )
        self.cmd_pub.publish(out)
        self.scale_pub.publish(Float32(data=float(scale)))
        self.diag.output_rate.tick()

    # --- managed (lifecycle) node: ros.lifecycle.ManagedNode calls these while inactive ---

    def on_inactive_message(self, topic: str, msg) -> None:
        """Not active: each command in is answered with a zero (the governor passes zero)."""
        if isinstance(msg, self.msg_type):
            self._publish(self._zero(msg), 0.0)

    def on_deactivated(self) -> None:
        """Deactivated: stop the robot now rather than at the next command."""
        self._publish(self._zero(), 0.0)
        self.diag.set_status(DiagnosticStatus.WARN, "inactive: passing zero")

    def check_input_stopped(self) -> None:
        """The input went quiet: stop the robot once, never repeat an old command."""
        if not self.governor.input_stopped(self._now()):
            return
        if self.stop_pending:
            self._publish(self._zero(), 0.0)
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
