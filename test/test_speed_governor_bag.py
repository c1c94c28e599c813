"""speed_governor fed by a replayed bag: cmd_vel + plan (in odom) + grids + odometry, 3 s.

The bag is built here from real messages: the robot drives up a free lane in the odometry frame,
the predictor's grids stop after 1.5 s. The recorded cmd_vel stream must be the input scaled as
``core.speed_law`` says while the grid is fresh, and zero once it is stale.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry, Path
from std_msgs.msg import Header

from proxmap_ros.bag.codec import deserialize, serialize
from proxmap_ros.bag.io import BagReader, BagWriter
from proxmap_ros.bag.replay import ReplayOptions, replay_bag
from proxmap_ros.core import speed_law as law
from proxmap_ros.core.grid import PROXIMAL_GRID as G
from proxmap_ros.core.transforms import quaternion_from_yaw, se2_apply, se2_inverse_apply
from proxmap_ros.ros.grid_msgs import grid_msg

PARAMS = {
    "max_scale_increase_rate": 1000.0,
    "max_scale_decrease_rate": 1000.0,
    "grid_timeout": 0.6,
    "odom_timeout": 0.6,
    "cmd_vel_timeout": 0.4,
}
CMD = (0.5, 0.2)
# each command turns a little faster, so an output names its input by angular / linear
TURN_STEP = 0.002
GRID_UNTIL = 1.5  # s of bag time with grids
CMD_FROM, END = 0.3, 3.0
SPEED = 0.5  # m/s of the robot up the lane (odom +y)


def robot_pose(t: float) -> tuple[float, float, float]:
    return (2.0, 1.0 + SPEED * t, math.radians(90.0))


def lane_wire() -> np.ndarray:
    """P(free) 0.6 in a 1 m lane straight ahead (base_link), occupied elsewhere."""
    wire = np.zeros(G.shape, dtype=np.int8)
    _, y = G.cell_centers()
    wire[np.abs(y) < 0.5] = 60
    return wire


def plan_xy() -> np.ndarray:
    """The lane in odom coordinates, from the robot's start onwards."""
    ahead = np.stack([np.linspace(0.0, 6.0, 121), np.zeros(121)], axis=1)
    return se2_apply(robot_pose(0.0), ahead)


def command_turn(k: int) -> float:
    return CMD[1] + TURN_STEP * k


def input_index(linear: float, angular: float) -> int:
    """Which input an output scaled from: scaling keeps angular / linear (scale_angular is on)."""
    k = (angular / linear * CMD[0] - CMD[1]) / TURN_STEP
    assert abs(k - round(k)) < 1e-3, f"output ({linear}, {angular}) is no scaled input"
    return round(k)


def stamp(header: Header, t_ns: int) -> None:
    header.stamp.sec, header.stamp.nanosec = divmod(t_ns, 1_000_000_000)


def make_bag(path, stamped: bool) -> int:
    base = time.time_ns()
    cmd_type = "geometry_msgs/msg/TwistStamped" if stamped else "geometry_msgs/msg/Twist"
    wire = lane_wire()
    n_cmd = 0
    with BagWriter(path) as bag:
        for k in range(int(END * 100)):  # a 100 Hz tick; each stream at its own rate
            t = k / 100.0
            t_ns = base + k * 10_000_000
            if k % 5 == 0:  # odom 20 Hz
                odom = Odometry(child_frame_id="base_link")
                odom.header.frame_id = "odom"
                stamp(odom.header, t_ns)
                x, y, yaw = robot_pose(t)
                odom.pose.pose.position.x, odom.pose.pose.position.y = x, y
                o = odom.pose.pose.orientation
                o.x, o.y, o.z, o.w = quaternion_from_yaw(yaw)
                bag.write("/odom", "nav_msgs/msg/Odometry", t_ns, serialize(odom))
            if k % 100 == 0:  # plan 1 Hz
                msg = Path()
                msg.header.frame_id = "odom"
                stamp(msg.header, t_ns)
                for x, y in plan_xy():
                    p = PoseStamped(header=msg.header)
                    p.pose.position.x, p.pose.position.y, p.pose.orientation.w = (
                        float(x),
                        float(y),
                        1.0,
                    )
                    msg.poses.append(p)
                bag.write("/plan", "nav_msgs/msg/Path", t_ns, serialize(msg))
            if k % 10 == 0 and t < GRID_UNTIL:  # grids 10 Hz, then the predictor stops
                header = Header(frame_id="base_link")
                stamp(header, t_ns)
                bag.write(
                    "/proxmap/free_confidence",
                    "nav_msgs/msg/OccupancyGrid",
                    t_ns,
                    serialize(grid_msg(wire, G, header)),
                )
            if k % 5 == 2 and t >= CMD_FROM:  # cmd_vel 20 Hz
                msg = TwistStamped() if stamped else Twist()
                tw = msg
                if stamped:
                    msg.header.frame_id = "base_link"
                    stamp(msg.header, t_ns)
                    tw = msg.twist
                tw.linear.x, tw.angular.z = CMD[0], command_turn(n_cmd)
                n_cmd += 1
                bag.write("/cmd_vel_in", cmd_type, t_ns, serialize(msg))
    return base


