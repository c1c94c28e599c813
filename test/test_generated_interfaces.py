"""The interfaces built at set-up for what has no wheel (scripts/build_interfaces.py): tf2_msgs
and nav2_msgs import, carry the upstream type hashes, and travel between two rclpy nodes.

Where the reference hashes come from: rosbags computes RIHS01 hashes (``Typestore.hash_rihs01``)
from its own definitions, independently of rosidl.
- tf2_msgs/msg/TFMessage: the definition in rosbags' Jazzy typestore (``Stores.ROS2_JAZZY``),
  taken from geometry2 jazzy.
- nav2_msgs/msg/SpeedLimit: rosbags has no nav2_msgs, so the reference is rosbags' hash of
  navigation2 jazzy's text, written out below (``UPSTREAM_SPEED_LIMIT``), not of our .msg file.
- geometry_msgs/msg/TransformStamped, from its wheel, calibrates the method: rosbags' hash of a
  type both sides know equals the one rosidl wrote into the wheel.
The generated side is read twice: the type description rosidl installs
(share/<package>/msg/<Type>.json, "type_hashes") and the hash the C typesupport gives the
middleware, as rclpy reports it for a live publisher (``TopicEndpointInfo.topic_type_hash``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory
from conftest import spin_until
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

# navigation2 (jazzy) nav2_msgs/msg/SpeedLimit.msg, verbatim
UPSTREAM_SPEED_LIMIT = """\
# This is a message that holds the speed limit
std_msgs/Header header
# Setting speed limit in percentage if true or in absolute values in false case
bool percentage
# Maximum allowed speed (in percent of maximum robot speed or in m/s depending
# on "percentage" value). When no-limit it is set to 0.0
float64 speed_limit
"""

TYPES = ["tf2_msgs/msg/TFMessage", "nav2_msgs/msg/SpeedLimit"]
NOT_BUILT = (
    "not installed: scripts/setup_env.sh builds it (scripts/build_interfaces.py; "
    "its log is in .venv/.interfaces/)"
)


@pytest.fixture(scope="module")
def reference():
    """type name -> the RIHS01 hash rosbags computes from the upstream definition."""
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(UPSTREAM_SPEED_LIMIT, "nav2_msgs/msg/SpeedLimit"))
    return lambda name: store.hash_rihs01(name)


def message_class(name: str):
    package, _, type_name = name.split("/")
    try:
        module = __import__(f"{package}.msg", fromlist=[type_name])
    except ImportError as err:
        pytest.fail(f"{package} {NOT_BUILT}: {err}")
    return getattr(module, type_name)


def installed_hash(name: str) -> str:
    package, kind, type_name = name.split("/")
    path = Path(get_package_share_directory(package), kind, f"{type_name}.json")
    hashes = {
        h["type_name"]: h["hash_string"] for h in json.loads(path.read_text())["type_hashes"]
    }
    return hashes[name]


@pytest.mark.parametrize("name", TYPES)
def test_generated_type_imports(name):
    cls = message_class(name)
    assert cls.__module__.startswith(name.split("/")[0] + ".msg")
    assert cls() == cls()


def test_reference_method_agrees_with_rosidl_on_a_wheel_type(reference):
    name = "geometry_msgs/msg/TransformStamped"
    assert reference(name) == installed_hash(name)


@pytest.mark.parametrize("name", TYPES)
def test_generated_type_hash_is_upstream(name, reference):
    message_class(name)
    assert installed_hash(name) == reference(name)


def test_tf_message_definition_is_the_typestore_one():
    message_class("tf2_msgs/msg/TFMessage")
    store = get_typestore(Stores.ROS2_JAZZY)
    upstream = store.generate_msgdef("tf2_msgs/msg/TFMessage", ros_version=2)[0]
    ours = Path(get_package_share_directory("tf2_msgs"), "msg", "TFMessage.msg").read_text()
    assert ours.strip() == upstream.split("\n=====")[0].strip()


def tf_message():
    from geometry_msgs.msg import TransformStamped

    msg = message_class("tf2_msgs/msg/TFMessage")()
    for child, x in (("laser", 0.12), ("camera", -0.05)):
        t = TransformStamped()
        t.header.stamp.sec = 42
        t.header.stamp.nanosec = 500_000_000
        t.header.frame_id = "base_link"
        t.child_frame_id = child
        t.transform.translation.x = x
        t.transform.translation.z = 0.2
        t.transform.rotation.z = 0.7071067811865476
        t.transform.rotation.w = 0.7071067811865476
        msg.transforms.append(t)
    return msg


def speed_limit():
    msg = message_class("nav2_msgs/msg/SpeedLimit")()
    msg.header.stamp.sec = 7
    msg.header.frame_id = "base_link"
    msg.percentage = True
    msg.speed_limit = 37.5
    return msg


@pytest.mark.parametrize(
    ("name", "make", "topic"),
    [
        ("tf2_msgs/msg/TFMessage", tf_message, "tf"),
        ("nav2_msgs/msg/SpeedLimit", speed_limit, "speed_limit"),
    ],
)
def test_round_trip_between_two_nodes(context, reference, name, make, topic):
    """Published by one node and received by another in this process (the test's own
    ROS_DOMAIN_ID, localhost only): equal, and advertised with the upstream hash."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    cls = message_class(name)
    sent = make()
    topic = f"proxmap_test_interfaces/{topic}"
    talker = Node("interfaces_talker", context=context)
    listener = Node("interfaces_listener", context=context)
    received = []
    listener.create_subscription(cls, topic, received.append, 10)
    publisher = talker.create_publisher(cls, topic, 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(talker)
    executor.add_node(listener)
    listener.test_executor = executor
    try:
        assert spin_until(listener, lambda: publisher.get_subscription_count() >= 1), (
            "the listener never matched the talker"
        )
        (info,) = listener.get_publishers_info_by_topic(topic)
        assert str(info.topic_type_hash) == reference(name)
        deadline = time.monotonic() + 10.0
        while not received and time.monotonic() < deadline:
            publisher.publish(sent)
            spin_until(listener, lambda: bool(received), timeout=0.5)
        assert received, f"no {name} arrived within 10 s"
        assert received[0] == sent
    finally:
        executor.shutdown()
        talker.destroy_node()
        listener.destroy_node()
