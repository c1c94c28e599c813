"""The two scoring protocols on hand-made maps with known answers (the paper's per-map
normalisation included), occupied F1 by distance, and the validation threshold choice."""

from __future__ import annotations

import numpy as np
import pytest

from proxmap_ros.core import grid as g
from proxmap_ros.core.completion import DecisionRule
from proxmap_ros.learning import calibration as C
from proxmap_ros.learning import metrics as M

F, U, O = g.FREE, g.UNKNOWN, g.OCCUPIED  # noqa: E741 - the paper's free/unknown/occupied


def test_paper_protocol_normalises_each_map_before_averaging():
    # map 1: 4 cells, all right (2 free, 2 occupied); map 2: 2 x 8 cells, 16 free, 4 predicted
    # occupied
    t1 = np.array([[F, F], [O, O]])
    p1 = t1.copy()
    t2 = np.full((4, 4), F)
    p2 = t2.copy()
    p2[0, :] = O
    per = [M.per_map_confusion(t1, p1)[0], M.per_map_confusion(t2, p2)[0]]
    np.testing.assert_allclose(per[0], [[0.5, 0, 0], [0, 0, 0], [0, 0, 0.5]])
    np.testing.assert_allclose(per[1], [[0.75, 0, 0.25], [0, 0, 0], [0, 0, 0]])
    row = M.paper_protocol(np.stack(per))
    mean = (per[0] + per[1]) / 2  # free->free 0.625, free->occ 0.125, occ->occ 0.25
    np.testing.assert_allclose(row["confusion"], mean)
    assert row["accuracy"] == pytest.approx(0.875)
    assert row["occupied"]["precision"] == pytest.approx(0.25 / 0.375)
    assert row["occupied"]["recall"] == pytest.approx(1.0)
    assert row["free"]["recall"] == pytest.approx(0.625 / 0.75)
    # pooled counts would weigh the 16-cell map 4x: occupied precision 2 / 6, not 2 / 3
    pooled = M.confusion(
        np.concatenate([t1.ravel(), t2.ravel()]), np.concatenate([p1.ravel(), p2.ravel()])
    )
    assert M.class_scores(pooled, O)["precision"] == pytest.approx(2 / 6)
    # the sum-and-count form gives the same
    assert M.paper_protocol(per[0] + per[1], maps=2)["accuracy"] == pytest.approx(0.875)
    # a stack of maps at once
    np.testing.assert_allclose(
        M.per_map_confusion(np.stack([t2, t2]), np.stack([p2, t2])).sum(0),
        per[1] + [[1, 0, 0], [0, 0, 0], [0, 0, 0]],
    )


def test_evaluation_cell_protocol_counts_only_input_unknown_target_known_cells():
    inp = np.array([[U, U, U, F]])
    tgt = np.array([[F, O, U, F]])
    # the observed free cell and the target-unknown cell do not count
    pred = np.array([[F, U, O, F]])
    row = M.evaluation_cell_protocol(M.confusions(inp, tgt, pred))
    assert row["cells"]["evaluation"] == 2
    assert row["free"]["f1"] == pytest.approx(1.0)
    assert row["occupied"]["recall"] == 0.0 and row["left_unknown"] == pytest.approx(0.5)
    assert row["accuracy"] == pytest.approx(0.5)


def test_distance_bands_cover_the_grid_by_range_from_the_robot():
    masks = M.distance_masks(g.PROXIMAL_GRID)
    assert list(masks) == ["0-1 m", "1-2 m", "2-3.5 m", "3.5-5 m"]
    total = sum(m.sum() for m in masks.values())
    x, y = g.PROXIMAL_GRID.cell_centers()
    assert total == (np.hypot(x, y) < 5.0).sum()  # the far corners (> 5 m) are in no band
    i, j = 128, 20  # 0.4 m ahead of the robot
    assert masks["0-1 m"][i, j] and not masks["1-2 m"][i, j]
    inp = np.full(g.PROXIMAL_GRID.shape, U)
    tgt = np.full(g.PROXIMAL_GRID.shape, U)
    tgt[i, j] = O
    tgt[128, 200] = O  # 3.9 m ahead
    pred = np.full(g.PROXIMAL_GRID.shape, U)
    pred[i, j] = O
    f1 = M.occupied_f1_by_distance(M.band_confusions(inp, tgt, pred, masks))
    assert f1["0-1 m"]["f1"] == 1.0 and f1["3.5-5 m"]["f1"] == 0.0 and np.isnan(f1["1-2 m"]["f1"])


