"""Exact ray traversal and the LaserScan sensor model (REP-117 readings, fov, both free-space
modes)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sensor_msgs.msg import LaserScan

from proxmap_ros.core.errors import InputRejected
from proxmap_ros.core.grid import PROXIMAL_GRID, GridGeometry
from proxmap_ros.core.laser import LaserModel, scan_to_counts
from proxmap_ros.core.raycast import traverse_cells, traverse_segments

RES = PROXIMAL_GRID.resolution
BEAMS = LaserModel(mode="beams")
POLYGON = LaserModel(mode="polygon")


# --- traversal -------------------------------------------------------------------------------


def crossed_cells_reference(u0, v0, u1, v1, size):
    """Every cell whose interior the segment crosses over a positive length, by brute force."""
    jj, ii = np.meshgrid(np.arange(size), np.arange(size))
    jj, ii = jj.ravel().astype(float), ii.ravel().astype(float)
    t_lo = np.zeros(jj.size)
    t_hi = np.ones(jj.size)
    for p, d, lo in ((u0, u1 - u0, jj), (v0, v1 - v0, ii)):
        if d == 0.0:
            outside = (p <= lo) | (p >= lo + 1)
            t_hi[outside] = -1.0
        else:
            ta, tb = (lo - p) / d, (lo + 1 - p) / d
            t_lo = np.maximum(t_lo, np.minimum(ta, tb))
            t_hi = np.minimum(t_hi, np.maximum(ta, tb))
    crossed = t_hi - t_lo > 1e-9
    return set(zip(ii[crossed].astype(int).tolist(), jj[crossed].astype(int).tolist()))


def random_segments(rng, n, size):
    seg = rng.uniform(-0.5 * size, 1.5 * size, size=(n, 4))
    seg[: n // 4, 2:] = seg[: n // 4, :2] + rng.normal(0.0, 2.0, size=(n // 4, 2))  # short ones
    seg[n // 4 : n // 4 + 20, 3] = seg[n // 4 : n // 4 + 20, 1]  # parallel to the rows
    seg[n // 4 + 20 : n // 4 + 40, 2] = seg[
        n // 4 + 20 : n // 4 + 40, 0
    ]  # parallel to the columns
    return seg


def test_traversal_visits_exactly_the_crossed_cells():
    size = 16
    rng = np.random.default_rng(5)
    seg = random_segments(rng, 400, size)
    tr = traverse_cells(seg[:, 0], seg[:, 1], seg[:, 2], seg[:, 3], size)
    nonempty = 0
    for s in range(len(seg)):
        cells = tr.cells_of(s)
        got = [tuple(c) for c in cells.tolist()]
        assert len(got) == len(set(got)), f"segment {s} visits a cell twice"
        assert set(got) == crossed_cells_reference(*seg[s], size), f"segment {s}"
        if len(got) > 1:
            steps = np.abs(np.diff(cells, axis=0)).sum(axis=1)
            assert (steps == 1).all(), f"segment {s} jumps between non-neighbouring cells"
        nonempty += bool(got)
    assert nonempty > 200  # the random set really exercises the walk


def test_traversal_parameters_locate_each_cell():
    size = 16
    rng = np.random.default_rng(6)
    seg = random_segments(rng, 300, size)
    tr = traverse_cells(seg[:, 0], seg[:, 1], seg[:, 2], seg[:, 3], size)
    assert (tr.t_enter <= tr.t_exit).all()
    assert ((tr.t_enter >= 0) & (tr.t_exit <= 1)).all()
    for s in range(len(seg)):
        lo, hi = tr.start[s], tr.start[s + 1]
        assert (np.diff(tr.t_enter[lo:hi]) >= 0).all()
        np.testing.assert_allclose(tr.t_exit[lo : hi - 1], tr.t_enter[lo + 1 : hi])
    mid = 0.5 * (tr.t_enter + tr.t_exit)
    s = tr.segment
    u = seg[s, 0] + mid * (seg[s, 2] - seg[s, 0])
    v = seg[s, 1] + mid * (seg[s, 3] - seg[s, 1])
    np.testing.assert_array_equal(np.floor(u), tr.j)
    np.testing.assert_array_equal(np.floor(v), tr.i)


def test_traversal_special_segments():
    size = 8
    tr = traverse_cells(
        [2.5, -3.0, 1.2, 0.0],
        [2.5, -3.0, 3.5, 3.5],
        [2.5, -1.0, 6.7, 10.0],
        [2.5, -1.0, 3.5, 3.5],
        size,
    )
    assert tr.cells_of(0).tolist() == [[2, 2]]  # zero length inside: its own cell
    assert tr.cells_of(1).tolist() == []  # entirely outside
    assert tr.cells_of(2).tolist() == [[3, j] for j in range(1, 7)]
    # from the edge, out of the far side
    assert tr.cells_of(3).tolist() == [[3, j] for j in range(8)]


def test_traversal_in_world_coordinates():
    geo = GridGeometry(size=10, resolution=0.5, origin_x=-1.0, origin_y=-2.0)
    tr = traverse_segments([-0.9], [-1.9], [0.4], [-1.9], geo)
    assert tr.cells_of(0).tolist() == [[0, 0], [0, 1], [0, 2]]


# --- helpers for scans -----------------------------------------------------------------------


def fan(n, fov_deg):
    """angle_min, angle_max, angle_increment and angles of n beams over fov_deg, centred."""
    inc = math.radians(fov_deg) / (n - 1)
    amin = -math.radians(fov_deg) / 2
    return amin, amin + (n - 1) * inc, inc, amin + inc * np.arange(n)


def wall_ranges(angles, x_wall, laser_x=0.0):
    """Ranges to a wall x = x_wall; +inf where the beam never reaches it."""
    c = np.cos(angles)
    with np.errstate(divide="ignore"):
        return np.where(c > 1e-9, (x_wall - laser_x) / c, np.inf).astype(np.float32)


def single_beam(r, range_min=0.05, range_max=30.0, model=BEAMS):
    return scan_to_counts([r], 0.0, 0.0, 0.01, range_min, range_max, model)


# --- one beam ----------------------------------------------------------------------------------


def test_a_hit_marks_its_cell_and_frees_the_cells_before():
    c = single_beam(3.01)
    hit_col = int(3.01 / RES)  # 154
    assert c.dtype == np.int8 and c.shape == (256, 256)
    assert c[128, hit_col] == 1
    np.testing.assert_array_equal(c[128, :hit_col], -1)
    assert np.count_nonzero(c) == hit_col + 1  # nothing beyond the hit, nothing off the beam


def test_laser_pose_in_base_link():
    model = LaserModel(x=1.0, y=0.5, yaw=math.pi / 2, mode="beams")
    c = scan_to_counts([1.0], 0.0, 0.0, 0.01, 0.05, 30.0, model)
    i, j, _ = PROXIMAL_GRID.world_to_cell(1.0 + 1e-6, 1.5)  # the beam runs along +y from (1, 0.5)
    assert c[int(i), int(j)] == 1
    occupied = np.argwhere(c > 0).tolist()
    assert occupied == [[int(i), int(j)]]
    free = np.argwhere(c < 0)
    assert (free[:, 1] == int(j)).all() and free[:, 0].min() == int((0.5 + 2.5) / RES)


def test_laser_behind_the_grid_still_sees_into_it():
    model = LaserModel(x=-0.5, mode="beams")
    c = scan_to_counts([2.0], 0.0, 0.0, 0.01, 0.05, 30.0, model)
    hit_col = int(1.5 / RES)
    assert c[128, hit_col] == 1
    np.testing.assert_array_equal(c[128, :hit_col], -1)


# --- REP-117 ----------------------------------------------------------------------------------


def test_plus_inf_clears_up_to_range_max():
    c = single_beam(np.inf, range_max=2.0)
    last_free = int(2.0 / RES) - 1  # the cell that contains 2.0 m is not passed through
    np.testing.assert_array_equal(c[128, : last_free + 1], -1)
    assert np.count_nonzero(c) == last_free + 1 and c.max() == 0


def test_plus_inf_is_ignored_when_inf_clears_is_off():
    model = LaserModel(mode="beams", inf_clears=False)
    with pytest.raises(InputRejected) as err:
        single_beam(np.inf, model=model)
    assert err.value.reason == "all_invalid"
    # next to a good beam it adds nothing
    amin, amax, inc, _ = fan(2, 10.0)
    both = scan_to_counts([np.inf, 2.0], amin, amax, inc, 0.05, 30.0, model)
    good = scan_to_counts([np.nan, 2.0], amin, amax, inc, 0.05, 30.0, model)
    np.testing.assert_array_equal(both, good)


@pytest.mark.parametrize("reading", [-np.inf, np.nan, 0.01, 31.0])
def test_unusable_readings_are_ignored(reading):
    amin, amax, inc, _ = fan(2, 10.0)
    with_bad = scan_to_counts([reading, 2.0], amin, amax, inc, 0.05, 30.0, BEAMS)
    only_good = scan_to_counts([2.0], amax, amax, inc, 0.05, 30.0, BEAMS)
    assert np.count_nonzero(only_good) > 0
    np.testing.assert_array_equal(with_bad, only_good)
    with pytest.raises(InputRejected) as err:
        single_beam(reading)
    assert err.value.reason == "all_invalid"


def test_readings_at_the_range_limits_count():
    assert single_beam(2.0, range_min=2.0)[128, int(2.0 / RES)] == 1
    assert single_beam(2.0, range_max=2.0)[128, int(2.0 / RES)] == 1


def test_hits_outside_the_grid_still_clear_inside():
    c = single_beam(12.0)
    np.testing.assert_array_equal(c[128], -1)
    assert c.max() == 0


# --- fov, directions, lengths --------------------------------------------------------------------


def test_beams_outside_the_fov_are_ignored():
    amin, amax, inc, angles = fan(1081, 270.0)
    r = np.full(1081, 2.0, dtype=np.float32)
    wide = scan_to_counts(r, amin, amax, inc, 0.05, 30.0, BEAMS)
    narrow = scan_to_counts(
        r, amin, amax, inc, 0.05, 30.0, LaserModel(mode="beams", fov=math.radians(90))
    )

    def bearings(c):
        # cells beyond 1 m, where a cell spans less than 1.2 degrees of bearing
        x, y = PROXIMAL_GRID.cell_center(*np.nonzero(c))
        far = np.hypot(x, y) > 1.0
        return np.degrees(np.abs(np.arctan2(y[far], x[far])))

    assert bearings(wide).max() > 80.0
    assert bearings(narrow).max() <= 45.0 + 1.2  # a cell's width of slack at the fov edge
    assert bearings(narrow).min() < 1.0
    yawed = LaserModel(mode="beams", fov=math.radians(90), yaw=math.radians(45))
    left = scan_to_counts(r, amin, amax, inc, 0.05, 30.0, yawed)
    x, y = PROXIMAL_GRID.cell_center(*np.nonzero(left))
    far = np.hypot(x, y) > 1.0
    assert np.degrees(np.arctan2(y[far], x[far])).min() >= -1.2  # now the whole fov is to the left
    with pytest.raises(InputRejected) as err:
        scan_to_counts(
            r[:5], amax - 4 * inc, amax, inc, 0.05, 30.0, LaserModel(fov=math.radians(90))
        )
    assert err.value.reason == "all_invalid"


def test_clockwise_scans_give_the_same_grid():
    amin, amax, inc, angles = fan(361, 180.0)
    r = np.random.default_rng(7).uniform(0.5, 6.0, size=361).astype(np.float32)
    for model in (BEAMS, POLYGON):
        ccw = scan_to_counts(r, amin, amax, inc, 0.05, 30.0, model)
        cw = scan_to_counts(r[::-1], amax, amin, -inc, 0.05, 30.0, model)
        np.testing.assert_array_equal(ccw, cw)


def test_ranges_length_tolerates_one_beam_either_way():
    amin, amax, inc, _ = fan(181, 90.0)
    for n in (180, 181, 182):
        scan_to_counts(np.full(n, 2.0), amin, amax, inc, 0.05, 30.0)
    for n in (179, 183, 10):
        with pytest.raises(InputRejected) as err:
            scan_to_counts(np.full(n, 2.0), amin, amax, inc, 0.05, 30.0)
        assert err.value.reason == "ranges_length"


@pytest.mark.parametrize("inc", [0.0, float("nan"), float("inf")])
def test_bad_angle_increment_is_rejected(inc):
    with pytest.raises(InputRejected) as err:
        scan_to_counts([1.0, 1.0], 0.0, 0.01, inc, 0.05, 30.0)
    assert err.value.reason == "angle_increment"


@pytest.mark.parametrize(
    "rmin, rmax", [(float("nan"), 30.0), (0.1, float("nan")), (5.0, 1.0), (-1.0, 3.0)]
)
def test_bad_range_limits_are_rejected(rmin, rmax):
    with pytest.raises(InputRejected) as err:
        scan_to_counts([1.0], 0.0, 0.0, 0.01, rmin, rmax)
    assert err.value.reason == "range_limits"


def test_a_real_laserscan_message_with_all_nan_is_rejected():
    msg = LaserScan()
    msg.angle_min, msg.angle_max, msg.angle_increment = -0.5, 0.5, 0.01
    msg.range_min, msg.range_max = 0.05, 20.0
    msg.ranges = [float("nan")] * 101
    with pytest.raises(InputRejected) as err:
        scan_to_counts(
            msg.ranges,
            msg.angle_min,
            msg.angle_max,
            msg.angle_increment,
            msg.range_min,
            msg.range_max,
        )
    assert err.value.reason == "all_invalid"
    msg.ranges = [3.0] * 101
    c = scan_to_counts(
        msg.ranges, msg.angle_min, msg.angle_max, msg.angle_increment, msg.range_min, msg.range_max
    )
    assert c[128, int(3.0 / RES)] >= 1


# --- walls in both modes
# --------------------------------------------------------------------------


def test_wall_at_known_range_in_both_modes():
    amin, amax, inc, angles = fan(1081, 270.0)
    r = wall_ranges(angles, 4.01)
    wall_col = int(4.01 / RES)  # 205
    for model in (BEAMS, POLYGON):
        c = scan_to_counts(r, amin, amax, inc, 0.05, 30.0, model)
        occupied = np.argwhere(c > 0)
        assert set(occupied[:, 1].tolist()) == {wall_col}
        # beams hit the wall 1.8 cm apart straight ahead (less than a cell), wider apart off-axis
        _, y = PROXIMAL_GRID.cell_center(np.arange(256), 0)
        assert (c[np.abs(y) < 1.5, wall_col] > 0).all()
        assert (c[:, wall_col + 1 :] == 0).all()  # nothing behind the wall
        # in front of the wall, where the readings are within range_max (|bearing| < 82 deg)
        x, y = PROXIMAL_GRID.cell_centers()
        front = (x < 4.0) & (np.abs(np.degrees(np.arctan2(y, x))) < 75.0)
        assert (c[front] < 0).mean() > (0.99 if model.mode == "beams" else 0.999999)
    beams = scan_to_counts(r, amin, amax, inc, 0.05, 30.0, BEAMS)
    polygon = scan_to_counts(r, amin, amax, inc, 0.05, 30.0, POLYGON)
    assert beams.min() == -10  # many beams through the cells near the laser, clipped
    assert polygon[:, :wall_col].min() == -1  # at most -1 per scan from the free area


def test_polygon_mode_fills_the_moire_that_beams_leave_at_range():
    amin, amax, inc, angles = fan(91, 90.0)  # 1 degree steps: 7 cm apart at 4 m
    r = wall_ranges(angles, 4.51)
    beams = scan_to_counts(r, amin, amax, inc, 0.05, 30.0, BEAMS)
    polygon = scan_to_counts(r, amin, amax, inc, 0.05, 30.0, POLYGON)
    x, y = PROXIMAL_GRID.cell_centers()
    ring = (x > 3.8) & (x < 4.3) & (np.abs(np.degrees(np.arctan2(y, x))) < 40.0)
    assert (beams[ring] == 0).mean() > 0.3  # unknown gaps between the beams
    assert (polygon[ring] == -1).all()  # the visibility polygon has none
    np.testing.assert_array_equal(polygon > 0, beams > 0)  # hits are the same


def test_polygon_wedges_stop_at_range_jumps():
    amin, amax, inc, angles = fan(91, 90.0)
    r = np.full(91, 4.0, dtype=np.float32)
    r[:45] = 2.0  # a doorway edge between the beams at -1 and 0 degrees
    c = scan_to_counts(r, amin, amax, inc, 0.05, 30.0, POLYGON)
    x, y = PROXIMAL_GRID.cell_centers()
    d, b = np.hypot(x, y), np.degrees(np.arctan2(y, x))
    # beyond 2 m, the wedge spanning the jump (bearings -1..0 degree) is free only along its beams
    edge_wedge = (d > 2.3) & (d < 3.5) & (b > -0.8) & (b < -0.2)
    assert edge_wedge.any() and (c[edge_wedge] == 0).any()
    assert (c[(d > 2.3) & (d < 3.5) & (b > 5) & (b < 40)] == -1).all()
    # with no wedge allowed, polygon mode frees exactly what the beams cross
    no_wedges = LaserModel(mode="polygon", polygon_max_gap=0.0)
    np.testing.assert_array_equal(
        scan_to_counts(r, amin, amax, inc, 0.05, 30.0, no_wedges) < 0,
        scan_to_counts(r, amin, amax, inc, 0.05, 30.0, BEAMS) < 0,
    )


def test_polygon_clears_between_no_return_beams():
    amin, amax, inc, angles = fan(91, 90.0)
    r = np.full(91, np.inf, dtype=np.float32)
    c = scan_to_counts(r, amin, amax, inc, 0.05, 3.0, POLYGON)
    x, y = PROXIMAL_GRID.cell_centers()
    d, b = np.hypot(x, y), np.degrees(np.abs(np.arctan2(y, x)))
    assert (c[(d < 2.9) & (b < 44)] == -1).all()
    assert (c[d > 3.0 + RES] == 0).all() and c.max() == 0


def test_bad_model_settings_are_refused():
    with pytest.raises(ValueError):
        LaserModel(mode="rays")
    with pytest.raises(ValueError):
        LaserModel(polygon_max_gap=-0.1)
    with pytest.raises(ValueError):
        LaserModel(fov=0.0)


# --- a blinded laser is not a free room --------------------------------------


def _blinded_chain(min_returns: int):
    """An all-+inf 270 degree scan (the bundled bag's laser) through the mapper's model and the
    predictor's completion (with a model that knows nothing), then the governor's policy with a
    straight plan: what the robot would do if the grid were published."""
    from proxmap_ros.core.completion import complete
    from proxmap_ros.core.governor import Governor, GovernorSettings
    from proxmap_ros.core.grid import encode_counts

    n = 1081
    amin, amax, inc, _ = fan(n, 270.0)
    model = LaserModel(min_returns=min_returns)
    counts = scan_to_counts(np.full(n, np.inf, np.float32), amin, amax, inc, 0.05, 10.0, model)
    unknown = np.full(PROXIMAL_GRID.shape, -1, np.int8)
    _, confidence = complete(encode_counts(counts), unknown, unknown)
    gov = Governor(GovernorSettings())
    gov.grid(10.0, 0, confidence, PROXIMAL_GRID)
    gov.plan(10.0, "base_link", np.stack([np.linspace(0.0, 3.0, 31), np.zeros(31)], axis=1))
    return gov.decide(10.0, 0)[0]


def test_a_scan_without_a_single_return_is_refused_not_a_free_room():
    # REP-117 literally (the simulator's exact laser): +inf frees the whole field of view, and the
    # governor would drive at its corridor-free speed
    assert _blinded_chain(min_returns=0) >= 0.7
    # the deployed default refuses it: no grid, so the governor's grid goes stale and it stops
    from proxmap_ros.core.laser import DEPLOYED_MIN_RETURNS

    assert DEPLOYED_MIN_RETURNS >= 1
    with pytest.raises(InputRejected) as err:
        _blinded_chain(min_returns=DEPLOYED_MIN_RETURNS)
    assert err.value.reason == "no_returns" and "laser.min_returns" in err.value.detail


def test_min_returns_counts_finite_returns_in_range_and_in_the_fov():
    amin, amax, inc, _ = fan(5, 90.0)
    three = LaserModel(min_returns=3)
    ranges = [np.inf, 2.0, 2.0, 2.0, np.inf]
    # +inf clears as usual
    assert scan_to_counts(ranges, amin, amax, inc, 0.05, 10.0, three).min() == -1
    for fewer in (
        [np.inf, 2.0, 2.0, 31.0, np.inf],  # one out of range
        [np.inf, 2.0, 2.0, np.nan, np.inf],
    ):
        with pytest.raises(InputRejected) as err:
            scan_to_counts(fewer, amin, amax, inc, 0.05, 10.0, three)
        assert err.value.reason == "no_returns"
    narrow = LaserModel(min_returns=3, fov=math.radians(30.0))  # only the middle beam is in view
    with pytest.raises(InputRejected):
        scan_to_counts(ranges, amin, amax, inc, 0.05, 10.0, narrow)
    with pytest.raises(ValueError):
        LaserModel(min_returns=-1)


def test_scans_with_more_beams_than_allowed_are_refused_before_any_work():
    from proxmap_ros.core.cache import GeometryCache

    cache = GeometryCache()
    amin, amax, inc, _ = fan(101, 90.0)
    with pytest.raises(InputRejected) as err:
        scan_to_counts(
            np.full(101, 2.0), amin, amax, inc, 0.05, 10.0, POLYGON, cache=cache, max_beams=100
        )
    assert err.value.reason == "too_many_beams" and cache.builds == 0
    scan_to_counts(
        np.full(101, 2.0), amin, amax, inc, 0.05, 10.0, POLYGON, cache=cache, max_beams=101
    )
    assert cache.builds == 1 and len(cache) == 1 and cache.nbytes > 0
