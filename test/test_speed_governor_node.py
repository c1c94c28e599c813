"""speed_governor as a running process, fed real messages by the test node.

The test publishes cmd_vel_in, the plan, free-confidence grids and odometry itself, at rates like a
robot's, and checks the output stream against ``core.speed_law`` computed here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import spin_until, wait_for_publishers, wait_for_subscribers
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.duration import Duration
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.time import Time
from std_msgs.msg import Float32, Header

from proxmap_ros.core import speed_law as law
from proxmap_ros.core.grid import PROXIMAL_GRID as G
from proxmap_ros.core.transforms import quaternion_from_yaw, se2_apply
from proxmap_ros.ros.grid_msgs import grid_msg

FAST = {
    "max_scale_increase_rate": 1000.0,
    "max_scale_decrease_rate": 1000.0,
    "grid_timeout": 0.6,
    "odom_timeout": 0.6,
    "cmd_vel_timeout": 0.4,
}
CMD = (0.5, 0.4)  # linear.x, angular.z fed in


class Rig:
    """The test's side of the node: publishers of its inputs, a record of its outputs."""

    def __init__(self, node, stamped: bool = False):
        self.node = node
        self.stamped = stamped
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.cmd_type = TwistStamped if stamped else Twist
        self.cmd_pub = node.create_publisher(self.cmd_type, "cmd_vel_in", reliable)
        self.plan_pub = node.create_publisher(Path, "plan", reliable)
        self.grid_pub = node.create_publisher(OccupancyGrid, "proxmap/free_confidence", reliable)
        self.odom_pub = node.create_publisher(Odometry, "odom", reliable)
        self.out: list = []
        self.scales: list[float] = []
        self.diagnostics: list[dict[str, str]] = []
        node.create_subscription(self.cmd_type, "cmd_vel", self.out.append, reliable)
        node.create_subscription(
            Float32, "proxmap/speed_scale", lambda m: self.scales.append(m.data), reliable
        )
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.wire: np.ndarray | None = None
        self.plan: tuple[str, np.ndarray] | None = None
        self.odom_pose: tuple[float, float, float] | None = None
        self.cmd: tuple[float, float] | None = CMD
        self.frame = "base_link"
        # odometry's, if not from the yaw
        self.quaternion: tuple[float, float, float, float] | None = None
        # grids stamped this far from now (a stalled or skewed predictor)
        self.grid_stamp_offset_s = 0.0

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for s in msg.status:
            if s.name == "speed_governor":
                self.diagnostics.append({kv.key: kv.value for kv in s.values})

    def wait_ready(self) -> None:
        assert wait_for_subscribers(self.node, self.cmd_pub, timeout=30.0), (
            "speed_governor did not subscribe"
        )
        for pub in (self.plan_pub, self.grid_pub, self.odom_pub):
            assert wait_for_subscribers(self.node, pub, timeout=10.0)
        assert wait_for_publishers(self.node, "cmd_vel", timeout=10.0)

    def header(self, frame: str) -> Header:
        return Header(stamp=self.node.get_clock().now().to_msg(), frame_id=frame)

    def feed(self) -> None:
        """One round of inputs (the test calls it at about 20 Hz while spinning)."""
        if self.odom_pose is not None:
            odom = Odometry(header=self.header("odom"), child_frame_id="base_link")
            x, y, yaw = self.odom_pose
            odom.pose.pose.position.x, odom.pose.pose.position.y = x, y
            q = self.quaternion or quaternion_from_yaw(yaw)
            o = odom.pose.pose.orientation
            o.x, o.y, o.z, o.w = q
            self.odom_pub.publish(odom)
        if self.wire is not None:
            header = self.header("base_link")
            if self.grid_stamp_offset_s:
                header.stamp = (
                    Time.from_msg(header.stamp)
                    + Duration(nanoseconds=int(self.grid_stamp_offset_s * 1e9))
                ).to_msg()
            self.grid_pub.publish(grid_msg(self.wire, G, header))
        if self.plan is not None:
            frame, xy = self.plan
            path = Path(header=self.header(frame))
            for x, y in xy:
                p = PoseStamped(header=path.header)
                p.pose.position.x, p.pose.position.y = float(x), float(y)
                p.pose.orientation.w = 1.0
                path.poses.append(p)
            self.plan_pub.publish(path)
        if self.cmd is not None:
            self.publish_cmd(*self.cmd)

    def publish_cmd(self, vx: float, wz: float) -> None:
        msg = self.cmd_type()
        t = msg
        if self.stamped:
            msg.header = self.header(self.frame)
            t = msg.twist
        t.linear.x, t.angular.z = vx, wz
        self.cmd_pub.publish(msg)

    def run_until(self, predicate, timeout: float = 10.0) -> bool:
        """Feed at 20 Hz and spin until ``predicate()``; a deadline, never a blind sleep."""
        state = {"n": 0}

        def step():
            state["n"] += 1
            self.feed()
            return predicate()

        return spin_until(self.node, step, timeout=timeout, step=0.05)

    def last(self) -> tuple[float, float]:
        m = self.out[-1]
        t = m.twist if self.stamped else m
        return t.linear.x, t.angular.z


