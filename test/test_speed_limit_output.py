"""The governor's nav2 output, read as nav2's controller_server would read it.

The stand-in subscriber takes the raw bytes and decodes them with rosbags from navigation2's own
definition of nav2_msgs/msg/SpeedLimit (not with our generated class), so a field out of place
or a wrong type would show. Every limit must be a percentage in (0, 100], never the 0 that
means "no limit", and it must follow the scale, also with no velocity command at all.
"""

from __future__ import annotations

import pytest
from conftest import spin_until
from rclpy.parameter import Parameter
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
from test_generated_interfaces import UPSTREAM_SPEED_LIMIT


@pytest.fixture
def decode():
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(UPSTREAM_SPEED_LIMIT, "nav2_msgs/msg/SpeedLimit"))
    return lambda raw: store.deserialize_cdr(raw, "nav2_msgs/msg/SpeedLimit")


def test_speed_limit_output_is_a_percentage_that_follows_the_scale(context, ros_node, decode):
    from nav2_msgs.msg import SpeedLimit
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from proxmap_ros.nodes.speed_governor import SpeedGovernor
    from proxmap_ros.ros.executors import PerNodeExecutors

    # no plan, grid or odometry: the policy gives fallback_scale, which the test then moves
    governor = SpeedGovernor(
        context=context,
        parameter_overrides={
            "output": "speed_limit",
            "fallback_scale": 0.5,
            "max_scale_increase_rate": 1000.0,
            "max_scale_decrease_rate": 1000.0,
        },
    )
    got: list = []
    ros_node.create_subscription(
        SpeedLimit,
        "speed_limit",
        lambda raw: got.append(decode(raw)),
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
        raw=True,
    )
    executors = PerNodeExecutors([governor], context=context)
    import threading

    spinner = threading.Thread(target=executors.spin, daemon=True)
    spinner.start()
    try:
        assert ros_node.count_publishers("/cmd_vel") == 0  # this output sends no commands
        assert spin_until(ros_node, lambda: any(m.speed_limit == 50.0 for m in got), 10.0), got
        governor.set_parameters([Parameter("fallback_scale", value=0.0)])
        assert spin_until(ros_node, lambda: got[-1].speed_limit == 1.0, 10.0), got[-5:]
        governor.set_parameters([Parameter("fallback_scale", value=1.0)])
        assert spin_until(ros_node, lambda: got[-1].speed_limit == 100.0, 10.0), got[-5:]
    finally:
        executors.shutdown()
        governor.destroy_node()
    assert all(m.percentage for m in got)
    assert all(0.0 < m.speed_limit <= 100.0 for m in got)
    assert {m.header.frame_id for m in got} == {"base_link"}


def test_the_scale_goes_out_at_10_hz_without_any_command(context, ros_node):
    """A dashboard (``ros2 topic hz /proxmap/speed_scale``) must tell an idle governor from a dead
    one: the scale is published on a timer, commands or not."""
    import threading
    import time

    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float32

    from proxmap_ros.nodes.speed_governor import SpeedGovernor
    from proxmap_ros.ros.executors import PerNodeExecutors

    governor = SpeedGovernor(context=context)
    stamps: list[float] = []
    ros_node.create_subscription(
        Float32,
        "proxmap/speed_scale",
        lambda m: stamps.append(time.monotonic()),
        QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE),
    )
    executors = PerNodeExecutors([governor], context=context)
    threading.Thread(target=executors.spin, daemon=True).start()
    try:
        assert spin_until(ros_node, lambda: len(stamps) >= 3, 10.0)
        start = len(stamps)
        t0 = time.monotonic()
        spin_until(ros_node, lambda: time.monotonic() - t0 > 2.0, 3.0)
        rate = (len(stamps) - start) / (time.monotonic() - t0)
    finally:
        executors.shutdown()
        governor.destroy_node()
    assert rate >= 7.0, f"{rate:.1f} Hz"
