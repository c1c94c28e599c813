"""The proximal grid's conventions: geometry, evidence counts, classes, wire encoding, fusion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from std_msgs.msg import Header

from proxmap_ros.core import grid
from proxmap_ros.core.grid import (
    COUNT_MAX,
    COUNT_MIN,
    FREE,
    OCCUPIED,
    PROXIMAL_GRID,
    UNKNOWN,
    GridGeometry,
    accumulate,
    counts_to_class,
    counts_to_log_odds,
    counts_to_prob,
    decode_counts,
    encode_counts,
    fuse_views,
    one_hot,
    prob_to_class,
)
from proxmap_ros.ros.grid_msgs import grid_msg

RES = 5.0 / 256.0


# --- geometry --------------------------------------------------------------------------------


def test_paper_grid_geometry():
    assert PROXIMAL_GRID.size == 256
    assert PROXIMAL_GRID.resolution == pytest.approx(RES)
    assert PROXIMAL_GRID.extent == pytest.approx(5.0)
    assert (PROXIMAL_GRID.origin_x, PROXIMAL_GRID.origin_y) == (0.0, -2.5)
    assert PROXIMAL_GRID.shape == (256, 256)


def test_cell_centres_are_at_half_cells():
    x, y = PROXIMAL_GRID.cell_center(0, 0)
    assert (x, y) == pytest.approx((0.5 * RES, -2.5 + 0.5 * RES))
    # column j runs along +x, row i along +y
    x, y = PROXIMAL_GRID.cell_center(10, 200)
    assert (x, y) == pytest.approx((200.5 * RES, -2.5 + 10.5 * RES))


def test_world_cell_round_trip_over_every_cell():
    ii, jj = np.indices(PROXIMAL_GRID.shape)
    x, y = PROXIMAL_GRID.cell_center(ii, jj)
    i, j, inside = PROXIMAL_GRID.world_to_cell(x, y)
    assert inside.all()
    np.testing.assert_array_equal(i, ii)
    np.testing.assert_array_equal(j, jj)
    # any point of a cell, not only its centre, maps back to it
    rng = np.random.default_rng(1)
    off = rng.uniform(-0.499, 0.499, size=(2,) + PROXIMAL_GRID.shape) * RES
    i, j, _ = PROXIMAL_GRID.world_to_cell(x + off[0], y + off[1])
    np.testing.assert_array_equal(i, ii)
    np.testing.assert_array_equal(j, jj)


@pytest.mark.parametrize(
    "x, y, inside",
    [
        (0.0, -2.5, True),  # the corner belongs to cell (0, 0)
        (4.999, 2.499, True),
        (5.0, 0.0, False),  # the far edges are outside: x in [0, 5), y in [-2.5, 2.5)
        (1.0, 2.5, False),
        (-1e-9, 0.0, False),
        (1.0, -2.5 - 1e-9, False),
    ],
)
def test_grid_bounds_are_half_open(x, y, inside):
    assert bool(PROXIMAL_GRID.contains(x, y)) is inside


def test_from_extent_centres_on_the_x_axis():
    geo = GridGeometry.from_extent(64, 3.2)
    assert geo.resolution == pytest.approx(0.05)
    assert geo.origin_y == pytest.approx(-1.6)
    assert geo.matches(GridGeometry(64, 0.05 + 1e-9, 0.0, -1.6))
    assert not geo.matches(GridGeometry(64, 0.051, 0.0, -1.6))


@pytest.mark.parametrize("size, resolution", [(0, 0.1), (-3, 0.1), (10, 0.0), (10, float("nan"))])
def test_bad_geometry_is_refused(size, resolution):
    with pytest.raises(ValueError):
        GridGeometry(size=size, resolution=resolution)


def test_occupancy_grid_message_index_convention():
    """data[i * width + j] of the published message is array cell [i, j]: rows along +y."""
    x, y = 3.3, 1.2  # forward and to the left
    i, j, inside = PROXIMAL_GRID.world_to_cell(x, y)
    assert inside and int(i) == int((1.2 + 2.5) / RES) and int(j) == int(3.3 / RES)
    counts = accumulate([i], [j], 1)
    msg = grid_msg(
        encode_counts(counts), PROXIMAL_GRID, Header(stamp=Time(sec=1), frame_id="base_link")
    )
    data = np.asarray(msg.data, dtype=np.int8)
    occupied = np.flatnonzero(data != -1)
    assert occupied.tolist() == [int(i) * msg.info.width + int(j)]
    # a consumer following the OccupancyGrid convention finds the cell where the point is
    k = int(occupied[0])
    cx = msg.info.origin.position.x + (k % msg.info.width + 0.5) * msg.info.resolution
    cy = msg.info.origin.position.y + (k // msg.info.width + 0.5) * msg.info.resolution
    assert abs(cx - x) <= RES / 2 and abs(cy - y) <= RES / 2


# --- accumulation and clipping ----------------------------------------------------------------


def test_accumulate_clips_the_total_not_each_point():
    # 15 hits then 6 frees in one cell: total 9; clipping per point would give 4
    i = np.full(21, 7)
    j = np.full(21, 9)
    delta = np.array([1] * 15 + [-1] * 6)
    counts = accumulate(i, j, delta)
    assert counts.dtype == np.int8 and counts.shape == (256, 256)
    assert counts[7, 9] == 9
    assert np.count_nonzero(counts) == 1
    assert accumulate(np.full(30, 3), np.full(30, 4), 1)[3, 4] == COUNT_MAX
    assert accumulate(np.full(30, 3), np.full(30, 4), -1)[3, 4] == COUNT_MIN


def test_accumulate_ignores_points_outside_and_adds_to_existing():
    counts = accumulate([-1, 0, 256, 5], [0, -1, 3, 256], 1)  # negative indices must not wrap
    assert np.count_nonzero(counts) == 0
    base = accumulate([2], [2], -1)
    total = accumulate([2, 2, 4], [2, 2, 4], [1, 1, -1], counts=base)
    assert total[2, 2] == 1 and total[4, 4] == -1


# --- log-odds, probability, classes ----------------------------------------------------------


def test_log_odds_and_probability_of_counts():
    counts = np.arange(COUNT_MIN, COUNT_MAX + 1)
    np.testing.assert_allclose(counts_to_log_odds(counts), 0.1 * counts, rtol=1e-6)
    np.testing.assert_allclose(
        counts_to_prob(counts), 1.0 / (1.0 + np.exp(-0.1 * counts)), rtol=1e-6
    )
    assert counts_to_prob(0) == pytest.approx(0.5)


@pytest.mark.parametrize(
    "p, cls",
    [
        (0.0, FREE),
        (0.495, FREE),
        (0.4951, UNKNOWN),
        (0.5, UNKNOWN),
        (0.5049, UNKNOWN),
        (0.505, OCCUPIED),
        (1.0, OCCUPIED),
        (float("nan"), UNKNOWN),
    ],
)
def test_class_thresholds(p, cls):
    assert int(prob_to_class(np.array([p]))[0]) == cls


def test_one_count_of_evidence_is_enough_for_a_class():
    # sigmoid(+-0.1) = 0.525 / 0.475: a single point or beam decides the class
    np.testing.assert_array_equal(
        counts_to_class(np.array([-10, -1, 0, 1, 10])), [FREE, FREE, UNKNOWN, OCCUPIED, OCCUPIED]
    )


def test_one_hot_channels_follow_the_class_order():
    rng = np.random.default_rng(2)
    classes = rng.integers(0, 3, size=(2, 5, 7))
    hot = one_hot(classes)
    assert hot.shape == (2, 3, 5, 7) and hot.dtype == np.float32
    np.testing.assert_array_equal(hot.sum(axis=1), 1.0)
    for c in (FREE, UNKNOWN, OCCUPIED):
        np.testing.assert_array_equal(hot[:, c], classes == c)


# --- wire encoding ---------------------------------------------------------------------------


def test_encode_decode_round_trip_over_all_counts():
    counts = np.arange(COUNT_MIN, COUNT_MAX + 1, dtype=np.int8)
    wire = encode_counts(counts)
    assert wire.dtype == np.int8
    assert wire[counts == 0].tolist() == [-1]
    assert len(set(wire.tolist())) == counts.size  # lossless: every count has its own value
    known = wire[counts != 0]
    assert ((known >= 0) & (known <= 100)).all()
    np.testing.assert_array_equal(known, np.rint(100 / (1 + np.exp(-0.1 * counts[counts != 0]))))
    np.testing.assert_array_equal(decode_counts(wire, strict=True), counts)
    grid2d = (
        np.random.default_rng(3)
        .integers(COUNT_MIN, COUNT_MAX + 1, size=(256, 256))
        .astype(np.int8)
    )
    np.testing.assert_array_equal(decode_counts(encode_counts(grid2d)), grid2d)


def test_decode_of_values_no_count_encodes_to():
    exact = set(encode_counts(np.arange(COUNT_MIN, COUNT_MAX + 1)).tolist())
    others = np.array([v for v in range(0, 101) if v not in exact], dtype=np.int8)
    assert others.size > 0
    p = np.clip(others / 100.0, 1e-3, 1 - 1e-3)
    expected = np.clip(np.rint(np.log(p / (1 - p)) / 0.1), COUNT_MIN, COUNT_MAX)
    np.testing.assert_array_equal(decode_counts(others), expected)
    assert decode_counts(np.array([50], dtype=np.int8))[0] == 0
    assert decode_counts(np.array([100], dtype=np.int8))[0] == COUNT_MAX
    assert decode_counts(np.array([0], dtype=np.int8))[0] == COUNT_MIN
    with pytest.raises(ValueError):
        decode_counts(others, strict=True)


def test_decode_prob_marks_unknown():
    prob = grid.decode_prob(np.array([-1, 0, 50, 100], dtype=np.int8))
    assert math.isnan(prob[0])
    np.testing.assert_allclose(prob[1:], [0.0, 0.5, 1.0])


# --- three-view fusion (paper Eq. 1) ----------------------------------------------------------


@pytest.mark.parametrize(
    "center, left, right, fused",
    [
        (3, -2, 0, 3),  # strongest evidence, sign of the total
        (-5, 2, 2, -5),
        (2, 2, -5, -5),
        (1, 4, 2, 4),
        (3, -3, 0, 0),  # a tie of opposite evidence is unknown
        (0, 0, 0, 0),
        (0, -7, 0, -7),  # a cell seen by one side camera only
        (10, 10, 10, 10),
    ],
)
def test_fusion_rule(center, left, right, fused):
    out = fuse_views(np.array([[center]]), np.array([[left]]), np.array([[right]]))
    assert out.dtype == np.int8
    assert int(out[0, 0]) == fused


def test_fusion_matches_the_formula_on_random_grids():
    rng = np.random.default_rng(4)
    views = rng.integers(COUNT_MIN, COUNT_MAX + 1, size=(3, 64, 64)).astype(np.int8)
    expected = np.abs(views.astype(int)).max(axis=0) * np.sign(views.astype(int).sum(axis=0))
    np.testing.assert_array_equal(fuse_views(*views), expected)
    np.testing.assert_array_equal(
        fuse_views(views[0], views[1]),
        np.abs(views[:2].astype(int)).max(axis=0) * np.sign(views[:2].astype(int).sum(axis=0)),
    )
