"""Loss on /diagnostics tells the transport's losses apart from a producer's outage."""

from __future__ import annotations

import time

from builtin_interfaces.msg import Time

from proxmap_ros.core.stamps import split_ns
from proxmap_ros.ros import diagnostics
from proxmap_ros.ros.diagnostics import NodeDiagnostics, TopicMonitor


def _stamp(t_ns: int) -> Time:
    sec, nanosec = split_ns(t_ns)
    return Time(sec=sec, nanosec=nanosec)


def test_a_gap_without_silence_is_loss_a_gap_after_silence_is_an_outage(context, monkeypatch):
    from rclpy.node import Node

    monkeypatch.setattr(diagnostics, "OUTAGE_MIN_S", 0.3)
    node = Node("monitor_probe", context=context)
    try:
        monitor = TopicMonitor(node, NodeDiagnostics(node), "grid")
        period = 20_000_000  # 50 Hz: ten periods are shorter than the outage threshold
        t = 10 * period
        for _ in range(10):
            t += period
            monitor.on_message(_stamp(t))
        t += 4 * period  # three stamps never came, and nothing was quiet for long
        assert monitor.on_message(_stamp(t)) == 3
        assert monitor.gaps.lost == 3 and monitor.outages == 0
        time.sleep(0.4)  # the producer is down...
        t += 60 * period  # ...and comes back with stamps far ahead
        assert monitor.on_message(_stamp(t)) == 0
        assert monitor.gaps.lost == 3 and monitor.outages == 1
        monitor.restart()  # the node itself was not listening (inactive)
        t += 20 * period
        assert monitor.on_message(_stamp(t)) == 0 and monitor.gaps.lost == 3
    finally:
        node.destroy_node()
