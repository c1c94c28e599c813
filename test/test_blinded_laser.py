"""A blinded laser through the whole chain: mapper, predictor (the packaged
laser model) and governor in one process, as the composition runs them. A laser that sees a
corridor lets the robot drive; the same laser covered (every reading +inf) must not make the
corridor look free: the mapper refuses the scans (no_returns), the governor's grid goes stale,
and cmd_vel goes to zero instead of the corridor-free speed."""

from __future__ import annotations

import math
import os
import threading
import time

import numpy as np
from conftest import REPO, spin_until, wait_for_subscribers
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Header

from proxmap_ros.ros.executors import PerNodeExecutors

N_BEAMS = 1081  # the bundled bag's 270 degree laser


def corridor_ranges(half_width: float = 1.0, length: float = 6.0) -> np.ndarray:
    """Ranges from the middle of a corridor (walls at y = +-half_width, an end wall ahead)."""
    angles = -0.75 * math.pi + 1.5 * math.pi * np.arange(N_BEAMS) / (N_BEAMS - 1)
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        to_side = np.where(np.abs(s) > 1e-9, half_width / np.abs(s), np.inf)
        to_end = np.where(c > 1e-9, length / c, np.inf)
    return np.minimum(to_side, to_end).astype(np.float32)


def test_a_covered_laser_stops_the_robot_instead_of_freeing_the_corridor(context):
    from proxmap_ros.nodes.occupancy_mapper import OccupancyMapperNode
    from proxmap_ros.nodes.predictor import PredictorNode
    from proxmap_ros.nodes.speed_governor import SpeedGovernor

    ns = f"/blinded_{os.getpid()}"
    nodes = [
        OccupancyMapperNode(
            "occupancy_mapper",
            namespace=ns,
            context=context,
            parameter_overrides={"input": "scan", "laser.fov": math.pi / 2},
        ),
        PredictorNode(
            "predictor",
            namespace=ns,
            context=context,
            parameter_overrides={
                "model": str(REPO / "models" / "proxmap_laser.pt"),
                "device": "cpu",
                "threads": 1,
            },
        ),
        SpeedGovernor(
            "speed_governor",
            namespace=ns,
            context=context,
            parameter_overrides={"max_scale_increase_rate": 1000.0},
        ),
    ]
    executors = PerNodeExecutors(nodes, context=context, survive_errors=True)
    thread = threading.Thread(target=executors.spin, daemon=True)
    thread.start()
    probe = Node(f"blinded_probe_{os.getpid()}", context=context)
    probe.test_executor = SingleThreadedExecutor(context=context)
    probe.test_executor.add_node(probe)
    try:
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        scan_pub = probe.create_publisher(LaserScan, f"{ns}/scan", reliable)
        cmd_pub = probe.create_publisher(Twist, f"{ns}/cmd_vel_in", reliable)
        plan_pub = probe.create_publisher(Path, f"{ns}/plan", reliable)
        out: list[float] = []
        probe.create_subscription(
            Twist, f"{ns}/cmd_vel", lambda m: out.append(m.linear.x), reliable
        )
        for pub in (scan_pub, cmd_pub, plan_pub):
            assert wait_for_subscribers(probe, pub, timeout=30.0)
        plan = Path(header=Header(frame_id="base_link"))
        for k in range(40):
            p = PoseStamped(header=plan.header)
            p.pose.position.x, p.pose.orientation.w = 0.1 * k, 1.0
            plan.poses.append(p)

        def drive(ranges, seconds: float) -> list[float]:
            """Scans at 10 Hz, commands at 20 Hz for ``seconds``; the governor's outputs
            meanwhile."""
            first, start = len(out), time.monotonic()
            for k in range(int(seconds * 20)):
                if k % 2 == 0:
                    scan = LaserScan(
                        header=Header(stamp=probe.get_clock().now().to_msg(), frame_id="laser")
                    )
                    scan.angle_min, scan.angle_max = -0.75 * math.pi, 0.75 * math.pi
                    scan.angle_increment = 1.5 * math.pi / (N_BEAMS - 1)
                    scan.range_min, scan.range_max = 0.05, 10.0
                    scan.ranges = ranges.tolist()
                    scan_pub.publish(scan)
                if k % 10 == 0:
                    plan_pub.publish(plan)
                cmd = Twist()
                cmd.linear.x = 0.5
                cmd_pub.publish(cmd)
                spin_until(
                    probe,
                    lambda: time.monotonic() >= start + 0.05 * (k + 1),
                    timeout=1.0,
                    step=0.01,
                )
            return out[first:]

        seen = drive(corridor_ranges(), 4.0)
        assert seen and max(seen) > 0.0, "the corridor never let the robot move"
        corridor_speed = seen[-1]
        blinded = drive(np.full(N_BEAMS, np.inf, np.float32), 3.0)
        mapper = nodes[0]
        assert mapper.diag.dropped["no_returns"] >= 20
        # after grid_timeout (1 s) of refused scans only zeros, never the corridor-free speed
        late = blinded[len(blinded) // 2 :]
        print(
            f"corridor: {corridor_speed:.3f} m/s; covered laser, last 1.5 s: max {max(late):.3f} "
            "m/s"
        )
        assert late and all(v == 0.0 for v in late), late
        assert nodes[2].reason == "stale"
    finally:
        executors.shutdown()
        thread.join(timeout=10)
        for node in nodes:
            node.destroy_node()
        probe.test_executor.shutdown()
        probe.destroy_node()