def straight(length: float = 4.0) -> np.ndarray:
    return np.stack([np.linspace(0.0, length, 81), np.zeros(81)], axis=1)


def uniform(value: int) -> np.ndarray:
    return np.full(G.shape, value, dtype=np.int8)


def settled_at(rig: Rig, vx: float, wz: float, tol: float = 1e-4):
    return lambda: (
        len(rig.out) > 3 and abs(rig.last()[0] - vx) < tol and abs(rig.last()[1] - wz) < tol
    )


def test_twist_scaled_as_the_law_says(start_node, ros_node):
    start_node("speed_governor", params=FAST)
    rig = Rig(ros_node)
    rig.wait_ready()
    rig.wire, rig.plan = uniform(70), ("base_link", straight())
    expected = law.evaluate(rig.wire, G, straight(), law.SpeedLawParams()).target
    assert 0.2 < expected < 1.0  # proportional range, not a clamp
    assert rig.run_until(settled_at(rig, CMD[0] * expected, CMD[1] * expected)), rig.out[-3:]
    assert rig.run_until(lambda: abs(rig.scales[-1] - expected) < 1e-6)
    # an obstacle appears inside the stop distance: stop at once
    wire = uniform(100)
    i, j, _ = G.world_to_cell(0.2, 0.0)
    wire[i, j] = 0
    rig.wire = wire
    assert rig.run_until(settled_at(rig, 0.0, 0.0))
    assert rig.run_until(lambda: rig.diagnostics and rig.diagnostics[-1]["reason"] == law.OBSTACLE)


def test_twist_stamped_keeps_header_and_optionally_the_turn_rate(start_node, ros_node):
    start_node(
        "speed_governor", params={**FAST, "cmd_vel_type": "twist_stamped", "scale_angular": False}
    )
    rig = Rig(ros_node, stamped=True)
    rig.frame = "base_footprint"
    rig.wait_ready()
    rig.wire, rig.plan = uniform(50), ("base_link", straight())
    expected = law.evaluate(rig.wire, G, straight(), law.SpeedLawParams()).target
    assert rig.run_until(settled_at(rig, CMD[0] * expected, CMD[1])), rig.out[-3:]
    assert rig.out[-1].header.frame_id == "base_footprint"
    assert rig.out[-1].header.stamp.sec > 0
    rig.wire = None  # a stale grid stops the turn as well: the robot is blind
    assert rig.run_until(settled_at(rig, 0.0, 0.0), timeout=5.0)


def test_stale_grid_stops_until_fresh(start_node, ros_node):
    start_node("speed_governor", params=FAST)
    rig = Rig(ros_node)
    rig.wait_ready()
    rig.wire, rig.plan = uniform(100), ("base_link", straight())
    assert rig.run_until(settled_at(rig, CMD[0], CMD[1]))
    fresh = rig.wire
    rig.wire = None  # the predictor dies; cmd_vel keeps coming
    assert rig.run_until(settled_at(rig, 0.0, 0.0), timeout=5.0)
    assert rig.run_until(lambda: rig.scales[-1] == 0.0)
    assert rig.run_until(lambda: rig.diagnostics and rig.diagnostics[-1]["reason"] == law.STALE)
    rig.wire = fresh
    assert rig.run_until(settled_at(rig, CMD[0], CMD[1]), timeout=5.0)