def _stats(p_free, p_occ, targets):
    s = C.ValidationStats()
    s.add(
        np.full(len(targets), U)[None],
        np.asarray(targets)[None],
        np.asarray(p_free)[None],
        np.asarray(p_occ)[None],
    )
    return s


def test_threshold_choice_finds_obstacles_the_argmax_hides():
    # occupied cells get P(occ) 0.3 (argmax: unknown 0.5), free cells P(free) 0.8 / P(occ) 0.05
    n_occ, n_free = 50, 500
    p_occ = np.r_[np.full(n_occ, 0.3), np.full(n_free, 0.05)]
    p_free = np.r_[np.full(n_occ, 0.2), np.full(n_free, 0.8)]
    targets = np.r_[np.full(n_occ, O), np.full(n_free, F)]
    stats = _stats(p_free, p_occ, targets)
    argmax_classes = DecisionRule().classify(p_free, p_occ)
    assert (argmax_classes[:n_occ] == U).all()
    argmax = {
        "free_f1": 1.0,
        "occupied_f1": 0.0,
        "unknown_f1": 0.0,
        "left_unknown": n_occ / (n_occ + n_free),
    }
    rule, info = C.choose_thresholds(stats, argmax)
    assert not rule.is_argmax and 0.05 < rule.occupied_min_p <= 0.3 and rule.free_min_p <= 0.8
    classes = rule.classify(p_free, p_occ)
    assert (classes == targets).all()
    assert info["validation"]["occupied_f1"] == pytest.approx(1.0)
    assert C.rule_scores(stats, rule.occupied_min_p, rule.free_min_p)["free_f1"] == pytest.approx(
        1.0
    )


def test_threshold_choice_keeps_the_argmax_when_nothing_beats_it_without_losing_free_cells():
    # occupied and free cells look alike: any t_occ that finds obstacles costs free F1
    p_occ = np.full(200, 0.3)
    p_free = np.full(200, 0.6)
    targets = np.r_[np.full(20, O), np.full(180, F)]
    stats = _stats(p_free, p_occ, targets)
    argmax = C.rule_scores(stats, 0.99, 0.5)  # the argmax here: free everywhere
    rule, info = C.choose_thresholds(stats, argmax)
    assert rule.is_argmax and info["chosen"] == "argmax"


def test_reliability_bins_match_the_observed_rate():
    p_occ = np.r_[np.full(100, 0.25), np.full(100, 0.75)]
    targets = np.r_[np.full(25, O), np.full(75, F), np.full(75, O), np.full(25, F)]
    rel = C.reliability(_stats(1 - p_occ, p_occ, targets))["occupied"]
    assert rel["cells"][2] == 100 and rel["observed"][2] == pytest.approx(0.25)
    assert rel["mean_p"][7] == pytest.approx(0.75) and rel["observed"][7] == pytest.approx(0.75)


