"""Simulator bags: real rosbag2 MCAP files whose messages decode to what the truth file says."""

from __future__ import annotations

import json

import numpy as np
import pytest

from proxmap_ros.bag.codec import deserialize
from proxmap_ros.bag.io import BagError, BagReader
from proxmap_ros.core.depth import check_camera_info, decode_depth_image, depth_to_counts
from proxmap_ros.core.transforms import yaw_from_quaternion
from proxmap_ros.sim.simbags import SimBagSettings, make_sim_bags

SHORT = SimBagSettings(duration_s=1.0, name="t")


@pytest.fixture(scope="module")
def sim_bags(tmp_path_factory):
    out = tmp_path_factory.mktemp("simbags")
    return out, make_sim_bags(out, SHORT)


def test_bags_hold_the_sensor_topics_at_their_rates(sim_bags):
    _, paths = sim_bags
    with BagReader(paths["depth"]) as bag:
        topics = bag.topics
        assert topics["/depth/image_raw"].msgtype == "sensor_msgs/msg/Image"
        assert topics["/depth/image_raw"].count == 10 and topics["/depth/camera_info"].count == 10
        assert topics["/odom"].count == 20 and "/plan" in topics and "/cmd_vel_nav" in topics
    with BagReader(paths["scan"]) as bag:
        scans = [deserialize(m.data, m.msgtype) for m in bag.messages(["/scan"])]
    assert len(scans) == 10 and scans[0].header.frame_id == "laser"
    assert len(scans[0].ranges) == SHORT.laser_beams
    # a closed room: nearly every beam hits
    assert np.isfinite(np.asarray(scans[0].ranges)).mean() > 0.9


def test_bags_carry_the_sensor_mounts_on_tf_static_as_the_mapper_defaults(sim_bags):
    from proxmap_ros.bag.frames import static_tree
    from proxmap_ros.core.depth import DepthCameraModel
    from proxmap_ros.core.laser import LaserModel
    from proxmap_ros.core.tf_tree import MountResolver, laser_mount

    _, paths = sim_bags
    with BagReader(paths["depth"]) as bag:
        assert (
            bag.topics["/tf_static"].count == 1
            and bag.topics["/tf_static"].msgtype == "tf2_msgs/msg/TFMessage"
        )
    optical = static_tree(paths["depth"]).lookup("base_link", "camera_depth_optical_frame")
    np.testing.assert_allclose(optical, DepthCameraModel().base_from_optical(), atol=1e-12)
    laser = laser_mount(static_tree(paths["scan"]).lookup("base_link", "laser"))
    assert (laser.x, laser.y, laser.yaw, laser.upside_down) == (0.0, 0.0, 0.0, False)
    # the mapper's lookup finds both frames: no "no transform" warning, the same models as the
    # defaults
    for kind, model, frame in (
        ("depth", DepthCameraModel(), "camera_depth_optical_frame"),
        ("scan", LaserModel(), "laser"),
    ):
        resolver = MountResolver("base_link", model, "laser" if kind == "scan" else "camera", True)
        resolver.add(static_tree(paths[kind]).transforms())
        mount = resolver.resolve(frame)
        assert mount.problem is None and "tf_static" in mount.source


def test_depth_messages_decode_to_the_truth_inputs(sim_bags):
    _, paths = sim_bags
    truth = np.load(paths["truth"])
    with BagReader(paths["depth"]) as bag:
        msgs = {}
        for m in bag.messages(["/depth/image_raw", "/depth/camera_info"]):
            msgs.setdefault(m.topic, []).append(deserialize(m.data, m.msgtype))
    image, info = msgs["/depth/image_raw"][3], msgs["/depth/camera_info"][3]
    assert image.encoding == "16UC1" and image.header.frame_id == "camera_depth_optical_frame"
    stamp = image.header.stamp.sec * 10**9 + image.header.stamp.nanosec
    assert stamp == truth["stamp_ns"][3]
    fx, fy, cx, cy = check_camera_info(info.k, info.width, info.height, image.width, image.height)
    depth = decode_depth_image(
        bytes(image.data),
        image.encoding,
        image.height,
        image.width,
        image.step,
        bool(image.is_bigendian),
    )
    assert np.nanmin(depth) > 0.1 and np.isfinite(depth).mean() > 0.95
    np.testing.assert_array_equal(depth_to_counts(depth, fx, fy, cx, cy), truth["depth_input"][3])
    # the fused target knows more than the one view
    assert (truth["depth_target"][3] != 0).sum() > (truth["depth_input"][3] != 0).sum()
    assert truth["laser_target"].shape == (10, 256, 256)


