"""The speed law on constructed grids and paths (base_link, the paper's grid unless noted)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proxmap_ros.core import speed_law as law
from proxmap_ros.core.grid import OCCUPIED_MIN_P, PROXIMAL_GRID, GridGeometry

G = PROXIMAL_GRID
P = law.SpeedLawParams()  # lookahead 2, width 0.6, min_scale 0.2, stop 0.3, slowdown 1.0


def straight(length: float = 4.0, y: float = 0.0, n: int = 81) -> np.ndarray:
    return np.stack([np.linspace(0.0, length, n), np.full(n, y)], axis=1)


def grid(value: int) -> np.ndarray:
    return np.full(G.shape, value, dtype=np.int8)


def put(wire: np.ndarray, x: float, y: float, value: int) -> np.ndarray:
    i, j, inside = G.world_to_cell(x, y)
    assert inside
    wire[i, j] = value
    return wire


def test_all_free_is_full_speed():
    d = law.evaluate(grid(100), G, straight(), P)
    assert d.target == 1.0 and d.reason == law.OK
    assert d.path_length == pytest.approx(P.lookahead)


def test_unknown_corridor_is_min_scale():
    d = law.evaluate(grid(-1), G, straight(), P)
    assert d.target == pytest.approx(P.min_scale)
    assert d.reason == law.CONFIDENCE
    assert math.isinf(d.obstacle_distance)  # unknown is doubtful, not an obstacle


def test_occupied_at_stop_distance_stops():
    wire = put(grid(100), P.stop_distance - G.resolution / 2, 0.0, 0)
    d = law.evaluate(wire, G, straight(), P)
    assert d.target == 0.0 and d.reason == law.OBSTACLE
    assert d.obstacle_distance <= P.stop_distance


def test_occupied_just_beyond_stop_distance_only_slows():
    x = P.stop_distance + 0.1
    wire = put(grid(100), x, 0.0, 0)
    d = law.evaluate(wire, G, straight(), P)
    expected = (d.obstacle_distance - P.stop_distance) / (P.slowdown_distance - P.stop_distance)
    assert d.target == pytest.approx(expected)
    assert 0.0 < d.target < P.min_scale  # below min_scale: the robot must be able to stop
    assert d.reason == law.OBSTACLE
    assert d.obstacle_distance == pytest.approx(x, abs=G.resolution)
    # farther away the occupied cell is still no better than an unknown one: min_scale
    far = law.evaluate(put(grid(100), 0.8, 0.0, 0), G, straight(), P)
    assert far.target == pytest.approx(P.min_scale)


def test_obstacle_slows_more_as_it_gets_closer():
    targets = []
    for x in (1.2, 0.9, 0.7, 0.5, 0.35, 0.25):
        targets.append(law.evaluate(put(grid(100), x, 0.0, 0), G, straight(), P).target)
    assert all(a >= b for a, b in zip(targets, targets[1:]))
    assert targets[0] > targets[-2] > targets[-1] == 0.0


def test_low_confidence_cell_slows_more_as_it_gets_closer():
    targets = [
        law.evaluate(put(grid(100), x, 0.0, 70), G, straight(), P).target
        for x in (1.95, 1.7, 1.4, 0.9, 0.6)
    ]
    # fading in between lookahead and slowdown
    assert all(a > b for a, b in zip(targets[:3], targets[1:4]))
    # full weight inside
    assert targets[3] == targets[4] == pytest.approx(0.70 / P.full_speed_confidence)


def test_monotone_in_confidence():
    values = list(range(0, 101, 5))
    targets = [law.evaluate(grid(v), G, straight(), P).target for v in values]
    assert all(a <= b for a, b in zip(targets, targets[1:]))
    assert targets[0] == 0.0 and targets[-1] == 1.0
    # between the occupied threshold and full_speed_confidence the scale is proportional to P(free)
    for v, t in zip(values, targets):
        c = v / 100.0
        if 1.0 - OCCUPIED_MIN_P < c < P.full_speed_confidence:
            assert t == pytest.approx(max(P.min_scale, c / P.full_speed_confidence))


def test_percentile_ignores_a_few_noisy_cells_min_does_not():
    wire = grid(100)
    put(wire, 0.8, 0.0, 60)  # one doubtful (not occupied) cell
    by_min = law.evaluate(wire, G, straight(), P).target
    by_pct = law.evaluate(
        wire, G, straight(), law.SpeedLawParams(aggregation="percentile", percentile=5.0)
    ).target
    assert by_min == pytest.approx(0.6 / P.full_speed_confidence)
    assert by_pct == 1.0


def test_obstacle_min_cells():
    wire = put(grid(100), 0.2, 0.0, 0)
    assert (
        law.evaluate(wire, G, straight(), law.SpeedLawParams(obstacle_min_cells=1)).reason
        == law.OBSTACLE
    )
    relaxed = law.evaluate(
        wire, G, straight(), law.SpeedLawParams(obstacle_min_cells=2, min_scale=0.0)
    )
    assert relaxed.reason != law.OBSTACLE


def test_outside_grid_is_unknown():
    # 1 m ahead only; a 2 m lookahead leaves it
    small = GridGeometry.from_extent(size=64, extent=1.0)
    wire = np.full(small.shape, 100, dtype=np.int8)
    d = law.evaluate(wire, small, straight(), P)
    assert d.target == pytest.approx(max(P.min_scale, 0.0 + (1.0 - 0.0) * float(law.fade(1.0, P))))
    inside_only = law.evaluate(
        wire, small, straight(), law.SpeedLawParams(lookahead=0.9, slowdown_distance=0.8)
    )
    assert inside_only.target == 1.0
    # a path that turns backwards leaves the grid behind the robot: unknown, never free
    behind = np.array([[0.0, 0.0], [0.3, 0.0], [0.3, 0.3], [-1.0, 0.3]])
    assert law.evaluate(grid(100), G, behind, P).target == pytest.approx(P.min_scale)


def test_corridor_width_matters():
    wire = grid(100)
    for x in np.arange(0.0, 3.0, G.resolution):  # a wall of occupied cells 0.4 m to the left
        put(wire, x, 0.4, 0)
    narrow = law.evaluate(wire, G, straight(), law.SpeedLawParams(robot_width=0.6))
    wide = law.evaluate(wire, G, straight(), law.SpeedLawParams(robot_width=1.0))
    assert narrow.target == 1.0
    assert wide.target == 0.0 and wide.reason == law.OBSTACLE


def test_corridor_follows_the_path_not_the_heading():
    wire = grid(100)
    put(wire, 1.5, 0.0, 0)  # straight ahead; the path swerves left around it
    swerve = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 1.0], [2.5, 1.0]])
    d = law.evaluate(wire, G, swerve, P)
    assert d.reason != law.OBSTACLE and math.isinf(d.obstacle_distance)
    assert law.evaluate(wire, G, straight(), P).obstacle_distance == pytest.approx(
        1.5, abs=G.resolution
    )


def test_corridor_covers_the_outside_of_a_sharp_bend():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, -1.0]])  # right turn by 90 degrees
    c = law.corridor_cells(path, G, law.SpeedLawParams(lookahead=2.0, slowdown_distance=1.0))
    x, y = G.cell_center(c.i, c.j)
    # the outer corner region (x > 1, y > 0) within the half width of the bend point
    outer = (x > 1.0) & (y > 0.0) & (np.hypot(x - 1.0, y) < 0.25)
    ii, jj = np.meshgrid(np.arange(G.size), np.arange(G.size), indexing="ij")
    gx, gy = G.cell_center(ii, jj)
    want = (gx > 1.0) & (gy > 0.0) & (np.hypot(gx - 1.0, gy) < 0.25)
    assert outer.sum() == want.sum()


def test_path_pruned_from_the_nearest_point_and_cut_at_lookahead():
    path = np.stack([np.linspace(-1.0, 5.0, 121), np.full(121, 0.1)], axis=1)
    poly = law.prune_path(path, 2.0)
    assert np.allclose(poly[0], (0.0, 0.0)) and np.allclose(poly[1], (0.0, 0.1))
    length = np.hypot(*np.diff(poly, axis=0).T).sum()
    assert length == pytest.approx(2.0)
    assert law.prune_path(np.zeros((0, 2)), 2.0).shape == (0, 2)


def test_empty_path_is_no_path():
    d = law.evaluate(grid(100), G, np.zeros((0, 2)), P)
    assert d.reason == law.NO_PATH


def test_goal_at_the_robot_checks_the_robot_line_only():
    d = law.evaluate(grid(100), G, np.array([[0.0, 0.0]]), P)
    assert d.target == 1.0 and d.cells > 0


def test_acceleration_limit():
    lim = law.ScaleLimiter(law.RateLimits(increase_rate=0.5, decrease_rate=2.0), scale=0.0)
    ups = [lim.step(1.0, 0.1) for _ in range(25)]
    assert np.allclose(np.diff([0.0] + ups)[:19], 0.05)  # 0.5 /s at 10 Hz
    assert ups[-1] == 1.0
    assert lim.step(0.0, 0.1) == pytest.approx(0.8)  # 2 /s down
    assert lim.step(0.0, 0.1, immediate=True) == 0.0  # a stop is never delayed
    assert lim.step(1.0, 0.1, immediate=True) == pytest.approx(0.05)  # 'immediate' never speeds up


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(stop_distance=1.5),
        dict(slowdown_distance=3.0),
        dict(aggregation="mean"),
        dict(min_scale=1.5),
        dict(occupied_confidence=0.95),
        dict(obstacle_min_cells=0),
        dict(sensed_only_distance=-0.1),
        dict(sensed_only_distance=2.5),
        dict(sensed_only_scale=1.5),
    ],
)
def test_bad_parameter_combinations_are_refused(kwargs):
    with pytest.raises(ValueError):
        law.SpeedLawParams(**kwargs)


def test_cells_under_the_robot_behind_the_grid_edge_are_not_unknown():
    # heading 40 degrees left: the corridor's right edge starts behind x = 0, under the robot
    # itself
    a = math.radians(40.0)
    path = np.stack(
        [np.linspace(0.0, 3.0, 61) * math.cos(a), np.linspace(0.0, 3.0, 61) * math.sin(a)], axis=1
    )
    assert law.evaluate(grid(100), G, path, P).target == 1.0


def test_unknown_cells_under_the_robot_itself_are_not_doubt():
    """A 90 degree sensor sees nothing beside its own front: only the robot stands there."""
    xs, ys = G.cell_centers()
    # beside a 90 degree field of view
    under = (np.hypot(xs, ys) <= P.robot_width / 2) & (np.abs(ys) > xs)
    wire = np.where(under, -1, 100).astype(np.int8)
    d = law.evaluate(wire, G, straight(), P)
    assert d.target == 1.0 and d.reason == law.OK
    # the same unknown just outside the footprint, where the robot is about to drive, is doubt
    beside = (
        (np.hypot(xs, ys) > P.robot_width / 2 + 0.02)
        & (np.hypot(xs, ys) < 0.5)
        & (np.abs(ys) < 0.3)
    )
    d = law.evaluate(np.where(beside, -1, wire).astype(np.int8), G, straight(), P)
    assert d.target == pytest.approx(P.min_scale) and d.reason == law.CONFIDENCE


def test_sensed_only_distance_lets_only_sensed_cells_carry_speed_near_the_robot():
    """Within sensed_only_distance a predicted free cell counts as unknown (min_scale), however
    sure the model is; a sensed one, or one remembered sensed, still gives full speed; beyond
    the distance the prediction counts as before."""
    strict = law.SpeedLawParams(sensed_only_distance=0.5)
    xs, ys = G.cell_centers()
    strip = (xs > P.robot_width / 2 + 0.05) & (xs < 0.45) & (np.abs(ys) < 0.3)
    guessed = np.where(strip, 89, 100).astype(np.int8)  # the model's surest free, in the strip
    off = law.evaluate(guessed, G, straight(), P)
    assert off.target == pytest.approx(89 / 90, abs=1e-6)
    on = law.evaluate(guessed, G, straight(), strict)
    assert on.target == pytest.approx(P.min_scale) and on.reason == law.CONFIDENCE
    # the same guess farther out than the distance is bounded by the ordinary rule only
    far = np.where((xs > 0.7) & (xs < 0.9) & (np.abs(ys) < 0.3), 89, 100).astype(np.int8)
    assert law.evaluate(far, G, straight(), strict).target == pytest.approx(89 / 90, abs=1e-6)
    # sensed free cells in the strip (90 and up) are untouched
    sensed = np.where(strip, 90, 100).astype(np.int8)
    assert law.evaluate(sensed, G, straight(), strict).target == 1.0
    # a guess over a cell the memory holds sensed free: the memory wins first
    recall = lambda x, y, at_least=None: np.ones(len(x))  # noqa: E731
    assert law.evaluate(guessed, G, straight(), strict, recall=recall).target == 1.0
    # a sensed obstacle within the stop distance still stops the robot
    stop = put(guessed.copy(), P.stop_distance - G.resolution / 2, 0.0, 0)
    d = law.evaluate(stop, G, straight(), strict)
    assert d.target == 0.0 and d.reason == law.OBSTACLE
    # a partial cap: the guess gives at most sensed_only_scale, a weaker guess less than that
    capped = law.SpeedLawParams(sensed_only_distance=0.5, sensed_only_scale=0.7)
    assert law.evaluate(guessed, G, straight(), capped).target == pytest.approx(0.7)
    weak = np.where(strip, 54, 100).astype(np.int8)  # P(free) 0.54: 0.6 of full speed
    assert law.evaluate(weak, G, straight(), capped).target == pytest.approx(0.6, abs=1e-6)


def test_grid_memory_recalls_points_through_odometry_newest_first_within_its_horizon():
    memory = law.GridMemory(horizon_s=3.0)
    xs, ys = G.cell_centers()
    # at t = 0 s, pose (1, 2, 90 deg): known beyond 1 m
    old = np.where(xs > 1.0, 90, -1).astype(np.int8)
    memory.add(0, (1.0, 2.0, math.pi / 2), old, G)
    newer = np.where(xs > 1.2, 30, -1).astype(np.int8)  # at t = 1 s, same pose: 30 beyond 1.2 m
    memory.add(int(1e9), (1.0, 2.0, math.pi / 2), newer, G)
    # at t = 2 s the robot has moved 1 m along +y (its forward): old 1.1 m / 1.5 m ahead = now 0.1
    # / 0.5
    now = (1.0, 3.0, math.pi / 2)
    got = memory.recall([0.1, 0.5, -0.5], [0.0, 0.0, 0.0], now, int(2e9))
    # only the old grid knew 1.1 m
    assert got[0] == pytest.approx(0.9) and got[1] == pytest.approx(0.3)
    assert math.isnan(got[2])  # behind the robot then as now: never seen
    # past the horizon nothing is recalled; a jump back in time (bag loop) forgets everything
    assert np.isnan(memory.recall([0.5], [0.0], now, int(5e9))).all()
    memory.add(0, (0.0, 0.0, 0.0), old, G)
    assert len(memory) == 1


def test_grid_memory_spans_its_horizon_at_any_grid_rate():
    """At 100 grids/s a fixed count of grids would span well under a second; the memory keeps one
    grid per spacing and drops only what is older than its horizon."""
    memory = law.GridMemory(horizon_s=3.0, spacing_s=0.1)
    seen = np.full(G.shape, 90, dtype=np.int8)

    def pose(k):  # driving along x at 0.1 m/s (min_scale speed)
        return (0.001 * k, 0.0, 0.0)

    for k in range(500):  # 5 s of grids at 100 Hz
        memory.add(k * 10_000_000, pose(k), seen if k < 250 else grid(-1), G)
    assert 30 <= len(memory) <= 31
    # 2.4 s after the last known grid (at 2.49 s) it is still recalled; the unknown newer ones add
    # nothing
    assert memory.recall([1.0], [0.0], pose(499), 4_990_000_000)[0] == pytest.approx(0.9)


def test_grid_memory_ages_only_while_the_robot_moves_or_turns():
    """Standing still the robot learns nothing of its blind strip, so it forgets nothing: an
    obstacle it stopped for stays recalled however long it waits (it used to be forgotten after
    the horizon, and the robot crept into it at min_scale), and is forgotten once the robot has
    moved or turned for the horizon. Odometry jitter below the still thresholds is standing."""
    memory = law.GridMemory(horizon_s=3.0)
    xs, _ = G.cell_centers()
    obstacle = np.where(np.abs(xs - 1.0) < 0.05, 30, -1).astype(np.int8)  # 1 m ahead
    blind = grid(-1)
    memory.add(0, (0.0, 0.0, 0.0), obstacle, G)
    # it drives 0.7 m in 2 s and stops 0.3 m short of it, which is now in its blind strip
    memory.add(2_000_000_000, (0.7, 0.0, 0.0), blind, G)
    for k in range(3, 60):  # 57 s of waiting, with 1 mm of odometry jitter
        jitter = 0.001 * (k % 2)
        memory.add(k * 1_000_000_000, (0.7 + jitter, 0.0, 0.0), blind, G)
        got = memory.recall([0.3], [0.0], (0.7, 0.0, 0.0), k * 1_000_000_000)
        assert got[0] == pytest.approx(0.3), k
    # turning on the spot counts as motion: after 2 s more of turning (4 s in all) it is gone
    memory.add(61_000_000_000, (0.7, 0.0, 1.0), blind, G)
    assert np.isnan(memory.recall([0.3], [0.0], (0.7, 0.0, 0.0), 61_000_000_000)).all()


# --- long plans ---------------------------------------------------------------


def test_a_plan_index_window_prunes_exactly_as_the_whole_plan_does():
    """The window a PlanIndex hands out gives prune_path's result for the whole plan, wherever the
    robot stands: on it, beside it, far off it, on plans that loop back past the robot."""
    rng = np.random.default_rng(0)
    for trial in range(120):
        n = int(rng.integers(600, 4000))
        if trial % 3 == 0:  # circles: the plan passes the robot again and again
            steps = 0.05 * np.stack(
                [np.cos(np.arange(n) / 100), np.sin(np.arange(n) / 100)], axis=1
            )
        else:
            steps = rng.normal(size=(n, 2)) * 0.05 + (0.03, 0.0)
        xy = np.cumsum(steps, axis=0) + rng.normal(size=2) * 3
        if trial % 5 == 0:
            xy[rng.integers(0, n, 10)] = xy[rng.integers(0, n, 10)]  # repeated poses
        index = law.PlanIndex(xy)
        for robot in (
            np.zeros(2),
            xy[rng.integers(0, n)] + rng.normal(size=2) * 0.3,
            rng.normal(size=2) * 20,
        ):
            lookahead = float(rng.uniform(0.5, 5.0))
            window = index.window(robot, lookahead)
            assert len(window) < n
            np.testing.assert_array_equal(
                law.prune_path(window - robot, lookahead), law.prune_path(xy - robot, lookahead)
            )
    short = np.stack([np.linspace(0, 3, 50), np.zeros(50)], axis=1)
    assert law.PlanIndex(short).window((1.0, 0.0), 2.0) is not None
    # small: whole
    np.testing.assert_array_equal(law.PlanIndex(short).window((1.0, 0.0), 2.0), short)
