"""bag-dataset, train --init and bag-eval end to end on a slice of the real Intel Lab drive."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import REPO
from test_real_bags import _proxmap, intel_slice, needs_intel

from proxmap_ros.bag.dataset import SplitSettings, split_by_time
from proxmap_ros.data.shards import load_dataset, read_manifest


def test_the_time_split_drops_test_frames_where_the_drive_revisits_training_places():
    poses = np.zeros((20, 3))
    poses[:, 0] = np.arange(20) * 0.5
    poses[16:, 0] = [0.2, 0.4, 9.0, 9.5]  # the drive comes back to its start, then goes on
    parts = split_by_time(poses, np.ones(20, bool), SplitSettings(0.7, 0.2, 1.0))
    assert list(parts["train"]) == list(range(11)) and list(parts["val"]) == [11, 12, 13]
    # 14 and 15 (7.0, 7.5 m) lie within 1 m of the last validation pose (6.5 m); 16 and 17 revisit
    # the start
    assert set(parts["excluded"]) == {14, 15, 16, 17} and set(parts["test"]) == {18, 19}


def test_training_frames_are_thinned_by_motion_and_the_test_part_is_not():
    n = 100
    poses = np.zeros((n, 3))
    poses[:60, 0] = np.arange(60) * 0.04  # 10 Hz at 0.4 m/s
    poses[60:70, 0] = poses[59, 0]
    poses[60:70, 2] = np.linspace(0.1, 1.0, 10)  # turning on the spot: kept by the turn
    poses[70:, 0] = 20.0 + np.arange(30) * 0.04  # the test part, far away
    parts = split_by_time(
        poses, np.ones(n, bool), SplitSettings(0.7, 0.2, 1.0, spacing_m=0.2, turn=np.radians(15))
    )
    kept = np.concatenate([parts["train"], parts["val"]])
    steps = np.hypot(*np.diff(poses[kept, :2], axis=0).T)
    turns = np.abs(np.diff(poses[kept, 2]))
    assert ((steps >= 0.2 - 1e-9) | (turns >= np.radians(15) - 1e-9)).all()
    assert 10 <= len(kept) <= 20 and len(parts["thinned"]) == 70 - len(kept)
    assert any(60 <= k < 70 for k in kept)  # the turn on the spot is kept
    assert list(parts["test"]) == list(range(70, 100))  # every test frame: nothing chosen on it


@needs_intel
def test_bag_dataset_then_a_fine_tune_then_bag_eval_on_a_real_drive(tmp_path):
    bag = intel_slice(tmp_path / "intel", 60)
    rc, out, err = _proxmap("bag-dataset", bag, "--out", tmp_path / "ds")
    assert rc == 0, err[-2000:]
    manifest = read_manifest(tmp_path / "ds" / "train")
    assert manifest["bags"][0]["sha256"] and manifest["split_rule"]["train_fraction"] == 0.7
    train = load_dataset(tmp_path / "ds" / "train")
    assert len(train["inputs"]) >= 30 and train["targets"].shape[1:] == (256, 256)
    # the targets know more than the inputs (motion ground truth), and the inputs are the 90-degree
    # grid
    assert (train["targets"] != 0).mean() > (train["inputs"] != 0).mean()

    model = REPO / "models" / "proxmap_laser.pt"
    rc, out, err = _proxmap(
        "train",
        "--init",
        model,
        "--data",
        tmp_path / "ds",
        "--out",
        tmp_path / "run",
        "--epochs",
        "1",
        "--max-pairs",
        "16",
        "--val-pairs",
        "8",
        "--quiet",
        "--threads",
        "1",
    )
    assert rc == 0, err[-2000:]
    from proxmap_ros.learning.checkpoint import read_checkpoint

    tuned = read_checkpoint(tmp_path / "run" / "best.pt")
    assert tuned["config"]["training"]["init"]["path"] == str(model)
    shipped = read_checkpoint(model)["state_dict"]
    changed = [
        k
        for k, v in tuned["state_dict"].items()
        if v.is_floating_point() and not v.equal(shipped[k])
    ]
    # trained from the shipped weights (a fresh init would differ everywhere: checked below)
    assert changed
    first = next(k for k, v in shipped.items() if v.is_floating_point() and v.ndim == 4)
    assert (tuned["state_dict"][first] - shipped[first]).abs().max() < 0.05

    rc, out, err = _proxmap(
        "bag-eval",
        bag,
        "--model",
        model,
        tmp_path / "run" / "best.pt",
        "--out",
        tmp_path / "eval",
        "--frames",
        "2",
    )
    assert rc == 0, err[-2000:]
    report = json.loads((tmp_path / "eval" / "report.json").read_text())
    assert report["frames_scored"] >= 50 and report["input_mismatches"] == 0
    assert report["mount"] == "tf_static base_link -> laser"
    assert set(report["scores"]) >= {
        "No prediction (input)",
        "Nearest known cell",
        "proxmap_laser.pt",  # the predictor node's, by file name
        "best.pt",
    }
    assert report["scores"]["best.pt"]["role"] == "offline"
    # both protocols of proxmap evaluate, from the same functions
    for s in report["scores"].values():
        assert {"paper", "evaluation_cells", "occupied_by_distance", "near_field"} <= set(s)
        assert s["paper"]["maps"] == report["frames_scored"]
        assert sum(map(sum, s["paper"]["confusion"])) == pytest.approx(1.0)
    assert report["scores"]["Unknown -> free"]["evaluation_cells"]["left_unknown"] == 0.0
    assert report["scores"]["No prediction (input)"]["evaluation_cells"]["left_unknown"] == 1.0
    # the paper's, the evaluation cells', by distance, and the near field's two tables
    assert (tmp_path / "eval" / "report.md").read_text().count("| Nearest known cell |") == 5
    # the near-field table on the terminal, the model by its file name and role
    assert "| proxmap_laser.pt (predictor node) |" in out
    assert (tmp_path / "eval" / "sheet.png").stat().st_size > 1000
