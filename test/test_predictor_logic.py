"""The predictor's pure logic: how model outputs become grid values, sensed-cell preference,
and resampling between grid geometries. No rclpy, no model: fast and exact."""

from __future__ import annotations

import numpy as np
import pytest

from proxmap_ros.core.completion import (
    ConfidenceMapping,
    DecisionRule,
    GridResampler,
    complete,
    complete_counts,
    model_wire,
)
from proxmap_ros.core.grid import (
    FREE,
    FREE_WIRE_MAX,
    OCCUPIED,
    OCCUPIED_WIRE_MIN,
    PREDICTED_FREE_CONFIDENCE_MAX,
    PROXIMAL_GRID,
    SENSED_FREE_CONFIDENCE_MIN,
    UNKNOWN,
    WIRE_UNKNOWN,
    GridGeometry,
    counts_to_class,
    decode_counts,
    decode_prob,
    encode_counts,
    prob_to_class,
)
from proxmap_ros.nodes.predictor import LatestGrid


def random_probabilities(shape, rng):
    logits = rng.normal(scale=3.0, size=(3,) + shape).astype(np.float32)
    p = np.exp(logits) / np.exp(logits).sum(axis=0)
    return p[FREE], p[UNKNOWN], p[OCCUPIED]


def test_model_values_classify_as_the_model_class_under_both_decodings():
    rng = np.random.default_rng(0)
    p_free, p_unknown, p_occ = random_probabilities((64, 64), rng)
    classes = np.argmax(np.stack([p_free, p_unknown, p_occ]), axis=0)
    wire, confidence = model_wire(
        classes, p_free, p_occ, ConfidenceMapping(predicted_obstacles_stop=True)
    )
    _, default = model_wire(classes, p_free, p_occ)
    # by default a predicted obstacle slows the robot like an unknown cell; it does not stop it
    assert np.all(default[classes == OCCUPIED] == WIRE_UNKNOWN)
    assert np.array_equal(default[classes != OCCUPIED], confidence[classes != OCCUPIED])

    assert np.all(wire[classes == UNKNOWN] == WIRE_UNKNOWN)
    known = classes != UNKNOWN
    assert np.array_equal(prob_to_class(decode_prob(wire))[known], classes[known])
    assert np.array_equal(counts_to_class(decode_counts(wire))[known], classes[known])
    # free confidence: P(free) inside the class band; unknown-class cells are unknown, not
    # obstacles
    assert np.all(confidence[classes == UNKNOWN] == WIRE_UNKNOWN)
    raw = np.rint(100 * p_free).astype(np.int16)
    capped = np.clip(raw, 100 - FREE_WIRE_MAX, PREDICTED_FREE_CONFIDENCE_MAX)
    assert np.array_equal(confidence[classes == FREE], capped[classes == FREE])
    assert np.array_equal(
        confidence[classes == OCCUPIED],
        np.minimum(raw, 100 - OCCUPIED_WIRE_MIN)[classes == OCCUPIED],
    )
    assert np.all(confidence[classes == FREE] / 100 > 0.495)
    assert np.all(confidence[classes == OCCUPIED] / 100 <= 0.495)


def test_model_value_is_occupied_share_of_the_known_mass_with_a_class_clamp():
    classes = np.array([[FREE, FREE, OCCUPIED, OCCUPIED]])
    p_free = np.array([[0.9, 0.40, 0.05, 0.30]], dtype=np.float32)
    p_occ = np.array([[0.1, 0.39, 0.90, 0.31]], dtype=np.float32)
    wire, _ = model_wire(classes, p_free, p_occ)
    # 0.1/1.0 -> 10; 0.39/0.79 = 0.494 -> 49 clamped to 48; 0.9/0.95 -> 95; 0.31/0.61 = 0.508 -> 51
    # -> 52
    assert wire.tolist() == [[10, FREE_WIRE_MAX, 95, OCCUPIED_WIRE_MIN]]
    assert (FREE_WIRE_MAX, OCCUPIED_WIRE_MIN) == (48, 52)


def test_sensed_cells_win_and_sensed_free_is_trusted_more_than_any_prediction():
    counts = np.array([[-3, 0, 4, 0, -10, 10, -1]])
    observed = encode_counts(counts)
    predicted = np.array([[80, 10, 5, WIRE_UNKNOWN, 90, 2, 3]], dtype=np.int8)
    confidence = np.array([[20, 89, 95, 30, 10, 98, 89]], dtype=np.int8)
    out, free = complete(observed, predicted, confidence)

    sensed = counts != 0
    assert np.array_equal(out[sensed], observed[sensed])
    assert out[0, 1] == 10 and out[0, 3] == WIRE_UNKNOWN
    # sensed free: from SENSED_FREE_CONFIDENCE_MIN (one point) to 100 (COUNT_MIN points)
    assert free[0, 6] == SENSED_FREE_CONFIDENCE_MIN and free[0, 4] == 100
    assert SENSED_FREE_CONFIDENCE_MIN < free[0, 0] < 100
    # sensed occupied: 1 - p, inside the occupied band
    p = 1 / (1 + np.exp(-0.1 * counts))
    occupied = counts > 0
    assert np.array_equal(free[occupied], np.rint(100 * (1 - p)).astype(np.int8)[occupied])
    assert free[0, 1] == 89 and free[0, 3] == 30


