"""The replay's ear: record live topics raw into a bag and count what arrives.

Each message is written with its receive time, as ``ros2 bag record`` does. The subscription
callbacks run on the executor's thread while the replay publishes from its own, so everything
they touch sits behind one condition variable, which the publishing side waits on: for an answer
to each input in lock-step, and for the outputs to settle at the end.
"""

from __future__ import annotations

import collections
import contextlib
import time
from pathlib import Path
from threading import Condition
from typing import TYPE_CHECKING, Callable, Iterator, Sequence

from .codec import message_class
from .errors import ReplayError
from .io import BagWriter, has_header, header_stamp_ns

if TYPE_CHECKING:
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
    from rclpy.subscription import Subscription

#: recorded but never a sign of progress: every node publishes it about once a second
DIAGNOSTICS = "/diagnostics"


class LiveRecorder:
    """Subscribes raw to ``topics`` through ``node``; ``writing()`` writes them to a bag."""

    def __init__(self, node: Node, topics: Sequence[str]) -> None:
        self.node = node
        self.topics = list(topics)
        self._lock = Condition()
        self._received: dict[str, int] = {t: 0 for t in self.topics}
        self._last_receive = time.monotonic()
        self._receive_stamps: dict[str, list[tuple[int, float]]] = {t: [] for t in self.topics}
        # stamp -> every time it went out: a looped bag publishes the same stamps once a pass
        self._publish_times: dict[int, list[float]] = collections.defaultdict(list)
        self._writer: BagWriter | None = None
        self._closed = False
        self._subscriptions: dict[str, Subscription] = {}

    def discover_types(self, deadline: float, timeout_s: float) -> dict[str, str]:
        """Types of the recorded topics, from the graph (their publishers must exist)."""
        types: dict[str, str] = {}
        while True:
            graph = dict(self.node.get_topic_names_and_types())
            for t in self.topics:
                if t not in types and graph.get(t):
                    types[t] = graph[t][0]
            if len(types) == len(self.topics):
                return types
            if time.monotonic() > deadline:
                missing = [t for t in self.topics if t not in types]
                raise ReplayError(
                    f"no publisher of {', '.join(missing)} appeared within "
                    f"{timeout_s:g} s; is the node running and "
                    "are its topics remapped as expected?"
                )
            time.sleep(0.05)  # graph polling interval (the graph has no wait-for-topic call)

    def _qos(self, topic: str) -> QoSProfile:
        """Reliable unless a publisher of the topic is best effort (then reliable would not
        match)."""
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        infos = self.node.get_publishers_info_by_topic(topic)
        best_effort = any(
            i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos
        )
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=100,
            reliability=ReliabilityPolicy.BEST_EFFORT
            if best_effort
            else ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )

    def subscribe(self, types: dict[str, str]) -> None:
        for topic in self.topics:
            msgtype = types[topic]
            self._subscriptions[topic] = self.node.create_subscription(
                message_class(msgtype),
                topic,
                self._callback(topic, msgtype, has_header(msgtype)),
                self._qos(topic),
                raw=True,
            )

    def unmatched(self) -> list[str]:
        """The recorded topics no publisher is matched to yet, each with why."""
        return [
            f"{t} (no publisher matched)"
            for t, s in self._subscriptions.items()
            if s.get_publisher_count() < 1
        ]

    def _callback(self, topic: str, msgtype: str, stamped: bool) -> Callable[[bytes], None]:
        def on_message(data: bytes) -> None:
            now_wall = time.monotonic()
            receive_ns = time.time_ns()
            with self._lock:
                if self._closed:
                    return  # after the end: neither recorded nor counted
                if self._writer is not None:
                    self._writer.write(topic, msgtype, receive_ns, data)
                self._received[topic] += 1
                if topic != DIAGNOSTICS:
                    self._last_receive = now_wall
                if stamped:
                    self._receive_stamps[topic].append((header_stamp_ns(data), now_wall))
                self._lock.notify_all()

        return on_message

    @contextlib.contextmanager
    def writing(self, out: Path | None, types: dict[str, str]) -> Iterator[None]:
        """Write what arrives into a new bag at ``out`` (None: only count) for the block; after
        it, late callbacks neither write nor count."""
        with contextlib.ExitStack() as stack:
            if out is not None:
                self._writer = stack.enter_context(BagWriter(out))
                for topic in self.topics:
                    self._writer.add_topic(topic, types[topic])
            try:
                yield
            finally:
                with self._lock:
                    self._closed = True  # late callbacks must not touch a closed (or removed) bag
                    self._writer = None

    def remember_publish(self, stamp_ns: int) -> None:
        """An input with this header stamp went out now: answers to it give the latency."""
        with self._lock:
            self._publish_times[stamp_ns].append(time.monotonic())

    def wait_count(self, topic: str, needed: int, timeout: float) -> bool:
        """Block until ``topic`` has ``needed`` messages (condition wait, with deadline)."""
        if needed <= 0:
            return True
        with self._lock:
            return self._lock.wait_for(lambda: self._received[topic] >= needed, timeout)

    def settle(
        self, topic: str | None, expected: int, settle_s: float, settle_timeout_s: float
    ) -> str:
        """Wait until ``topic`` has ``expected`` messages, or the outputs were quiet for
        ``settle_s``, at the latest ``settle_timeout_s`` from now; why it ended."""
        deadline = time.monotonic() + settle_timeout_s
        with self._lock:
            self._last_receive = max(self._last_receive, time.monotonic())
            while True:
                now = time.monotonic()
                if topic is not None and self._received[topic] >= expected:
                    return "every expected output arrived"
                if now - self._last_receive >= settle_s:
                    return f"outputs quiet for {settle_s:g} s"
                if now >= deadline:
                    return f"settle deadline of {settle_timeout_s:g} s"
                self._lock.wait(timeout=min(deadline, self._last_receive + settle_s) - now)

    def finish(self) -> tuple[dict[str, int], dict[str, list[float]]]:
        """Unsubscribe; the messages received per topic, and per topic the latencies (s) from
        publishing an input to receiving the answer with its stamp."""
        for sub in self._subscriptions.values():
            self.node.destroy_subscription(sub)
        self._subscriptions.clear()
        with self._lock:
            return dict(self._received), self._latencies()

    def _latencies(self) -> dict[str, list[float]]:
        """Each answer against the latest publish of its stamp before it arrived (a looped bag
        sends a stamp once a pass; an answer is to the pass it came after)."""
        out: dict[str, list[float]] = {}
        for topic, stamps in self._receive_stamps.items():
            lat = []
            for stamp, received in stamps:
                sent = [t for t in self._publish_times.get(stamp, ()) if t <= received]
                if sent:
                    lat.append(received - max(sent))
            if lat:
                out[topic] = lat
        return out
