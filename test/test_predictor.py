"""The predictor node in this process with a real (tiny, trained-here) model and real messages.

The node runs in its own rclpy context on a single-threaded executor in a background thread, as
``main()`` (rclpy.spin) runs it; the test talks to it over DDS from the ``ros_node``
fixture. Grids here are published directly (the mapper + bag replay path is test_predictor_replay).
"""

from __future__ import annotations

import contextlib
import threading
import time

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from conftest import spin_until, wait_for_subscribers
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import OccupancyGrid
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import Header
from test_predictor_models import (
    corridor_counts,
    cpu_seconds,
    isolated_names,
    slow_model,
    tiny_trained_model,
)

from proxmap_ros.core.completion import ConfidenceMapping
from proxmap_ros.core.grid import (
    PROXIMAL_GRID,
    WIRE_UNKNOWN,
    GridGeometry,
    decode_prob,
    encode_counts,
    prob_to_class,
)
from proxmap_ros.nodes.predictor import PredictorNode
from proxmap_ros.ros.errors import StartupError
from proxmap_ros.ros.grid_msgs import grid_from_msg, grid_msg


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return tiny_trained_model(tmp_path_factory.mktemp("model") / "tiny.pt")


@pytest.fixture
def names():
    return isolated_names()


@contextlib.contextmanager
def running_predictor(names, **parameters):
    """A PredictorNode spinning on its own single-threaded executor, as rclpy.spin runs it; torn
    down afterwards."""
    context = rclpy.Context()
    rclpy.init(context=context)
    node = executor = thread = None
    namespace, name = names
    try:
        node = PredictorNode(name, namespace=namespace, context=context, **parameters)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        thread = threading.Thread(target=executor.spin, daemon=True)
        thread.start()
        yield node
    finally:
        if executor is not None:
            executor.shutdown(timeout_sec=5)
        if thread is not None:
            thread.join(5)
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=context)


class Collector:
    def __init__(self, ros_node, topic, msg_type=OccupancyGrid):
        self.msgs = []
        self.sub = ros_node.create_subscription(msg_type, topic, self.msgs.append, 10)


