"""Closed-loop episodes through the real nodes: a robot -> occupancy_mapper -> predictor ->
speed_governor -> the robot, in one process (nodes.ros_runner), on the robot's /clock. The paper
robot (the offline runner's loop asking the nodes) must match the offline runner; the continuous
sim robot (10 Hz, steering while it drives) must reach the goal as it does."""

from __future__ import annotations

import json
import os

import pytest

from proxmap_ros.nav.episode import Episode, NavParams, reference_run, room_nav_of, run_episode
from proxmap_ros.nodes.ros_runner import run_ros_episode
from proxmap_ros.resources import model_path
from proxmap_ros.sim.world_file import world_description
from proxmap_ros.sim.world import world_from_primitives

pytestmark = pytest.mark.skipif(not model_path("proxmap.pt").is_file(), reason="no packaged model")


def _box_room(folder):
    """A 4 m x 2.4 m room with a box to pass on the way, and its world file in ``folder``."""
    walls = [
        (2.0, -0.1, 0.0, 2.2, 0.1, 0.0, 2.5),
        (2.0, 2.5, 0.0, 2.2, 0.1, 0.0, 2.5),
        (-0.1, 1.2, 0.0, 0.1, 1.4, 0.0, 2.5),
        (4.1, 1.2, 0.0, 0.1, 1.4, 0.0, 2.5),
    ]
    world = world_from_primitives(
        boxes=walls + [(2.0, 1.7, 0.0, 0.25, 0.25, 0.0, 0.6)], floor_rects=[(0.0, 0.0, 4.0, 2.4)]
    )
    path = folder / "world.json"
    path.write_text(json.dumps(world_description(world)))
    return world, path


def test_short_closed_loop_episode_through_the_real_nodes(tmp_path):
    world, path = _box_room(tmp_path)
    params = NavParams()
    room = room_nav_of(world, params)
    start, goal, yaw = (0.7, 0.9), (3.1, 0.9), 0.0
    ok, t_ref, length, _ = reference_run(room, start, yaw, goal, params)
    assert ok
    ep = Episode(0, "custom", "custom", 0, start, yaw, goal, 1, t_ref, length)
    ros = run_ros_episode(
        "proxmap",
        ep,
        params,
        wall_timeout=25.0,
        domain_id=int(os.environ["PROXMAP_TEST_DOMAIN"]),
        world_file=str(path),
        motion="continuous",
    )
    assert ros.state == "success", ros
    assert not ros.collision and ros.min_gap > 0.0
    assert ros.time > t_ref  # the governor slowed the robot below full speed somewhere
    assert 0.0 < ros.sct < 1.0
    offline = run_episode("proxmap", ep, params, room=room)
    assert offline.success and not offline.collision
    assert ros.timeouts == 0  # lock-step never had to give up waiting for the chain
    assert abs(ros.sct - offline.sct) < 0.35


@pytest.mark.parametrize("method", ["proxmap", "proxmap-laser"])
def test_the_paper_robot_through_the_nodes_drives_as_the_offline_runner(tmp_path, method):
    """Every grid from the mapper and predictor nodes and every move's speed from the governor
    node: the episode's time, length and outcome are the offline runner's (its functions are
    the nodes' functions), to float rounding."""
    world, path = _box_room(tmp_path)
    params = NavParams()
    room = room_nav_of(world, params)
    start, goal, yaw = (0.7, 0.9), (3.1, 0.9), 0.0
    ok, t_ref, length, _ = reference_run(room, start, yaw, goal, params)
    ep = Episode(0, "custom", "custom", 0, start, yaw, goal, 1, t_ref, length)
    ros = run_ros_episode(
        method,
        ep,
        params,
        wall_timeout=60.0,
        domain_id=int(os.environ["PROXMAP_TEST_DOMAIN"]),
        world_file=str(path),
    )
    offline = run_episode(method, ep, params, room=room)
    assert ros.state == "success" and offline.success, (ros, offline)
    assert ros.time > t_ref  # the governor slowed the robot somewhere: its answers mattered
    assert ros.time == pytest.approx(offline.time, abs=1e-6)
    assert ros.distance == pytest.approx(offline.length, abs=1e-9)
    assert ros.sct == pytest.approx(offline.sct, abs=1e-6)