def test_no_prediction_is_trusted_more_than_the_least_sensed_free_cell():
    rng = np.random.default_rng(3)
    p_free, p_unknown, p_occ = random_probabilities((64, 64), rng)
    p_free[:8] = 1.0  # a model that is certain
    classes = DecisionRule().classify(p_free, p_occ)
    counts = rng.integers(-10, 11, size=(64, 64)).astype(np.int8)
    counts[::2] = 0
    for mapping in (
        ConfidenceMapping(),
        ConfidenceMapping(sensed_free_min=70, predicted_free_max=60),
    ):
        _, free = complete_counts(counts, classes, p_free, p_occ, mapping)
        sensed_free = free[counts < 0]
        predicted_free = free[(counts == 0) & (classes == FREE)]
        assert predicted_free.size and sensed_free.size
        assert predicted_free.max() <= mapping.predicted_free_max <= sensed_free.min()
    with pytest.raises(ValueError, match="trusted more"):
        ConfidenceMapping(sensed_free_min=70, predicted_free_max=80)


def test_decision_rule_thresholds_and_argmax():
    p_free = np.array([0.50, 0.20, 0.30, 0.10, 0.60])
    p_occ = np.array([0.10, 0.30, 0.25, 0.20, 0.30])
    # argmax over (free, unknown = 1 - free - occ, occupied)
    assert DecisionRule().classify(p_free, p_occ).tolist() == [
        FREE,
        UNKNOWN,
        UNKNOWN,
        UNKNOWN,
        FREE,
    ]
    rule = DecisionRule(occupied_min_p=0.25, free_min_p=0.4)
    # occupied is tested first: 0.30 >= 0.25 beats P(free) 0.60
    assert rule.classify(p_free, p_occ).tolist() == [FREE, OCCUPIED, OCCUPIED, UNKNOWN, OCCUPIED]
    assert (
        DecisionRule.from_config({"task": "classification", "decision": rule.to_config()}) == rule
    )
    assert DecisionRule.from_config({"task": "classification"}).is_argmax
    paper = DecisionRule.from_config({"task": "regression"})
    p = np.array([0.49, 0.495, 0.5, 0.505, 0.6], dtype=np.float32)
    assert paper.classify(1 - p, p).tolist() == prob_to_class(p).tolist()
    for bad in ({"rule": "vote"}, {"rule": "thresholds", "occupied_min_p": 0.3}, [1, 2]):
        with pytest.raises(ValueError):
            DecisionRule.from_config({"task": "classification", "decision": bad})


def test_resampling_the_model_grid_onto_itself_is_the_identity():
    rng = np.random.default_rng(1)
    geometry = GridGeometry.from_extent(32, 5.0)
    counts = rng.integers(-10, 11, size=geometry.shape).astype(np.int8)
    r = GridResampler(geometry, geometry)
    assert np.array_equal(r.to_model(counts), counts)
    assert np.array_equal(r.to_source(counts), counts)


def test_a_finer_grid_fuses_its_evidence_per_model_cell():
    model = GridGeometry.from_extent(4, 4.0)  # 1 m cells
    fine = GridGeometry.from_extent(8, 4.0)  # 0.5 m cells: 2x2 per model cell
    counts = np.zeros(fine.shape, dtype=np.int8)
    counts[0:2, 0:2] = [[3, 0], [0, -1]]  # strongest 3, total +2 -> +3
    counts[0:2, 2:4] = [[-5, 2], [0, 0]]  # strongest 5, total -3 -> -5
    counts[2:4, 0:2] = [[2, -2], [0, 0]]  # a tie cancels -> unknown
    out = GridResampler(fine, model).to_model(counts)
    assert out[0, 0] == 3 and out[0, 1] == -5 and out[1, 0] == 0
    assert np.count_nonzero(out) == 2


def test_a_coarser_grid_is_read_under_each_model_cell_centre_and_mapped_back():
    model = GridGeometry.from_extent(8, 4.0)
    coarse = GridGeometry.from_extent(4, 4.0)
    counts = np.arange(16, dtype=np.int8).reshape(4, 4) - 8
    r = GridResampler(coarse, model)
    up = r.to_model(counts)
    assert np.array_equal(up, np.kron(counts, np.ones((2, 2), dtype=np.int8)))
    assert np.array_equal(r.to_source(up), counts)


def test_cells_outside_the_model_grid_come_back_unknown():
    model = GridGeometry(size=4, resolution=1.0, origin_x=0.0, origin_y=-2.0)
    wider = GridGeometry(size=8, resolution=1.0, origin_x=-2.0, origin_y=-4.0)
    values = np.full(model.shape, 7, dtype=np.int8)
    back = GridResampler(wider, model).to_source(values)
    assert np.count_nonzero(back == 7) == 16
    assert np.all(back[:2] == WIRE_UNKNOWN) and np.all(back[:, :2] == WIRE_UNKNOWN)
    assert np.array_equal(back[2:6, 2:6], values)


