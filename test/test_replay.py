"""Live replay: messages published bit-exactly, timing, lock-step pacing, recording, deadlines."""

from __future__ import annotations

import os
import time

import pytest
from bag_world import SCAN_BAG
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan

from proxmap_ros.bag.codec import serialize
from proxmap_ros.bag.io import BagError, BagReader, BagWriter, header_stamp_ns
from proxmap_ros.bag.replay import ReplayError, ReplayOptions, replay_bag

# names of our own: another test run on this machine may share the ROS domain
SCAN = f"/replay_test_{os.getpid()}/scan"
ECHO = f"/replay_test_{os.getpid()}/echo"


class Echo(Node):
    """Republishes what it receives (raw bytes) on another topic; optionally slow or lossy."""

    def __init__(
        self,
        context,
        source=SCAN,
        target=ECHO,
        delay_s=0.0,
        drop_every=0,
        depth=10,
        best_effort=False,
    ):
        super().__init__("echo", context=context)
        qos = QoSProfile(
            depth=depth,
            reliability=ReliabilityPolicy.BEST_EFFORT
            if best_effort
            else ReliabilityPolicy.RELIABLE,
        )
        self.pub = self.create_publisher(LaserScan, target, 10)
        self.sub = self.create_subscription(LaserScan, source, self.on_scan, qos, raw=True)
        self.delay_s, self.drop_every = delay_s, drop_every
        self.received = 0
        self.clock_ns: list[int] = []
        from rosgraph_msgs.msg import Clock

        self.create_subscription(
            Clock,
            "/clock",
            lambda m: self.clock_ns.append(m.clock.sec * 10**9 + m.clock.nanosec),
            100,
        )

    def on_scan(self, data: bytes) -> None:
        self.received += 1
        if self.drop_every and self.received % self.drop_every == 0:
            return
        if self.delay_s:
            time.sleep(self.delay_s)  # simulated processing time of a slow node
        self.pub.publish(data)


def _scan_bag(path, n, spacing_s):
    t0 = 1_700_000_000 * 10**9
    with BagWriter(path) as bag:
        for k in range(n):
            msg = LaserScan()
            t = t0 + int(k * spacing_s * 1e9)
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 10**9)
            msg.ranges = [1.0 + k]
            bag.write("/scan", "sensor_msgs/msg/LaserScan", t, serialize(msg))
    return path


def test_lock_step_replay_records_every_answer_bit_exactly(tmp_path, context):
    out = tmp_path / "out"
    echo = Echo(context)
    try:
        options = ReplayOptions(rate=0, remap={"/scan": SCAN}, record=[ECHO])
        result = replay_bag(SCAN_BAG, out, options, nodes=[echo], context=context)
    finally:
        echo.destroy_node()
    with BagReader(SCAN_BAG) as bag:
        scans = [m.data for m in bag.messages(["/scan"])]
        others = {
            t: i.count for t, i in bag.topics.items() if t != "/scan" and t not in result.left_out
        }
    assert result.published == {SCAN: len(scans), **others}
    # /tf_static (tf2_msgs has no pip wheel) is named as left out, not published, where it is
    # missing
    assert set(result.left_out) <= {"/tf_static"}
    assert result.recorded == {ECHO: len(scans)}
    assert result.pace_input == SCAN and result.pace_output == ECHO
    assert result.pace_timeouts == 0 and result.expected_missing() == 0
    assert result.settled == "every expected output arrived"
    assert len(result.latencies_s[ECHO]) == len(scans)
    with BagReader(out) as bag:
        assert {t: (i.msgtype, i.count) for t, i in bag.topics.items()} == {
            ECHO: ("sensor_msgs/msg/LaserScan", len(scans))
        }
        recorded = [m for m in bag.messages()]
    assert [m.data for m in recorded] == scans  # same bytes, so same stamps, frames, ranges
    # and the other MCAP implementation reads the recording too
    from mcap.reader import make_reader

    (mcap_file,) = out.glob("*.mcap")
    with open(mcap_file, "rb") as f:
        rows = [
            (s.name, c.topic, m.log_time, m.data) for s, c, m in make_reader(f).iter_messages()
        ]
    assert rows == [("sensor_msgs/msg/LaserScan", ECHO, m.timestamp_ns, m.data) for m in recorded]
    # recorded at receive time, like `ros2 bag record`: now, not the bag's 2023 stamps
    assert abs(recorded[0].timestamp_ns - time.time_ns()) < 120e9
    assert header_stamp_ns(recorded[0].data) == header_stamp_ns(scans[0])


