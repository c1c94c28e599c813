"""The near-field report (``learning.near_field``) on hand-made grids, each figure counted by
hand, and its place in ``proxmap evaluate``'s output."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from proxmap_ros.core import grid as g
from proxmap_ros.core.completion import complete_counts, completed_classes
from proxmap_ros.core.speed_law import SpeedLawParams
from proxmap_ros.learning import metrics as M
from proxmap_ros.learning.near_field import (
    NearField,
    NearFieldAccumulator,
    markdown_near_field,
    region_scores,
)

F, U, O = g.FREE, g.UNKNOWN, g.OCCUPIED  # noqa: E741 - the paper's free/unknown/occupied

#: 10 x 10 cells of 0.1 m: cell centres x = 0.05 .. 0.95 ahead, y = -0.45 .. 0.45 across
SMALL = g.GridGeometry(size=10, resolution=0.1, origin_x=0.0, origin_y=-0.5)
#: a 0.2 m corridor (rows 4 and 5), bands 0.2 m (columns 0-1) and 0.5 m (columns 0-4),
#: lookahead 0.8 m (columns 0-7), stop distance 0.3 m (columns 0-2)
FIELD = NearField(bands=(0.2, 0.5), robot_width=0.2, lookahead=0.8, stop_distance=0.3)


def _hand_made():
    """Truth and completed classes; every cell not listed is unknown in both."""
    truth = np.full(SMALL.shape, U)
    pred = np.full(SMALL.shape, U)
    cells = {  # (row, column): (truth, prediction)
        (4, 0): (O, F),  # an obstacle called free, inside the stop distance
        (5, 0): (O, O),
        (4, 1): (F, F),
        (5, 1): (U, F),  # free where the truth does not know
        (4, 2): (F, U),  # left unknown: a missed free cell
        (5, 2): (O, O),
        (4, 3): (F, F),  # corridor, beyond the stop distance
        (5, 4): (F, O),  # a free cell called occupied
        (0, 0): (F, F),  # band, outside the corridor
        (9, 1): (O, F),
        (4, 7): (O, F),  # corridor, beyond the 0.5 m band, within the lookahead
        (4, 9): (O, F),  # beyond the lookahead: in no region
    }
    for (i, j), (t, p) in cells.items():
        truth[i, j], pred[i, j] = t, p
    return truth, pred


def test_the_regions_are_the_cells_whose_centres_lie_ahead_within_each_reach():
    masks = FIELD.masks(SMALL)
    assert list(masks) == [
        "corridor 0-0.2 m",
        "band 0-0.2 m",
        "corridor 0-0.5 m",
        "band 0-0.5 m",
        "corridor 0-0.8 m",
        "corridor 0-0.3 m",
    ]
    rows, cols = np.nonzero(masks["corridor 0-0.3 m"])
    assert set(rows.tolist()) == {4, 5} and set(cols.tolist()) == {0, 1, 2}
    assert {k: int(m.sum()) for k, m in masks.items()} == {
        "corridor 0-0.2 m": 4,
        "band 0-0.2 m": 20,
        "corridor 0-0.5 m": 10,
        "band 0-0.5 m": 50,
        "corridor 0-0.8 m": 16,
        "corridor 0-0.3 m": 6,
    }
    assert FIELD.stop_region == "corridor 0-0.3 m"


def test_the_defaults_are_the_speed_laws_on_the_papers_grid():
    law = SpeedLawParams()
    field = NearField()
    assert (field.robot_width, field.lookahead, field.stop_distance) == (
        law.robot_width,
        law.lookahead,
        law.stop_distance,
    )
    masks = field.masks()
    # 5 m / 256 cells: x < 0.5 m is columns 0-25, x < 0.3 m columns 0-14, x < 2 m columns 0-101;
    # |y| <= 0.3 m is rows 113-142
    assert int(masks["band 0-0.5 m"].sum()) == 26 * 256
    assert int(masks["corridor 0-0.5 m"].sum()) == 26 * 30
    assert int(masks["corridor 0-0.3 m"].sum()) == 15 * 30
    assert int(masks["corridor 0-2 m"].sum()) == 102 * 30
    assert np.nonzero(masks["corridor 0-1 m"].any(axis=1))[0].tolist() == list(range(113, 143))


def test_stop_distance_figures_by_hand():
    truth, pred = _hand_made()
    acc = NearFieldAccumulator(SMALL, FIELD)
    acc.add(truth, pred)
    s = acc.result()["regions"]["corridor 0-0.3 m"]
    # six cells: (4,0) O->F, (5,0) O->O, (4,1) F->F, (5,1) U->F, (4,2) F->U, (5,2) O->O
    assert s["cells"] == 6
    assert (s["occupied_cells"], s["occupied_called_free"]) == (3, 1)
    assert s["false_free"] == pytest.approx(1 / 3)
    assert (s["unknown_truth_cells"], s["unknown_truth_called_free_cells"]) == (1, 1)
    assert s["unknown_truth_called_free"] == 1.0
    assert s["not_free_called_free"] == pytest.approx(2 / 4)
    # called free with known truth: (4,0) occupied, (4,1) free; truly free: (4,1), (4,2)
    assert s["free"]["precision"] == pytest.approx(1 / 2)
    assert s["free"]["recall"] == pytest.approx(1 / 2)
    assert s["free"]["support"] == 2
    assert s["truth_known"] == pytest.approx(5 / 6)
    assert s["left_unknown"] == pytest.approx(1 / 6)
    assert s["called_occupied"] == pytest.approx(2 / 6)


def test_free_precision_and_recall_per_band_and_corridor_by_hand():
    truth, pred = _hand_made()
    acc = NearFieldAccumulator(SMALL, FIELD)
    acc.add(truth, pred)
    r = acc.result()["regions"]
    expected = {
        # region: (free called free, occupied called free, truly free, occupied cells)
        "corridor 0-0.2 m": (1, 1, 1, 2),  # (4,1) | (4,0) | (4,1) | (4,0), (5,0)
        "band 0-0.2 m": (2, 2, 2, 3),  # + (0,0) and (9,1)
        "corridor 0-0.5 m": (2, 1, 4, 3),  # (4,1),(4,3) | (4,0) | + (4,2), (5,4) | + (5,2)
        "band 0-0.5 m": (3, 2, 5, 4),
        "corridor 0-0.8 m": (2, 2, 4, 4),  # + (4,7), not (4,9)
    }
    for name, (ff, of, free, occ) in expected.items():
        s = r[name]
        assert s["free"]["precision"] == pytest.approx(ff / (ff + of)), name
        assert s["free"]["recall"] == pytest.approx(ff / free), name
        assert s["false_free"] == pytest.approx(of / occ), name
        assert s["occupied_cells"] == occ, name


def test_maps_are_summed_in_any_batching_and_an_empty_class_gives_no_ratio():
    truth, pred = _hand_made()
    one = NearFieldAccumulator(SMALL, FIELD)
    one.add(np.stack([truth, truth]), np.stack([pred, np.full_like(pred, F)]))
    two = NearFieldAccumulator(SMALL, FIELD)
    two.add(truth, pred)
    two.add(truth, np.full_like(pred, F))
    assert one.result() == two.result() and one.result()["maps"] == 2
    s = one.result()["regions"]["corridor 0-0.3 m"]
    assert (s["occupied_cells"], s["occupied_called_free"]) == (6, 4)  # 1 + all 3
    nothing = region_scores(np.zeros((3, 3), np.int64))
    assert math.isnan(nothing["false_free"]) and math.isnan(nothing["free"]["precision"])


def test_the_protocol_accumulator_carries_the_near_field_of_its_grids():
    rng = np.random.default_rng(2)
    inp = rng.choice([F, U, O], (3, 256, 256), p=[0.3, 0.6, 0.1])
    tgt = rng.choice([F, U, O], (3, 256, 256))
    pred = np.where(inp != U, inp, rng.choice([F, U, O], (3, 256, 256)))
    acc = M.ProtocolAccumulator()
    acc.add(inp, tgt, pred)
    near = NearFieldAccumulator()
    near.add(tgt, pred)
    assert acc.result()["near_field"] == near.result()


def test_completed_classes_are_the_classes_the_predictor_publishes():
    """Sensed cells win, model cells keep the model's class: decoding complete_counts' wire gives
    completed_classes, and so does evaluation.sensed_over on class grids."""
    from proxmap_ros.learning.evaluation import sensed_over

    rng = np.random.default_rng(4)
    counts = rng.integers(g.COUNT_MIN, g.COUNT_MAX + 1, (32, 32)).astype(np.int8)
    counts[rng.random((32, 32)) < 0.5] = 0
    p = rng.dirichlet([1, 1, 1], (32, 32)).astype(np.float32)
    p_free, p_occ = p[..., 0], p[..., 2]
    classes = np.argmax(p, axis=-1)
    wire, _ = complete_counts(counts, classes, p_free, p_occ)
    published = g.prob_to_class(g.decode_prob(wire))
    np.testing.assert_array_equal(completed_classes(counts, classes), published)
    np.testing.assert_array_equal(sensed_over(g.counts_to_class(counts), classes), published)


def test_the_markdown_tables_show_the_figures():
    truth, pred = _hand_made()
    acc = NearFieldAccumulator(SMALL, FIELD)
    acc.add(truth, pred)
    text = markdown_near_field({"hand": acc.result()})
    assert "| corridor 0-0.2 m P / R |" in text.splitlines()[2] + " |"
    row = [line for line in text.splitlines() if line.startswith("| hand |")]
    assert row[0].startswith("| hand | 50.00% / 100.00% | 50.00% / 100.00% | 66.67% / 50.00% |")
    assert row[1] == (
        "| hand | 33.33% (1 / 3) | 100.00% (1 / 1) | 50.00% | 50.00% / 50.00% | 16.67% | 33.33% |"
    )
    assert markdown_near_field({}) == ""


def test_evaluate_reports_the_near_field_of_every_method(tmp_path, capsys):
    from learning_data import TINY, write_rooms

    from proxmap_ros.cli.main import main as proxmap
    from proxmap_ros.data.shards import load_dataset
    from proxmap_ros.learning.checkpoint import save_checkpoint
    from proxmap_ros.learning.inference import GridPredictor
    from proxmap_ros.learning.variants import build_model

    data = write_rooms(tmp_path / "test", 5, seed=8)
    path = save_checkpoint(
        tmp_path / "m.pt", *build_model("proxmap", width=4, pool=1, geometry=TINY, name="tiny")
    )
    out = tmp_path / "eval"
    args = ["evaluate", "--data", str(data), "--models", str(path), "--out", str(out)]
    assert proxmap([*args, "--quiet", "--threads", "1", "--examples", "0"]) == 0
    printed = capsys.readouterr().out
    assert "near field ahead of the robot" in printed and "| Nearest known cell |" in printed
    methods = json.loads((out / "results.json").read_text())["methods"]
    pairs = load_dataset(data)
    in_cls, tg_cls = g.counts_to_class(pairs["inputs"]), g.counts_to_class(pairs["targets"])
    nearest = NearFieldAccumulator(TINY)
    nearest.add(tg_cls, M.nearest_known_fill(in_cls))
    for name, s in nearest.result()["regions"].items():
        assert (
            methods["Nearest known cell"]["near_field"]["regions"][name]["confusion"]
            == (s["confusion"])
        )
    predictor = GridPredictor(path, threads=1)
    model = NearFieldAccumulator(TINY)
    for counts, t in zip(pairs["inputs"], tg_cls):
        model.add(t, completed_classes(counts, predictor.predict(counts).classes))
    got = methods["ProxMaP"]["near_field"]["regions"]["corridor 0-0.3 m"]
    assert got["confusion"] == model.result()["regions"]["corridor 0-0.3 m"]["confusion"]
    assert "## Near field ahead of the robot" in (out / "results.md").read_text()


def test_a_merge_with_a_run_made_before_the_report_leaves_the_near_field_out(tmp_path):
    from learning_data import write_rooms

    from proxmap_ros.cli.main import main as proxmap
    from proxmap_ros.learning.evaluation import merge_results

    data = write_rooms(tmp_path / "test", 3, seed=9)
    common = ["--data", str(data), "--quiet", "--threads", "1", "--examples", "0"]
    for name in ("old", "new"):
        assert proxmap(["evaluate", *common, "--out", str(tmp_path / name)]) == 0
    merged = merge_results([tmp_path / "new", tmp_path / "new"], tmp_path / "both")
    assert all("near_field" in v for v in merged["methods"].values())
    assert "## Near field" in (tmp_path / "both" / "results.md").read_text()
    old = json.loads((tmp_path / "old" / "results.json").read_text())
    for v in old["methods"].values():
        del v["near_field"]
    (tmp_path / "old" / "results.json").write_text(json.dumps(old))
    merge_results([tmp_path / "old", tmp_path / "new"], tmp_path / "mixed")
    assert "## Near field" not in (tmp_path / "mixed" / "results.md").read_text()


def test_lengths_must_be_positive():
    with pytest.raises(ValueError, match="positive"):
        NearField(stop_distance=0.0)