def header(k: int, frame: str = "base_link") -> Header:
    return Header(stamp=Time(sec=1000 + k // 10, nanosec=(k % 10) * 100_000_000), frame_id=frame)


def spin_for(ros_node, until: float) -> None:
    """Spin (serving callbacks) until a monotonic time: the pacing clock of an input rate."""
    spin_until(
        ros_node, lambda: time.monotonic() >= until, timeout=max(0.0, until - time.monotonic()) + 1
    )


def publish_until_received(ros_node, pub, msg, received, count_before, timeout=20.0):
    pub.publish(msg)
    return spin_until(ros_node, lambda: len(received.msgs) > count_before, timeout)


@pytest.fixture
def grids(ros_node, names):
    """(publisher of proxmap/observed, collector of predicted, collector of free_confidence)."""
    ns = names[0]
    pub = ros_node.create_publisher(OccupancyGrid, f"{ns}/proxmap/observed", 10)
    return (
        pub,
        Collector(ros_node, f"{ns}/proxmap/predicted"),
        Collector(ros_node, f"{ns}/proxmap/free_confidence"),
    )


def test_each_grid_at_10hz_gets_one_completed_grid_with_its_header(
    ros_node, grids, model_path, names
):
    pub, predicted, confidence = grids
    with running_predictor(names, model=str(model_path), device="cpu", threads=1) as node:
        assert wait_for_subscribers(ros_node, pub)
        assert spin_until(
            ros_node, lambda: ros_node.count_publishers(f"{names[0]}/proxmap/predicted") >= 1
        )
        sent = []
        busy0, own0 = cpu_seconds()
        start = time.monotonic()
        for k in range(10):
            counts = corridor_counts(np.random.default_rng(k), PROXIMAL_GRID, visible_columns=100)
            wire = encode_counts(counts)
            msg = grid_msg(
                wire, PROXIMAL_GRID, header(k, frame="base_link" if k % 2 else "robot_1/base_link")
            )
            sent.append((msg.header, wire))
            pub.publish(msg)
            spin_for(ros_node, start + 0.1 * (k + 1))  # the 10 Hz clock
        assert spin_until(
            ros_node,
            lambda: (
                len(predicted.msgs) + node.mailbox.skipped >= 10
                and len(confidence.msgs) == len(predicted.msgs)
            ),
        )
        skipped = node.mailbox.skipped
        busy1, own1 = cpu_seconds()
        others_cores = ((busy1 - busy0) - (own1 - own0)) / (time.monotonic() - start)

    # at 10 Hz nothing is skipped, unless other processes took the CPU (see test_predictor_replay)
    assert len(predicted.msgs) + skipped == 10
    assert skipped == 0 or others_cores > 0.33, (skipped, others_cores)
    by_stamp = {(h.stamp.sec, h.stamp.nanosec): (h, w) for h, w in sent}
    for out, free in zip(predicted.msgs, confidence.msgs):
        head, wire = by_stamp[(out.header.stamp.sec, out.header.stamp.nanosec)]
        assert out.header == head and free.header == head
        values, geometry = grid_from_msg(out)
        assert geometry.matches(PROXIMAL_GRID)
        sensed = wire != WIRE_UNKNOWN
        assert np.array_equal(values[sensed], wire[sensed])
        unknown_in = ~sensed
        filled = values[unknown_in] != WIRE_UNKNOWN
        assert filled.mean() > 0.5, "most unknown cells should be filled by the model"
        conf, _ = grid_from_msg(free)
        assert np.array_equal(conf[sensed], ConfidenceMapping().sensed(wire)[sensed])
        assert conf.max() <= 100
        # -1 exactly where the model left a cell unknown or predicts an obstacle (slow, not stop)
        predicted_obstacle = unknown_in & (prob_to_class(decode_prob(values)) == 2)
        assert np.array_equal(
            conf == -1, predicted_obstacle | (unknown_in & (values == WIRE_UNKNOWN))
        )
        # a cell the model fills free must be the more-likely-free one on the confidence grid too
        free_cells = unknown_in & (prob_to_class(decode_prob(values)) == 0)
        assert free_cells.any() and np.median(conf[free_cells]) > 50


def test_a_slow_model_skips_intermediate_grids_and_always_serves_the_newest(
    ros_node, grids, tmp_path, names
):
    pub, predicted, _ = grids
    with running_predictor(
        names,
        model=str(slow_model(tmp_path / "slow.pt")),
        device="cpu",
        threads=1,
        publish_confidence=False,
    ) as node:
        assert wait_for_subscribers(ros_node, pub)
        counts = corridor_counts(np.random.default_rng(0), PROXIMAL_GRID, visible_columns=80)
        sent = 20
        for k in range(sent):  # 50 Hz, far faster than the slow model
            pub.publish(grid_msg(encode_counts(counts), PROXIMAL_GRID, header(k)))
            spin_for(ros_node, time.monotonic() + 0.02)
        last = header(sent - 1).stamp
        assert spin_until(
            ros_node, lambda: predicted.msgs and predicted.msgs[-1].header.stamp == last, 30
        )
        assert spin_until(ros_node, lambda: node.diag.input_rate.total == sent, 5)
        skipped = node.mailbox.skipped
        assert node.count_publishers("proxmap/free_confidence") == 0

    assert not node.inference_thread.is_alive(), "destroy_node stops the inference thread"
    assert skipped > 0
    assert len(predicted.msgs) + skipped == sent, (
        "every grid is either predicted or counted as skipped"
    )
    stamps = [(m.header.stamp.sec, m.header.stamp.nanosec) for m in predicted.msgs]
    assert stamps == sorted(stamps), "no grid is served after a newer one"


def test_grids_of_another_size_are_resampled_to_the_model_and_back(
    ros_node, grids, model_path, names
):
    pub, predicted, confidence = grids
    half = GridGeometry.from_extent(128, PROXIMAL_GRID.extent)
    with running_predictor(names, model=str(model_path), device="cpu", threads=1) as node:
        assert wait_for_subscribers(ros_node, pub)
        wire = encode_counts(corridor_counts(np.random.default_rng(3), half, visible_columns=50))
        msg = grid_msg(wire, half, header(0))
        assert publish_until_received(ros_node, pub, msg, confidence, 0)
        assert spin_until(ros_node, lambda: len(predicted.msgs) >= 1)
        assert node.resampled == 1

    values, geometry = grid_from_msg(predicted.msgs[0])
    assert geometry.matches(half)
    sensed = wire != WIRE_UNKNOWN
    assert np.array_equal(values[sensed], wire[sensed])
    assert (values[~sensed] != WIRE_UNKNOWN).mean() > 0.5


def test_rejected_grids_are_counted_on_diagnostics_and_the_node_goes_on(
    ros_node, grids, model_path, names
):
    pub, predicted, _ = grids
    diagnostics = Collector(ros_node, "/diagnostics", DiagnosticArray)
    half = GridGeometry.from_extent(128, PROXIMAL_GRID.extent)
    shifted = GridGeometry(
        size=256, resolution=PROXIMAL_GRID.resolution, origin_x=-2.5, origin_y=-2.5
    )
    with running_predictor(
        names, model=str(model_path), device="cpu", threads=1, resample_mismatched=False
    ) as node:
        assert wait_for_subscribers(ros_node, pub)
        empty = np.zeros((128, 128), dtype=np.int8)
        # other size, no resampling
        pub.publish(grid_msg(encode_counts(empty), half, header(0)))
        assert spin_until(ros_node, lambda: node.diag.dropped["geometry_mismatch"] == 1)
        pub.publish(
            grid_msg(encode_counts(np.zeros((256, 256), np.int8)), shifted, header(1, "odom"))
        )
        assert spin_until(ros_node, lambda: node.diag.dropped["frame_geometry"] == 1)
        good = grid_msg(
            encode_counts(np.zeros((256, 256), np.int8)), PROXIMAL_GRID, header(2, "camera")
        )
        assert publish_until_received(ros_node, pub, good, predicted, 0)

        def counted():
            for array in diagnostics.msgs:
                kv = {v.key: v.value for v in array.status[0].values} if array.status else {}
                if (
                    array.status
                    and array.status[0].name == names[1]
                    and kv.get("dropped.geometry_mismatch") == "1"
                    and kv.get("dropped.frame_geometry") == "1"
                ):
                    return kv
            return None

        assert spin_until(ros_node, lambda: counted() is not None, 10)
        kv = counted()

    assert predicted.msgs[0].header.frame_id == "camera"
    assert len(predicted.msgs) == 1
    assert kv["model"] == "tiny" and kv["skipped_grids"] == "0" and kv["messages_out"] == "1"
    for key in (
        "inference_p50_ms",
        "inference_p95_ms",
        "processing_p50_ms",
        "input_rate_hz",
        "output_rate_hz",
    ):
        assert key in kv


def test_a_grid_configuration_the_model_cannot_serve_is_refused_at_start(model_path, names):
    with pytest.raises(StartupError, match=r"trained on 256x256"):
        with running_predictor(
            names,
            model=str(model_path),
            device="cpu",
            resample_mismatched=False,
            parameter_overrides={"grid.size": 128},
        ):
            pass


def test_a_grid_geometry_that_changes_every_message_is_bounded_counted_and_warned(
    ros_node, grids, model_path, names
):
    """Issue 10, items 5, 7 and 12: a publisher whose origin drifts with every grid costs a
    resampler build at most at the budget's rate (no rebuild and no INFO line per grid), the cache
    stays within its bytes, the rest is refused as geometry_churn, oversized grids are refused
    before any work, and the node says WARN while it drops them."""
    pub, predicted, _ = grids
    diagnostics = Collector(ros_node, "/diagnostics", DiagnosticArray)
    half = GridGeometry.from_extent(128, PROXIMAL_GRID.extent)
    with running_predictor(
        names,
        model=str(model_path),
        device="cpu",
        threads=1,
        max_grid_cells=256 * 256,
        parameter_overrides={
            "resample.max_rebuilds_per_s": 0.01,
            "resample.cache_max_bytes": 2 << 20,
        },
    ) as node:
        assert wait_for_subscribers(ros_node, pub)
        empty = encode_counts(np.zeros((128, 128), np.int8))
        for k in range(10):
            drifting = GridGeometry(
                size=128, resolution=half.resolution, origin_x=0.001 * k, origin_y=-2.5
            )
            before = len(predicted.msgs) + sum(node.diag.dropped.values())
            pub.publish(grid_msg(empty, drifting, header(k)))
            assert spin_until(
                ros_node, lambda: len(predicted.msgs) + sum(node.diag.dropped.values()) > before
            )
        big = GridGeometry.from_extent(257, PROXIMAL_GRID.extent)
        pub.publish(grid_msg(encode_counts(np.zeros((257, 257), np.int8)), big, header(20)))
        assert spin_until(ros_node, lambda: node.diag.dropped["grid_too_large"] == 1)
        cache = node._resamplers
        # the burst, then refused
        assert cache.builds == 4 and node.diag.dropped["geometry_churn"] == 6
        assert cache.nbytes <= 2 << 20 and len(predicted.msgs) == 4

        def warned():
            for array in diagnostics.msgs:
                for status in array.status:
                    if status.name == names[1] and "geometry_churn" in status.message:
                        return status
            return None

        assert spin_until(ros_node, lambda: warned() is not None, 10)
        assert warned().level == DiagnosticStatus.WARN
        values = {kv.key: kv.value for kv in warned().values}
        assert int(values["resampler_cache.builds"]) == 4


def test_grids_lost_in_transport_are_counted_from_their_stamps(ros_node, grids, model_path, names):
    """Issue 10, item 11: a stalled predictor's input queue overflows and the grids it never sees
    were not counted anywhere (the mailbox only counts what arrived); the gaps in the input's
    stamps say how many were lost."""
    pub, predicted, _ = grids
    with running_predictor(names, model=str(model_path), device="cpu", threads=1) as node:
        assert wait_for_subscribers(ros_node, pub)
        empty = encode_counts(np.zeros((256, 256), np.int8))
        sent = [k for k in range(30) if not 12 <= k < 19]  # 10 Hz stamps, 7 of them lost
        for k in sent:
            pub.publish(grid_msg(empty, PROXIMAL_GRID, header(k)))
            spin_for(ros_node, time.monotonic() + 0.02)
        assert spin_until(ros_node, lambda: node.diag.input_rate.total == len(sent))
        status = node.diag.status()
        values = {kv.key: kv.value for kv in status.values}
    assert values["topic.observed.lost"] == "7" and values["topic.observed.period_ms"] == "100.0"
    assert (
        status.level == DiagnosticStatus.WARN and "lost in transport on observed" in status.message
    )
    assert (
        float(values["topic.observed.rate_hz"]) > 0 and "topic.observed.stamp_age_max_ms" in values
    )