def test_under_use_sim_time_inputs_age_on_the_bag_clock(start_node, ros_node):
    """A replayed bag's /clock, not the wall clock, decides when the grid is stale."""
    from rosgraph_msgs.msg import Clock

    start_node("speed_governor", params={**FAST, "use_sim_time": True})
    rig = Rig(ros_node)
    clock_pub = ros_node.create_publisher(Clock, "/clock", 10)
    bag_time = {"ns": 1_700_000_000 * 10**9, "step_ns": 50_000_000}  # the bag's 20 Hz
    feed = rig.feed

    def feed_with_clock():
        bag_time["ns"] += bag_time["step_ns"]
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(bag_time["ns"], 10**9)
        clock_pub.publish(clock)
        feed()

    rig.feed = feed_with_clock
    # the publishers stamp their headers with the bag's clock too, as a replayed bag's do
    rig.header = lambda frame: Header(
        stamp=Clock(clock=Time(nanoseconds=bag_time["ns"]).to_msg()).clock, frame_id=frame
    )
    rig.wait_ready()
    assert wait_for_subscribers(ros_node, clock_pub, timeout=10.0), (
        "use_sim_time did not subscribe /clock"
    )
    rig.wire, rig.plan = uniform(100), ("base_link", straight())
    assert rig.run_until(settled_at(rig, CMD[0], CMD[1]))
    # the predictor stops, while the bag's clock stands still
    rig.wire, bag_time["step_ns"] = None, 0
    moving = len(rig.out)
    assert not rig.run_until(
        lambda: rig.last()[0] == 0.0, timeout=2.0 * FAST["grid_timeout"] + 0.5
    ), "stale by the wall clock although no bag time passed"
    assert len(rig.out) > moving + 10 and rig.last() == pytest.approx(CMD)
    bag_time["step_ns"] = 50_000_000  # now the bag's time moves on
    assert rig.run_until(settled_at(rig, 0.0, 0.0), timeout=5.0)
    assert rig.run_until(lambda: rig.diagnostics and rig.diagnostics[-1]["reason"] == law.STALE)


def test_path_in_odom_frame_is_transformed_with_odometry(start_node, ros_node):
    start_node("speed_governor", params=FAST)
    rig = Rig(ros_node)
    rig.wait_ready()
    # free only in a 1 m wide lane straight ahead of the robot; occupied everywhere else
    wire = uniform(0)
    x, y = G.cell_centers()
    wire[np.abs(y) < 0.5] = 100
    rig.wire = wire
    pose = (2.0, 1.0, math.radians(90.0))  # the robot in odom, facing +y
    rig.odom_pose = pose
    ahead = se2_apply(pose, straight())  # the lane ahead, written in odom coordinates
    rig.plan = ("odom", ahead)
    # used raw: crawl at most
    assert law.evaluate(wire, G, ahead, law.SpeedLawParams()).target <= 0.2
    assert rig.run_until(settled_at(rig, CMD[0], CMD[1])), rig.out[-3:]
    rig.odom_pose = None  # odometry stops: the plan cannot be related any more
    assert rig.run_until(settled_at(rig, 0.0, 0.0), timeout=5.0)


def test_unrelatable_plan_frame_falls_back(start_node, ros_node):
    proc = start_node("speed_governor", params={**FAST, "fallback_scale": 0.1})
    rig = Rig(ros_node)
    rig.wait_ready()
    rig.wire, rig.plan = uniform(100), ("map", straight())
    rig.odom_pose = (0.0, 0.0, 0.0)
    assert rig.run_until(settled_at(rig, 0.1 * CMD[0], 0.1 * CMD[1]))
    assert rig.run_until(
        lambda: rig.diagnostics and rig.diagnostics[-1]["reason"] == law.NO_TRANSFORM
    )
    out = proc.stop()
    assert "cannot relate plan frame 'map'" in out
    assert out.count("cannot relate plan frame") <= 2  # throttled


