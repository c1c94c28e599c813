"""The one scorer of both protocols (``metrics.ProtocolAccumulator``) that proxmap evaluate and
proxmap bag-eval share: the same counts as the per-function definitions, batch by batch."""

from __future__ import annotations

import numpy as np
import pytest

from proxmap_ros.core import grid as g
from proxmap_ros.learning import metrics as M


def _grids(rng, n):
    inp = rng.choice([g.FREE, g.UNKNOWN, g.OCCUPIED], (n, 256, 256), p=[0.2, 0.75, 0.05])
    tgt = np.where(
        inp != g.UNKNOWN,
        inp,
        rng.choice([g.FREE, g.UNKNOWN, g.OCCUPIED], (n, 256, 256), p=[0.5, 0.4, 0.1]),
    )
    pred = np.where(
        inp != g.UNKNOWN, inp, rng.choice([g.FREE, g.UNKNOWN, g.OCCUPIED], (n, 256, 256))
    )
    return inp, tgt, pred


def test_the_accumulator_gives_the_counts_of_the_protocol_functions_in_any_batching():
    rng = np.random.default_rng(3)
    inp, tgt, pred = _grids(rng, 5)
    acc = M.ProtocolAccumulator()
    acc.add(inp[:2], tgt[:2], pred[:2])
    for k in range(2, 5):
        acc.add(inp[k], tgt[k], pred[k])  # single (H, W) grids too
    result = acc.result()
    cms = M.confusions(inp, tgt, pred)
    for s in M.CELL_SETS:
        np.testing.assert_array_equal(acc.cms[s], cms[s])
    assert result["row"] == M.evaluation_cell_protocol(cms)
    expected = M.paper_protocol(M.per_map_confusion(tgt, pred))
    assert result["paper"]["maps"] == 5
    np.testing.assert_allclose(result["paper"]["confusion"], expected["confusion"], atol=1e-12)
    assert result["paper"]["occupied"]["f1"] == pytest.approx(expected["occupied"]["f1"])
    bands = M.occupied_f1_by_distance(M.band_confusions(inp, tgt, pred, M.distance_masks()))
    assert result["occupied_by_distance"] == bands


def test_mismatched_grids_are_refused():
    with pytest.raises(ValueError, match="matching"):
        M.ProtocolAccumulator().add(
            np.zeros((1, 256, 256)), np.zeros((1, 256, 256)), np.zeros((1, 128, 128))
        )


def test_int8_counts_classify_by_the_table_exactly_as_by_the_probability_rule():
    counts = np.arange(-128, 128, dtype=np.int8).reshape(16, 16)
    np.testing.assert_array_equal(
        g.counts_to_class(counts), g.prob_to_class(g.counts_to_prob(counts))
    )
    assert g.counts_to_class(np.int8(0)) == g.UNKNOWN and g.counts_to_class(np.int8(-1)) == g.FREE


def test_nearest_known_fill_matches_a_brute_force_search():
    rng = np.random.default_rng(5)
    for _ in range(3):
        c = np.full((40, 56), g.UNKNOWN)
        n = int(rng.integers(1, 30))
        i, j = rng.integers(0, 40, n), rng.integers(0, 56, n)
        c[i, j] = rng.choice([g.FREE, g.OCCUPIED], n)
        known = np.argwhere(c != g.UNKNOWN)
        out = M.nearest_known_fill(c)
        for a, b in np.argwhere(c == g.UNKNOWN)[::7]:
            d2 = ((known - (a, b)) ** 2).sum(1)
            assert out[a, b] in set(c[tuple(known[d2 == d2.min()].T)])
