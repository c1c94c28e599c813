"""The low-obstacle episode family (setting living-low): low things collide, the episodes are
deterministic, and the obstacles stand where the family says (beside the way, in the blind strip
after a turn, seen before it), never on the robot or the goal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proxmap_ros.nav.episode import (
    Episode,
    NavParams,
    first_contact,
    make_episodes,
    reference_run,
    room_nav,
    room_nav_of,
    run_episode,
)
from proxmap_ros.nav.low_obstacles import (
    LowObstacles,
    episode_room,
    plannable,
    with_obstacles,
)
from proxmap_ros.sim.freespace import obstacle_clearance
from proxmap_ros.sim.world import world_from_primitives

FLOOR = [(0.0, 0.0, 4.0, 2.0)]


@pytest.mark.parametrize("height, hits", [(0.04, False), (0.06, True), (0.3, True)])
def test_a_low_obstacle_in_front_of_the_robot_is_hit_above_the_floor_tolerance(height, hits):
    """The robot's body clears 5 cm (the floor tolerance of the sensor models): a cable 6 cm
    high is hit, a 4 cm one is floor."""
    cable = (1.0, 1.0, math.pi / 2, 0.5, 0.02, 0.0, height)  # across the way at x = 1
    room = room_nav_of(world_from_primitives(boxes=[cable], floor_rects=FLOOR))
    xs = np.linspace(0.5, 0.9, 41)
    points = np.stack([xs, np.full_like(xs, 1.0)], axis=1)
    hit = first_contact(points, room.clearance(points[:, 0], points[:, 1]) - 0.2)
    assert (hit is not None) == hits
    if hits:
        assert hit[0] == pytest.approx(0.78, abs=0.03)  # cable face 0.98 - radius 0.2


def test_a_shoe_in_the_blind_strip_that_was_never_seen_is_hit():
    """Straight ahead of the start, 0.07 m from the robot's edge: the camera, 0.5 m up, sees the
    floor from 0.5 m on and the top of this shoe (0.27-0.36 m ahead) from 0.38 m on: the first
    move runs into it."""
    shoe = (0.31, 1.0, 0.0, 0.045, 0.13, 0.0, 0.12)
    room = room_nav_of(world_from_primitives(boxes=[shoe], floor_rects=FLOOR))
    ep = Episode(0, "custom", "custom", 0, (0.0, 1.0), 0.0, (3.5, 1.0), 1, 7.0, 3.5)
    r = run_episode("baseline", ep, NavParams(), room=room)
    assert r.collision and r.moves == 0 and r.collision_at[0] < 0.12
    # it bumps at the speed the governor allows where it cannot see: min_scale, from standstill
    law = NavParams().law
    assert 0.0 < r.collision_speed <= law.min_scale * NavParams().max_speed + 1e-9


def test_plannable_asks_the_planner_with_the_whole_room_sensed():
    """A walkway between two walls, open, then crossed by a cable: with everything sensed the
    planner finds its way along the open one from every position given, and none across the
    cable (it is an obstacle, not floor)."""
    walls = [(2.0, 0.5, 0.0, 2.0, 0.05, 0.0, 1.0), (2.0, 1.5, 0.0, 2.0, 0.05, 0.0, 1.0)]
    cable = (2.0, 1.0, math.pi / 2, 0.5, 0.02, 0.0, 0.07)
    floor = [(0.0, 0.55, 4.0, 1.45)]
    params = NavParams()
    open_room = room_nav_of(world_from_primitives(boxes=walls, floor_rects=floor))
    crossed = room_nav_of(world_from_primitives(boxes=walls + [cable], floor_rects=floor))
    goal = (3.5, 1.0)
    assert plannable(open_room, [(0.5, 1.0), (1.5, 1.0), (3.0, 1.0)], goal, params)
    assert not plannable(crossed, [(0.5, 1.0)], goal, params)
    assert plannable(crossed, [(3.0, 1.0)], goal, params)  # beyond the cable the way is open


@pytest.fixture(scope="module")
def low_episodes():
    return make_episodes("living-low", 4, seed=1)


def test_low_episodes_are_deterministic_and_hold_low_obstacles(low_episodes):
    again = make_episodes("living-low", 4, seed=1)
    assert again == low_episodes
    assert make_episodes("living-low", 1, seed=2)[0] != low_episodes[0]
    assert sum(len(e.obstacles) for e in low_episodes) >= 8
    tops = [b[6] for e in low_episodes for b in e.obstacles.boxes]
    tops += [c[4] for e in low_episodes for c in e.obstacles.cylinders]
    assert 0.06 <= min(tops) and max(tops) <= 0.3
    # the living rooms themselves are untouched; the episode's room has the obstacles
    ep = next(e for e in low_episodes if len(e.obstacles))
    plain, low = (
        room_nav(ep.domain, ep.room),
        episode_room(ep.domain, ep.room, ep.obstacles, NavParams()),
    )
    assert len(low.world.boxes) + len(low.world.cylinders) == len(plain.world.boxes) + len(
        plain.world.cylinders
    ) + len(ep.obstacles)
    # l_i is the reference in the room with the obstacles
    reached, t, length, _ = reference_run(low, ep.start, ep.yaw, ep.goal, NavParams())
    assert reached and (t, length) == pytest.approx((ep.reference_time, ep.reference_length))


def test_low_obstacles_leave_the_robot_the_goal_and_the_furniture_alone(low_episodes):
    for ep in low_episodes:
        plain = room_nav(ep.domain, ep.room).world
        only = with_obstacles(world_from_primitives(floor_rects=plain.floor_rects), ep.obstacles)
        if not len(ep.obstacles):
            continue
        for point, keep in ((ep.start, 0.2), (ep.goal, 0.5)):
            gap = obstacle_clearance(only, np.array([[point[0]]]), np.array([[point[1]]]))
            assert gap[0, 0] >= keep
        for cx, cy, *_ in ep.obstacles.boxes + ep.obstacles.cylinders:
            assert plain.inside_floor(cx, cy)
            # no furniture under the obstacle's centre
            assert obstacle_clearance(plain, np.array([[cx]]), np.array([[cy]]))[0, 0] > 0.05


def test_an_episode_without_obstacles_is_the_old_episode():
    ep = make_episodes("living", 1)[0]
    assert ep.obstacles == LowObstacles()
    assert episode_room(ep.domain, ep.room, ep.obstacles, NavParams()) is room_nav(
        ep.domain, ep.room
    )


def test_the_real_nodes_get_the_episodes_own_low_obstacles(tmp_path):
    """--ros hands sim_robot a world file of the episode's room: its digest is the offline
    runner's, so the low obstacles are there to be seen and hit."""
    import json

    from proxmap_ros.nav.methods import method
    from proxmap_ros.nodes.ros_runner import episode_world_file, node_parameters
    from proxmap_ros.sim.world_file import world_from_description

    ep = make_episodes("living-low", 1, seed=1)[0]
    assert len(ep.obstacles)
    path = episode_world_file(ep, NavParams(), tmp_path)
    world = world_from_description(json.loads(open(path).read()))
    offline = episode_room(ep.domain, ep.room, ep.obstacles, NavParams()).world
    assert world.digest() == offline.digest()
    plain = episode_room(ep.domain, ep.room, LowObstacles(), NavParams()).world
    assert world.digest() != plain.digest()
    params = node_parameters(method("proxmap"), ep, NavParams(), path)
    assert params["sim_robot"]["world_file"] == path


def test_the_blind_family_hides_flat_things_in_the_strip_after_the_first_turn():
    """living-low-blind also puts obstacles where the robot has seen nothing: straight ahead of
    it after its first turn at the start, too flat for the camera to see from there."""
    eps = make_episodes("living-low-blind", 3, seed=1)
    assert eps == make_episodes("living-low-blind", 3, seed=1)
    near_start = [
        b[6] if len(b) == 7 else b[4]
        for e in eps
        for b in e.obstacles.boxes + e.obstacles.cylinders
        if math.hypot(b[0] - e.start[0], b[1] - e.start[1]) < 0.45
    ]
    assert near_start and max(near_start) <= 0.1