def test_no_plan_passes_at_min_scale(start_node, ros_node):
    start_node("speed_governor", params={**FAST, "min_scale": 0.3})
    rig = Rig(ros_node)
    rig.wait_ready()
    rig.wire = uniform(100)
    assert rig.run_until(settled_at(rig, 0.3 * CMD[0], 0.3 * CMD[1]))
    assert rig.run_until(lambda: rig.diagnostics and rig.diagnostics[-1]["reason"] == law.NO_PATH)


def test_nonfinite_command_is_zeroed_and_counted(start_node, ros_node):
    start_node("speed_governor", params=FAST)
    rig = Rig(ros_node)
    rig.wait_ready()
    rig.wire, rig.plan = uniform(100), ("base_link", straight())
    assert rig.run_until(settled_at(rig, CMD[0], CMD[1]))
    rig.cmd = (math.nan, 0.4)
    assert rig.run_until(settled_at(rig, 0.0, 0.0))
    rig.cmd = (0.5, math.inf)
    n = len(rig.out)
    assert rig.run_until(lambda: len(rig.out) > n + 3)
    assert all((m.linear.x, m.angular.z) == (0.0, 0.0) for m in rig.out[n:])

    def counted():
        return (
            rig.diagnostics and int(rig.diagnostics[-1].get("dropped.nonfinite_cmd_vel", "0")) >= 5
        )

    assert rig.run_until(counted)
    assert {"scale", "reason", "age.free_confidence_s", "age.plan_s", "age.odom_s"} <= set(
        rig.diagnostics[-1]
    )


def test_input_stop_sends_one_zero_and_no_stale_command(start_node, ros_node):
    start_node("speed_governor", params=FAST)
    rig = Rig(ros_node)
    rig.wait_ready()
    rig.wire, rig.plan = uniform(100), ("base_link", straight())
    assert rig.run_until(settled_at(rig, CMD[0], CMD[1]))
    rig.cmd = None  # the controller stops sending; grid and plan keep coming
    assert rig.run_until(lambda: rig.last() == (0.0, 0.0), timeout=5.0)
    n = len(rig.out)
    # exactly one zero after the stream
    assert (rig.out[-2].linear.x, rig.out[-2].angular.z) == CMD
    rig.run_until(lambda: False, timeout=1.5)  # watch for more output, 3x the timeout
    assert len(rig.out) == n


def test_parameters_change_at_run_time_and_bad_combinations_are_refused(start_node, ros_node):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    start_node("speed_governor", params=FAST)
    rig = Rig(ros_node)
    rig.wait_ready()
    rig.wire, rig.plan = uniform(-1), ("base_link", straight())
    # unknown corridor: min_scale
    assert rig.run_until(settled_at(rig, 0.2 * CMD[0], 0.2 * CMD[1]))
    client = AsyncParameterClient(ros_node, "speed_governor")
    assert client.wait_for_services(timeout_sec=10.0)

    def set_parameters(**values):
        future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        assert spin_until(ros_node, future.done, timeout=10.0)
        return future.result().results

    assert set_parameters(min_scale=0.5)[0].successful
    assert rig.run_until(settled_at(rig, 0.5 * CMD[0], 0.5 * CMD[1]))
    refused = set_parameters(stop_dist=1.5)[0]  # beyond slowdown_dist
    assert not refused.successful and "stop_dist (1.5) < slowdown_dist (1.0)" in refused.reason
    assert not set_parameters(**{"qos.cmd_vel.depth": 3})[0].successful
    assert not set_parameters(cmd_vel_type="twist_stamped")[0].successful  # read-only


def test_bad_parameter_combination_stops_start_up(start_node):
    proc = start_node("speed_governor", params={"stop_dist": 1.5, "slowdown_dist": 1.0})
    code, out = proc.wait(timeout=30.0)
    assert code == 2
    assert "stop_dist (1.5) < slowdown_dist (1.0) <= lookahead_dist (2.0)" in out


