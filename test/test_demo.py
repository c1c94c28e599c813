"""`proxmap demo` end to end on the bundled bags, as a user runs it (a real process)."""

from __future__ import annotations

import json
import os
import subprocess

import pytest
from conftest import REPO, executable, flatten

from proxmap_ros.bag.io import BagReader, header_stamp_ns
from proxmap_ros.cli.demo import SAMPLE_BAG

DEPTH_BAG, SCAN_BAG = SAMPLE_BAG["depth"], SAMPLE_BAG["scan"]

# a namespace of its own: another test run on this machine may share the ROS domain
NS = f"/demo_test_{os.getpid()}"


def _demo(*args, cwd=None, timeout=120):
    return subprocess.run(
        [executable("proxmap"), "demo", "--namespace", NS, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
    )


@pytest.fixture(scope="module")
def untrained_model(tmp_path_factory):
    """A width-4 UNet with random weights: the demo's plumbing does not depend on what it
    learned."""
    import torch

    from proxmap_ros.core.grid import PROXIMAL_GRID
    from proxmap_ros.learning.checkpoint import save_checkpoint
    from proxmap_ros.learning.variants import build_model

    torch.manual_seed(0)
    model, config = build_model(
        "proxmap", width=4, pool=2, geometry=PROXIMAL_GRID, name="untrained-test"
    )
    return save_checkpoint(tmp_path_factory.mktemp("model") / "untrained.pt", model, config)


def _sensor_stamps(bag, topic):
    with BagReader(bag) as reader:
        return sorted(header_stamp_ns(m.data) for m in reader.messages([topic]))


def test_demo_runs_the_whole_chain_on_the_depth_bag(tmp_path, untrained_model):
    out = tmp_path / "demo"
    run = _demo("--rate", "0", "--out", str(out), "--model", str(untrained_model))
    assert run.returncode == 0, run.stdout + run.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["namespace"] == NS
    assert summary["chain"][:2] == ["occupancy_mapper", "predictor"]
    frames = summary["frames_in"]
    images = _sensor_stamps(REPO / "bags" / DEPTH_BAG, "/depth/image_raw")
    assert frames == len(images) >= 50 and summary["unanswered_frames"] == 0
    assert summary["outputs"]["/proxmap/observed"] == frames
    # lock-step paces on the predictor: none skipped
    assert summary["outputs"]["/proxmap/predicted"] == frames
    assert summary["skipped_by_predictor"] == 0
    assert summary["dropped_by_mapper"]["dropped_total"] == 0
    # lock-step and reliable: everything published was recorded, and the summary says so
    delivery = summary["delivery"]
    assert delivery["sensor_frames"] == {
        "published": frames,
        "received_by_mapper": frames,
        "lost_by_stamps": 0,
    }
    assert delivery["topics"]["/proxmap/observed"] == {
        "published": frames,
        "recorded": frames,
        "missing": 0,
    }
    assert delivery["topics"]["/cmd_vel"]["published"] == summary["outputs"]["/cmd_vel"] > 0
    assert delivery["missing_total"] == 0
    # the bundled drive carries its plan: the governor's scale is a figure of the chain
    assert summary["speed_scale"]["n"] > 0 and 0.0 <= summary["speed_scale"]["max"] <= 1.0
    latency = summary["latency_from_sensor"]["/proxmap/predicted"]
    assert latency["n"] == frames and 0 < latency["p50_ms"] <= latency["p95_ms"]
    # the recorded bag: one observed and one predicted grid per image, stamps preserved
    for topic in ("/proxmap/observed", "/proxmap/predicted"):
        assert _sensor_stamps(out / "grids", NS + topic) == images
    assert (out / "sheet.png").stat().st_size > 10_000
    text = (out / "summary.txt").read_text()
    assert f"{frames} frames" in text and "p50" in text and "skipped: 0" in text
    assert (
        f"recorded: mapper got {frames} of {frames} frames, /proxmap/observed {frames} of "
        f"{frames}," in text
    )
    assert text.strip() in run.stdout


def test_demo_on_the_scan_bag_replaces_its_own_previous_output(tmp_path):
    out = tmp_path / "demo"
    first = _demo("--input", "scan", "--rate", "0", "--out", str(out), "--skip", "predictor")
    assert first.returncode == 0, first.stdout + first.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert "predictor" not in summary["chain"]
    assert summary["outputs"]["/proxmap/observed"] == len(
        _sensor_stamps(REPO / "bags" / SCAN_BAG, "/scan")
    )
    before = (out / "summary.json").stat().st_mtime_ns
    again = _demo(
        "--input",
        "scan",
        "--rate",
        "0",
        "--out",
        str(out),
        "--skip",
        "predictor",
        "speed_governor",
    )
    assert again.returncode == 0, again.stdout + again.stderr
    assert (out / "summary.json").stat().st_mtime_ns > before
    assert _sensor_stamps(out / "grids", NS + "/proxmap/observed") == _sensor_stamps(
        REPO / "bags" / SCAN_BAG, "/scan"
    )


def test_demo_refuses_foreign_folders_and_bad_arguments(tmp_path):
    (tmp_path / "mine.txt").write_text("keep me")
    run = _demo("--out", str(tmp_path))
    assert run.returncode == 2 and "not a previous demo's" in run.stderr
    assert (tmp_path / "mine.txt").read_text() == "keep me"
    run = _demo("--skip", "nonsense", "--out", str(tmp_path / "x"))
    assert run.returncode == 2 and "unknown stage nonsense" in run.stderr
    run = _demo("--bag", str(tmp_path / "nope"), "--out", str(tmp_path / "y"))
    assert run.returncode == 2 and "does not exist" in run.stderr
    assert "Traceback" not in run.stderr


def test_chain_config_files_name_real_parameters_at_their_defaults(untrained_model):
    """config/<node>.yaml (used by the launch file) must not drift from the nodes."""
    import rclpy
    import yaml

    from proxmap_ros.nodes.composition import CHAIN, instantiate, node_class
    from proxmap_ros.ros.errors import StartupError

    rclpy.init()  # the default context: every node class can be built in it
    try:
        for stage in CHAIN[1:]:
            cls = node_class(stage)
            text = (REPO / "config" / f"{stage.name}.yaml").read_text()
            shipped = flatten(yaml.safe_load(text)[stage.name]["ros__parameters"])
            overrides = {"model": str(untrained_model)} if stage.name == "predictor" else None
            try:
                node = instantiate(cls, stage.name, None, overrides)
            except StartupError as err:
                pytest.fail(f"{stage.name} does not start with its defaults: {err}")
            try:
                declared = {
                    n: node.get_parameter(n).value for n in node.list_parameters([], 0).names
                }
            finally:
                node.destroy_node()
            unknown = set(shipped) - set(declared)
            assert not unknown, (
                f"config/{stage.name}.yaml names parameters the node lacks: {sorted(unknown)}"
            )
            for name, value in shipped.items():
                assert (
                    value == pytest.approx(declared[name])
                    if isinstance(value, float)
                    else value == declared[name]
                ), (
                    f"config/{stage.name}.yaml: {name} is {value!r}, the node's default "
                    f"{declared[name]!r}"
                )
    finally:
        rclpy.try_shutdown()
