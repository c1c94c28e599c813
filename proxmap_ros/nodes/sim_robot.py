"""sim_robot: a simulated robot in a simulator world, for closed-loop runs of the three nodes.

It publishes what a TurtleBot-like robot would: ``depth/image_raw`` + ``depth/camera_info`` (or
``scan``), ``odom`` (odom -> base_link; odom is the world frame, odometry is perfect), ``/clock``
(simulated time), ``plan`` (nav_msgs/Path in odom, from its own planner) and ``cmd_vel_nav`` (its
controller's command, meant for the speed governor's ``cmd_vel_in``). It integrates the ``cmd_vel``
it receives (Twist or TwistStamped, unicycle, acceleration limits) and reports progress and any
collision with the true world on ``proxmap/sim_status`` (std_msgs/String, JSON).

Its planner is the offline runner's (``nav.closed_loop.Navigator``): a memory map fed by
``proxmap/observed`` and ``proxmap/predicted`` as the chain publishes them, Dijkstra on the 0.2 m
cost map, the paper's turn-then-drive rule. Time is simulated: with ``lock_step`` (default) the
robot waits, for each sensor frame, until ``proxmap/free_confidence`` for that frame has arrived,
and for each command until the governor has answered, so a slow CPU changes the wall time of a
run but not its outcome (only the order of callbacks can).
"""

from __future__ import annotations

import json
import math
import time
from typing import Any, Iterable

import numpy as np
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, LaserScan
from std_msgs.msg import String

from ..core.stamps import set_stamp, stamp_ns
from ..nav.closed_loop import BaseLimits, Navigator, UnicycleBase, collision
from ..nav.params import NavParams
from ..nav.rooms import room_nav, room_nav_of
from ..ros.cmd_vel import CMD_VEL_TYPES
from ..ros.errors import StartupError
from ..ros.grid_msgs import grid_from_msg
from ..ros.parameters import as_parameters, declare
from ..ros.qos import STATIC_TF_QOS
from ..ros.run import run_node
from ..sim.lockstep import LockStep, LockStepSettings
from ..sim.simbags import (
    BASE_FRAME,
    camera_info_msg,
    depth_to_mm,
    image_msg,
    mount_msg,
    odometry_msg,
    path_msg,
    scan_msg,
    set_header,
    transform_msg,
)
from ..sim.world_file import read_world_file