# 20 s, not the default 3 s: the rig stops "driving" after the move, and once the old grids age out
# the governor rightly falls back to min_scale, which would race the 1 Hz diagnostics check below
@pytest.mark.parametrize("memory_time", [20.0, 0.0])
def test_memory_recalls_the_floor_a_forward_camera_no_longer_sees(
    start_node, ros_node, memory_time
):
    """The floor just ahead of a forward camera is unknown in every grid once the robot is close;
    with memory the governor recalls it from the grids it saw on the way, moved by odometry."""
    start_node("speed_governor", params={**FAST, "memory_time": memory_time})
    rig = Rig(ros_node)
    rig.wait_ready()
    x, _ = G.cell_centers()
    rig.odom_pose, rig.plan = (0.0, 0.0, 0.0), ("base_link", straight())
    rig.wire = np.where(x < 0.6, -1, 100).astype(np.int8)  # blind up to 0.6 m, free beyond
    assert rig.run_until(settled_at(rig, CMD[0] * 0.2, CMD[1] * 0.2)), rig.out[-3:]  # min_scale
    # 0.7 m on: the cells now 0-0.6 m ahead were seen 0.7-1.3 m ahead
    rig.odom_pose = (0.7, 0.0, 0.0)
    if memory_time > 0:
        assert rig.run_until(settled_at(rig, CMD[0], CMD[1])), rig.out[-3:]
        assert rig.run_until(
            lambda: rig.diagnostics and rig.diagnostics[-1]["reason"] == law.OK
        ), rig.diagnostics[-2:]
    else:
        assert rig.run_until(lambda: len(rig.out) > 40)
        assert abs(rig.last()[0] - CMD[0] * 0.2) < 1e-4


# --- the governor fails towards zero -------------------------------------


def dropped(rig: Rig, reason: str) -> int:
    return int(rig.diagnostics[-1].get(f"dropped.{reason}", "0")) if rig.diagnostics else 0


def test_a_warning_and_an_error_from_one_log_site_do_not_crash_it(start_node, ros_node):
    """rclpy fixes each log call site's severity; a dropped-input warning and an unrelatable plan
    frame's error used to share one and raised, killing the node with the last command moving."""
    proc = start_node("speed_governor", params=FAST)
    rig = Rig(ros_node)
    rig.wait_ready()
    rig.wire, rig.plan = uniform(100), ("base_link", straight())
    assert rig.run_until(settled_at(rig, CMD[0], CMD[1]))
    rig.cmd = (math.nan, 0.4)  # a warning ...
    assert rig.run_until(lambda: dropped(rig, "nonfinite_cmd_vel") >= 1)
    rig.cmd, rig.plan = CMD, ("map", straight())  # ... then an error, without tf2
    assert rig.run_until(
        lambda: rig.diagnostics and rig.diagnostics[-1]["reason"] == law.NO_TRANSFORM
    )
    rig.cmd = (math.nan, 0.4)  # and a warning again
    n = len(rig.out)
    assert rig.run_until(lambda: dropped(rig, "nonfinite_cmd_vel") >= 3 and len(rig.out) > n + 5)
    assert proc.proc.poll() is None, "the governor died"
    assert all((m.linear.x, m.angular.z) == (0.0, 0.0) for m in rig.out[n:])
    out = proc.stop()
    print(out)
    assert "cannot relate plan frame 'map'" in out and "Traceback" not in out


def block_ahead(distance: float = 0.7) -> np.ndarray:
    """Free everywhere, with an obstacle 0.3 m wide ``distance`` ahead of the robot."""
    wire = uniform(100)
    x, y = G.cell_centers()
    wire[(np.abs(x - distance) < 0.05) & (np.abs(y) < 0.15)] = 0
    return wire