def test_navigate_ros_maps_the_sim_robots_scans_as_the_offline_runner(tmp_path, context):
    """proxmap-laser through the real nodes: the sim robot's laser is the offline runner's (the
    paper's 90 degrees), and the mapper, with the parameters node_parameters gives it, makes of
    the scan it publishes the offline runner's observed counts (nav.methods.sense), cell for
    cell, whatever the chain's own laser field of view (inputs.LASER_FOV_DEG)."""
    import dataclasses
    import math

    import numpy as np
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import LaserScan

    from proxmap_ros.core.laser import LaserModel, scan_to_counts
    from proxmap_ros.nav.methods import method, sense
    from proxmap_ros.nodes.occupancy_mapper import parameters
    from proxmap_ros.nodes.ros_runner import node_parameters
    from proxmap_ros.nodes.sim_robot import SimRobotNode
    from proxmap_ros.sim.render import NO_NOISE
    from proxmap_ros.sim.simbags import scan_msg

    world, path = _box_room(tmp_path)
    params = NavParams()
    room = room_nav_of(world, params)
    ep = Episode(0, "custom", "custom", 0, (0.7, 0.9), 0.0, (3.1, 0.9), 1, 1.0, 1.0)
    p = node_parameters(method("proxmap-laser"), ep, params, str(path))
    robot = SimRobotNode(context=context, parameter_overrides=p["sim_robot"], nav_params=params)
    try:
        laser = robot.laser
    finally:
        robot.destroy_node()
    assert laser == room.collect.laser() and laser.fov_deg == 90.0
    table = parameters("scan")
    chain = table.settings({**table.defaults(), **p["occupancy_mapper"]}, LaserModel())
    narrower = dataclasses.replace(chain, fov=math.radians(60.0))
    for pose in ((0.7, 0.9, 0.0), (2.0, 0.6, 1.2), (3.2, 1.5, -2.5)):
        ranges = room.renderer.laser_scan(pose, (0.0, 0.0, 0.0), laser, NO_NOISE)
        # as the mapper receives it: through the wire format (its float32 angles)
        msg = deserialize_message(serialize_message(scan_msg(0, ranges, laser, 10)), LaserScan)
        received = (msg.ranges, msg.angle_min, msg.angle_max, msg.angle_increment)
        limits = (msg.range_min, msg.range_max)
        offline = sense(room.renderer, pose, "laser", room.collect, NO_NOISE, None)
        np.testing.assert_array_equal(scan_to_counts(*received, *limits, chain), offline)
        # what the comparison would see of a chain that cropped the sim robot's laser
        assert not np.array_equal(scan_to_counts(*received, *limits, narrower), offline)


@pytest.mark.parametrize(
    "args, says",
    [
        (["-p", "control_rate:=-1.0"], "control_rate must be positive"),
        (["-p", "start_x:=-50.0"], "is not a free position"),
    ],
)
def test_sim_robot_refuses_bad_parameters_in_one_line(args, says):
    import subprocess
    import sys

    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "proxmap_ros.nodes.sim_robot",
            "--ros-args",
            "-p",
            "domain:=living",
            "-p",
            "room:=21",
            *args,
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and says in lines[0], proc.stderr


def test_navigate_ros_reports_the_paper_robots_agreement_with_its_provenance(tmp_path):
    from test_real_bags import _proxmap

    out = tmp_path / "ros"
    rc, _, err = _proxmap(
        "navigate", "--ros", "--setting", "living", "--episodes", "1", "--methods", "proxmap",
        "--quiet", "--out", out,
    )  # fmt: skip
    assert rc == 0, err
    text = (out / "ros.md").read_text()
    assert "paper motion" in text and "mean absolute difference 0.0000" in text, text
    assert "Made with commit" in text and "`proxmap.pt`" in text
    (row,) = json.loads((out / "ros.json").read_text())["rows"]
    assert row["ros"]["state"] == "success"
    assert row["ros"]["sct"] == pytest.approx(row["offline"]["sct"], abs=1e-6)


def test_the_paper_robot_gives_up_in_one_line_when_the_nodes_do_not_answer(tmp_path, context):
    """No chain in the graph: the first frame waits ``wait_timeout`` and ends the episode with
    ChainTimeout (ros_runner reports it as state wall_timeout), never hangs."""
    import time

    import numpy as np

    from proxmap_ros.nodes.paper_robot import ChainTimeout, PaperRobot

    world, _ = _box_room(tmp_path)
    params = NavParams()
    robot = PaperRobot(
        room_nav_of(world, params), "depth", params, context=context, wait_timeout=0.3
    )
    try:
        started = time.monotonic()
        with pytest.raises(ChainTimeout, match="did not answer in 0.3 s: the grids of the frame"):
            robot.perceive((0.7, 0.9, 0.0), 0, np.random.default_rng(0))
        assert time.monotonic() - started < 5.0
    finally:
        robot.destroy_node()
