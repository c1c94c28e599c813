"""Stop means zero on every exit path: the governor's last command on the wire is a zero.

A base without its own command timeout keeps driving at the last command it got, so a governor
that goes away after sending 0.1 m/s leaves the robot moving. Through the real process: it
passes a non-zero command, then SIGINT (or SIGTERM) ends it, and the last message on
``cmd_vel`` must be zero; the lifecycle shutdown path is covered in test_lifecycle.py.
"""

from __future__ import annotations

import signal
import time

import pytest
from conftest import spin_until, wait_for_subscribers
from geometry_msgs.msg import Twist
from rclpy.qos import QoSProfile, ReliabilityPolicy

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


@pytest.mark.parametrize(
    "stop_signal, composed",
    [(signal.SIGINT, False), (signal.SIGTERM, False), (signal.SIGINT, True)],
    ids=["int", "term", "composition-int"],
)
def test_the_last_command_after_a_stop_signal_is_zero(start_node, ros_node, stop_signal, composed):
    # fallback_scale 1: with no grid the governor passes commands on, so 0.1 goes out first
    params = {
        "fallback_scale": 1.0,
        "max_scale_increase_rate": 1000.0,
        "cmd_vel_timeout": 30.0,  # the input never counts as stopped during the test
    }
    if composed:  # the governor inside python -m proxmap_ros.nodes.composition
        governor = start_node(
            "python",
            extra_args=["-m", "proxmap_ros.nodes.composition", "--only", "speed_governor"],
            params=params,
        )
    else:
        governor = start_node("speed_governor", params=params)
    out: list[Twist] = []
    ros_node.create_subscription(Twist, "cmd_vel", out.append, RELIABLE)
    cmd = ros_node.create_publisher(Twist, "cmd_vel_in", RELIABLE)
    assert wait_for_subscribers(ros_node, cmd)

    def drive() -> bool:
        cmd.publish(Twist(linear=type(Twist().linear)(x=0.1)))
        spin_until(ros_node, lambda: bool(out) and out[-1].linear.x > 0.0, timeout=0.2)
        return bool(out) and out[-1].linear.x == pytest.approx(0.1)

    assert spin_until(ros_node, drive, timeout=15.0)
    governor.proc.send_signal(stop_signal)
    assert governor.proc.wait(15.0) in (0, 130)
    deadline = time.monotonic() + 2.0  # whatever is still on its way arrives
    spin_until(ros_node, lambda: time.monotonic() > deadline, timeout=3.0)
    assert out[-1].linear.x == 0.0 and out[-1].angular.z == 0.0