def test_rate_scales_the_bags_timing_and_clock_carries_bag_time(tmp_path, context):
    # 5 s of bag at rate 4 -> 1.25 s; unscaled it would be 5 s, unpaced about 0 s. The wide margins
    # absorb a late first message or a stall on a busy CI machine and still tell the three apart.
    bag = _scan_bag(tmp_path / "in", n=6, spacing_s=1.0)
    echo = Echo(context)
    try:
        result = replay_bag(
            bag,
            tmp_path / "out",
            ReplayOptions(rate=4.0, remap={"scan": SCAN[1:]}, record=[ECHO[1:]], clock=True),
            nodes=[echo],
            context=context,
        )
    finally:
        echo.destroy_node()
    with BagReader(tmp_path / "out") as out:
        times = [m.timestamp_ns / 1e9 for m in out.messages()]
    assert len(times) == 6
    span = times[-1] - times[0]
    assert 0.75 < span < 3.0, f"6 messages 1 s apart at rate 4 took {span:.3f} s"
    assert result.published == {SCAN: 6}
    t0 = 1_700_000_000 * 10**9
    assert echo.clock_ns[:6] == [t0 + k * 1_000_000_000 for k in range(6)]


def test_lock_step_keeps_up_with_a_slow_lossy_queue(tmp_path, context):
    """A depth-1 best-effort subscriber that takes 50 ms per message loses nothing in lock-step."""
    bag = _scan_bag(tmp_path / "in", n=12, spacing_s=0.001)
    echo = Echo(context, delay_s=0.05, depth=1, best_effort=True)
    try:
        result = replay_bag(
            bag,
            tmp_path / "out",
            ReplayOptions(rate=0, remap={"/scan": SCAN}, record=[ECHO]),
            nodes=[echo],
            context=context,
        )
    finally:
        echo.destroy_node()
    assert result.recorded == {ECHO: 12} and result.pace_timeouts == 0


def test_unanswered_inputs_time_out_and_the_replay_still_ends(tmp_path, context):
    bag = _scan_bag(tmp_path / "in", n=9, spacing_s=0.01)
    echo = Echo(context, drop_every=3)
    try:
        started = time.monotonic()
        result = replay_bag(
            bag,
            tmp_path / "out",
            ReplayOptions(
                rate=0, remap={"/scan": SCAN}, record=[ECHO], pace_timeout_s=1.5, settle_s=0.3
            ),
            nodes=[echo],
            context=context,
        )
        elapsed = time.monotonic() - started
    finally:
        echo.destroy_node()
    assert result.recorded == {ECHO: 6}
    # the 3rd and 6th (a 1.5 s wait, so that a merely slow answer on a busy machine is not one);
    # the 9th is the last, waited for by settling
    assert result.pace_timeouts == 2
    assert result.expected_missing() == 3
    assert result.settled == "outputs quiet for 0.3 s"
    assert elapsed < 12.0


def test_missing_node_is_an_error_naming_the_topic_within_the_deadline(tmp_path, context):
    bag = _scan_bag(tmp_path / "in", n=2, spacing_s=0.1)
    started = time.monotonic()
    nobody = f"/nobody_{os.getpid()}/answers"
    with pytest.raises(ReplayError, match=nobody):
        replay_bag(
            bag,
            tmp_path / "out",
            ReplayOptions(rate=0, remap={"/scan": SCAN}, record=[nobody], discovery_timeout_s=1.0),
            context=context,
        )
    with pytest.raises(ReplayError, match=SCAN):  # no subscriber for the input
        replay_bag(
            bag,
            None,
            ReplayOptions(rate=0, remap={"/scan": SCAN}, discovery_timeout_s=1.0),
            context=context,
        )
    assert time.monotonic() - started < 10.0
    assert not (tmp_path / "out").exists()


def test_bad_arguments_fail_before_anything_is_published(tmp_path, context):
    bag = _scan_bag(tmp_path / "in", n=2, spacing_s=0.1)
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="already exists"):
        replay_bag(bag, tmp_path / "exists", ReplayOptions(record=["/x"]), context=context)
    with pytest.raises(BagError, match="no topic /nope"):
        replay_bag(bag, None, ReplayOptions(play_topics=["/nope"]), context=context)
    with pytest.raises(BagError, match="rate"):
        replay_bag(bag, None, ReplayOptions(rate=-1.0), context=context)
