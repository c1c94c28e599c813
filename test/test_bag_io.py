"""Bag reading/writing: round trips through rclpy's CDR, read back by rosbags and by mcap."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from bag_world import (
    DEPTH_BAG,
    DEPTH_TOPICS,
    SCAN_BAG,
    SCAN_TOPICS,
    TRUTH_FILE,
    description,
    first_door_jamb,
    sensor_frames,
)
from mcap.reader import make_reader

from proxmap_ros.bag.codec import deserialize, message_class, serialize
from proxmap_ros.bag.io import (
    BagError,
    BagReader,
    BagWriter,
    has_header,
    header_stamp_ns,
    TopicInfo,
    normalise_topic,
    pick_topic,
    typestore,
)
from proxmap_ros.bag.replay import parse_remaps
from proxmap_ros.core.depth import check_camera_info, decode_depth_image


def _scan(sec: int, nanosec: int, ranges):
    from sensor_msgs.msg import LaserScan

    msg = LaserScan()
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.header.frame_id = "laser"
    msg.angle_min, msg.angle_max, msg.angle_increment = -0.5, 0.5, 0.5
    msg.range_min, msg.range_max = 0.1, 10.0
    msg.ranges = [float(r) for r in ranges]
    return msg


def _mcap_messages(bag_dir: Path):
    (mcap_file,) = bag_dir.glob("*.mcap")
    with open(mcap_file, "rb") as f:
        reader = make_reader(f)
        return [
            (schema.name, channel.topic, channel.message_encoding, message.log_time, message.data)
            for schema, channel, message in reader.iter_messages()
        ]


def test_round_trip_is_bit_exact_and_readable_by_rosbags_and_mcap(tmp_path):
    from geometry_msgs.msg import Twist

    out = tmp_path / "bag"
    scans = [_scan(100 + k, 250_000_000, [1.0 + k, math.inf, 2.5]) for k in range(3)]
    twist = Twist()
    twist.linear.x = 0.7
    # serialised once: rclpy leaves CDR padding bytes uninitialised, so two calls may differ there
    scan_bytes = [serialize(s) for s in scans]
    with BagWriter(out) as bag:
        for k, data in enumerate(scan_bytes):
            bag.write("scan", "sensor_msgs/msg/LaserScan", 10 + 2 * k, data)
        bag.write("/cmd_vel", "geometry_msgs/msg/Twist", 11, serialize(twist))
        assert bag.counts == {"/scan": 3, "/cmd_vel": 1}

    with BagReader(out) as bag:
        assert {t: (i.msgtype, i.count) for t, i in bag.topics.items()} == {
            "/scan": ("sensor_msgs/msg/LaserScan", 3),
            "/cmd_vel": ("geometry_msgs/msg/Twist", 1),
        }
        assert (bag.message_count, bag.start_ns, bag.end_ns) == (4, 10, 14)
        stored = list(bag.messages())
        only_scans = list(bag.messages(["scan"]))
    assert [m.timestamp_ns for m in stored] == [10, 11, 12, 14]  # log-time order across topics
    assert [m.data for m in only_scans] == scan_bytes
    back = deserialize(only_scans[1].data, only_scans[1].msgtype)
    assert back.header.stamp.sec == 101 and back.header.frame_id == "laser"
    assert list(back.ranges) == [2.0, math.inf, 2.5]

    # mcap (another implementation) sees the same schemas, encodings, log times and bytes
    rows = _mcap_messages(out)
    assert [(r[0], r[1], r[2], r[3]) for r in rows] == [
        ("sensor_msgs/msg/LaserScan", "/scan", "cdr", 10),
        ("geometry_msgs/msg/Twist", "/cmd_vel", "cdr", 11),
        ("sensor_msgs/msg/LaserScan", "/scan", "cdr", 12),
        ("sensor_msgs/msg/LaserScan", "/scan", "cdr", 14),
    ]
    assert rows[2][4] == scan_bytes[1]
    # and rosbags' own CDR decoder agrees with rclpy's encoder
    decoded = typestore().deserialize_cdr(rows[3][4], "sensor_msgs/msg/LaserScan")
    assert decoded.header.stamp.sec == 102 and decoded.ranges[0] == pytest.approx(3.0)


def test_writer_refuses_to_overwrite_and_reports_bad_paths(tmp_path):
    out = tmp_path / "bag"
    with BagWriter(out) as bag:
        bag.write(
            "/x",
            "std_msgs/msg/String",
            1,
            serialize(message_class("std_msgs/msg/String")(data="a")),
        )
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(BagError, match="already exists"):
        BagWriter(out)
    assert sorted(p.name for p in out.iterdir()) == before
    with pytest.raises(BagError, match="does not exist"):
        BagWriter(tmp_path / "no" / "such" / "dir")
    with pytest.raises(BagError, match="does not exist"):
        BagReader(tmp_path / "missing")
    (tmp_path / "plain").mkdir()
    with pytest.raises(BagError, match="not a rosbag2 directory"):
        BagReader(tmp_path / "plain")
    with BagReader(out) as bag, pytest.raises(BagError, match="no topic /y"):
        list(bag.messages(["/y"]))
    with (
        BagWriter(tmp_path / "other") as bag,
        pytest.raises(BagError, match="not in the ROS 2 Jazzy typestore"),
    ):
        bag.add_topic("/z", "my_msgs/msg/Unknown")


def test_damaged_bag_is_a_bag_error(tmp_path):
    out = tmp_path / "bag"
    with BagWriter(out) as bag:
        bag.write(
            "/x",
            "std_msgs/msg/String",
            1,
            serialize(message_class("std_msgs/msg/String")(data="a")),
        )
    (mcap_file,) = out.glob("*.mcap")
    mcap_file.write_bytes(mcap_file.read_bytes()[:40])
    with pytest.raises(BagError):
        with BagReader(out) as bag:
            list(bag.messages())


def test_header_stamp_is_read_without_deserialising():
    data = serialize(_scan(1_700_000_123, 456_789, [1.0]))
    assert header_stamp_ns(data) == 1_700_000_123 * 10**9 + 456_789
    assert has_header("sensor_msgs/msg/LaserScan") and has_header("nav_msgs/msg/OccupancyGrid")
    assert not has_header("geometry_msgs/msg/Twist") and not has_header("no/msg/Such")
    with pytest.raises(BagError):
        header_stamp_ns(b"\x00\x01\x00\x00")


def test_topic_names_and_remaps_are_normalised():
    assert normalise_topic("scan") == "/scan" and normalise_topic("/a/b") == "/a/b"
    assert parse_remaps(["scan:=/front/scan", "/odom:=wheel_odom"]) == {
        "/scan": "/front/scan",
        "/odom": "/wheel_odom",
    }
    for bad in ("scan", "scan:=", ":=x"):
        with pytest.raises(BagError):
            parse_remaps([bad])
    with pytest.raises(BagError, match="not a ROS 2 type name"):
        message_class("LaserScan")
    with pytest.raises(BagError, match="not installed"):
        message_class("no_such_pkg/msg/Thing")


def test_every_bag_tool_picks_its_sensor_topic_by_one_rule():
    image, info, scan = (
        "sensor_msgs/msg/Image",
        "sensor_msgs/msg/CameraInfo",
        "sensor_msgs/msg/LaserScan",
    )
    topics = {
        t: TopicInfo(t, m, 1)
        for t, m in [
            ("/b/image_raw", image),
            ("/cam/image_raw", image),
            ("/a/camera_info", info),
            ("/cam/camera_info", info),
            ("/front", scan),
        ]
    }
    # no default present: the first of the type; a CameraInfo beside the image wins over the
    # first; a named topic is taken as named, normalised
    assert pick_topic(topics, image, "bag", default="/depth/image_raw") == "/b/image_raw"
    assert pick_topic(topics, info, "bag", beside="/cam/image_raw") == "/cam/camera_info"
    assert pick_topic(topics, info, "bag", beside="/b/image_raw") == "/a/camera_info"
    assert pick_topic(topics, image, "bag", named="cam/image_raw") == "/cam/image_raw"
    assert pick_topic(topics, scan, "bag", default="/front") == "/front"
    with pytest.raises(BagError, match=r"bag 'x' has no sensor_msgs/msg/Image topic '/front'"):
        pick_topic(topics, image, "bag 'x'", named="/front")  # there, of another type
    with pytest.raises(
        BagError, match=r"no sensor_msgs/msg/Odometry topic \(it has /a/camera_info \(CameraInfo\)"
    ):
        pick_topic(topics, "sensor_msgs/msg/Odometry", "bag", why="; needed for poses")


# --- the bundled simulator bags ------------------------------------------------------------------


@pytest.mark.parametrize(
    "bag_dir, topics", [(SCAN_BAG, SCAN_TOPICS), (DEPTH_BAG, DEPTH_TOPICS)], ids=["scan", "depth"]
)
def test_bundled_bags_are_small_complete_and_readable_by_both_libraries(bag_dir, topics):
    size = sum(p.stat().st_size for p in bag_dir.iterdir())
    assert size < 6e6, f"{bag_dir.name} is {size / 1e6:.1f} MB; bundled bags must stay small"
    frames = sensor_frames()
    with BagReader(bag_dir) as bag:
        assert {t: i.msgtype for t, i in bag.topics.items()} == topics
        sensor_topic = "/scan" if bag_dir == SCAN_BAG else "/depth/image_raw"
        assert bag.topics[sensor_topic].count == frames == len(np.load(TRUTH_FILE)["stamp_ns"])
        stored = list(bag.messages())
    for m in stored:
        if has_header(m.msgtype):  # the simulator logs messages at their header stamps
            assert header_stamp_ns(m.data) == m.timestamp_ns
    rows = _mcap_messages(bag_dir)
    assert len(rows) == len(stored)
    assert {r[1]: r[0] for r in rows} == topics
    assert all(r[2] == "cdr" for r in rows)


def _first(bag_dir, topic):
    with BagReader(bag_dir) as bag:
        return next(deserialize(m.data, m.msgtype) for m in bag.messages([topic]))


def _first_pose():
    odom = _first(DEPTH_BAG, "/odom")
    q = odom.pose.pose.orientation
    assert (q.x, q.y, q.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)  # the drive starts along +x
    return odom.pose.pose.position.x, odom.pose.pose.position.y, 0.0


def test_first_depth_image_sees_the_door_jamb_at_its_distance_and_the_floor():
    """Frame 0: the wall on the robot's left ends at a door; its end face (the jamb) is square to
    the camera, so every pixel that sees it reads the face's forward distance."""
    image, info = _first(DEPTH_BAG, "/depth/image_raw"), _first(DEPTH_BAG, "/depth/camera_info")
    fx, fy, cx, cy = check_camera_info(info.k, info.width, info.height, image.width, image.height)
    depth = decode_depth_image(
        bytes(image.data),
        image.encoding,
        image.height,
        image.width,
        image.step,
        bool(image.is_bigendian),
    )
    camera = description()["sensors"]
    assert camera["camera_frame"] == image.header.frame_id
    camera_z = camera["camera_z"]  # at base_link's origin, level
    jamb = first_door_jamb(_first_pose())
    d = jamb["x"]
    # where a pixel's ray meets the face's plane: left of the optical axis (-optical x) and height
    v, u = np.indices(depth.shape)
    left = -(u - cx) / fx * d
    height = camera_z - (v - cy) / fy * d
    on_face = (
        (left > jamb["y0"] + 0.01)
        & (left < jamb["y1"] - 0.01)
        & (height > 0.01)
        & (height < jamb["z1"] - 0.01)
    )
    assert on_face.sum() > 200
    np.testing.assert_allclose(depth[on_face], d, atol=0.0015)  # mm encoding
    # the bottom row sees the floor, camera_z below the optical axis
    v = image.height - 1
    assert np.nanmedian(depth[v]) == pytest.approx(camera_z * fy / (v - cy), abs=0.003)


def test_first_scan_sees_the_door_jamb_at_its_distance():
    scan = _first(SCAN_BAG, "/scan")
    assert scan.header.frame_id == description()["sensors"]["laser_frame"]  # at base_link's origin
    jamb = first_door_jamb(_first_pose())
    angles = scan.angle_min + np.arange(len(scan.ranges)) * scan.angle_increment
    left = jamb["x"] * np.tan(angles)
    on_face = (
        (np.abs(angles) < math.pi / 2) & (left > jamb["y0"] + 0.01) & (left < jamb["y1"] - 0.01)
    )
    assert on_face.sum() >= 10
    np.testing.assert_allclose(
        np.asarray(scan.ranges)[on_face], jamb["x"] / np.cos(angles[on_face]), atol=1e-4
    )
