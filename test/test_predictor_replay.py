"""The bundled scan bag replayed at its own 10 Hz through occupancy_mapper + predictor, composed in
a thread per node as the demo runs them, with a real (tiny, trained-here) model."""

from __future__ import annotations

import numpy as np
import pytest
import rclpy
from bag_world import SCAN_BAG, sensor_frames
from test_predictor_models import isolated_names, tiny_trained_model

from proxmap_ros.bag.codec import deserialize
from proxmap_ros.bag.io import BagReader
from proxmap_ros.bag.replay import ReplayOptions, replay_bag
from proxmap_ros.core.grid import WIRE_UNKNOWN
from proxmap_ros.nodes.occupancy_mapper import OccupancyMapperNode
from proxmap_ros.nodes.predictor import PredictorNode
from proxmap_ros.resources import model_path
from proxmap_ros.ros.grid_msgs import grid_from_msg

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
MODELS = [
    pytest.param("tiny", 0.5, id="tiny-trained-here"),
    pytest.param(
        "shipped",
        0.01,
        id="shipped",
        marks=pytest.mark.skipif(shipped_model() is None, reason="no shipped model in models/"),
    ),
]


@pytest.mark.parametrize("which,least_filled", MODELS)
def test_the_scan_bag_replayed_lock_step_gives_one_completed_grid_per_observed_grid(
    tmp_path, which, least_filled
):
    model = tiny_trained_model(tmp_path / "tiny.pt") if which == "tiny" else shipped_model()
    with BagReader(SCAN_BAG) as reader:
        scans = reader.topics["/scan"].count
        scan_stamps = {
            (s.header.stamp.sec, s.header.stamp.nanosec)
            for s in (
                deserialize(m.data, "sensor_msgs/msg/LaserScan")
                for m in reader.messages(["/scan"])
            )
        }
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        ns, name = isolated_names()
        mapper = OccupancyMapperNode(f"mapper_{name}", namespace=ns, context=context, input="scan")
        predictor = PredictorNode(
            name, namespace=ns, context=context, model=str(model), device="cpu", threads=1
        )
        try:
            # Lock-step (rate 0): each scan waits for the previous one's predicted grid. At bag
            # timing, this one process (replay + recorder + mapper + predictor on 2 cores) lost
            # scans and skipped grids even on an idle machine, so the 10 Hz figures belong to
            # benchmarks/bench_predictor.py (separate processes), and test_predictor.py checks
            # 10 Hz completion against a predictor process.
            result = replay_bag(
                SCAN_BAG,
                tmp_path / "out",
                ReplayOptions(
                    rate=0.0,
                    play_topics=["/scan"],
                    remap={"/scan": f"{ns}/scan"},
                    record=[
                        f"{ns}/proxmap/predicted",
                        f"{ns}/proxmap/observed",
                        f"{ns}/proxmap/free_confidence",
                    ],
                    # a busy CI may be slow, not lossy
                    pace_output=f"{ns}/proxmap/predicted",
                    pace_timeout_s=15.0,
                ),
                nodes=[mapper, predictor],
                context=context,
            )
            skipped = predictor.mailbox.skipped
            intake = predictor.diag.input_rate.total
            served = predictor.diag.output_rate.total
        finally:
            predictor.destroy_node()
            mapper.destroy_node()
    finally:
        rclpy.shutdown(context=context)

    # Lock-step pacing leaves nothing to timing: the predictor receives one grid per scan, never
    # skips, and publishes one completed grid per grid. The in-process recorder shares the two
    # cores with everything else and may miss a message, so the recording is checked for
    # consistency (stamps of scans, predicted only what was observed), not for completeness.
    assert result.published[f"{ns}/scan"] == scans == sensor_frames()
    assert (intake, skipped, served) == (scans, 0, scans)
    observed = grids_by_stamp(tmp_path / "out", f"{ns}/proxmap/observed")
    predicted = grids_by_stamp(tmp_path / "out", f"{ns}/proxmap/predicted")
    confidence = grids_by_stamp(tmp_path / "out", f"{ns}/proxmap/free_confidence")
    assert observed.keys() <= scan_stamps
    assert len(observed) >= scans - 2 and len(predicted) >= scans - 2, (
        len(observed),
        len(predicted),
    )
    predicted = {k: v for k, v in predicted.items() if k in observed}
    assert len(predicted) >= scans - 4
    assert confidence.keys() <= scan_stamps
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
    assert np.median(filled_fractions) > least_filled, (
        "unknown proximal cells are filled by the model"
    )
