"""Metric functions against hand-computed confusion matrices, the baseline fills, and
``proxmap evaluate`` end to end on a tiny dataset."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from learning_data import TINY, write_rooms

from proxmap_ros.cli.main import main as proxmap
from proxmap_ros.core import grid as g
from proxmap_ros.learning import metrics as M
from proxmap_ros.learning.checkpoint import save_checkpoint
from proxmap_ros.learning.variants import build_model

F, U, O = g.FREE, g.UNKNOWN, g.OCCUPIED  # noqa: E741 - the paper's free/unknown/occupied


def test_confusion_counts_target_rows_and_predicted_columns():
    target = np.array([F, F, O, O, U, O])
    pred = np.array([F, O, O, U, U, O])
    cm = M.confusion(target, pred)
    expected = np.array([[1, 0, 1], [0, 1, 0], [0, 1, 2]])
    np.testing.assert_array_equal(cm, expected)
    np.testing.assert_array_equal(
        M.confusion(target, pred, mask=target != U), expected * [[1], [0], [1]]
    )


def test_class_scores_by_hand():
    cm = np.array([[50, 5, 10], [0, 0, 0], [20, 5, 30]])
    occ = M.class_scores(cm, O)
    assert occ["precision"] == pytest.approx(30 / 40)
    assert occ["recall"] == pytest.approx(30 / 55)
    assert occ["f1"] == pytest.approx(2 * 0.75 * (30 / 55) / (0.75 + 30 / 55))
    free = M.class_scores(cm, F)
    assert free["precision"] == pytest.approx(50 / 70) and free["recall"] == pytest.approx(50 / 65)
    unk = M.class_scores(cm, U)
    assert unk["precision"] == 0.0 and math.isnan(unk["recall"]) and unk["f1"] == 0.0


def test_a_class_never_predicted_has_no_precision_and_zero_f1():
    cm = np.array([[4, 0, 0], [0, 0, 0], [3, 0, 0]])
    occ = M.class_scores(cm, O)
    assert math.isnan(occ["precision"]) and occ["recall"] == 0.0 and occ["f1"] == 0.0


def test_cell_sets_and_table_row():
    # input:  F U U U ; target: F O F U ; prediction: F O U O
    inp = np.array([F, U, U, U])
    tgt = np.array([F, O, F, U])
    pred = np.array([F, O, U, O])
    masks = M.cell_masks(inp, tgt)
    assert masks["evaluation"].tolist() == [False, True, True, False]
    assert masks["inpainting"].tolist() == [False, True, True, True]
    row = M.table_row(M.confusions(inp, tgt, pred))
    assert row["cells"] == {"evaluation": 2, "inpainting": 3, "all": 4}
    assert row["occupied"]["precision"] == 1.0 and row["occupied"]["recall"] == 1.0
    assert row["free"]["recall"] == 0.0  # the free cell was left unknown: a miss
    assert row["accuracy"] == 0.5 and row["left_unknown"] == 0.5
    # unknown on the inpainting cells: one unknown target, predicted occupied; one false unknown
    assert row["unknown"]["recall"] == 0.0 and row["unknown"]["precision"] == 0.0
    assert row["all_cells_accuracy"] == 0.5


def test_no_prediction_scores_zero_recall_on_evaluation_cells():
    inp = np.array([F, U, U])
    tgt = np.array([F, O, F])
    row = M.table_row(M.confusions(inp, tgt, inp))
    assert row["accuracy"] == 0.0 and row["left_unknown"] == 1.0
    assert math.isnan(row["occupied"]["precision"]) and row["occupied"]["f1"] == 0.0


def test_unknown_free_fill():
    assert M.fill_unknown_free(np.array([F, U, O, U])).tolist() == [F, F, O, F]


def test_nearest_known_fill_is_exact_euclidean():
    c = np.full((7, 9), U)
    c[0, 0] = O
    c[6, 8] = F
    c[3, 1] = F
    out = M.nearest_known_fill(c)
    rng = np.random.default_rng(0)
    known = np.argwhere(c != U)
    for i, j in np.argwhere(c == U):
        d = ((known - [i, j]) ** 2).sum(1)
        assert out[i, j] in {c[tuple(k)] for k in known[d == d.min()]}
    assert out[0, 1] == O and out[5, 8] == F and out[3, 2] == F
    # random grids against brute force
    for _ in range(3):
        c = np.full((20, 17), U)
        m = rng.random(c.shape) < 0.08
        c[m] = rng.choice([F, O], m.sum())
        out = M.nearest_known_fill(c)
        known = np.argwhere(c != U)
        for i, j in np.argwhere(c == U):
            d = ((known - [i, j]) ** 2).sum(1)
            assert out[i, j] in {c[tuple(k)] for k in known[d == d.min()]}
    assert (M.nearest_known_fill(np.full((4, 4), U)) == U).all()
    assert M.nearest_known_fill(np.stack([c, c])).shape == (2,) + c.shape


def test_markdown_table_layout():
    row = M.table_row(M.confusions(np.array([U, U]), np.array([F, O]), np.array([F, O])))
    table = M.markdown_table({"perfect": row})
    header, rule, line = table.splitlines()
    assert header.count("|") == rule.count("|") == line.count("|") == 13
    assert "| perfect | 100.00% |" in line


def test_evaluate_cli_end_to_end(tmp_path, capsys):
    data = write_rooms(tmp_path / "test", 12, seed=3)
    model, config = build_model("proxmap", width=4, pool=1, geometry=TINY, name="untrained")
    path = save_checkpoint(tmp_path / "m.pt", model.eval(), config)
    out = tmp_path / "eval"
    assert (
        proxmap(
            [
                "evaluate",
                "--data",
                str(data),
                "--models",
                str(path),
                "--out",
                str(out),
                "--examples",
                "2",
                "--quiet",
                "--threads",
                "1",
                "--forced",
            ]
        )
        == 0
    )
    result = json.loads((out / "results.json").read_text())
    assert set(result["methods"]) == {
        "No prediction (input)",
        "Unknown -> free",
        "Nearest known cell",
        "ProxMaP",
        "ProxMaP (forced free/occupied)",
    }
    forced = result["methods"]["ProxMaP (forced free/occupied)"]
    assert forced["row"]["left_unknown"] == 0.0 and forced["model"] == str(path)
    nop = result["methods"]["No prediction (input)"]["row"]
    assert nop["accuracy"] == 0.0 and nop["left_unknown"] == 1.0
    all_cells = np.array(result["methods"]["Unknown -> free"]["confusion"]["all"])
    assert all_cells.sum() == 12 * 64 * 64 and all_cells[:, U].sum() == 0
    assert (out / "sheet.png").stat().st_size > 1000
    md = (out / "results.md").read_text()
    assert "evaluation cells" in md and "### ProxMaP" in md
    assert "| Nearest known cell |" in capsys.readouterr().out
    assert (
        proxmap(
            [
                "evaluate",
                "--data",
                str(data),
                "--out",
                str(tmp_path / "strided"),
                "--stride",
                "5",
                "--examples",
                "0",
                "--quiet",
            ]
        )
        == 0
    )
    strided = json.loads((tmp_path / "strided" / "results.json").read_text())
    assert strided["dataset"]["pairs"] == 3 and strided["dataset"]["stride"] == 5  # pairs 0, 5, 10
    wrong = save_checkpoint(tmp_path / "w.pt", *build_model("proxmap", width=4, pool=1))
    assert (
        proxmap(
            ["evaluate", "--data", str(data), "--models", str(wrong), "--out", str(out), "--quiet"]
        )
        == 2
    )