@pytest.mark.parametrize(
    "quaternion, usable",
    [
        ((0.0, 0.0, 0.72, 0.72), True),  # 2% long: normalised, read as the 90 degrees it means
        ((0.0, 0.0, 0.5, 0.5), False),  # 29% short: not a rotation a driver meant; refused
        ((0.0, 0.0, 2.0, 2.0), False),
        ((0.0, 0.0, 0.0, 0.0), False),
    ],
    ids=["slightly-off", "short", "long", "zero"],
)
def test_odometry_quaternions_are_normalised_or_refused(start_node, ros_node, quaternion, usable):
    start_node("speed_governor", params=FAST)
    rig = Rig(ros_node)
    rig.wait_ready()
    pose = (2.0, 1.0, math.radians(90.0))
    rig.wire, rig.odom_pose, rig.quaternion = block_ahead(), pose, quaternion
    rig.plan = ("odom", se2_apply(pose, straight()))
    expected = law.evaluate(rig.wire, G, straight(), law.SpeedLawParams()).target
    assert expected < 0.5  # the obstacle 0.7 m ahead slows the robot (a wrong heading misses it)
    if usable:
        assert rig.run_until(settled_at(rig, CMD[0] * expected, CMD[1] * expected)), rig.out[-3:]
    else:
        assert rig.run_until(lambda: dropped(rig, "odom_quaternion") >= 5)
        assert rig.run_until(settled_at(rig, 0.0, 0.0))
        assert all(abs(m.linear.x) <= CMD[0] * expected + 1e-9 for m in rig.out)


@pytest.mark.parametrize("value", [102, 127, -2, -27])
def test_grid_values_outside_the_occupancy_range_are_refused(start_node, ros_node, value):
    start_node("speed_governor", params=FAST)
    rig = Rig(ros_node)
    rig.wait_ready()
    rig.wire, rig.plan = uniform(100), ("base_link", straight())
    assert rig.run_until(settled_at(rig, CMD[0], CMD[1]))
    bad = uniform(100)
    bad[100:110, 0:50] = value
    rig.wire = bad
    assert rig.run_until(settled_at(rig, 0.0, 0.0), timeout=5.0)
    assert rig.run_until(
        lambda: dropped(rig, "grid_values") >= 3 and rig.diagnostics[-1]["reason"] == law.STALE
    )
    assert rig.last() == (0.0, 0.0)


@pytest.mark.parametrize("offset_s", [-30.0, -1.5, 3600.0, 1.0])
def test_grids_stamped_long_ago_or_in_the_future_stop_the_robot(start_node, ros_node, offset_s):
    """A grid is as old as its sensor data: a predictor that stalled (SIGSTOP) and then sends its
    backlog, or a machine whose clock is off, must not drive the robot."""
    start_node("speed_governor", params=FAST)  # grid_timeout 0.6 s, stamp_tolerance 0.25 s
    rig = Rig(ros_node)
    rig.wait_ready()
    rig.wire, rig.plan = uniform(100), ("base_link", straight())
    assert rig.run_until(settled_at(rig, CMD[0], CMD[1]))
    rig.grid_stamp_offset_s = offset_s
    assert rig.run_until(settled_at(rig, 0.0, 0.0), timeout=5.0)
    assert rig.run_until(
        lambda: (
            rig.diagnostics
            and rig.diagnostics[-1]["reason"] == law.STALE
            and "stamped" in rig.diagnostics[-1]["why"]
        )
    )
    rig.grid_stamp_offset_s = -0.2  # a slightly late grid, within grid_timeout, is fine
    assert rig.run_until(settled_at(rig, CMD[0], CMD[1]), timeout=5.0)


# --- bounded work: very long plans ----------------------------------------


