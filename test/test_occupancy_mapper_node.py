"""occupancy_mapper as a real process: sample bags replayed through it, bad input sent live."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
import rclpy

from proxmap_ros.bag.codec import deserialize
from proxmap_ros.bag.io import BagReader, header_stamp_ns
from proxmap_ros.bag.replay import ReplayOptions, replay_bag
from proxmap_ros.bag.samples import DEPTH_BAG, SCAN_BAG, WORLD_FILE
from proxmap_ros.core import grid as g
from proxmap_ros.core.transforms import se2_apply, yaw_from_quaternion
from proxmap_ros.nodes.common import grid_from_msg

from conftest import REPO, spin_until, wait_for_subscribers

BAGS = REPO / "bags"
WORLD = json.loads((BAGS / WORLD_FILE).read_text())["world"]
FOOTPRINTS = {f["name"]: (f["xmin"], f["ymin"], f["xmax"], f["ymax"]) for f in WORLD["footprints"]}


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def _inside(points, box, margin=0.0):
    x0, y0, x1, y1 = box
    return ((points[:, 0] >= x0 - margin) & (points[:, 0] <= x1 + margin)
            & (points[:, 1] >= y0 - margin) & (points[:, 1] <= y1 + margin))


# Best-effort sensor subscriptions (the default) may lose an 86 kB image on a loaded machine; these
# tests are about what the mapper makes of every message, so its inputs are made reliable here.
RELIABLE_INPUTS = {"qos.scan.reliability": "reliable", "qos.depth_image.reliability": "reliable",
                   "qos.camera_info.reliability": "reliable"}


_ISOLATED = iter(range(10**6))


def _isolated_mapper(start_node, params):
    """A mapper in a namespace and under a node name of its own: another test run on this machine
    may share the ROS domain, and its nodes must neither feed nor answer ours."""
    k = next(_ISOLATED)
    ns, name = f"/mapper_test_{os.getpid()}_{k}", f"occupancy_mapper_{os.getpid()}_{k}"
    proc = start_node("occupancy_mapper", params={**params, **RELIABLE_INPUTS},
                      remaps={"__ns": ns, "__node": name})
    return proc, ns, name


def _replay_through_mapper(start_node, context, tmp_path, bag_name, sensor_topic, params):
    mapper, ns, _ = _isolated_mapper(start_node, params)
    out = tmp_path / "grids"
    with BagReader(BAGS / bag_name) as bag:
        remap = {t: ns + t for t in bag.topics}
    # lock-step with a generous wait: this test is about what the grids hold, not how fast they
    # come (a cold first frame on a busy CI machine once took longer than the default 2 s)
    result = replay_bag(BAGS / bag_name, out, ReplayOptions(rate=0, remap=remap, record=[f"{ns}/proxmap/observed"],
                                                            pace_timeout_s=15.0),
                        context=context)
    assert mapper.proc.poll() is None, mapper.stop()
    result.mapper_log = mapper.stop()
    with BagReader(BAGS / bag_name) as bag:
        sensor_stamps = [header_stamp_ns(m.data) for m in bag.messages([sensor_topic])]
        poses = {}
        for m in bag.messages(["/odom"]):
            odom = deserialize(m.data, m.msgtype)
            q = odom.pose.pose.orientation
            poses[header_stamp_ns(m.data)] = (odom.pose.pose.position.x, odom.pose.pose.position.y,
                                              yaw_from_quaternion(q.x, q.y, q.z, q.w))
    with BagReader(out) as bag:
        grids = [deserialize(m.data, m.msgtype) for m in bag.messages([f"{ns}/proxmap/observed"])]
    result.recorded = {t[len(ns):]: n for t, n in result.recorded.items()}
    return result, sensor_stamps, poses, grids


def _check_grids_against_world(grids, sensor_stamps, poses, first_frame_box_cells, floor_free_fraction):
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in grids]
    assert sorted(stamps) == sensor_stamps  # one grid per input message, each with its input's stamp
    geometry = None
    occupied_hits = occupied_total = free_wrong = free_total = 0
    for msg, stamp in zip(grids, stamps):
        assert msg.header.frame_id == "base_link"
        wire, geometry = grid_from_msg(msg)
        assert geometry.matches(g.PROXIMAL_GRID)
        classes = g.prob_to_class(g.decode_prob(wire))
        xs, ys = geometry.cell_centers()
        world = se2_apply(poses[stamp], np.stack([xs.ravel(), ys.ravel()], axis=1))
        occupied = world[classes.ravel() == g.OCCUPIED]
        free = world[classes.ravel() == g.FREE]
        near_obstacle = np.zeros(len(occupied), dtype=bool)
        in_obstacle = np.zeros(len(free), dtype=bool)
        for box in FOOTPRINTS.values():
            near_obstacle |= _inside(occupied, box, margin=2 * geometry.resolution)
            in_obstacle |= _inside(free, box, margin=-geometry.resolution)
        occupied_hits += near_obstacle.sum()
        occupied_total += len(occupied)
        free_wrong += in_obstacle.sum()
        free_total += len(free)
    assert occupied_total > 0 and free_total > 0
    assert occupied_hits / occupied_total > 0.97, "occupied cells must lie on the world's obstacles"
    assert free_wrong / free_total < 0.005, "free cells must not lie inside obstacles"

    # frame 0: the robot faces box_ahead; its front face is occupied, the floor before it is free
    first = grids[stamps.index(sensor_stamps[0])]
    wire, geometry = grid_from_msg(first)
    classes = g.prob_to_class(g.decode_prob(wire))
    pose = poses[sensor_stamps[0]]
    xs, ys = geometry.cell_centers()
    world = se2_apply(pose, np.stack([xs.ravel(), ys.ravel()], axis=1))
    box = FOOTPRINTS["box_ahead"]
    at_box = _inside(world, box, margin=geometry.resolution).reshape(classes.shape)
    assert (classes[at_box] == g.OCCUPIED).sum() >= first_frame_box_cells
    distance_to_face = box[0] - pose[0]
    floor = (xs > 0.8) & (xs < distance_to_face - 0.2) & (np.abs(ys) < 0.25)
    assert floor.sum() > 500 and not (classes[floor] == g.OCCUPIED).any()
    assert (classes[floor] == g.FREE).mean() >= floor_free_fraction


def test_scan_bag_replays_into_one_grid_per_scan(start_node, context, tmp_path):
    result, stamps, poses, grids = _replay_through_mapper(start_node, context, tmp_path, SCAN_BAG, "/scan",
                                                          {"input": "scan"})
    assert result.recorded["/proxmap/observed"] == len(stamps) == 50 and result.pace_timeouts == 0, \
        (result, result.mapper_log)
    # 0.8 m wide face at 2.2 m, beams every 0.25 deg: ~80 beam hits over ~41 cells of face
    _check_grids_against_world(grids, stamps, poses, first_frame_box_cells=35, floor_free_fraction=1.0)


def test_depth_bag_replays_into_one_grid_per_image(start_node, context, tmp_path):
    result, stamps, poses, grids = _replay_through_mapper(start_node, context, tmp_path, DEPTH_BAG,
                                                          "/depth/image_raw", {"input": "depth"})
    assert result.recorded["/proxmap/observed"] == len(stamps) == 50 and result.pace_timeouts == 0, \
        (result, result.mapper_log)
    # image rows sample the floor more sparsely than 2 cm beyond ~1 m: free with unknown gaps
    _check_grids_against_world(grids, stamps, poses, first_frame_box_cells=35, floor_free_fraction=0.5)
    # the shelf 1.3 m up is above max_obstacle_height: nothing under it may be occupied
    shelf = next(b for b in WORLD["boxes"] if b["name"] == "high_shelf")
    shelf_box = (shelf["min"][0], shelf["min"][1], shelf["max"][0], shelf["max"][1])
    seen_under_shelf = 0
    for msg in grids:
        wire, geometry = grid_from_msg(msg)
        classes = g.prob_to_class(g.decode_prob(wire))
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        xs, ys = geometry.cell_centers()
        world = se2_apply(poses[stamp], np.stack([xs.ravel(), ys.ravel()], axis=1))
        under = _inside(world, shelf_box, margin=-0.1).reshape(classes.shape)
        seen_under_shelf += (classes[under] != g.UNKNOWN).sum()
        assert not (classes[under] == g.OCCUPIED).any()
    assert seen_under_shelf > 0, "the test needs the floor under the shelf in view"


# --- bad input, live -------------------------------------------------------------------------

class Probe:
    """Publishes into the mapper and collects its grids and diagnostics."""

    def __init__(self, node, inputs, ns, mapper_name):
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import OccupancyGrid
        self.node = node
        self.mapper_name = mapper_name
        self.pubs = {topic: node.create_publisher(msgtype, f"{ns}/{topic}", 10) for topic, msgtype in inputs.items()}
        self.grids: dict[int, object] = {}
        self.diagnostics: dict[str, str] = {}
        self.grid_sub = node.create_subscription(OccupancyGrid, f"{ns}/proxmap/observed", self._on_grid, 10)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)

    def _on_grid(self, msg):
        self.grids[msg.header.stamp.sec] = msg

    def _on_diag(self, msg):
        for status in msg.status:
            if status.name == self.mapper_name:
                self.diagnostics = {kv.key: kv.value for kv in status.values}

    def wait_ready(self):
        for pub in self.pubs.values():
            assert wait_for_subscribers(self.node, pub), f"mapper never subscribed {pub.topic_name}"
        # the grids are volatile: our subscription must be matched before the first one is sent
        assert spin_until(self.node, lambda: self.grid_sub.get_publisher_count() >= 1), "no grid publisher matched"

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
    mapper, ns, name = _isolated_mapper(start_node, {"input": "scan", "grid.size": 128, "grid.extent": 4.0})
    probe = Probe(ros_node, {"scan": LaserScan}, ns, name)
    probe.wait_ready()
    send = probe.pubs["scan"].publish
    bad_cases = [("angle_increment", _scan(11, increment=0.0)),
                 ("ranges_length", _scan(12, n=181)),  # filled below with the wrong count
                 ("all_invalid", _scan(13, value=float("nan")))]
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
    assert probe.expect_drops({"angle_increment": 1, "ranges_length": 1, "all_invalid": 1}), probe.diagnostics
    assert not {11, 12, 13} & set(probe.grids)
    assert probe.diagnostics["dropped_total"] == "3"
    assert int(probe.diagnostics["messages_out"]) == 4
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
    cases = [("encoding", lambda s: image(_image(s, encoding="rgb8"))),
             ("size_mismatch", lambda s: image(_image(s, width=120, height=90))),
             ("image_size", lambda s: image(_image(s, short=True))),
             ("all_invalid", lambda s: image(_image(s, encoding="32FC1", depth_m=float("nan")))),
             ("camera_info", lambda s: (info(_info(s, f=0.0)), image(_image(s))))]
    for k, (reason, send_bad) in enumerate(cases):
        send_bad(20 + k)
        info(_info(2 + k))
        image(_image(2 + k))
        assert probe.expect_grid(2 + k), f"no grid after the '{reason}' image"
    assert probe.expect_drops({"camera_info_missing": 2, "encoding": 1, "size_mismatch": 1, "image_size": 1,
                               "all_invalid": 1, "camera_info": 1}), probe.diagnostics
    assert not set(range(20, 25)) & set(probe.grids) and not {9, 10} & set(probe.grids)
    # a wall 1.5 m ahead at 0.5 m camera height: occupied cells at x = 1.5 m
    wire, geometry = grid_from_msg(probe.grids[1])
    classes = g.prob_to_class(g.decode_prob(wire))
    _, j, _ = geometry.world_to_cell(1.5, 0.0)
    assert (classes[:, int(j) - 1:int(j) + 2] == g.OCCUPIED).sum() > 50
    assert not (classes[:, int(j) + 2:] == g.OCCUPIED).any()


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

def _flatten(tree, prefix=""):
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def test_config_file_lists_every_parameter_with_the_nodes_defaults(context):
    import yaml
    from proxmap_ros.nodes.occupancy_mapper import OccupancyMapperNode
    shipped = _flatten(yaml.safe_load((REPO / "config" / "occupancy_mapper.yaml").read_text())
                       ["occupancy_mapper"]["ros__parameters"])
    declared = {}
    for mode in ("depth", "scan"):
        node = OccupancyMapperNode(context=context, input=mode)
        try:
            for name in node.list_parameters([], 0).names:
                if name not in ("use_sim_time", "start_type_description_service", "input"):
                    declared[name] = node.get_parameter(name).value
        finally:
            node.destroy_node()
    assert shipped.pop("input") == "depth"
    assert set(shipped) == set(declared)
    for name, value in declared.items():
        assert shipped[name] == pytest.approx(value) if isinstance(value, float) else shipped[name] == value, name


def test_launch_file_compiles():
    source = (REPO / "launch" / "proxmap.launch.py").read_text()
    compile(source, "proxmap.launch.py", "exec")
    for executable in ("occupancy_mapper", "predictor", "speed_governor"):
        assert f'executable="{executable}"' in source
