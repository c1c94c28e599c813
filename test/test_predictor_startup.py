"""The predictor as a real process from its console script: bad model files stop it with one
line naming the file and the problem (exit 2, no traceback); a good one starts and serves."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest
import torch
from conftest import spin_until, wait_for_subscribers
from nav_msgs.msg import OccupancyGrid
from std_msgs.msg import Header
from test_predictor_models import isolated_names

from proxmap_ros.core.grid import PROXIMAL_GRID, encode_counts
from proxmap_ros.learning.checkpoint import save_checkpoint
from proxmap_ros.learning.variants import build_model
from proxmap_ros.ros.grid_msgs import grid_msg


@pytest.fixture(scope="module")
def good_model(tmp_path_factory):
    path = tmp_path_factory.mktemp("models") / "good.pt"
    return save_checkpoint(path, *build_model("proxmap", width=4, pool=2, name="good"))


def assert_one_line_error(start_node, model, *fragments, **params):
    proc = start_node("predictor", params={"model": str(model), "device": "cpu", **params})
    code, output = proc.wait(timeout=60)
    lines = [line for line in output.splitlines() if line.strip()]
    assert code == 2, output
    assert "Traceback" not in output, output
    errors = [line for line in lines if "error" in line.lower()]
    assert len(errors) == 1, output
    for fragment in fragments:
        assert fragment in errors[0], errors[0]
    return errors[0]


def test_a_missing_model_file_is_one_line(start_node, tmp_path):
    missing = tmp_path / "nowhere.pt"
    assert_one_line_error(start_node, missing, str(missing), "does not exist")


def test_a_truncated_model_file_is_one_line(start_node, tmp_path, good_model):
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good_model.read_bytes()[: good_model.stat().st_size // 2])
    assert_one_line_error(start_node, truncated, str(truncated), "not a readable")


def test_a_file_that_is_not_a_model_is_one_line(start_node, tmp_path):
    text = tmp_path / "notes.pt"
    text.write_text("these are not weights\n")
    assert_one_line_error(start_node, text, str(text), "not a readable")


def test_weights_that_do_not_fit_their_config_are_one_line(start_node, tmp_path, good_model):
    payload = torch.load(good_model, weights_only=True)
    config = json.loads(payload["config_json"])
    config["network"]["width"] = 8  # the stored weights are width 4
    payload["config_json"] = json.dumps(config)
    wrong = tmp_path / "wrong_config.pt"
    torch.save(payload, wrong)
    assert_one_line_error(start_node, wrong, str(wrong), "do not fit")


def test_the_onnxruntime_backend_without_onnxruntime_is_one_line(start_node, good_model):
    if importlib.util.find_spec("onnxruntime") is not None:
        pytest.skip("onnxruntime is installed here (test_predictor_onnx covers the backend)")
    assert_one_line_error(
        start_node, good_model, "needs the onnxruntime package", backend="onnxruntime"
    )


def test_a_good_model_starts_and_completes_a_grid(start_node, ros_node, good_model):
    ns, name = isolated_names()
    proc = start_node(
        "predictor",
        params={"model": str(good_model), "device": "cpu", "threads": 1},
        remaps={"__ns": ns, "__node": name},
    )
    pub = ros_node.create_publisher(OccupancyGrid, f"{ns}/proxmap/observed", 10)
    received = []
    ros_node.create_subscription(OccupancyGrid, f"{ns}/proxmap/predicted", received.append, 10)
    assert wait_for_subscribers(ros_node, pub, timeout=60), proc.stop()
    counts = np.zeros(PROXIMAL_GRID.shape, dtype=np.int8)
    counts[:, :40] = -3
    msg = grid_msg(encode_counts(counts), PROXIMAL_GRID, Header(frame_id="base_link"))
    msg.header.stamp.sec = 7
    assert spin_until(
        ros_node, lambda: ros_node.count_publishers(f"{ns}/proxmap/predicted") >= 1, 30
    )
    pub.publish(msg)
    assert spin_until(ros_node, lambda: len(received) == 1, 30), proc.stop()
    assert received[0].header.stamp.sec == 7 and received[0].header.frame_id == "base_link"
    output = proc.stop()
    assert "Traceback" not in output


def test_an_oversized_architecture_is_one_line_before_any_allocation(
    start_node, tmp_path, good_model
):
    """A JSON-valid config asking for width 4096 with 8 blocks used to give a 52-line traceback or
    try to allocate several GB; it is checked against sane bounds before anything is built."""
    payload = torch.load(good_model, weights_only=True)
    config = json.loads(payload["config_json"])
    config["network"].update(width=4096, blocks=8)
    payload["config_json"] = json.dumps(config)
    huge = tmp_path / "huge.pt"
    torch.save(payload, huge)
    assert_one_line_error(start_node, huge, str(huge), "width is 4096")


def test_a_directory_as_the_model_is_named_a_directory(context, tmp_path):
    from proxmap_ros.nodes.predictor import PredictorNode
    from proxmap_ros.ros.errors import StartupError

    with pytest.raises(StartupError, match="is a directory, not a model file"):
        PredictorNode(
            f"predictor_dir_{id(tmp_path)}", context=context, model=str(tmp_path), device="cpu"
        )