def long_plan_bytes(n: int, frame: str = "base_link", spacing: float = 0.05) -> bytes:
    """A serialized nav_msgs/Path of ``n`` poses straight ahead, made with numpy (building 100,000
    PoseStamped objects in Python would take the test seconds): rclpy's own bytes for the header
    and first pose, then fixed-stride records for the others."""
    from rclpy.serialization import serialize_message

    assert frame == "base_link"  # the record layout below is for a 10-byte frame_id
    head = Path()
    head.header.frame_id = frame
    first = PoseStamped()
    first.header.frame_id = frame
    first.pose.orientation.w = 1.0
    head.poses.append(first)
    data = bytearray(serialize_message(head))
    # the pose count, after "base_link\0" padded to 24
    data[4 + 24 : 4 + 28] = np.uint32(n).tobytes()
    record = np.dtype(
        [
            ("sec", "<i4"),
            ("nanosec", "<u4"),
            ("len", "<u4"),
            ("frame", "S10"),
            ("pad", "S2"),
            ("pose", "<f8", 7),
        ]
    )
    assert record.itemsize == 80
    rest = np.zeros(n - 1, dtype=record)
    rest["len"], rest["frame"] = 10, frame.encode()
    rest["pose"][:, 0] = spacing * np.arange(1, n)
    rest["pose"][:, 6] = 1.0
    return bytes(data) + rest.tobytes()


def test_very_long_plans_do_not_stall_cmd_vel_and_too_long_ones_are_refused(start_node, ros_node):
    """20,000-100,000 poses held the governor's thread 0.6-3 s per plan (rclpy built every pose as
    a Python object) and no command came out meanwhile; now the plan is read from its bytes."""
    import time

    from rclpy.serialization import deserialize_message

    assert [
        (p.pose.position.x, p.pose.position.y)
        for p in deserialize_message(long_plan_bytes(4), Path).poses
    ] == [(0.05 * k, 0.0) for k in range(4)]
    # Input timeouts of 2 s, not FAST's 0.4-0.6 s: a pause of this test process itself (seen in
    # clean-clone CI: 0.41 s without a cmd_vel, in the suite's last minutes) made the governor send
    # its one zero for a silent cmd_vel_in, rightly. A stalled governor still shows here: it
    # loses commands beyond its queue of 5 (the answered count below).
    patient = {"cmd_vel_timeout": 2.0, "grid_timeout": 2.0, "odom_timeout": 2.0}
    start_node("speed_governor", params={**FAST, **patient, "max_plan_poses": 150_000})
    rig = Rig(ros_node)
    rig.wait_ready()
    rig.wire = block_ahead(0.7)  # an obstacle 0.7 m ahead: the plan must be read to slow for it
    expected = law.evaluate(rig.wire, G, straight(), law.SpeedLawParams()).target
    assert expected < 0.5
    rig.plan_pub.publish(long_plan_bytes(100_000))  # 5 km, 8 MB: read and used
    assert rig.run_until(settled_at(rig, CMD[0] * expected, CMD[1] * expected)), rig.out[-3:]
    # Fast DDS's default transport moves an 8 MB message slowly, so the stream below uses 20,000
    # poses (1.6 MB; 0.62 s of rclpy deserialisation each, before)
    plan = long_plan_bytes(20_000)
    arrivals: list[float] = []
    rig.node.create_subscription(Twist, "cmd_vel", lambda _: arrivals.append(time.monotonic()), 10)
    sent, commands = len(rig.out), 60
    started = time.monotonic()
    for k in range(commands):  # 20 Hz commands, a 20,000-pose plan at 2 Hz
        rig.feed()
        if k % 10 == 0:
            rig.plan_pub.publish(plan)
        spin_until(ros_node, lambda: time.monotonic() >= started + 0.05 * (k + 1), timeout=1.0)
    rig.cmd = None
    spin_until(ros_node, lambda: len(rig.out) - sent >= commands, timeout=10.0)
    answered = len(rig.out) - sent
    gaps = np.diff(arrivals) if len(arrivals) > 1 else np.zeros(1)
    print(
        f"20,000-pose plans at 2 Hz: {answered} of {commands} commands answered, "
        f"largest cmd_vel gap {gaps.max():.3f} s"
    )
    # a stalled callback loses commands in the governor's queue of 5; every one is answered here
    assert answered >= commands - 5
    assert all(
        abs(m.linear.x - CMD[0] * expected) < 1e-4 for m in rig.out[sent : sent + answered - 1]
    )
    rig.plan_pub.publish(long_plan_bytes(150_001))
    assert rig.run_until(lambda: dropped(rig, "plan_too_long") >= 1)