class SimRobotNode(Node):
    """World + sensor + planner + controller + base. Built in-process like the package's nodes:
    ``SimRobotNode(parameter_overrides={'domain': 'living', 'room': 21, ...}, context=ctx)``."""

    def __init__(
        self,
        node_name: str = "sim_robot",
        *,
        namespace: str | None = None,
        context=None,
        parameter_overrides: dict[str, Any] | Iterable[Parameter] | None = None,
        nav_params: NavParams | None = None,
        **parameters: Any,
    ):
        super().__init__(
            node_name,
            namespace=namespace,
            context=context,
            parameter_overrides=as_parameters(parameter_overrides) + as_parameters(parameters),
        )
        p = self._declare()
        self.params = nav_params or NavParams()
        try:
            if p["world_file"]:
                room = room_nav_of(read_world_file(p["world_file"]), self.params)
            else:
                room = room_nav(p["domain"], p["room"], self.params)
        except (OSError, ValueError, KeyError) as err:
            raise StartupError(f"sim_robot: cannot build the world: {err}") from err
        self.room = room
        start = (p["start_x"], p["start_y"], p["start_yaw"])
        goal = (p["goal_x"], p["goal_y"])
        if not room.truth_free.is_free(np.array([start[0]]), np.array([start[1]]))[0]:
            raise StartupError(
                f"sim_robot: start ({start[0]}, {start[1]}) is not a free position in the world"
            )
        self.base = UnicycleBase(
            start,
            BaseLimits(
                p["max_speed"],
                p["max_angular_speed"],
                p["max_linear_accel"],
                p["max_angular_accel"],
            ),
        )
        nav = NavParams(
            **{
                **{f: getattr(self.params, f) for f in self.params.__dataclass_fields__},
                "max_speed": p["max_speed"],
                "rotation_speed": p["max_angular_speed"],
            }
        )
        self.navigator = Navigator(room, goal, nav)
        self.p = p
        self.input = p["input"]
        # the offline runner's sensors (nav.methods.sense reads room.collect), so that --ros maps
        # what it maps: the paper's 90 degree laser, the 160x160 90 degree camera
        self.camera = room.collect.camera()
        self.laser = room.collect.laser()
        self.noise = room.collect.sensor_noise(room.world)
        self.msg_type = CMD_VEL_TYPES[p["cmd_vel_type"]]

        self.loop = LockStep(
            LockStepSettings.of_rates(
                p["control_rate"],
                p["sensor_rate"],
                p["replan_period"],
                p["time_limit"],
                p["lock_step"],
                p["wait_timeout"],
            )
        )
        self.frames = self.loop.frames
        self.status: dict[str, Any] = {
            "state": "running",
            "success": False,
            "collision": False,
            "time": 0.0,
            "distance": 0.0,
            "collision_at": None,
            "min_gap": math.inf,
            "governor_answers": 0,
            "timeouts": 0,
            "scale_sum": 0.0,
        }

        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.odom_pub = self.create_publisher(Odometry, "odom", 10)
        self.plan_pub = self.create_publisher(Path, "plan", 1)
        self.cmd_pub = self.create_publisher(self.msg_type, p["command_topic"], 5)
        self.status_pub = self.create_publisher(String, "proxmap/sim_status", 1)
        if self.input == "scan":
            self.scan_pub = self.create_publisher(LaserScan, "scan", 5)
        else:
            self.image_pub = self.create_publisher(Image, "depth/image_raw", 5)
            self.info_pub = self.create_publisher(CameraInfo, "depth/camera_info", 5)
        self._frames_publishers()
        self.create_subscription(self.msg_type, "cmd_vel", self.on_cmd_vel, 5)
        self.create_subscription(OccupancyGrid, "proxmap/observed", self.on_observed, 5)
        self.create_subscription(OccupancyGrid, "proxmap/predicted", self.on_predicted, 5)
        self.create_subscription(OccupancyGrid, "proxmap/free_confidence", self.on_confidence, 5)
        self.create_timer(0.002, self.tick)
        self.create_timer(1.0, self.publish_status)
        self._publish_clock_and_odom()
        self.get_logger().info(
            f"sim robot in {room.world.domain} {room.world.room_id}: start {start}, goal {goal}, "
            f"input {self.input}, {'lock-step' if p['lock_step'] else 'free-running'}"
        )

    def _declare(self) -> dict[str, Any]:
        d = BaseLimits()
        spec = {
            "domain": ("living", "world domain (living, apartment, cluttered)"),
            "room": (21, "room id in the domain"),
            "world_file": (
                "",
                "a world JSON (proxmap bags make's sim_living_world.json) instead of domain/room",
            ),
            "start_x": (0.0, "start x in the world [m]"),
            "start_y": (0.0, "start y [m]"),
            "start_yaw": (0.0, "start heading [rad]"),
            "goal_x": (0.0, "goal x [m]"),
            "goal_y": (0.0, "goal y [m]"),
            "input": ("depth", "sensor to publish: depth or scan"),
            "cmd_vel_type": ("twist", "type of cmd_vel_nav and cmd_vel: twist or twist_stamped"),
            "command_topic": (
                "cmd_vel_nav",
                "where the controller's command goes (the governor's cmd_vel_in)",
            ),
            "sensor_rate": (10.0, "sensor frames per simulated second [Hz]"),
            "control_rate": (20.0, "control steps per simulated second [Hz]"),
            "replan_period": (0.5, "simulated seconds between plans [s]"),
            "max_speed": (d.max_speed, "linear speed of the controller's command [m/s]"),
            "max_angular_speed": (d.max_angular_speed, "turn rate [rad/s]"),
            "max_linear_accel": (d.max_linear_accel, "base acceleration limit [m/s^2]"),
            "max_angular_accel": (
                d.max_angular_accel,
                "base angular acceleration limit [rad/s^2]",
            ),
            "time_limit": (120.0, "simulated seconds before the run counts as failed [s]"),
            "lock_step": (
                True,
                "wait for the chain's grid of each frame and the governor's answer to each "
                "command",
            ),
            "wait_timeout": (
                5.0,
                "wall seconds to wait in lock-step before going on regardless [s]",
            ),
        }
        out = {}
        for name, (default, text) in spec.items():
            choices = {"input": ("depth", "scan"), "cmd_vel_type": tuple(CMD_VEL_TYPES)}.get(name)
            out[name] = declare(self, name, default, text, choices=choices, read_only=True)
        for name in (
            "sensor_rate",
            "control_rate",
            "max_speed",
            "max_angular_speed",
            "max_linear_accel",
            "max_angular_accel",
            "replan_period",
            "time_limit",
        ):
            if not out[name] > 0.0:
                raise StartupError(f"sim_robot: {name} must be positive, got {out[name]}")
        return out

    # --- inputs ---------------------------------------------------------------------------

    def on_cmd_vel(self, msg) -> None:
        twist = msg.twist if isinstance(msg, TwistStamped) else msg
        self.loop.command_received(twist.linear.x, twist.angular.z)

    def on_observed(self, msg: OccupancyGrid) -> None:
        self.frames.observed[stamp_ns(msg.header.stamp)] = grid_from_msg(msg)[0]

    def on_predicted(self, msg: OccupancyGrid) -> None:
        self.frames.predicted[stamp_ns(msg.header.stamp)] = grid_from_msg(msg)[0]

    def on_confidence(self, msg: OccupancyGrid) -> None:
        self.frames.confidence.add(stamp_ns(msg.header.stamp))

    # --- outputs --------------------------------------------------------------------------

    def _frames_publishers(self) -> None:
        """/tf (odom -> base_link) and /tf_static (the sensor's mount), as a robot's drivers and
        robot_state_publisher send them, where tf2_msgs is installed."""
        self.tf_pub = None
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            return
        self.tf_type = TFMessage
        self.tf_pub = self.create_publisher(TFMessage, "/tf", 100)
        self.tf_static_pub = self.create_publisher(TFMessage, "/tf_static", STATIC_TF_QOS)
        mount = mount_msg(
            self.room.collect.camera_z,
            self.laser.height,
            "scan" if self.input == "scan" else "depth",
        )
        self.tf_static_pub.publish(TFMessage(transforms=[mount]))

    def _publish_clock_and_odom(self) -> None:
        t_ns = self.loop.t_ns
        clock = Clock()
        set_stamp(clock.clock, t_ns)
        self.clock_pub.publish(clock)
        x, y, yaw = self.base.pose
        self.odom_pub.publish(odometry_msg(t_ns, self.base.pose, (self.base.v, self.base.w)))
        if self.tf_pub is not None:
            half = 0.5 * yaw
            odom = transform_msg(
                t_ns, "odom", "base_link", (x, y, 0.0), (0.0, 0.0, math.sin(half), math.cos(half))
            )
            self.tf_pub.publish(self.tf_type(transforms=[odom]))

    def _publish_sensor(self, t_ns: int) -> None:
        pose = self.base.pose
        rng = np.random.default_rng([self.p["room"], t_ns // 1_000_000])
        if self.input == "scan":
            ranges = self.room.renderer.laser_scan(
                pose, (0.0, 0.0, 0.0), self.laser, self.noise, rng
            )
            self.scan_pub.publish(scan_msg(t_ns, ranges, self.laser, self.p["sensor_rate"]))
        else:
            depth = self.room.renderer.depth_image(
                pose,
                (0.0, 0.0, self.room.collect.camera_z, 0.0, 0.0, 0.0),
                self.camera,
                self.noise,
                rng,
            )
            self.info_pub.publish(camera_info_msg(t_ns, self.camera))
            self.image_pub.publish(image_msg(t_ns, depth_to_mm(depth)))

    def _publish_plan(self, path_world: np.ndarray | None, t_ns: int) -> None:
        points = np.zeros((0, 2)) if path_world is None else np.asarray(path_world)
        self.plan_pub.publish(path_msg(t_ns, points[:, 0], points[:, 1], np.zeros(len(points))))

    def _command(self, v: float, w: float, t_ns: int) -> Any:
        out = self.msg_type()
        if isinstance(out, TwistStamped):
            set_header(out.header, t_ns, BASE_FRAME)
            t = out.twist
        else:
            t = out
        t.linear.x, t.angular.z = float(v), float(w)
        return out

    @property
    def done(self) -> bool:
        """The run is over (success, timeout or collision)."""
        return self.loop.done

    def publish_status(self) -> None:
        self.status["time"] = self.loop.t_ns / 1e9
        self.status["distance"] = self.base.distance
        self.status_pub.publish(String(data=json.dumps(self.status, default=float)))

    # --- the loop -------------------------------------------------------------------------

    def _finish(self, state: str) -> None:
        self.status["state"] = state
        self.status["success"] = state == "success"
        self.loop.finish()
        self.cmd_pub.publish(self._command(0.0, 0.0, self.loop.t_ns))
        self.publish_status()

    def tick(self) -> None:
        """Do what the lock-step loop says is due (``sim.lockstep``)."""
        pose = self.base.pose
        step = self.loop.tick(time.monotonic(), pose, self.navigator.reached(pose))
        self.status["timeouts"] = self.loop.timeouts
        if step.finish is not None:
            self._finish(step.finish)
            return
        if step.sense:
            self._publish_sensor(step.stamp_ns)
        if step.replan:
            for frame_pose, observed, predicted in self.frames.complete(step.stamp_ns):
                self.navigator.add_grids(frame_pose, observed, predicted)
            self._publish_plan(self.navigator.replan(pose), step.stamp_ns)
        if step.command:
            v, w = self.navigator.command(pose)
            self.cmd_pub.publish(self._command(v, w, step.stamp_ns))
        if step.advance is not None:
            self._advance(*step.advance)

    def _advance(self, v: float, w: float) -> None:
        points = self.base.step(v, w, self.loop.settings.control_period_ns / 1e9)
        self.status["governor_answers"] += 1
        self.status["scale_sum"] += min(1.0, abs(v) / self.p["max_speed"]) if v else 0.0
        hit, gap = collision(self.room, points, self.params.robot_radius)
        self.status["min_gap"] = min(self.status["min_gap"], gap)
        self._publish_clock_and_odom()
        if hit is not None:
            self.status["collision"] = True
            self.status["collision_at"] = hit
            self._finish("collision")


def main(args=None) -> int:
    return run_node(lambda: SimRobotNode(), args)


if __name__ == "__main__":
    raise SystemExit(main())
