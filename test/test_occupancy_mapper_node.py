"""occupancy_mapper as a real process: the simulator bags replayed through it, bad input sent
live."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from bag_world import (
    DEPTH_BAG,
    DEPTH_BAND,
    SCAN_BAG,
    above,
    description,
    first_door_jamb,
    footprint_distance,
    in_band,
    laser_height,
    selected,
    sensor_frames,
    shrunk,
    world,
)
from conftest import REPO, flatten, spin_until, wait_for_subscribers

from proxmap_ros.bag.codec import deserialize
from proxmap_ros.bag.io import BagReader, header_stamp_ns
from proxmap_ros.bag.replay import ReplayOptions, replay_bag
from proxmap_ros.core import grid as g
from proxmap_ros.core.depth import (
    DepthCameraModel,
    check_camera_info,
    decode_depth_image,
    depth_to_counts,
)
from proxmap_ros.core.laser import LaserModel, scan_to_counts
from proxmap_ros.core.transforms import yaw_from_quaternion
from proxmap_ros.ros.grid_msgs import grid_from_msg

# Best-effort sensor subscriptions (the default) may lose a 51 kB image on a loaded machine; these
# tests are about what the mapper makes of every message, so its inputs are made reliable here.
RELIABLE_INPUTS = {
    "qos.scan.reliability": "reliable",
    "qos.depth_image.reliability": "reliable",
    "qos.camera_info.reliability": "reliable",
}


_ISOLATED = iter(range(10**6))


def _isolated_mapper(start_node, params):
    """A mapper in a namespace and under a node name of its own: another test run on this machine
    may share the ROS domain, and its nodes must neither feed nor answer ours."""
    k = next(_ISOLATED)
    ns, name = f"/mapper_test_{os.getpid()}_{k}", f"occupancy_mapper_{os.getpid()}_{k}"
    proc = start_node(
        "occupancy_mapper",
        params={**params, **RELIABLE_INPUTS},
        remaps={"__ns": ns, "__node": name},
    )
    return proc, ns, name


def _replay_through_mapper(start_node, context, tmp_path, bag_dir, sensor_topic, params):
    mapper, ns, _ = _isolated_mapper(start_node, params)
    out = tmp_path / "grids"
    with BagReader(bag_dir) as bag:
        remap = {t: ns + t for t in bag.topics}
    # lock-step with a generous wait: this test is about what the grids hold, not how fast they
    # come (a cold first frame on a busy CI machine once took longer than the default 2 s)
    result = replay_bag(
        bag_dir,
        out,
        ReplayOptions(rate=0, remap=remap, record=[f"{ns}/proxmap/observed"], pace_timeout_s=15.0),
        context=context,
    )
    assert mapper.proc.poll() is None, mapper.stop()
    result.mapper_log = mapper.stop()
    with BagReader(bag_dir) as bag:
        sensor_stamps = [header_stamp_ns(m.data) for m in bag.messages([sensor_topic])]
        poses = {}
        for m in bag.messages(["/odom"]):
            odom = deserialize(m.data, m.msgtype)
            q = odom.pose.pose.orientation
            poses[header_stamp_ns(m.data)] = (
                odom.pose.pose.position.x,
                odom.pose.pose.position.y,
                yaw_from_quaternion(q.x, q.y, q.z, q.w),
            )
    with BagReader(out) as bag:
        grids = [deserialize(m.data, m.msgtype) for m in bag.messages([f"{ns}/proxmap/observed"])]
    result.recorded = {t[len(ns) :]: n for t, n in result.recorded.items()}
    return result, sensor_stamps, poses, grids


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def _check_counts(grids, expected_by_stamp):
    """Each grid carries exactly the counts the core functions give for its input message: the
    node and the simulator's truth file (tested against the same functions in test_sim_bags) share
    one code path."""
    for msg in grids:
        wire, _ = grid_from_msg(msg)
        np.testing.assert_array_equal(
            g.decode_counts(wire, strict=True), expected_by_stamp[_stamp(msg)]
        )


def _check_grids_against_world(
    grids, sensor_stamps, poses, sees, hides_floor, ahead_free, wedge_free
):
    """The grids against the simulator world the bag was rendered from.

    ``sees``: the height band (lo, hi) of what the sensor calls an obstacle; ``hides_floor``: the
    band of primitives no free cell may lie inside; ``ahead_free``: (up to x, least fraction) of
    the floor straight ahead in frame 0 that must be free; ``wedge_free``: the least free fraction
    of the floor between the robot and the door jamb in frame 0.
    """
    stamps = [_stamp(m) for m in grids]
    # one grid per input message, each with its input's stamp
    assert sorted(stamps) == sensor_stamps
    res = g.PROXIMAL_GRID.resolution
    obstacles = selected(world(), in_band(*sees))
    solid = shrunk(selected(world(), in_band(*hides_floor)), res)
    # door lintels, the lamp shade, table tops above a laser: what the sensor sees over or under
    overhangs = shrunk(selected(world(), above(sees[1])), 2 * res)
    occupied_hits = occupied_total = free_wrong = free_total = seen_under = 0
    for msg, stamp in zip(grids, stamps):
        assert msg.header.frame_id == "base_link"
        wire, geometry = grid_from_msg(msg)
        assert geometry.matches(g.PROXIMAL_GRID)
        classes = g.prob_to_class(g.decode_prob(wire))
        occupied, free = classes == g.OCCUPIED, classes == g.FREE
        near_obstacle = footprint_distance(obstacles, poses[stamp]) <= 2 * res
        occupied_hits += (occupied & near_obstacle).sum()
        occupied_total += occupied.sum()
        free_wrong += (free & (footprint_distance(solid, poses[stamp]) == 0)).sum()
        free_total += free.sum()
        under = (footprint_distance(overhangs, poses[stamp]) == 0) & ~near_obstacle
        assert not (occupied & under).any(), "nothing under an overhang may be occupied"
        seen_under += (under & ~(classes == g.UNKNOWN)).sum()
    assert occupied_total > 0 and free_total > 0
    assert occupied_hits / occupied_total > 0.99, (
        "occupied cells must lie on the world's obstacles"
    )
    assert free_wrong / free_total < 0.005, "free cells must not lie inside obstacles"
    assert seen_under > 0, "the test needs the floor under an overhang in view"

    # frame 0: the wall on the left is interrupted by a door, and the wall's end beyond the door
    # (its jamb) faces the robot: occupied at its distance, the floor on the rays to it clear
    first = grids[stamps.index(sensor_stamps[0])]
    wire, geometry = grid_from_msg(first)
    classes = g.prob_to_class(g.decode_prob(wire))
    pose = poses[sensor_stamps[0]]
    jamb = first_door_jamb(pose)
    xs, ys = geometry.cell_centers()
    face = (np.abs(xs - jamb["x"]) <= res) & (ys > jamb["y0"] + res) & (ys < jamb["y1"] - res)
    rows = np.unique(np.nonzero(face)[0])
    assert len(rows) >= 4 and all((classes[r][face[r]] == g.OCCUPIED).any() for r in rows), (
        f"the jamb {jamb['x']:.3f} m ahead must be occupied across its face"
    )
    slope = ys / np.maximum(xs, 1e-9)
    wedge = (
        (xs > 0.2)
        & (xs < jamb["x"] - 2 * res)
        & (slope > (jamb["y0"] + res) / jamb["x"])
        & (slope < (jamb["y1"] - res) / jamb["x"])
    )
    assert wedge.sum() > 100 and not (classes[wedge] == g.OCCUPIED).any()
    assert (classes[wedge] == g.FREE).mean() >= wedge_free
    # straight ahead the world is clear to the grid's end (the next obstacle is 5.9 m away)
    ahead = (xs > 0.5) & (np.abs(ys) < 0.1)
    assert (footprint_distance(obstacles, pose)[ahead] > 2 * res).all()
    assert not (classes[ahead] == g.OCCUPIED).any()
    up_to, fraction = ahead_free
    assert (classes[ahead & (xs < up_to)] == g.FREE).mean() >= fraction


def test_scan_bag_replays_into_the_truth_grids(start_node, context, tmp_path):
    # as the truth file and the demo
    fov = math.radians(description()["settings"]["truth_laser_fov_deg"])
    result, stamps, poses, grids = _replay_through_mapper(
        start_node, context, tmp_path, SCAN_BAG, "/scan", {"input": "scan", "laser.fov": fov}
    )
    assert (
        result.recorded["/proxmap/observed"] == len(stamps) == sensor_frames()
        and result.pace_timeouts == 0
    ), (result, result.mapper_log)
    expected = {}
    with BagReader(SCAN_BAG) as bag:
        for m in bag.messages(["/scan"]):
            s = deserialize(m.data, m.msgtype)
            expected[_stamp(s)] = scan_to_counts(
                np.asarray(s.ranges),
                s.angle_min,
                s.angle_max,
                s.angle_increment,
                s.range_min,
                s.range_max,
                LaserModel(fov=fov),
            )
    _check_counts(grids, expected)
    height = laser_height()
    # beams pass through everything except what stands at the laser's height
    _check_grids_against_world(
        grids,
        stamps,
        poses,
        sees=(height, height),
        hides_floor=(height, height),
        ahead_free=(5.0, 1.0),
        wedge_free=1.0,
    )


def test_depth_bag_replays_into_the_truth_grids(start_node, context, tmp_path):
    result, stamps, poses, grids = _replay_through_mapper(
        start_node, context, tmp_path, DEPTH_BAG, "/depth/image_raw", {"input": "depth"}
    )
    assert (
        result.recorded["/proxmap/observed"] == len(stamps) == sensor_frames()
        and result.pace_timeouts == 0
    ), (result, result.mapper_log)
    expected = {}
    with BagReader(DEPTH_BAG) as bag:
        info = deserialize(
            next(bag.messages(["/depth/camera_info"])).data, "sensor_msgs/msg/CameraInfo"
        )
        for m in bag.messages(["/depth/image_raw"]):
            image = deserialize(m.data, m.msgtype)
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
            expected[_stamp(image)] = depth_to_counts(depth, fx, fy, cx, cy, DepthCameraModel())
    _check_counts(grids, expected)
    # obstacles are points between the floor band and max_obstacle_height; the floor is hidden only
    # by what stands on it (the camera sees the floor under a table top); image rows sample the
    # floor more sparsely than a cell beyond ~1.5 m, so the free fractions are lower bounds
    _check_grids_against_world(
        grids,
        stamps,
        poses,
        sees=DEPTH_BAND,
        hides_floor=(DEPTH_BAND[0], DEPTH_BAND[0]),
        ahead_free=(1.5, 0.7),
        wedge_free=0.6,
    )


# --- bad input, live -------------------------------------------------------------------------


class Probe:
    """Publishes into the mapper and collects its grids and diagnostics."""

    def __init__(self, node, inputs, ns, mapper_name):
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import OccupancyGrid

        self.node = node
        self.mapper_name = mapper_name
        self.pubs = {
            topic: node.create_publisher(msgtype, f"{ns}/{topic}", 10)
            for topic, msgtype in inputs.items()
        }
        self.grids: dict[int, object] = {}
        self.diagnostics: dict[str, str] = {}
        self.grid_sub = node.create_subscription(
            OccupancyGrid, f"{ns}/proxmap/observed", self._on_grid, 10
        )
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_grid(self, msg):
        self.grids[msg.header.stamp.sec] = msg

    def _on_diag(self, msg):
        for status in msg.status:
            if status.name == self.mapper_name:
                self.diagnostics = {kv.key: kv.value for kv in status.values}

    def wait_ready(self):
        for pub in self.pubs.values():
            assert wait_for_subscribers(self.node, pub), (
                f"mapper never subscribed {pub.topic_name}"
            )
        # the grids are volatile: our subscription must be matched before the first one is sent
        assert spin_until(self.node, lambda: self.grid_sub.get_publisher_count() >= 1), (
            "no grid publisher matched"
        )

    def expect_grid(self, sec, timeout=10.0) -> bool:
        return spin_until(self.node, lambda: sec in self.grids, timeout)

    def expect_drops(self, expected: dict[str, int], timeout=10.0) -> bool:
        def done():
            return all(self.diagnostics.get(f"dropped.{k}") == str(v) for k, v in expected.items())

        return spin_until(self.node, done, timeout)


def _scan(sec, n=181, increment=math.radians(1.0), value=2.0):
    from sensor_msgs.msg import LaserScan

    msg = LaserScan()
    msg.header.stamp.sec = sec
    msg.header.frame_id = "laser"
    msg.angle_min = -math.radians(90.0)
    msg.angle_increment = increment
    msg.angle_max = msg.angle_min + (n - 1) * math.radians(1.0)
    msg.range_min, msg.range_max = 0.05, 20.0
    msg.ranges = [value] * n
    return msg


def test_bad_scans_are_dropped_counted_and_the_next_scan_works(start_node, ros_node):
    from sensor_msgs.msg import LaserScan

    mapper, ns, name = _isolated_mapper(
        start_node, {"input": "scan", "grid.size": 128, "grid.extent": 4.0}
    )
    probe = Probe(ros_node, {"scan": LaserScan}, ns, name)
    probe.wait_ready()
    send = probe.pubs["scan"].publish
    bad_cases = [
        ("angle_increment", _scan(11, increment=0.0)),
        ("ranges_length", _scan(12, n=181)),  # filled below with the wrong count
        ("all_invalid", _scan(13, value=float("nan"))),
        ("no_returns", _scan(14, value=float("inf"))),  # a blinded laser, not a free room
        ("too_many_beams", _scan(15, n=8193)),
    ]
    bad_cases[1][1].ranges = [2.0] * 90
    send(_scan(1))
    assert probe.expect_grid(1), mapper.stop()
    first = probe.grids[1]
    assert (first.info.width, first.info.height) == (128, 128)
    assert first.info.resolution == pytest.approx(4.0 / 128)
    assert first.header.frame_id == "base_link"
    for k, (reason, bad) in enumerate(bad_cases):
        send(bad)
        send(_scan(2 + k))
        assert probe.expect_grid(2 + k), f"no grid after the '{reason}' scan"
    assert probe.expect_drops(
        {
            "angle_increment": 1,
            "ranges_length": 1,
            "all_invalid": 1,
            "no_returns": 1,
            "too_many_beams": 1,
        }
    ), probe.diagnostics
    assert not {11, 12, 13, 14, 15} & set(probe.grids)
    assert probe.diagnostics["dropped_total"] == "5"
    # a status published just before the last grid may arrive after it: wait for the one after
    assert spin_until(ros_node, lambda: probe.diagnostics.get("messages_out") == "6"), (
        probe.diagnostics
    )
    assert float(probe.diagnostics["processing_p50_ms"]) > 0
    output = mapper.stop()
    assert "dropped a message" in output and "angle_increment" in output


def _info(sec, width=240, height=180, f=120.0):
    from sensor_msgs.msg import CameraInfo

    msg = CameraInfo()
    msg.header.stamp.sec = sec
    msg.width, msg.height = width, height
    msg.k = [f, 0.0, (width - 1) / 2, 0.0, f, (height - 1) / 2, 0.0, 0.0, 1.0]
    return msg


def _image(sec, width=240, height=180, encoding="16UC1", depth_m=1.5, short=False):
    from sensor_msgs.msg import Image

    msg = Image()
    msg.header.stamp.sec = sec
    msg.width, msg.height, msg.encoding = width, height, encoding
    if encoding == "32FC1":
        pixels = np.full((height, width), depth_m, dtype="<f4")
    else:
        pixels = np.full((height, width), int(depth_m * 1000), dtype="<u2")
    msg.step = width * pixels.itemsize
    data = pixels.tobytes()
    msg.data = data[: len(data) // 2] if short else data
    return msg


def test_bad_depth_input_is_dropped_counted_and_the_next_image_works(start_node, ros_node):
    from sensor_msgs.msg import CameraInfo, Image

    mapper, ns, name = _isolated_mapper(start_node, {"input": "depth"})
    probe = Probe(ros_node, {"depth/image_raw": Image, "depth/camera_info": CameraInfo}, ns, name)
    probe.wait_ready()
    image, info = probe.pubs["depth/image_raw"].publish, probe.pubs["depth/camera_info"].publish

    # before any CameraInfo: 9 waits for one and is replaced by 10, which waits; CameraInfo 1 is
    # not 10's, so 10 goes too; the image of 1 then works
    image(_image(9))
    image(_image(10))
    assert probe.expect_drops({"camera_info_missing": 1}), probe.diagnostics
    info(_info(1))
    assert probe.expect_drops({"camera_info_missing": 2}), probe.diagnostics
    image(_image(1))
    assert probe.expect_grid(1), mapper.stop()
    cases = [
        ("encoding", lambda s: image(_image(s, encoding="rgb8"))),
        ("size_mismatch", lambda s: image(_image(s, width=120, height=90))),
        ("image_size", lambda s: image(_image(s, short=True))),
        ("all_invalid", lambda s: image(_image(s, encoding="32FC1", depth_m=float("nan")))),
        ("image_too_large", lambda s: image(_image(s, width=1281, height=720))),
        # a garbage K is refused on arrival; the image is mapped with the last good one
        ("camera_info", lambda s: (info(_info(s, f=0.0)), image(_image(s)))),
        ("camera_info", lambda s: (info(_info(s, f=1e-30)), image(_image(s)))),
    ]
    for k, (reason, send_bad) in enumerate(cases):
        send_bad(20 + k)
        info(_info(2 + k))
        image(_image(2 + k))
        assert probe.expect_grid(2 + k), f"no grid after the '{reason}' image"
    assert probe.expect_drops(
        {
            "camera_info_missing": 2,
            "encoding": 1,
            "size_mismatch": 1,
            "image_size": 1,
            "all_invalid": 1,
            "image_too_large": 1,
            "camera_info": 2,
        }
    ), probe.diagnostics
    assert not set(range(20, 25)) & set(probe.grids) and not {9, 10} & set(probe.grids)
    assert {25, 26} <= set(probe.grids)
    # a wall 1.5 m ahead at 0.5 m camera height: occupied cells at x = 1.5 m
    wire, geometry = grid_from_msg(probe.grids[1])
    classes = g.prob_to_class(g.decode_prob(wire))
    _, j, _ = geometry.world_to_cell(1.5, 0.0)
    assert (classes[:, int(j) - 1 : int(j) + 2] == g.OCCUPIED).sum() > 50
    assert not (classes[:, int(j) + 2 :] == g.OCCUPIED).any()


def test_an_image_that_overtakes_its_first_camera_info_waits_for_it(start_node, ros_node):
    from sensor_msgs.msg import CameraInfo, Image

    mapper, ns, name = _isolated_mapper(start_node, {"input": "depth"})
    probe = Probe(ros_node, {"depth/image_raw": Image, "depth/camera_info": CameraInfo}, ns, name)
    probe.wait_ready()
    probe.pubs["depth/image_raw"].publish(_image(5))
    # the image is held, neither mapped nor dropped, until its CameraInfo comes
    assert spin_until(ros_node, lambda: probe.diagnostics.get("messages_in") == "0")
    assert not probe.grids
    probe.pubs["depth/camera_info"].publish(_info(5))
    assert probe.expect_grid(5), mapper.stop()
    assert spin_until(ros_node, lambda: probe.diagnostics.get("messages_out") == "1")
    assert probe.diagnostics["dropped_total"] == "0"


def test_bad_parameters_stop_the_node_with_one_line(start_node):
    proc = start_node("occupancy_mapper", params={"input": "lidar"})
    code, output = proc.wait(timeout=30)
    assert code == 2
    assert "input" in output and "scan, depth" in output and "Traceback" not in output


# --- shipped configuration -------------------------------------------------------------------


def test_config_file_lists_every_parameter_with_the_nodes_defaults(context):
    import yaml

    from proxmap_ros.nodes.occupancy_mapper import OccupancyMapperNode

    text = (REPO / "config" / "occupancy_mapper.yaml").read_text()
    shipped = flatten(yaml.safe_load(text)["occupancy_mapper"]["ros__parameters"])
    declared = {}
    for mode in ("depth", "scan"):
        node = OccupancyMapperNode(context=context, input=mode)
        try:
            for name in node.list_parameters([], 0).names:
                # autostart is the lifecycle base's (launch sets it), not a mapper setting
                skip = ("use_sim_time", "start_type_description_service", "input", "autostart")
                if name not in skip:
                    declared[name] = node.get_parameter(name).value
        finally:
            node.destroy_node()
    assert shipped.pop("input") == "depth"
    # laser.fov is left out of the file on purpose: it comes with the input's model (inputs.py)
    assert "laser.fov" not in shipped and declared.pop("laser.fov") == 0.0
    assert set(shipped) == set(declared)
    for name, value in declared.items():
        assert (
            shipped[name] == pytest.approx(value)
            if isinstance(value, float)
            else shipped[name] == value
        ), name


def test_launch_file_compiles():
    from proxmap_ros.launch_plan import chain_nodes

    source = (REPO / "launch" / "proxmap.launch.py").read_text()
    compile(source, "proxmap.launch.py", "exec")
    # what it starts: the plan's
    assert "chain_nodes(" in source and "executable=spec.executable" in source
    for spec in chain_nodes({}):
        assert (Path(sys.executable).parent / spec.executable).exists(), spec.executable