def test_calibrated_rule_is_what_grid_predictor_and_evaluate_apply(tmp_path):
    """calibrate() stores thresholds; GridPredictor and proxmap evaluate then classify with them,
    and evaluate's paper-protocol and evaluation-cell figures are those of GridPredictor's
    classes."""
    import json

    import torch
    from learning_data import TINY, write_rooms

    from proxmap_ros.cli.main import main as proxmap
    from proxmap_ros.data.shards import load_dataset
    from proxmap_ros.learning.checkpoint import read_checkpoint, save_checkpoint
    from proxmap_ros.learning.inference import GridPredictor
    from proxmap_ros.learning.variants import build_model

    torch.manual_seed(0)
    val = write_rooms(tmp_path / "val", 8, seed=4)
    test = write_rooms(tmp_path / "test", 6, seed=5)
    model, config = build_model("proxmap", width=4, pool=1, geometry=TINY, name="tiny")
    path = save_checkpoint(tmp_path / "m.pt", model.eval(), config)
    decision = C.calibrate(path, val, progress=False)
    stored = read_checkpoint(path)["config"]["decision"]
    assert stored["chosen_on"] == str(val) and "reliability" in stored
    predictor = GridPredictor(path, threads=1)
    assert predictor.rule == DecisionRule.from_config(read_checkpoint(path)["config"])
    assert predictor.rule.to_config()["rule"] == decision["rule"]
    data = load_dataset(test)
    classes = np.stack([predictor.predict(x).classes for x in data["inputs"]])
    in_cls, tg_cls = g.counts_to_class(data["inputs"]), g.counts_to_class(data["targets"])
    out = tmp_path / "eval"
    assert (
        proxmap(
            [
                "evaluate",
                "--data",
                str(test),
                "--models",
                str(path),
                "--out",
                str(out),
                "--examples",
                "0",
                "--quiet",
                "--threads",
                "1",
            ]
        )
        == 0
    )
    result = json.loads((out / "results.json").read_text())["methods"]["ProxMaP"]
    np.testing.assert_array_equal(
        result["confusion"]["evaluation"], M.confusions(in_cls, tg_cls, classes)["evaluation"]
    )
    # evaluate scores the completed grid (sensed cells win, as the predictor publishes)
    from proxmap_ros.learning.evaluation import sensed_over

    completed = sensed_over(in_cls, classes)
    assert result["paper"]["accuracy"] == pytest.approx(
        M.paper_protocol(M.per_map_confusion(tg_cls, completed))["accuracy"]
    )
    assert result["decision"] == predictor.rule.to_config()


def test_merged_evaluations_are_one_table(tmp_path):
    import json

    from learning_data import TINY, write_rooms

    from proxmap_ros.cli.main import main as proxmap
    from proxmap_ros.learning.checkpoint import save_checkpoint
    from proxmap_ros.learning.evaluation import merge_results
    from proxmap_ros.learning.variants import build_model

    data = write_rooms(tmp_path / "test", 4, seed=6)
    path = save_checkpoint(
        tmp_path / "m.pt", *build_model("proxmap", width=4, pool=1, geometry=TINY, name="tiny")
    )
    common = ["--data", str(data), "--quiet", "--threads", "1", "--examples", "0"]
    assert proxmap(["evaluate", *common, "--out", str(tmp_path / "fills")]) == 0
    assert (
        proxmap(
            [
                "evaluate",
                *common,
                "--models",
                str(path),
                "--no-baselines",
                "--out",
                str(tmp_path / "model"),
            ]
        )
        == 0
    )
    merged = merge_results([tmp_path / "fills", tmp_path / "model"], tmp_path / "table")
    assert list(merged["methods"]) == [
        "No prediction (input)",
        "Unknown -> free",
        "Nearest known cell",
        "ProxMaP",
    ]
    assert (
        json.loads((tmp_path / "table" / "results.json").read_text())["methods"].keys()
        == merged["methods"].keys()
    )
    other = write_rooms(tmp_path / "other", 3, seed=7)
    assert (
        proxmap(
            [
                "evaluate",
                "--data",
                str(other),
                "--quiet",
                "--threads",
                "1",
                "--examples",
                "0",
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 0
    )
    with pytest.raises(ValueError, match="another dataset"):
        merge_results([tmp_path / "fills", tmp_path / "o"], tmp_path / "bad")
