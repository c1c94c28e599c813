"""One short closed-loop episode through the real nodes: sim_robot -> occupancy_mapper ->
predictor -> speed_governor -> sim_robot, in one process (nodes.ros_runner), lock-stepped on the
sim robot's /clock. The offline runner drives the same episode; both must reach the goal."""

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


def test_short_closed_loop_episode_through_the_real_nodes(tmp_path):
    # a 4 m x 2.4 m room with a box to pass on the way
    walls = [
        (2.0, -0.1, 0.0, 2.2, 0.1, 0.0, 2.5),
        (2.0, 2.5, 0.0, 2.2, 0.1, 0.0, 2.5),
        (-0.1, 1.2, 0.0, 0.1, 1.4, 0.0, 2.5),
        (4.1, 1.2, 0.0, 0.1, 1.4, 0.0, 2.5),
    ]
    world = world_from_primitives(
        boxes=walls + [(2.0, 1.7, 0.0, 0.25, 0.25, 0.0, 0.6)], floor_rects=[(0.0, 0.0, 4.0, 2.4)]
    )
    path = tmp_path / "world.json"
    path.write_text(json.dumps(world_description(world)))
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
    )
    assert ros.state == "success", ros
    assert not ros.collision and ros.min_gap > 0.0
    assert ros.time > t_ref  # the governor slowed the robot below full speed somewhere
    assert 0.0 < ros.sct < 1.0
    offline = run_episode("proxmap", ep, params, room=room)
    assert offline.success and not offline.collision
    assert ros.timeouts == 0  # lock-step never had to give up waiting for the chain
    assert abs(ros.sct - offline.sct) < 0.35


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
