"""The bundled scan bag replayed at its own 10 Hz through occupancy_mapper + predictor, composed in
one MultiThreadedExecutor as the demo runs them, with a real (tiny, trained-here) model."""

from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy

from conftest import REPO
from proxmap_ros.bag.codec import deserialize
from proxmap_ros.bag.io import BagReader
from proxmap_ros.bag.replay import ReplayOptions, replay_bag
from proxmap_ros.core.grid import WIRE_UNKNOWN
from proxmap_ros.nodes.common import grid_from_msg
from proxmap_ros.nodes.occupancy_mapper import OccupancyMapperNode
from proxmap_ros.nodes.predictor import PredictorNode
from proxmap_ros.resources import model_path
from test_predictor_models import cpu_seconds, isolated_names, tiny_trained_model

SCAN_BAG = REPO / "bags" / "sample_scan"
GRID = "nav_msgs/msg/OccupancyGrid"


def grids_by_stamp(bag, topic):
    out = {}
    with BagReader(bag) as reader:
        for m in reader.messages([topic]):
            msg = deserialize(m.data, GRID)
            out[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg
    return out


def shipped_model():
    """The packaged model for laser grids (proxmap_laser.pt), else the default proxmap.pt."""
    for name in ("proxmap_laser.pt", "proxmap.pt"):
        if model_path(name).is_file():
            return model_path(name)
    return None


# (model, least median fraction of the unknown cells it must fill): the tiny model is trained on
# corridors that are known everywhere, so it fills nearly all; a real model may rightly leave far,
# unseeable cells unknown, but must fill some.
MODELS = [pytest.param("tiny", 0.5, id="tiny-trained-here"),
          pytest.param("shipped", 0.01, id="shipped",
                       marks=pytest.mark.skipif(shipped_model() is None, reason="no shipped model in models/"))]


@pytest.mark.skipif(not (SCAN_BAG / "metadata.yaml").is_file(), reason="bags/sample_scan not built")
@pytest.mark.parametrize("which,least_filled", MODELS)
def test_the_scan_bag_at_10hz_gives_one_completed_grid_per_observed_grid(tmp_path, which, least_filled):
    model = tiny_trained_model(tmp_path / "tiny.pt") if which == "tiny" else shipped_model()
    with BagReader(SCAN_BAG) as reader:
        scans = reader.topics["/scan"].count
        scan_stamps = {(s.header.stamp.sec, s.header.stamp.nanosec) for s in
                       (deserialize(m.data, "sensor_msgs/msg/LaserScan") for m in reader.messages(["/scan"]))}
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        ns, name = isolated_names()
        mapper = OccupancyMapperNode(f"mapper_{name}", namespace=ns, context=context, input="scan")
        predictor = PredictorNode(name, namespace=ns, context=context, model=str(model), device="cpu", threads=1)
        try:
            busy0, own0, t0 = *cpu_seconds(), time.monotonic()
            result = replay_bag(SCAN_BAG, tmp_path / "out", ReplayOptions(
                rate=1.0, play_topics=["/scan"], remap={"/scan": f"{ns}/scan"},
                record=[f"{ns}/proxmap/predicted", f"{ns}/proxmap/observed", f"{ns}/proxmap/free_confidence"],
                pace_output=f"{ns}/proxmap/predicted"), nodes=[mapper, predictor], context=context)
            skipped = predictor.mailbox.skipped
            intake = predictor.diag.input_rate.total
            served = predictor.diag.output_rate.total
            busy1, own1, t1 = *cpu_seconds(), time.monotonic()
        finally:
            predictor.destroy_node()
            mapper.destroy_node()
    finally:
        rclpy.shutdown(context=context)

    # Other work on the machine (other test runs) can stall this process, so that scans are lost
    # before the mapper or grids arrive bunched; the predictor must then skip and count, never
    # queue. So: every observed grid is predicted or counted as skipped, and on a machine that
    # other processes left idle (less than a third of a core busy on average), every scan gives
    # exactly one observed and one predicted grid.
    others_cores = ((busy1 - busy0) - (own1 - own0)) / (t1 - t0)
    idle = others_cores < 0.33
    assert result.published[f"{ns}/scan"] == scans == 50
    observed = grids_by_stamp(tmp_path / "out", f"{ns}/proxmap/observed")
    predicted = grids_by_stamp(tmp_path / "out", f"{ns}/proxmap/predicted")
    confidence = grids_by_stamp(tmp_path / "out", f"{ns}/proxmap/free_confidence")
    assert observed.keys() <= scan_stamps
    assert intake == len(observed), (intake, len(observed))
    assert len(predicted) + skipped == intake, (intake, served, skipped, len(predicted), result.settled)
    assert predicted.keys() <= observed.keys()
    # the replay ends once the last predicted grid is in; its free_confidence twin may still be on the way
    assert confidence.keys() <= predicted.keys() and len(confidence) >= len(predicted) - 1
    if idle:
        assert len(observed) == scans and skipped == 0, (len(observed), skipped, others_cores)
    assert len(predicted) >= scans // 2
    filled_fractions = []
    for stamp, out in predicted.items():
        obs = observed[stamp]
        assert out.header == obs.header
        assert out.header.frame_id == "base_link"
        obs_values, obs_geometry = grid_from_msg(obs)
        out_values, out_geometry = grid_from_msg(out)
        assert out_geometry == obs_geometry
        sensed = obs_values != WIRE_UNKNOWN
        assert sensed.any()
        assert np.array_equal(out_values[sensed], obs_values[sensed])
        filled_fractions.append(np.mean(out_values[~sensed] != WIRE_UNKNOWN))
    assert np.median(filled_fractions) > least_filled, "unknown proximal cells are filled by the model"
