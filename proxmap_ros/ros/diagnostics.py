"""``/diagnostics`` for a node: counted drops with throttled logs, per-topic rate, stamp ages
and loss.
"""

from __future__ import annotations

import collections
import os
import time
import traceback
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from ..core import stamps
from ..core.errors import InputRejected
from ..core.stats import LatencyStats, RateMeter, StampAges, StampGaps

#: the shortest silence on a topic that counts as its producer's outage, not transport loss
OUTAGE_MIN_S = 1.0


class NodeDiagnostics:
    """One DiagnosticStatus per node on ``/diagnostics`` at about 1 Hz, plus throttled warnings.

    ``drop(reason, detail)`` is the single path for refused input: it counts the reason (a
    diagnostics key ``dropped.<reason>``) and logs the sentence at most once per ``throttle_s``
    per reason, so a sensor that sends garbage at 30 Hz does not flood the log. While anything was
    dropped in the last ``throttle_s`` the status is at least WARN, naming the reasons: a node
    whose good messages still get through is not silently OK while it loses the others.
    """

    def __init__(
        self, node: Node, hardware_id: str = "", period_s: float = 1.0, throttle_s: float = 5.0
    ):
        self._node = node
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._hardware_id = hardware_id
        self._throttle_s = throttle_s
        self._last_log: dict[str, float] = {}
        self._last_drop: dict[str, float] = {}
        self._last_loss: dict[str, float] = {}
        self.dropped: collections.Counter[str] = collections.Counter()
        self.input_rate = RateMeter()
        self.output_rate = RateMeter()
        self.latency = LatencyStats()
        self.values: dict[str, Callable[[], Any] | Any] = {}
        self.monitors: list[TopicMonitor] = []
        self.level = DiagnosticStatus.OK
        self.message = "starting"
        self._timer = node.create_timer(period_s, self.publish)

    def drop(self, reason: str, detail: str) -> None:
        self.dropped[reason] += 1
        self._last_drop[reason] = time.monotonic()
        self.warn_throttled(reason, f"dropped a message: {detail}")

    def note_loss(self, topic: str, missed: int, total: int) -> None:
        """``missed`` messages of ``topic`` never arrived (seen in its stamps,
        ``TopicMonitor``)."""
        self._last_loss[topic] = time.monotonic()
        self.warn_throttled(
            f"lost.{topic}",
            f"{missed} message(s) on '{topic}' never arrived (a gap in the "
            f"header stamps; {total} so far): the transport lost them",
        )

    def recent_drops(self, window_s: float | None = None) -> list[str]:
        """Reasons something was dropped for in the last ``window_s`` (default: the log
        throttle)."""
        window = self._throttle_s if window_s is None else window_s
        now = time.monotonic()
        return sorted(r for r, t in self._last_drop.items() if now - t <= window)

    def reject(self, err: InputRejected) -> None:
        self.drop(err.reason, err.detail)

    def warn_throttled(self, key: str, text: str, error: bool = False) -> None:
        now = time.monotonic()
        if now - self._last_log.get(key, -1e9) >= self._throttle_s:
            self._last_log[key] = now
            logger = self._node.get_logger()
            suppressed = (
                f" (reason '{key}' seen {self.dropped[key]} times)"
                if self.dropped[key] > 1
                else ""
            )
            # one call site per severity: rclpy fixes the severity of each call site, and raises
            # (crashing the node) if the same line logs at another one
            if error:
                logger.error(text + suppressed)
            else:
                logger.warning(text + suppressed)

    def set_status(self, level: int, message: str) -> None:
        self.level, self.message = level, message

    def status(self) -> DiagnosticStatus:
        kv = {
            "input_rate_hz": f"{self.input_rate.rate():.2f}",
            "output_rate_hz": f"{self.output_rate.rate():.2f}",
            "messages_in": str(self.input_rate.total),
            "messages_out": str(self.output_rate.total),
        }
        if len(self.latency):
            s = self.latency.summary_ms()
            kv["processing_p50_ms"] = f"{s['p50_ms']:.2f}"
            kv["processing_p95_ms"] = f"{s['p95_ms']:.2f}"
        kv["dropped_total"] = str(sum(self.dropped.values()))
        for reason, n in sorted(self.dropped.items()):
            kv[f"dropped.{reason}"] = str(n)
        for k, v in self.values.items():
            kv[k] = str(v() if callable(v) else v)
        level, message = self.level, self.message
        recent = self.recent_drops()
        now = time.monotonic()
        losing = sorted(t for t, at in self._last_loss.items() if now - at <= self._throttle_s)
        if recent or losing:
            # a node that drops or loses input is not OK, even if the messages it gets work
            if level == DiagnosticStatus.OK:
                level = DiagnosticStatus.WARN
            if recent:
                message = (
                    f"{message}; dropping input ({', '.join(recent)}) in the last "
                    f"{self._throttle_s:g} s"
                )
            if losing:
                message = (
                    f"{message}; input lost in transport on {', '.join(losing)} in the last "
                    f"{self._throttle_s:g} s"
                )
        return DiagnosticStatus(
            level=level,
            name=f"{self._node.get_name()}",
            message=message,
            hardware_id=self._hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in kv.items()],
        )

    def publish(self) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = [self.status()]
        self._pub.publish(msg)