def test_odometry_follows_a_collision_free_path(sim_bags):
    _, paths = sim_bags
    truth = np.load(paths["truth"])
    with BagReader(paths["depth"]) as bag:
        odom = [deserialize(m.data, m.msgtype) for m in bag.messages(["/odom"])]
    assert odom[0].header.frame_id == "odom" and odom[0].child_frame_id == "base_link"
    p = odom[2].pose.pose  # odom at 20 Hz: message 2 is sensor frame 1
    q = p.orientation
    assert (p.position.x, p.position.y, yaw_from_quaternion(q.x, q.y, q.z, q.w)) == pytest.approx(
        tuple(truth["pose"][1]), abs=1e-9
    )
    # every pose is a reachable position of the true free-space map
    free, res, origin = truth["free_free"], float(truth["free_resolution"]), truth["free_origin"]
    cols = np.floor((truth["pose"][:, 0] - origin[0]) / res).astype(int)
    rows = np.floor((truth["pose"][:, 1] - origin[1]) / res).astype(int)
    assert free[rows, cols].all()
    world = json.loads(paths["world"].read_text())
    assert world["world"]["room_id"] == SHORT.room and world["path"]["length_m"] > 3.0


def test_bags_made_twice_are_the_same_bytes(sim_bags, tmp_path):
    out, _ = sim_bags
    make_sim_bags(tmp_path, SHORT)
    made = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert made and made == sorted(
        p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file()
    )
    for name in made:
        assert (out / name).read_bytes() == (tmp_path / name).read_bytes(), name


def test_existing_bags_are_refused_unless_forced(sim_bags):
    out, _ = sim_bags
    with pytest.raises(BagError, match="already exists"):
        make_sim_bags(out, SHORT)


def test_scans_map_to_the_truth_inputs_with_the_datasets_field_of_view(sim_bags):
    import math

    from proxmap_ros.core.laser import LaserModel, scan_to_counts

    _, paths = sim_bags
    truth = np.load(paths["truth"])
    with BagReader(paths["scan"]) as bag:
        scans = [deserialize(m.data, m.msgtype) for m in bag.messages(["/scan"])]
    for k in (0, 7):
        s = scans[k]
        counts = scan_to_counts(
            np.asarray(s.ranges),
            s.angle_min,
            s.angle_max,
            s.angle_increment,
            s.range_min,
            s.range_max,
            LaserModel(fov=math.radians(SHORT.truth_laser_fov_deg)),
        )
        np.testing.assert_array_equal(counts, truth["laser_input"][k])


# --- the bundled bags (bags/sim_living_*) --------------------------------------------------------


def test_the_bundled_world_file_gives_back_the_simulator_world():
    from bag_world import WORLD_FILE

    from proxmap_ros.sim.world_file import world_from_description
    from proxmap_ros.sim.world import make_world

    description = json.loads(WORLD_FILE.read_text())
    world = world_from_description(description)
    st = description["settings"]
    rebuilt = make_world(st["domain"], st["room"], st["seed"], st.get("world_version", 1))
    assert world.digest() == description["world"]["digest"] == rebuilt.digest()
    assert (
        world.box_kinds.count("lintel") >= 1 and world.ceiling == description["world"]["ceiling"]
    )


def test_the_bundled_truth_is_what_the_mapper_makes_of_the_bundled_bags():
    """``<name>_truth.npz`` holds the occupancy_mapper's counts (depth defaults; laser with the
    truth's field of view) for every frame of the bundled bags. After a change to the counting,
    regenerate the bags: ``proxmap bags make --force``."""
    import math

    from bag_world import DEPTH_BAG, SCAN_BAG, TRUTH_FILE, description

    from proxmap_ros.core.depth import DepthCameraModel
    from proxmap_ros.core.laser import LaserModel, scan_to_counts

    truth = np.load(TRUTH_FILE)
    stale = (
        "bags/sim_living_truth.npz is stale for {}: regenerate with 'proxmap bags make --force'"
    )
    fov = math.radians(description()["settings"]["truth_laser_fov_deg"])
    with BagReader(SCAN_BAG) as bag:
        scans = [deserialize(m.data, m.msgtype) for m in bag.messages(["/scan"])]
    assert [s.header.stamp.sec * 10**9 + s.header.stamp.nanosec for s in scans] == truth[
        "stamp_ns"
    ].tolist()
    for k, s in enumerate(scans):
        counts = scan_to_counts(
            np.asarray(s.ranges),
            s.angle_min,
            s.angle_max,
            s.angle_increment,
            s.range_min,
            s.range_max,
            LaserModel(fov=fov),
        )
        same = np.array_equal(counts, truth["laser_input"][k])
        assert same, stale.format(f"laser frame {k}")
    with BagReader(DEPTH_BAG) as bag:
        info = deserialize(
            next(bag.messages(["/depth/camera_info"])).data, "sensor_msgs/msg/CameraInfo"
        )
        images = [deserialize(m.data, m.msgtype) for m in bag.messages(["/depth/image_raw"])]
    assert [i.header.stamp.sec * 10**9 + i.header.stamp.nanosec for i in images] == truth[
        "stamp_ns"
    ].tolist()
    model = DepthCameraModel()
    for k, image in enumerate(images):
        fx, fy, cx, cy = check_camera_info(
            info.k, info.width, info.height, image.width, image.height
        )
        depth = decode_depth_image(
            bytes(image.data),
            image.encoding,
            image.height,
            image.width,
            image.step,
            bool(image.is_bigendian),
        )
        same = np.array_equal(
            depth_to_counts(depth, fx, fy, cx, cy, model), truth["depth_input"][k]
        )
        assert same, stale.format(f"depth frame {k}")
