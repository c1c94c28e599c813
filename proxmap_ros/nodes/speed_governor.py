"""speed_governor: scales the controller's velocity command by free-cell confidence on the plan.

Sits between a controller (or nav2's velocity smoother) and the robot base: ``cmd_vel_in`` in,
``cmd_vel`` out, the scale chosen by ``core.speed_law`` from the predictor's free-confidence grid
and the plan. Every command in produces one command out; the node never invents motion: when the
input stops it publishes one zero and goes quiet, and a stale input stops the robot.
"""

from __future__ import annotations

import collections
import math
import re
import time
from typing import Any, Iterable

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time import Time
from std_msgs.msg import Float32

from ..core import speed_law as law
from ..core.errors import InputRejected
from ..core.grid import GridGeometry
from ..core.transforms import se2_apply, se2_inverse_apply, yaw_from_quaternion
from .common import (NodeDiagnostics, StartupError, as_parameters, declare, declare_qos, grid_from_msg,
                     refuse_runtime_changes, run_node)

try:  # a full ROS 2 install relates any frames; the pip install relies on odometry alone
    import tf2_ros
except ImportError:  # pragma: no cover - depends on the installation
    tf2_ros = None

CMD_VEL_TYPES = {"twist": Twist, "twist_stamped": TwistStamped}
NO_PLAN_BEHAVIOURS = ("min_scale", "stop", "unscaled")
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
_RATE_PARAMETERS = {"max_scale_increase_rate": "increase_rate", "max_scale_decrease_rate": "decrease_rate"}


class OdometryHistory:
    """Recent odometry poses, so a path in the odometry frame is related at the grid's own stamp."""

    def __init__(self, maxlen: int = 200):
        self._stamps: collections.deque[int] = collections.deque(maxlen=maxlen)
        self._poses: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=maxlen)
        self.frame_id = ""

    def add(self, stamp_ns: int, frame_id: str, pose: tuple[float, float, float]) -> None:
        if self._stamps and stamp_ns < self._stamps[-1]:  # time went back (bag loop, sim reset)
            self._stamps.clear()
            self._poses.clear()
        self.frame_id = frame_id
        self._stamps.append(stamp_ns)
        self._poses.append(pose)

    def __len__(self) -> int:
        return len(self._stamps)

    def pose_at(self, stamp_ns: int) -> tuple[float, float, float]:
        """Pose interpolated at ``stamp_ns``; the nearest end outside the recorded span."""
        stamps = np.fromiter(self._stamps, dtype=np.int64)
        k = int(np.searchsorted(stamps, stamp_ns))
        if k <= 0:
            return self._poses[0]
        if k >= len(stamps):
            return self._poses[-1]
        (x0, y0, a0), (x1, y1, a1) = self._poses[k - 1], self._poses[k]
        t = (stamp_ns - stamps[k - 1]) / max(1, stamps[k] - stamps[k - 1])
        da = math.atan2(math.sin(a1 - a0), math.cos(a1 - a0))
        return (x0 + t * (x1 - x0), y0 + t * (y1 - y0), a0 + t * da)