class TopicMonitor:
    """Rate, stamp ages and transport loss of one input topic, on the node's ``/diagnostics``.

    What diagnostic_updater's FrequencyStatus and TimeStampStatus report, plus what neither
    can see: messages the transport lost (best effort drops, a reliable queue that overflowed,
    a stalled publisher's backlog overwritten), estimated from the gaps between header stamps
    (``core.stats.StampGaps``). Keys ``topic.<name>.{rate_hz, period_ms, lost, stamp_age_*_ms}``.
    Ages are measured on the node's clock (ROS time, so simulated time under use_sim_time).
    """

    def __init__(self, node: Node, diag: NodeDiagnostics, name: str, counts_loss: bool = True):
        """``counts_loss`` False: the producer skips messages by design (the predictor keeps only
        the newest grid when behind), so gaps in the stamps say nothing about the transport."""
        self.counts_loss = counts_loss
        self._node = node
        self._diag = diag
        self.name = name
        self.rate = RateMeter()
        self.gaps = StampGaps()
        self.ages = StampAges()
        self.outages = 0  # silences longer than an outage: the producer was down, not the wire
        self._last_arrival: float | None = None
        diag.monitors.append(self)
        prefix = f"topic.{name}"

        def age(which: str) -> str:
            s = self.ages.summary()
            return f"{1e3 * s[which]:.1f}" if s else "n/a"

        def period() -> str:
            p = self.gaps.period_ns()
            return f"{p / 1e6:.1f}" if p else "n/a"

        diag.values.update(
            {
                f"{prefix}.rate_hz": lambda: f"{self.rate.rate():.2f}",
                f"{prefix}.period_ms": period,
                f"{prefix}.lost": lambda: str(self.gaps.lost),
                f"{prefix}.outages": lambda: str(self.outages),
                f"{prefix}.stamp_age_p50_ms": lambda: age("p50"),
                f"{prefix}.stamp_age_max_ms": lambda: age("max"),
            }
        )

    def outage_s(self) -> float:
        """A silence longer than this (ten periods, at least ``OUTAGE_MIN_S``) is an outage."""
        period = self.gaps.period_ns()
        return max(OUTAGE_MIN_S, 10.0 * period * 1e-9) if period else OUTAGE_MIN_S

    def restart(self) -> None:
        """The node was not listening (inactive, or time jumped): the next gap is no loss."""
        self.gaps.restart()
        self._last_arrival = None

    def on_message(self, stamp) -> int:
        """Record one message by its header stamp; returns how many were lost just before it.

        A loss is logged (throttled) and makes the node's status WARN for a while, like a drop:
        a node that silently misses 43% of its images is not OK."""
        stamp_ns = stamps.stamp_ns(stamp)
        self.rate.tick()
        self.ages.add((self._node.get_clock().now().nanoseconds - stamp_ns) * 1e-9)
        arrival = time.monotonic()
        if self._last_arrival is not None and arrival - self._last_arrival > self.outage_s():
            # nothing arrived for a long while: a producer that was down (or restarted), whose
            # stamps then jump ahead; the transport did not lose what was never sent
            self.outages += 1
            self.gaps.restart()
        self._last_arrival = arrival
        missed = self.gaps.add(stamp_ns) if self.counts_loss else 0
        if missed:
            self._diag.note_loss(self.name, missed, self.gaps.lost)
        return missed


def report_callback_error(node: Node, err: BaseException) -> None:
    """An error that escaped a callback (or rclpy's take): counted and logged, throttled."""
    diag = getattr(node, "diag", None)
    where = traceback.extract_tb(err.__traceback__)[-1] if err.__traceback__ else None
    text = f"a callback failed and its message was dropped: {err!r}" + (
        f" at {os.path.basename(where.filename)}:{where.lineno}" if where else ""
    )
    if isinstance(diag, NodeDiagnostics):
        diag.dropped["callback_error"] += 1
        diag._last_drop["callback_error"] = time.monotonic()
        diag.warn_throttled("callback_error", text, error=True)
    else:
        node.get_logger().error(text, throttle_duration_sec=5.0)
