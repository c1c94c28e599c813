"""bag-eval names models by their file names, and replays only the part it scores
(``bag.io.write_tail``) while the truth and the offline models are scored beside it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO
from test_real_bags import _proxmap, intel_slice, needs_intel

from proxmap_ros.bag.io import BagError, BagReader, header_stamp_ns, write_tail
from proxmap_ros.cli.bag_scoring import model_names
from proxmap_ros.inputs import LASER_FOV_DEG


def test_models_are_named_by_file_name_and_by_path_where_two_share_one():
    assert model_names([Path("models/proxmap_laser.pt"), Path("runs/mine.pt")]) == [
        "proxmap_laser.pt",
        "mine.pt",
    ]
    assert model_names([Path("a/best.pt"), Path("b/best.pt"), Path("b/best.pt")]) == [
        "a/best.pt",
        "b/best.pt",
        "b/best.pt'",
    ]


@needs_intel
def test_the_tail_of_a_bag_keeps_what_a_late_joiner_would_hold(tmp_path):
    bag = intel_slice(tmp_path / "intel", 30)
    with BagReader(bag) as reader:
        messages = list(reader.messages())
    scans = [m for m in messages if m.topic == "/scan"]
    cut = header_stamp_ns(scans[20].data)
    counts = write_tail(bag, tmp_path / "tail", "/scan", cut)
    with BagReader(tmp_path / "tail") as reader:
        tail = list(reader.messages())
    assert counts["/scan"] == 10 and [m.data for m in tail if m.topic == "/scan"] == [
        m.data for m in scans[20:]
    ]
    # every static transform, and the last pose before the cut, come first
    statics = [m.data for m in messages if m.topic == "/tf_static"]
    assert statics and [m.data for m in tail if m.topic == "/tf_static"] == statics
    at = next(k for k, m in enumerate(messages) if m is scans[20])
    before = [m for m in messages[:at] if m.topic == "/odom"]
    assert tail[0].timestamp_ns <= scans[20].timestamp_ns
    assert [m.data for m in tail if m.topic == "/odom"][0] == before[-1].data
    with pytest.raises(BagError, match="no /scan message"):
        write_tail(bag, tmp_path / "none", "/scan", header_stamp_ns(scans[-1].data) + 1)
    assert not (tmp_path / "none").exists()


@needs_intel
def test_bag_eval_names_two_model_files_by_name_and_scores_the_tail(tmp_path):
    bag = intel_slice(tmp_path / "intel", 40)
    shipped = REPO / "models" / "proxmap_laser.pt"
    alpha, beta = tmp_path / "alpha.pt", tmp_path / "beta.pt"
    shutil.copyfile(shipped, alpha)
    shutil.copyfile(shipped, beta)  # the same weights under another name
    rc, out, err = _proxmap(
        "bag-eval",
        bag,
        "--model",
        alpha,
        beta,
        "--start-fraction",
        "0.5",
        "--out",
        tmp_path / "eval",
        "--frames",
        "2",
    )
    assert rc == 0, err[-2000:]
    report = json.loads((tmp_path / "eval" / "report.json").read_text())
    assert [(m["name"], m["role"]) for m in report["models"]] == [
        ("alpha.pt", "predictor node"),
        ("beta.pt", "offline"),
    ]
    scores = report["scores"]
    assert {"alpha.pt", "beta.pt", "Nearest known cell"} <= set(scores)
    md = (tmp_path / "eval" / "report.md").read_text()
    assert "| alpha.pt (predictor node) |" in md and "| beta.pt (offline) |" in md
    assert "alpha.pt (predictor node)" in out and "beta.pt (offline)" in out
    # only the scored half went through the chain, and it answered every frame of it
    with BagReader(tmp_path / "eval" / "scored_part") as reader:
        assert 19 <= reader.topics["/scan"].count <= 21
    assert report["frames_without_output"] == 0 and report["input_mismatches"] == 0
    # the chain's default field of view, said; the node (laser.fov 0.0) and the offline mapper
    # (LaserModel.fov None) kept the same beams: no input mismatches above
    assert report["laser_fov_deg"] == LASER_FOV_DEG == 0.0
    assert "Laser input: every beam (--fov 0)." in md
    assert report["frames_scored"] >= 15
    # the node and the offline run of the same weights publish the same grids
    for protocol in ("paper", "evaluation_cells"):
        for c in ("free", "occupied"):
            a, b = scores["alpha.pt"][protocol][c]["f1"], scores["beta.pt"][protocol][c]["f1"]
            assert a == pytest.approx(b, abs=2e-3), (protocol, c)
    assert np.isfinite(report["seconds"]["chain"]) and report["seconds"]["chain"] > 0
    # the Intel drive carries no plan: the governor held zero, which is no figure of the chain
    assert report["chain"]["speed_scale"] is None and "speed scale" not in md
