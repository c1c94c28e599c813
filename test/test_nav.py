"""Closed-loop navigation (proxmap_ros.nav): planner, motion rules, SCT, determinism, collisions,
and the confidence contract as navigation uses it. Small constructed maps and worlds; fast."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proxmap_ros.core import grid as g
from proxmap_ros.core.completion import ConfidenceMapping, complete_counts
from proxmap_ros.nav import methods as M
from proxmap_ros.nav.episode import (
    Episode,
    Motion,
    NavParams,
    first_contact,
    make_episodes,
    reference_run,
    room_nav_of,
    run_episode,
)
from proxmap_ros.nav.experiment import paired_gain, sct, summarise
from proxmap_ros.nav.planner import (
    CostWeights,
    MapFrame,
    MemoryMap,
    dilate,
    shortest_path,
    waypoint,
)
from proxmap_ros.sim.world import make_cluttered_world, make_world, world_from_primitives


def path_cost(cost, path):
    total = 0.0
    for (i0, j0), (i1, j1) in zip(path, path[1:]):
        total += math.hypot(i1 - i0, j1 - j0) * 0.5 * (cost[i0, j0] + cost[i1, j1])
    return total


# --- planner -----------------------------------------------------------------------------------


def test_shortest_path_on_an_open_grid_is_the_octile_distance():
    cost = np.ones((10, 12))
    path = shortest_path(cost, (1, 1), (4, 9))
    assert path[0] == (1, 1) and path[-1] == (4, 9)
    assert path_cost(cost, path) == pytest.approx(5 + 3 * math.sqrt(2))


def test_shortest_path_goes_round_a_wall_and_never_cuts_its_corner():
    cost = np.ones((9, 9))
    cost[1:9, 4] = math.inf  # a wall with a gap at row 0
    path = shortest_path(cost, (8, 1), (8, 7))
    assert all(math.isfinite(cost[p]) for p in path)
    assert (0, 4) in path  # through the gap
    for (i0, j0), (i1, j1) in zip(path, path[1:]):
        if i0 != i1 and j0 != j1:  # a diagonal step: both orthogonal cells free
            assert math.isfinite(cost[i0, j1]) and math.isfinite(cost[i1, j0])
    cost[0, 4] = math.inf
    assert shortest_path(cost, (8, 1), (8, 7)) is None


def test_planner_prefers_sensed_free_over_predicted_free():
    """Two equally long corridors round a block: one seen free, one only predicted free."""
    frame = MapFrame(0.0, 0.0, rows=7, cols=9)
    mm = MemoryMap(frame)
    k = frame.k
    mm.sensed[:] = 0
    block = (slice(2 * k, 5 * k), slice(2 * k, 7 * k))
    mm.sensed[block] = 5  # a sensed obstacle in the middle
    mm.sensed[: 2 * k, :] = -3  # the lower corridor was seen free
    mm.predicted[5 * k :, :] = -3  # the upper one only predicted free
    weights = CostWeights(sensed_free=1.0, predicted_free=1.5, unknown=2.0, inflation=0.0)
    cm = mm.cost_map(weights, robot_radius=0.1)
    path = shortest_path(cm.cost, (3, 0), (3, 8))
    rows = [p[0] for p in path]
    assert min(rows) < 2 and max(rows) <= 3  # the sensed side
    # swap the evidence: the planner follows the sensed corridor again
    mm.sensed[: 2 * k, :], mm.predicted[5 * k :, :] = 0, 0
    mm.sensed[5 * k :, :], mm.predicted[: 2 * k, :] = -3, -3
    path = shortest_path(mm.cost_map(weights, robot_radius=0.1).cost, (3, 0), (3, 8))
    assert max(p[0] for p in path) > 4


def test_cost_map_blocks_sensed_obstacles_with_inflation_and_weighs_predicted_ones():
    frame = MapFrame(0.0, 0.0, rows=5, cols=5)
    mm = MemoryMap(frame)
    mm.sensed[12, 12] = 3  # centre of planner cell (2, 2)
    mm.predicted[2, 22] = 3  # centre of planner cell (0, 4), unsensed
    weights = CostWeights(predicted_occupied=20.0, inflation=0.05)
    cm = mm.cost_map(weights, robot_radius=0.2)
    assert math.isinf(cm.cost[2, 2]) and math.isinf(cm.cost[2, 3])  # 0.2 m away: inside 0.25 m
    assert math.isfinite(cm.cost[2, 4])  # 0.4 m away
    assert cm.cost[0, 4] == 20.0 and math.isfinite(cm.cost[0, 4])
    assert cm.cost[4, 0] == weights.unknown


def test_dilate_is_a_disc():
    m = np.zeros((11, 11), dtype=bool)
    m[5, 5] = True
    d = dilate(m, 3.0)
    ii, jj = np.indices(m.shape)
    assert np.array_equal(d, (ii - 5) ** 2 + (jj - 5) ** 2 <= 9)


def test_memory_map_fuses_views_with_eq1():
    frame = MapFrame(-1.0, -3.0, rows=40, cols=40)
    mm = MemoryMap(frame)
    counts = g.empty_counts()
    counts[128, 100] = -4  # a cell about 1.96 m ahead
    mm.update((0.0, 0.0, 0.0), counts)
    first = mm.sensed.copy()
    assert first.min() == -4 and (first != 0).sum() == 1
    # weaker, opposite evidence from a second look: |max| 4, sign of the sum (-)
    counts[128, 100] = 2
    mm.update((0.0, 0.0, 0.0), counts)
    assert np.array_equal(mm.sensed, first)


def test_waypoint_shortcuts_the_zigzag_but_not_through_blocked_cells():
    frame = MapFrame(0.0, 0.0, rows=6, cols=10)
    mm = MemoryMap(frame)
    cm = mm.cost_map(CostWeights(), robot_radius=0.2)
    path = shortest_path(cm.cost, (0, 0), (3, 9))
    idx, target = waypoint(cm, path, frame.centre(0, 0))
    assert idx == len(path) - 1  # open floor: straight to the goal
    mm.sensed[10:15, 20:25] = 4  # an obstacle on the straight line (planner cell (2, 4))
    cm = mm.cost_map(CostWeights(), robot_radius=0.2)
    path = shortest_path(cm.cost, (0, 0), (3, 9))
    idx, target = waypoint(cm, path, frame.centre(0, 0))
    assert idx < len(path) - 1


# --- motion rules, SCT -------------------------------------------------------------------------


def test_motion_rotates_first_then_moves_in_20cm_steps():
    world = world_from_primitives(floor_rects=[(0.0, 0.0, 4.0, 2.0)])
    params = NavParams(rotation_speed=1.0, max_speed=0.5)
    room = room_nav_of(world, params)
    ok, t, length, steps = reference_run(room, (0.5, 1.1), math.pi / 2, (3.3, 1.1), params)
    assert ok
    # one rotation of pi/2 (1.571 s), then 2.8 m in 14 steps of 0.2 m at 0.5 m/s, stopping within
    # one diagonal cell: 13 moves reach 3.1 m, 0.2 m from the goal
    assert steps == 1 + 13
    assert length == pytest.approx(2.6)
    assert t == pytest.approx(math.pi / 2 + 2.6 / 0.5)
    m = Motion((0.0, 0.0), 0.0, params)
    assert abs(m.heading_error((1.0, 0.01))) < math.radians(1.0)  # within 1 degree: would move
    assert abs(m.heading_error((1.0, 0.05))) > math.radians(1.0)  # else rotate first


def test_move_follows_the_governor_ramp():
    params = NavParams(max_speed=0.5, substep=0.05)
    from proxmap_ros.core.speed_law import RateLimits, ScaleLimiter

    limiter = ScaleLimiter(RateLimits(increase_rate=0.5, decrease_rate=2.0), 0.0)
    m = Motion((0.0, 0.0), 0.0, params)
    dt = m.move(0.2, limiter, 1.0, False)
    # from rest the scale rises 0.5/s, v = 0.5 m/s x 0.5 t: 0.125 t^2 = 0.2 m -> t = 1.26 s (the
    # scale is applied per 0.05 s substep, at its value after the substep's rise)
    assert dt == pytest.approx(math.sqrt(0.2 / 0.125), abs=0.05)
    assert limiter.scale == pytest.approx(0.5 * 1.25, abs=0.03)
    assert m.x == pytest.approx(0.2)
    assert Motion((0.0, 0.0), 0.0, params).move(0.2, None, 1.0, False) == pytest.approx(0.4)


def test_sct_on_hand_made_episodes():
    assert sct([1, 1, 0], [10.0, 10.0, 10.0], [10.0, 20.0, 5.0]) == pytest.approx(
        (1 + 0.5 + 0) / 3
    )
    assert sct([1], [10.0], [8.0]) == 1.0  # faster than the reference counts as the reference
    gain, lo, hi = paired_gain(np.array([0.6, 0.7, 0.8, 0.5]), np.array([0.5, 0.6, 0.7, 0.5]))
    assert gain == pytest.approx(2.6 / 2.3 - 1)
    assert lo <= gain <= hi and lo > 0


def test_summary_counts_collisions_and_pairs_gains():
    rows = []
    for i, (b, p) in enumerate([(0.5, 0.6), (0.4, 0.5), (0.6, 0.0)]):
        for m, s in (("baseline", b), ("proxmap", p)):
            rows.append(
                dict(
                    method=m,
                    episode=i,
                    sct=s,
                    success=s > 0,
                    collision=(m == "proxmap" and s == 0),
                    collision_at=(1.0, 2.0) if (m == "proxmap" and s == 0) else None,
                    mean_clearance=0.3,
                    min_clearance=0.1,
                    mean_speed=0.2,
                    time=10.0,
                    steps=10,
                    stalls=0,
                    no_path=0,
                )
            )
    t = summarise(rows, ["baseline", "proxmap"])
    assert t["proxmap"]["collisions"] == 1 and t["proxmap"]["collisions_at"] == [(2, (1.0, 2.0))]
    assert t["proxmap"]["gain"] == pytest.approx(1.1 / 1.5 - 1)


# --- episodes ----------------------------------------------------------------------------------


def test_episodes_and_their_outcome_are_deterministic_by_seed():
    a = make_episodes("living", 2, seed=3)
    b = make_episodes("living", 2, seed=3)
    assert a == b
    assert make_episodes("living", 2, seed=4) != a
    for e in a:
        assert e.room in range(20, 30)  # test rooms only
        assert math.hypot(e.goal[0] - e.start[0], e.goal[1] - e.start[1]) >= 2.0
    r1 = run_episode("baseline", a[0])
    r2 = run_episode("baseline", a[0])
    assert r1 == r2
    assert r1.success and not r1.collision and 0 < r1.sct <= 1


def test_the_choice_settings_use_training_and_validation_rooms_only():
    from proxmap_ros.sim.world import LIVING_TRAIN_ROOMS, LIVING_VAL_ROOMS

    assert {e.room for e in make_episodes("living-train", 4)} <= set(LIVING_TRAIN_ROOMS)
    assert {e.room for e in make_episodes("living-val", 6)} == set(LIVING_VAL_ROOMS)


def test_cluttered_room_is_new_and_leaves_the_living_rooms_alone():
    w = make_cluttered_world()
    assert w.domain == "cluttered" and w.digest() == make_cluttered_world().digest()
    assert w.bounds == (0.0, 0.0, 9.0, 7.5)
    assert make_world("living", 3).digest() == make_world("living", 3).digest()


# --- collisions with the true world ------------------------------------------------------------


def test_collision_detection_against_the_true_world():
    box = (2.0, 1.0, 0.0, 0.1, 0.5, 0.0, 0.5)  # a 0.2 m thick box across the way at x = 2
    world = world_from_primitives(boxes=[box], floor_rects=[(0.0, 0.0, 4.0, 2.0)])
    room = room_nav_of(world)
    xs = np.linspace(1.0, 1.9, 91)
    points = np.stack([xs, np.full_like(xs, 1.0)], axis=1)
    gap = room.clearance(points[:, 0], points[:, 1]) - 0.2
    hit = first_contact(points, gap)
    assert hit is not None and hit[0] == pytest.approx(1.7, abs=0.03)  # box face 1.9 - radius 0.2
    assert first_contact(points[:60], gap[:60]) is None  # up to x = 1.59: clear
    assert room.clearance(np.array([1.0]), np.array([1.0]))[0] == pytest.approx(0.9, abs=0.01)


def test_a_run_into_an_unseen_obstacle_is_a_collision():
    """A glass-like obstacle: in the true world but invisible to the camera (too thin for the
    ray caster to hit at range is not reliable, so it is left out of the renderer's world)."""
    box = (2.0, 1.0, 0.0, 0.1, 0.5, 0.0, 0.5)
    truth = world_from_primitives(boxes=[box], floor_rects=[(0.0, 0.0, 4.0, 2.0)])
    room = room_nav_of(truth)
    from proxmap_ros.sim.render import Renderer

    room.renderer = Renderer(world_from_primitives(floor_rects=[(0.0, 0.0, 4.0, 2.0)]))
    ep = Episode(0, "custom", "custom", 0, (0.5, 1.1), 0.0, (3.5, 1.1), 1, 6.0, 3.0)
    r = run_episode("baseline", ep, NavParams(), room=room)
    assert r.collision and not r.success and r.sct == 0.0
    assert 1.6 <= r.collision_at[0] <= 1.75


# --- the confidence contract as navigation sees it ---------------------------------------------


@pytest.mark.parametrize("name", ["baseline", "nearest", "oracle", "proxmap"])
def test_a_sensed_free_cell_is_never_less_trusted_than_a_predicted_one(name):
    ep = make_episodes("living-train", 1)[0]
    from proxmap_ros.nav.episode import room_nav

    room = room_nav(ep.domain, ep.room)
    pose = (*ep.start, ep.yaw)
    rng = np.random.default_rng(0)
    observed = M.sense(
        room.renderer, pose, "depth", room.collect, room.collect.sensor_noise(room.world), rng
    )
    wire, conf = M.complete(M.method(name), observed, ConfidenceMapping(), pose, room.truth())
    sensed_free = conf[observed < 0]
    predicted_free = conf[(observed == 0) & (wire >= 0) & (wire <= g.FREE_WIRE_MAX)]
    assert sensed_free.size > 100
    if predicted_free.size:
        assert sensed_free.min() >= predicted_free.max()
    # sensed kept
    assert np.array_equal(wire[observed != 0], g.encode_counts(observed)[observed != 0])
    # what the node would publish for the same inputs
    if M.method(name).fill == "none":
        w2, c2 = complete_counts(
            observed,
            g.counts_to_class(observed),
            *M.one_hot_probabilities(g.counts_to_class(observed)),
            ConfidenceMapping(),
        )
        assert np.array_equal(w2, wire) and np.array_equal(c2, conf)


def test_memory_of_sensed_free_beats_a_current_guess_only_when_asked():
    """speed_law.sensed_memory_confidence: a cell sensed free a moment ago keeps its trust when the
    current grid only predicts it (the proposed fix); occupied cells of the current grid win."""
    from proxmap_ros.core import speed_law as law

    geo = g.GridGeometry(size=64, resolution=0.05, origin_x=0.0, origin_y=-1.6)
    path = np.array([[0.0, 0.0], [2.0, 0.0]])
    memory = law.GridMemory(horizon_s=10.0)
    memory.add(0, (0.0, 0.0, 0.0), np.full(geo.shape, 100, dtype=np.int8), geo)  # all sensed free
    guess = np.full(geo.shape, 60, dtype=np.int8)  # now: everything only predicted, P(free) 0.6
    recall = lambda x, y, **kw: memory.recall(x, y, (0.0, 0.0, 0.0), int(1e9), **kw)  # noqa: E731
    off = law.evaluate(
        guess,
        geo,
        path,
        law.SpeedLawParams(robot_width=0.4, sensed_memory_confidence=0.0),
        recall=recall,
    )
    on = law.evaluate(
        guess,
        geo,
        path,
        law.SpeedLawParams(robot_width=0.4, sensed_memory_confidence=0.9),
        recall=recall,
    )
    assert off.target == pytest.approx(60 / 90, abs=1e-6) and on.target == 1.0
    guess[32, 10] = 30  # an obstacle 0.5 m ahead in the current grid
    on = law.evaluate(
        guess,
        geo,
        path,
        law.SpeedLawParams(robot_width=0.4, sensed_memory_confidence=0.9),
        recall=recall,
    )
    assert on.reason == law.OBSTACLE and on.target < 0.5


def test_a_doorway_is_not_a_collision_but_its_jambs_are():
    """Off the room's floor rectangles (a door opening in the wall band) clearance comes from the
    footprints themselves: the opening is free, the wall beside it is not."""
    # gap x 1.45..2.45
    walls = [(1.0, -0.1, 0.0, 0.45, 0.1, 0.0, 2.5), (3.5, -0.1, 0.0, 1.05, 0.1, 0.0, 2.5)]
    world = world_from_primitives(boxes=walls, floor_rects=[(0.0, 0.0, 4.5, 2.0)])
    room = room_nav_of(world)
    gap = room.clearance(np.array([1.95, 1.95, 1.5]), np.array([-0.1, 1.0, -0.1])) - 0.2
    assert gap[0] > 0.0  # in the doorway, 0.5 m from either jamb
    assert gap[1] == pytest.approx(0.8, abs=0.02)
    assert gap[2] < 0.0  # against the jamb


def test_keep_turn_target_breaks_the_turn_back_and_forth_livelock():
    """Living test episode 14: without the rule the robot turns between two headings until S_max
    (Eq. 1 over time flips a cell between occupied and unknown as the view alternates)."""
    from proxmap_ros.nav.episode import with_params

    ep = make_episodes("living", 15)[14]
    stuck = run_episode(
        "baseline", ep, with_params(NavParams(), keep_turn_target=False), keep_trajectory=False
    )
    assert not stuck.success and stuck.rotations > 90
    fixed = run_episode("baseline", ep, NavParams(), keep_trajectory=False)  # on by default
    assert fixed.success and fixed.rotations < 20
