"""The predictor's optional ONNX Runtime backend and the ``proxmap export-onnx`` command.

Skipped where onnxruntime / onnx are not installed (they are optional dependencies)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import rclpy
from std_msgs.msg import Header
from test_predictor_models import corridor_counts, isolated_names, tiny_trained_model

from proxmap_ros.core.grid import PROXIMAL_GRID, UNKNOWN
from proxmap_ros.learning.checkpoint import save_checkpoint
from proxmap_ros.learning.inference import GridPredictor
from proxmap_ros.learning.onnx_backend import OnnxGridPredictor, onnx_sidecar
from proxmap_ros.learning.variants import build_model
from proxmap_ros.nodes.predictor import PredictorNode
from proxmap_ros.ros.errors import StartupError
from proxmap_ros.ros.grid_msgs import grid_msg

pytest.importorskip("onnxruntime")
pytest.importorskip("onnx")


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return tiny_trained_model(tmp_path_factory.mktemp("onnx") / "tiny.pt")


def export(model, *extra):
    return subprocess.run(
        [sys.executable, "-m", "proxmap_ros.cli.main", "export-onnx", str(model), *extra],
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_onnxruntime_predicts_what_torch_predicts(model):
    counts = corridor_counts(np.random.default_rng(5), PROXIMAL_GRID, visible_columns=90)
    expected = GridPredictor(model, threads=1).predict(counts)
    got = OnnxGridPredictor(model, threads=1).predict(counts)
    assert np.allclose(got.p_free, expected.p_free, atol=1e-4)
    assert np.allclose(got.p_occupied, expected.p_occupied, atol=1e-4)
    assert np.mean(got.classes == expected.classes) > 0.999
    assert np.mean(got.classes[counts == 0] != UNKNOWN) > 0.5


def test_the_export_command_writes_the_file_the_node_then_uses(model, tmp_path):
    local = tmp_path / "m.pt"
    local.write_bytes(model.read_bytes())
    done = export(local, "--check")
    assert done.returncode == 0, done.stderr
    assert onnx_sidecar(local).is_file() and "largest |torch - onnxruntime|" in done.stdout
    assert export(local).returncode == 2  # refuses to overwrite without --force
    assert OnnxGridPredictor(local).source == str(onnx_sidecar(local))


def test_a_stale_export_is_refused_and_a_missing_one_is_made_in_memory(model, tmp_path):
    other = save_checkpoint(tmp_path / "other.pt", *build_model("proxmap", width=4, pool=2))
    assert export(other).returncode == 0
    local = tmp_path / "m.pt"
    local.write_bytes(model.read_bytes())
    onnx_sidecar(local).write_bytes(onnx_sidecar(other).read_bytes())
    names = isolated_names()
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        with pytest.raises(StartupError, match=r"was not exported from"):
            PredictorNode(
                names[1],
                namespace=names[0],
                context=context,
                model=str(local),
                backend="onnxruntime",
            )
        onnx_sidecar(local).write_bytes(b"not a graph")
        with pytest.raises(StartupError, match=r"is not a usable ONNX file"):
            PredictorNode(
                names[1] + "_x",
                namespace=names[0],
                context=context,
                model=str(local),
                backend="onnxruntime",
            )
        onnx_sidecar(local).unlink()
        node = PredictorNode(
            names[1] + "_b",
            namespace=names[0],
            context=context,
            model=str(local),
            backend="onnxruntime",
            threads=1,
        )
        try:
            assert node.predictor.source == "in-memory export" and node.backend == "onnxruntime"
            unknown = np.full(PROXIMAL_GRID.shape, -1, dtype=np.int8)
            predicted, _, geometry = node.process(
                grid_msg(unknown, PROXIMAL_GRID, Header(frame_id="base_link"))
            )
            assert predicted.shape == PROXIMAL_GRID.shape and geometry.matches(PROXIMAL_GRID)
        finally:
            node.destroy_node()
        with pytest.raises(StartupError, match=r"CPU only"):
            PredictorNode(
                names[1] + "_c",
                namespace=names[0],
                context=context,
                model=str(local),
                backend="onnxruntime",
                device="cuda",
            )
    finally:
        rclpy.shutdown(context=context)