@pytest.mark.parametrize("stamped", [False, True], ids=["Twist", "TwistStamped"])
def test_replayed_bag_is_scaled_then_stopped(start_node, ros_node, tmp_path, stamped):
    make_bag(tmp_path / "in", stamped)
    # the bag's clock drives the governor, as a replay should: the grids' header stamps are checked
    # against it (on the wall clock they would be as old as the replay's discovery wait)
    start_node(
        "speed_governor",
        params={
            **PARAMS,
            "cmd_vel_type": "twist_stamped" if stamped else "twist",
            "use_sim_time": True,
        },
    )
    inputs = []
    with BagReader(tmp_path / "in") as reader:
        first = reader.start_ns
        inputs = [(m.timestamp_ns - first) / 1e9 for m in reader.messages(["/cmd_vel_in"])]
    options = ReplayOptions(
        rate=1.0,
        record=["/cmd_vel", "/proxmap/speed_scale"],
        clock=True,
        # settle on every answer
        pace_input="/cmd_vel_in",
        pace_output="/cmd_vel",
        wait_subscribers={
            t: 1 for t in ("/cmd_vel_in", "/plan", "/proxmap/free_confidence", "/odom")
        },
        discovery_timeout_s=30.0,
        settle_s=0.5,
        # on a busy CI an answer may be late; it must not be skipped
        pace_timeout_s=15.0,
    )
    result = replay_bag(tmp_path / "in", tmp_path / "out", options, context=ros_node.context)
    assert result.published["/cmd_vel_in"] == len(inputs)

    cmd_type = "geometry_msgs/msg/TwistStamped" if stamped else "geometry_msgs/msg/Twist"
    with BagReader(tmp_path / "out") as reader:
        outputs = [deserialize(m.data, cmd_type) for m in reader.messages(["/cmd_vel"])]
    # Keep-last QoS (nav2's depth 1 for cmd_vel) may drop a command on a busy machine and the input
    # watchdog may add a zero, so outputs are matched to inputs by their turn rate, not by
    # position.
    moving = [
        (input_index(twist(m, stamped).linear.x, twist(m, stamped).angular.z), twist(m, stamped))
        for m in outputs
        if twist(m, stamped).linear.x != 0.0
    ]
    assert len(moving) >= 10
    indices = [k for k, _ in moving]
    assert indices == sorted(set(indices)), "each input answered at most once, in order"

    # what the law says for the lane, the plan related by odometry at the grid's stamp
    t_grid = 1.0  # any grid time: the robot moves along the plan, so the corridor is the same
    expected = law.evaluate(
        lane_wire(), G, se2_inverse_apply(robot_pose(t_grid), plan_xy()), law.SpeedLawParams()
    ).target
    assert expected == pytest.approx(0.6 / law.SpeedLawParams().full_speed_confidence)

    fresh = [(k, m) for k, m in moving if CMD_FROM + 0.2 <= inputs[k] <= GRID_UNTIL - 0.1]
    assert len(fresh) >= 10
    assert all(m.linear.x == pytest.approx(CMD[0] * expected, abs=1e-6) for _, m in fresh)
    assert all(
        m.angular.z == pytest.approx(command_turn(k) * expected, abs=1e-6) for k, m in fresh
    )
    # once the grid is stale, nothing moves: no input from then on is passed on, and the stream
    # ends in zeros (one per stale input, less what the QoS dropped)
    stale_from = GRID_UNTIL + PARAMS["grid_timeout"] + 0.4
    assert all(inputs[k] < stale_from for k in indices)
    last_moving = max(i for i, m in enumerate(outputs) if twist(m, stamped).linear.x != 0.0)
    tail = outputs[last_moving + 1 :]
    assert len(tail) >= 5
    assert all(
        twist(m, stamped).linear.x == 0.0 and twist(m, stamped).angular.z == 0.0 for m in tail
    )
    if stamped:  # headers pass through: each output carries its input's stamp
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in outputs]
        assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)


def twist(m, stamped: bool):
    return m.twist if stamped else m
