"""``proxmap calibrate-depth``: the mount recovered from the floor, on the bundled depth bag (0.5
m,
level) and on a rendered tilted camera (1.35 m, 15 degrees down, as real hand-held frames); the
mapper's floor check tells the two apart when the mount is left at its defaults."""

from __future__ import annotations

import math

import numpy as np
import pytest
from bag_world import DEPTH_BAG, world
from test_real_bags import _proxmap

from proxmap_ros.core.depth import (
    FLOOR_CHECK_FRAMES,
    DepthCameraModel,
    FloorCheck,
    check_camera_info,
    decode_depth_image,
    lower_image_obstacle_share,
)
from proxmap_ros.core.floor_plane import fit_floor, mount_from_floor
from proxmap_ros.core.transforms import OPTICAL_FROM_BODY, rotation_rpy

TILTED = (0.1, 0.0, 1.35, math.radians(2.0), math.radians(15.0), 0.0)  # x, y, z, roll, pitch, yaw


def _tilted_bag(path, frames=4):
    """A depth bag rendered from the bundled drive's first poses with the camera at ``TILTED``."""
    from bag_world import TRUTH_FILE

    from proxmap_ros.bag.codec import serialize
    from proxmap_ros.bag.io import BagWriter
    from proxmap_ros.sim.render import CameraSpec, Renderer
    from proxmap_ros.sim.simbags import EPOCH_NS, camera_info_msg, depth_to_mm, image_msg

    spec = CameraSpec(160, 120, 90.0)
    renderer = Renderer(world())
    poses = np.load(TRUTH_FILE)["pose"][: frames * 5 : 5]
    with BagWriter(path) as bag:
        for k, pose in enumerate(poses):
            t = EPOCH_NS + k * 100_000_000
            mm = depth_to_mm(renderer.depth_image(tuple(pose), TILTED, spec))
            bag.write(
                "/camera/depth/camera_info",
                "sensor_msgs/msg/CameraInfo",
                t,
                serialize(camera_info_msg(t, spec)),
            )
            bag.write(
                "/camera/depth/image_rect_raw",
                "sensor_msgs/msg/Image",
                t,
                serialize(image_msg(t, mm)),
            )
    return path


def test_the_floor_normal_gives_back_height_pitch_and_roll():
    for roll, pitch in ((0.0, 0.0), (0.05, 0.3), (-0.1, -0.2)):
        # yaw does not matter
        up_body = rotation_rpy(roll, pitch, 0.7).T @ np.array([0.0, 0.0, 1.0])
        h, p, r = mount_from_floor(OPTICAL_FROM_BODY @ up_body, 1.2)
        assert (h, p, r) == (1.2, pytest.approx(pitch, abs=1e-9), pytest.approx(roll, abs=1e-9))


def test_a_wall_in_front_is_not_taken_for_the_floor():
    rng = np.random.default_rng(0)
    # optical z = 1.5
    wall = np.stack([rng.uniform(-1, 1, 3000), rng.uniform(-1, 0.4, 3000), np.full(3000, 1.5)], 1)
    # 0.5 m below
    floor = np.stack([rng.uniform(-1, 1, 800), np.full(800, 0.5), rng.uniform(0.5, 1.4, 800)], 1)
    fit = fit_floor(np.concatenate([wall, floor]), rng)
    assert fit is not None and fit.height == pytest.approx(0.5, abs=1e-6) and abs(fit.pitch) < 1e-6


def test_calibrate_depth_recovers_the_bundled_level_camera(tmp_path):
    rc, out, err = _proxmap(
        "calibrate-depth", DEPTH_BAG, "--frames", "8", "--json", tmp_path / "r.json"
    )
    assert rc == 0, err
    import json

    r = json.loads((tmp_path / "r.json").read_text())
    assert r["frames_used"] >= 6
    assert r["height"] == pytest.approx(0.5, abs=0.02)
    assert abs(math.degrees(r["pitch"])) < 1.0 and abs(math.degrees(r["roll"])) < 1.0
    assert "-p camera.z:=0.500" in out and "camera.pitch:" in out and "ros__parameters:" in out