class SpeedGovernor(Node):
    """cmd_vel_in x speed law -> cmd_vel. Constructible in-process for composition like every node
    of the package: ``SpeedGovernor(parameter_overrides={'min_scale': 0.3}, context=ctx)``."""

    def __init__(self, node_name: str = "speed_governor", *, namespace: str | None = None, context=None,
                 parameter_overrides: dict[str, Any] | Iterable[Parameter] | None = None, **parameters: Any):
        super().__init__(node_name, namespace=namespace, context=context,
                         parameter_overrides=as_parameters(parameter_overrides) + as_parameters(parameters))
        self.diag = NodeDiagnostics(self)
        self._declare_parameters()
        self.msg_type = CMD_VEL_TYPES[self.cmd_vel_type]

        self.limiter = law.ScaleLimiter(self.rates)
        self.odometry = OdometryHistory()
        self.memory = law.GridMemory(horizon_s=self.values["memory_time"])
        self.grid: tuple[np.ndarray, GridGeometry] | None = None
        self.grid_stamp_ns = 0
        self.plan_xy: np.ndarray | None = None
        self.plan_frame = ""
        self.received: dict[str, float] = {}  # input -> receive time on self._now()'s clock
        self.last_eval: float | None = None
        self.stop_pending = False  # a non-zero command went out; owe one zero when the input stops
        self.last_out_frame = ""
        self.decision: law.SpeedDecision | None = None
        self.reason = law.STALE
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
        refuse_runtime_changes(self, [f"qos.{endpoint}.{field}" for endpoint in QOS_ENDPOINTS
                                      for field in ("reliability", "depth", "durability")])
        self.cmd_pub = self.create_publisher(self.msg_type, "cmd_vel", qos_cmd_out)
        self.scale_pub = self.create_publisher(Float32, "proxmap/speed_scale", qos_scale)
        self.create_subscription(self.msg_type, "cmd_vel_in", self.on_cmd_vel, qos_cmd_in)
        self.create_subscription(Path, "plan", self.on_plan, qos_plan)
        self.create_subscription(OccupancyGrid, "proxmap/free_confidence", self.on_grid, qos_grid)
        self.create_subscription(Odometry, "odom", self.on_odom, qos_odom)
        self.create_timer(0.05, self.check_input_stopped)

        self.diag.values.update({
            "scale": lambda: f"{self.limiter.scale:.3f}",
            "target_scale": lambda: f"{self.target:.3f}",
            "reason": lambda: self.reason,
            "confidence": lambda: f"{self.decision.confidence:.3f}" if self.decision else "n/a",
            "obstacle_distance_m": lambda: f"{self.decision.obstacle_distance:.2f}" if self.decision else "n/a",
            "nonfinite_cmd_vel": lambda: str(self.nonfinite),
            "tf": "available" if self.tf_buffer is not None else "not used",
        })
        for name in ("cmd_vel_in", "plan", "free_confidence", "odom"):
            self.diag.values[f"age.{name}_s"] = (lambda n=name: self._age_text(n))
        self.diag.set_status(DiagnosticStatus.WARN, "waiting for inputs")
        self.get_logger().info(
            f"governing {self.cmd_vel_type} cmd_vel_in -> cmd_vel; lookahead {self.law.lookahead} m, "
            f"stop {self.law.stop_distance} m, min_scale {self.law.min_scale}, tf "
            f"{'on' if self.tf_buffer is not None else 'off (odometry only)'}")

    # --- parameters ------------------------------------------------------------------------

    def _declare_parameters(self) -> None:
        d = law.SpeedLawParams()
        r = law.RateLimits()
        self.cmd_vel_type = declare(self, "cmd_vel_type", "twist",
                                    "message type of cmd_vel_in and cmd_vel (nav2 on Jazzy: twist unless "
                                    "enable_stamped_cmd_vel)", choices=CMD_VEL_TYPES, read_only=True)
        self.base_frame = declare(self, "base_frame_id", "base_link",
                                  "robot frame: the grid's frame, and paths in it are used directly",
                                  read_only=True)
        self.use_tf = declare(self, "use_tf", True,
                              "relate other path frames with tf2 where tf2_ros is installed", read_only=True)
        values = {
            "lookahead_dist": declare(self, "lookahead_dist", d.lookahead,
                                      "path length ahead of the robot that is checked [m]",
                                      min_value=0.1, max_value=50.0),
            "robot_width": declare(self, "robot_width", d.robot_width,
                                   "width of the corridor swept along the path [m]", min_value=0.01, max_value=10.0),
            "min_scale": declare(self, "min_scale", d.min_scale,
                                 "scale when the corridor's confidence is lowest (obstacles still stop)",
                                 min_value=0.0, max_value=1.0),
            "full_speed_confidence": declare(self, "full_speed_confidence", d.full_speed_confidence,
                                             "P(free) from which the full commanded speed is allowed",
                                             min_value=0.01, max_value=1.0),
            "unknown_confidence": declare(self, "unknown_confidence", d.unknown_confidence,
                                          "P(free) assumed for unknown cells and cells outside the grid",
                                          min_value=0.0, max_value=1.0),
            "confidence_aggregation": declare(self, "confidence_aggregation", d.aggregation,
                                              "how corridor cells combine: the minimum or a low percentile",
                                              choices=law.AGGREGATIONS),
            "confidence_percentile": declare(self, "confidence_percentile", d.percentile,
                                             "percentile used when confidence_aggregation is percentile [%]",
                                             min_value=0.0, max_value=100.0),
            "stop_dist": declare(self, "stop_dist", d.stop_distance,
                                 "an occupied cell this close along the path stops the robot [m]",
                                 min_value=0.0, max_value=50.0),
            "slowdown_dist": declare(self, "slowdown_dist", d.slowdown_distance,
                                     "occupied cells closer than this slow the robot; doubtful cells "
                                     "beyond it count less up to lookahead_dist [m]",
                                     min_value=0.01, max_value=50.0),
            "occupied_confidence": declare(self, "occupied_confidence", float(d.occupied_confidence),
                                           "P(free) at or below which a cell is an obstacle (default: the "
                                           "paper's occupied class)", min_value=0.0, max_value=1.0),
            "sensed_memory_confidence": declare(self, "sensed_memory_confidence", float(d.sensed_memory_confidence),
                                                "a corridor cell only predicted free takes a remembered value of "
                                                "at least this (sensed free moments ago); 0 = off",
                                                min_value=0.0, max_value=1.0),
            "obstacle_min_cells": declare(self, "obstacle_min_cells", d.obstacle_min_cells,
                                          "occupied corridor cells needed before they count as an obstacle",
                                          min_value=1, max_value=100000),
            "max_scale_increase_rate": declare(self, "max_scale_increase_rate", r.increase_rate,
                                               "fastest rise of the scale [1/s]", min_value=1e-3, max_value=1e3),
            "max_scale_decrease_rate": declare(self, "max_scale_decrease_rate", r.decrease_rate,
                                               "fastest fall of the scale [1/s]; stops are immediate",
                                               min_value=1e-3, max_value=1e3),
            "scale_angular": declare(self, "scale_angular", True,
                                     "scale angular velocity too (false: keep the commanded turn rate, except when "
                                     "inputs are stale or the plan frame is unknown)"),
            "fallback_scale": declare(self, "fallback_scale", 0.0,
                                      "scale while an input is stale or a frame cannot be related",
                                      min_value=0.0, max_value=1.0),
            "no_plan_behavior": declare(self, "no_plan_behavior", "min_scale",
                                        "without a plan: drive at min_scale, stop, or pass commands unscaled",
                                        choices=NO_PLAN_BEHAVIOURS),
            "grid_timeout": declare(self, "grid_timeout", 1.0,
                                    "free-confidence grid older than this is stale [s]",
                                    min_value=0.01, max_value=3600.0),
            "plan_timeout": declare(self, "plan_timeout", 5.0,
                                    "plan older than this is stale [s]; 0 = a plan never goes stale",
                                    min_value=0.0, max_value=3600.0),
            "odom_timeout": declare(self, "odom_timeout", 0.5,
                                    "odometry older than this is stale when it relates the plan [s]",
                                    min_value=0.01, max_value=3600.0),
            "memory_time": declare(self, "memory_time", law.MEMORY_TIME_S,
                                   "unknown corridor cells take the newest known value from the grids of the "
                                   "last memory_time seconds, moved by odometry (the floor just ahead of a "
                                   "forward camera is seen only while the robot approaches it) [s]; 0 = off",
                                   min_value=0.0, max_value=60.0),
            "cmd_vel_timeout": declare(self, "cmd_vel_timeout", 0.5,
                                       "without cmd_vel_in for this long, one zero command is sent [s]",
                                       min_value=0.01, max_value=3600.0),
        }
        try:
            self._apply(values)
        except ValueError as err:
            raise StartupError(str(err)) from err
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _apply(self, values: dict) -> None:
        """Build the law's parameters from ROS values; ValueError (naming ROS parameters) if refused."""
        try:
            new_law = law.SpeedLawParams(**{field: values[p] for p, field in _LAW_PARAMETERS.items()})
            new_rates = law.RateLimits(**{field: values[p] for p, field in _RATE_PARAMETERS.items()})
        except ValueError as err:
            text = str(err)
            for ros_name, field in (("stop_dist", "stop_distance"), ("slowdown_dist", "slowdown_distance"),
                                    ("lookahead_dist", "lookahead")):
                text = re.sub(rf"\b{field}\b", ros_name, text)
            raise ValueError(text) from err
        self.values = dict(values)
        self.law, self.rates = new_law, new_rates
        if hasattr(self, "limiter"):
            self.limiter.limits = new_rates
        if hasattr(self, "memory"):
            self.memory.horizon_ns = int(values["memory_time"] * 1e9)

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

    def _touch(self, name: str) -> None:
        self.received[name] = self._now()
        self.diag.input_rate.tick()

    def _age(self, name: str) -> float:
        """Seconds since ``name`` last arrived; never arrived, or a clock that jumped back (a
        replay started over), is infinitely old: stale until the input arrives again."""
        t = self.received.get(name)
        if t is None:
            return math.inf
        age = self._now() - t
        return math.inf if age < 0.0 else age

    def _age_text(self, name: str) -> str:
        age = self._age(name)
        return "never" if math.isinf(age) else f"{age:.2f}"

    def on_grid(self, msg: OccupancyGrid) -> None:
        if msg.header.frame_id != self.base_frame:
            self.diag.drop("grid_frame", f"free-confidence grid is in '{msg.header.frame_id}', expected "
                           f"'{self.base_frame}' (base_frame_id)")
            return
        try:
            self.grid = grid_from_msg(msg)
        except InputRejected as err:
            self.diag.reject(err)
            return
        self.grid_stamp_ns = Time.from_msg(msg.header.stamp).nanoseconds
        if self.values["memory_time"] > 0.0 and len(self.odometry):
            self.memory.add(self.grid_stamp_ns, self.odometry.pose_at(self.grid_stamp_ns), *self.grid)
        self._touch("free_confidence")

    def on_plan(self, msg: Path) -> None:
        xy = np.array([(p.pose.position.x, p.pose.position.y) for p in msg.poses], dtype=np.float64).reshape(-1, 2)
        if not np.isfinite(xy).all():
            self.diag.drop("plan_nonfinite", "plan has NaN or infinite positions")
            return
        self.plan_xy, self.plan_frame = xy, msg.header.frame_id
        self._touch("plan")

    def on_odom(self, msg: Odometry) -> None:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        pose = (p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w))
        if not all(math.isfinite(v) for v in pose):
            self.diag.drop("odom_nonfinite", "odometry pose has NaN or infinite values")
            return
        if msg.child_frame_id and msg.child_frame_id != self.base_frame:
            self.diag.warn_throttled("odom_child_frame", f"odometry child_frame_id is '{msg.child_frame_id}', "
                                     f"not '{self.base_frame}'; using its pose as the robot's")
        self.odometry.add(Time.from_msg(msg.header.stamp).nanoseconds, msg.header.frame_id, pose)
        self._touch("odom")

    # --- the decision ----------------------------------------------------------------------

    def _path_in_base(self) -> tuple[np.ndarray | None, str]:
        """The plan in base_link at the grid's stamp, or (None, reason) when it cannot be had."""
        frame = self.plan_frame
        if frame == self.base_frame:
            return self.plan_xy, law.OK
        if len(self.odometry) and frame == self.odometry.frame_id:
            if self._age("odom") > self.values["odom_timeout"]:
                return None, law.STALE
            pose = self.odometry.pose_at(self.grid_stamp_ns)
            return se2_inverse_apply(pose, self.plan_xy), law.OK
        if self.tf_buffer is not None and frame:
            for stamp in (Time(nanoseconds=self.grid_stamp_ns), Time()):
                try:
                    t = self.tf_buffer.lookup_transform(self.base_frame, frame, stamp)
                except tf2_ros.TransformException:
                    continue
                tr, q = t.transform.translation, t.transform.rotation
                return se2_apply((tr.x, tr.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)), self.plan_xy), law.OK
        odom = (f"nor the odometry frame '{self.odometry.frame_id}'" if len(self.odometry)
                else "and no odometry has arrived to relate it")
        via_tf = "tf has no transform" if self.tf_buffer is not None else "tf2_ros is not installed"
        self.diag.warn_throttled(
            "no_transform", f"cannot relate plan frame '{frame}' to '{self.base_frame}': it is not "
            f"'{self.base_frame}' {odom}, and {via_tf}; using fallback_scale {self.values['fallback_scale']}",
            error=True)
        return None, law.NO_TRANSFORM

    def decide(self) -> tuple[float, str, bool]:
        """(target scale, reason, immediate) from the current inputs."""
        v = self.values
        self.decision = None
        if self.grid is None or self._age("free_confidence") > v["grid_timeout"]:
            return v["fallback_scale"], law.STALE, True
        if self.plan_xy is None or len(self.plan_xy) == 0:
            behaviour = v["no_plan_behavior"]
            if behaviour == "stop":
                return 0.0, law.NO_PATH, True
            return (1.0 if behaviour == "unscaled" else self.law.min_scale), law.NO_PATH, False
        if v["plan_timeout"] > 0 and self._age("plan") > v["plan_timeout"]:
            return v["fallback_scale"], law.STALE, True
        path, why = self._path_in_base()
        if path is None:
            return v["fallback_scale"], why, True
        wire, geometry = self.grid
        recall = None
        if len(self.memory) and self._age("odom") <= v["odom_timeout"]:
            pose, stamp = self.odometry.pose_at(self.grid_stamp_ns), self.grid_stamp_ns
            recall = lambda x, y, **kw: self.memory.recall(x, y, pose, stamp, **kw)  # noqa: E731
        self.decision = law.evaluate(wire, geometry, path, self.law, recall=recall)
        d = self.decision
        return d.target, d.reason, d.reason == law.OBSTACLE and d.target == 0.0

    def on_cmd_vel(self, msg) -> None:
        started = time.perf_counter()
        self._touch("cmd_vel_in")
        twist = msg.twist if isinstance(msg, TwistStamped) else msg
        components = (twist.linear.x, twist.linear.y, twist.linear.z,
                      twist.angular.x, twist.angular.y, twist.angular.z)
        if not all(math.isfinite(c) for c in components):
            self.nonfinite += 1
            self.diag.drop("nonfinite_cmd_vel", "cmd_vel_in has NaN or infinite components; sending zero")
            self._publish(self._zero(msg), 0.0)
            return
        now = self._now()
        dt = 0.0 if self.last_eval is None else min(max(now - self.last_eval, 0.0), self.values["cmd_vel_timeout"])
        self.last_eval = now
        self.target, self.reason, immediate = self.decide()
        scale = self.limiter.step(self.target, dt, immediate)
        out = self.msg_type()
        if isinstance(msg, TwistStamped):
            out.header = msg.header
        o = out.twist if isinstance(out, TwistStamped) else out
        o.linear.x, o.linear.y, o.linear.z = (scale * twist.linear.x, scale * twist.linear.y, scale * twist.linear.z)
        # a blind robot (stale input, unknown frame) must not keep turning either
        blind = self.reason in (law.STALE, law.NO_TRANSFORM)
        k = scale if self.values["scale_angular"] or blind else 1.0
        o.angular.x, o.angular.y, o.angular.z = (k * twist.angular.x, k * twist.angular.y, k * twist.angular.z)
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
        self.stop_pending = any(c != 0.0 for c in (t.linear.x, t.linear.y, t.linear.z,
                                                   t.angular.x, t.angular.y, t.angular.z))
        self.cmd_pub.publish(out)
        self.scale_pub.publish(Float32(data=float(scale)))
        self.diag.output_rate.tick()

    def check_input_stopped(self) -> None:
        """The input went quiet: stop the robot once, never repeat an old command."""
        if self.last_eval is None or self._age("cmd_vel_in") <= self.values["cmd_vel_timeout"]:
            return
        if self.stop_pending:
            self._publish(self._zero(), 0.0)
        self.limiter.reset(0.0)
        self.last_eval = None
        self.diag.set_status(DiagnosticStatus.OK, "idle: no cmd_vel_in")

    def _update_status(self) -> None:
        levels = {law.OK: DiagnosticStatus.OK, law.CONFIDENCE: DiagnosticStatus.OK,
                  law.OBSTACLE: DiagnosticStatus.WARN, law.NO_PATH: DiagnosticStatus.WARN,
                  law.STALE: DiagnosticStatus.WARN, law.NO_TRANSFORM: DiagnosticStatus.ERROR}
        self.diag.set_status(levels.get(self.reason, DiagnosticStatus.WARN),
                             f"scale {self.limiter.scale:.2f} ({self.reason})")


def main(args=None) -> int:
    return run_node(SpeedGovernor, args=args)


if __name__ == "__main__":
    raise SystemExit(main())