def test_the_paper_grid_resamples_to_half_resolution_and_back():
    half = GridGeometry.from_extent(128, PROXIMAL_GRID.extent)
    rng = np.random.default_rng(2)
    counts = rng.integers(-10, 11, size=half.shape).astype(np.int8)
    r = GridResampler(half, PROXIMAL_GRID)
    assert r.to_model(counts).shape == PROXIMAL_GRID.shape
    assert np.array_equal(r.to_source(r.to_model(counts)), counts)


def test_the_mailbox_keeps_only_the_newest_grid_and_counts_the_rest():
    box = LatestGrid()
    assert box.take() is None
    assert box.put("a", 0.0) is False
    assert box.put("b", 1.0) is True
    assert box.put("c", 2.0) is True
    assert box.take() == ("c", 2.0)
    assert box.take() is None
    assert box.skipped == 2


def test_the_mailbox_wakes_its_waiter_with_a_grid_and_lets_it_go_on_stop():
    import threading
    import time

    box, got, stop = LatestGrid(), [], threading.Event()

    def waiter():
        while (item := box.wait(stop.is_set)) is not None:
            got.append(item)

    thread = threading.Thread(target=waiter, daemon=True)
    thread.start()
    box.put("a", 0.0)
    deadline = time.monotonic() + 5.0  # until the waiter took it: a deadline, not a blind sleep
    while not got and time.monotonic() < deadline:
        time.sleep(0.01)
    assert got == [("a", 0.0)]
    stop.set()
    box.wake()
    thread.join(timeout=5.0)
    assert not thread.is_alive(), "wake() lets a stopped waiter return"


def test_the_hybrid_fills_only_what_the_model_leaves_unknown_and_trusts_it_less():
    """A strip the model abstains on takes the nearest known class; sensed and model cells stay."""
    counts = np.zeros((8, 8), dtype=np.int8)
    counts[:, 6:] = -3  # sensed free floor on the right
    counts[0, 7] = 4  # a sensed obstacle
    classes = np.full((8, 8), UNKNOWN)
    classes[:, 3:6] = FREE  # the model fills the middle as free ...
    classes[4, 3] = OCCUPIED  # ... with one obstacle
    p_free = np.where(classes == FREE, 0.95, 0.1).astype(np.float32)
    p_occ = np.where(classes == OCCUPIED, 0.8, 0.05).astype(np.float32)
    hybrid = ConfidenceMapping(fill_abstentions=True, fill_free_confidence=70)

    _, plain = complete_counts(counts, classes, p_free, p_occ)
    wire, free = complete_counts(counts, classes, p_free, p_occ, hybrid)
    assert np.all(plain[:, :3] == WIRE_UNKNOWN)  # without the hybrid the strip stays unknown
    # with it: the model's free cells are copied at the fill's confidence, below a sure model cell
    assert free[0, 0] == 70 and free[0, 2] == 70
    assert free[0, 4] == PREDICTED_FREE_CONFIDENCE_MAX  # the model's own cell, as before
    assert free[4, 2] == WIRE_UNKNOWN  # next to the model's obstacle: filled occupied, slows
    assert wire[4, 2] >= OCCUPIED_WIRE_MIN
    np.testing.assert_array_equal(free[:, 6:], plain[:, 6:])  # sensed cells win, unchanged
    np.testing.assert_array_equal(free[:, 3:6], plain[:, 3:6])  # the model's cells unchanged
    with pytest.raises(ValueError, match="observed counts"):
        model_wire(classes, p_free, p_occ, hybrid)
    with pytest.raises(ValueError, match="fill_free_confidence"):
        ConfidenceMapping(fill_free_confidence=40)
    # never above a predicted cell, whatever the two parameters say
    assert (
        ConfidenceMapping(predicted_free_max=60, sensed_free_min=70).filled_free_confidence == 60
    )
    # the cost map says the same doubt: 100 - 70 = 30 (a model's sure free cell is lower)
    assert wire[0, 0] == 30 and wire[0, 4] < 30


def test_the_known_classes_basis_reads_free_against_obstacle_only():
    """P(unknown) is where the truth stays silent; on that basis it does not lower the speed."""
    classes = np.array([[FREE, FREE]])
    p_free = np.array([[0.6, 0.6]], dtype=np.float32)
    p_occ = np.array([[0.01, 0.3]], dtype=np.float32)
    _, plain = model_wire(classes, p_free, p_occ)
    _, known = model_wire(classes, p_free, p_occ, ConfidenceMapping(free_basis="known_classes"))
    assert plain.tolist() == [[60, 60]]
    assert known.tolist() == [[PREDICTED_FREE_CONFIDENCE_MAX, 67]]  # 0.6 / 0.61 held; 0.6 / 0.9
    with pytest.raises(ValueError, match="free_basis"):
        ConfidenceMapping(free_basis="odds")