def test_calibrate_depth_recovers_a_tilted_camera_and_the_defaults_trip_the_floor_check(tmp_path):
    bag = _tilted_bag(tmp_path / "tilted")
    rc, out, err = _proxmap("calibrate-depth", bag, "--json", tmp_path / "r.json")
    assert rc == 0, err
    import json

    r = json.loads((tmp_path / "r.json").read_text())
    assert r["image_topic"] == "/camera/depth/image_rect_raw" and r["frames_used"] == 4
    assert r["height"] == pytest.approx(1.35, abs=0.03)
    assert math.degrees(r["pitch"]) == pytest.approx(15.0, abs=1.0)
    assert math.degrees(r["roll"]) == pytest.approx(2.0, abs=1.0)

    # the floor check: the tilted frames read with the defaults land as obstacle, with the
    # calibrated mount as floor; the bundled drive with its own (right) mount stays quiet
    from proxmap_ros.bag.io import BagReader, typestore

    store = typestore()
    with BagReader(bag) as reader:
        msgs = [store.deserialize_cdr(m.data, m.msgtype) for m in reader.messages()]
    info, image = msgs[0], msgs[1]
    fx, fy, cx, cy = check_camera_info(info.k, info.width, info.height, image.width, image.height)
    depth = decode_depth_image(
        bytes(image.data), image.encoding, image.height, image.width, image.step, False
    )
    wrong, _ = lower_image_obstacle_share(depth, fx, fy, cx, cy, DepthCameraModel())
    right, _ = lower_image_obstacle_share(
        depth,
        fx,
        fy,
        cx,
        cy,
        DepthCameraModel(x=0.1, z=r["height"], pitch=r["pitch"], roll=r["roll"]),
    )
    assert wrong > 0.9 and right < 0.3, (wrong, right)
    check = FloorCheck()
    problems = [check.add(wrong, 100) for _ in range(FLOOR_CHECK_FRAMES)]
    assert problems[:-1] == [None] * (FLOOR_CHECK_FRAMES - 1) and "calibrate-depth" in problems[-1]


def test_the_bundled_drive_never_trips_the_floor_check():
    from proxmap_ros.bag.io import BagReader, typestore

    store = typestore()
    info, shares, check, problems = None, [], FloorCheck(), []
    with BagReader(DEPTH_BAG) as reader:
        for m in reader.messages(["/depth/camera_info", "/depth/image_raw"]):
            msg = store.deserialize_cdr(m.data, m.msgtype)
            if m.topic.endswith("camera_info"):
                info = msg
                continue
            fx, fy, cx, cy = check_camera_info(
                info.k, info.width, info.height, msg.width, msg.height
            )
            depth = decode_depth_image(
                bytes(msg.data), msg.encoding, msg.height, msg.width, msg.step, False
            )
            share = lower_image_obstacle_share(depth, fx, fy, cx, cy)
            shares.append(share[0])
            problems.append(check.add(*share))
    windows = np.convolve(shares, np.ones(FLOOR_CHECK_FRAMES) / FLOOR_CHECK_FRAMES, "valid")
    assert not any(problems) and windows.max() <= 0.3, windows.max()


def test_a_bag_without_a_depth_image_names_what_it_has(tmp_path):
    from test_real_bags import _string_bag

    bag, _ = _string_bag(tmp_path / "nodepth", n=3)
    rc, _, err = _proxmap("calibrate-depth", bag)
    assert rc == 2 and "no sensor_msgs/msg/Image topic" in err and "/s (String)" in err, err
    assert "Traceback" not in err


def test_the_mapper_node_warns_on_diagnostics_when_the_floor_lands_as_obstacle(
    start_node, ros_node
):
    """Live: a camera whose lower image never meets the floor the mount puts it on (a flat surface
    1.5 m ahead, read from the default 0.5 m level mount, lies 0.1-0.6 m under the floor plane)."""
    from sensor_msgs.msg import CameraInfo, Image
    from test_occupancy_mapper_node import Probe, _image, _info, _isolated_mapper

    mapper, ns, name = _isolated_mapper(start_node, {"input": "depth"})
    probe = Probe(ros_node, {"depth/image_raw": Image, "depth/camera_info": CameraInfo}, ns, name)
    probe.wait_ready()
    probe.pubs["depth/camera_info"].publish(_info(1))
    for sec in range(1, FLOOR_CHECK_FRAMES + 2):
        probe.pubs["depth/image_raw"].publish(_image(sec))
        assert probe.expect_grid(sec), mapper.stop()
    from conftest import spin_until

    assert spin_until(
        ros_node, lambda: probe.diagnostics.get("floor_check", "").startswith("100%")
    ), probe.diagnostics.get("floor_check")
    assert "calibrate-depth" in mapper.stop()
