"""Replay a bag into the live ROS graph and record what the graph answers.

The replayer publishes each stored message's CDR bytes unchanged (so header stamps and frames
are exactly the bag's) and records the chosen output topics raw into a new MCAP bag, stamped
with their receive time as ``ros2 bag record`` does.

Timing
    ``rate > 0`` keeps the bag's spacing scaled by ``rate`` (1.0 = original timing; a late
    publish is not made up by skipping). ``rate == 0`` is lock-step: each *pace* input (the bag's
    sensor topic) is published only once the chain answered the previous one on the *pace*
    output, i.e. as fast as the subscribers keep up and with nothing lost to queue overflow. A
    pace input that gets no answer within ``pace_timeout_s`` is counted and the replay goes on.

Start and end
    Publishing starts once the expected subscribers are matched and every recorded topic has a
    matched publisher, with a deadline (a missing node is an error naming the topic, not a hang).
    The replay ends when the input is exhausted and the outputs have settled: every expected
    output arrived, or the outputs were quiet for ``settle_s``, at the latest ``settle_timeout_s``
    after the last input.

Types that are not installed
    A topic whose message type cannot be imported here (``tf2_msgs/msg/TFMessage`` where
    scripts/setup_env.sh could not build it) cannot be published; it is left out and named in
    ``left_out`` (one line for the user), and the replay goes on. Tools that need such a topic
    read it from the bag file, where rosbags' typestore decodes it (``proxmap_ros.bag.frames``).

Loop
    ``loop`` plays the bag that many times (0 = until interrupted), as ``ros2 bag play --loop``
    does: the stored messages replay unchanged and ``/clock`` starts again from the bag's start
    at every pass, so the nodes see time jump back, as after a simulator reset.

Clock
    No ``/clock`` is published by default: the mapper and predictor work on header stamps, which
    replay unchanged. With ``clock=True`` the bag's log time is published on ``/clock`` before
    each message, so nodes started with ``use_sim_time:=true`` see bag time; the speed governor's
    timeouts and ramp then follow the bag, however fast it is replayed.
"""

from __future__ import annotations

import contextlib
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator, Mapping, Sequence

from ..core.stamps import set_stamp
from .codec import message_class
from .errors import ReplayError
from .io import BagError, BagMessage, BagReader, has_header, header_stamp_ns, normalise_topic
from .recorder import DIAGNOSTICS, LiveRecorder

if TYPE_CHECKING:
    from rclpy.context import Context
    from rclpy.executors import Executor
    from rclpy.node import Node
    from rclpy.publisher import Publisher

    from ..ros.executors import PerNodeExecutors

__all__ = [
    "ReplayError",
    "ReplayOptions",
    "ReplayResult",
    "BagReplayer",
    "replay_bag",
    "spinning",
    "parse_remaps",
    "SENSOR_TYPES",
]

#: Types that drive a perception chain; the first such topic of a bag paces a lock-step replay.
SENSOR_TYPES = (
    "sensor_msgs/msg/LaserScan",
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/PointCloud2",
    "sensor_msgs/msg/CompressedImage",
)


@dataclass
class ReplayOptions:
    # >0: time scale of the bag's spacing; 0: lock-step, as fast as the chain answers
    rate: float = 1.0
    play_topics: Sequence[str] | None = None  # bag topics to publish (None: all)
    remap: Mapping[str, str] = field(default_factory=dict)  # bag topic -> live topic
    record: Sequence[str] = ()  # live topics to record
    pace_input: str | None = None  # bag topic that paces lock-step (None: first sensor topic)
    pace_output: str | None = None  # live topic answering each pace input (None: first recorded)
    pace_window: int = 1  # pace inputs allowed in flight in lock-step
    pace_timeout_s: float = 2.0  # lock-step wait for an answer before moving on
    wait_subscribers: Mapping[str, int] | None = None  # live topic -> matched subscribers needed
    discovery_timeout_s: float = 20.0
    settle_s: float = 1.0
    settle_timeout_s: float = 10.0
    clock: bool = False  # publish the bag's log time on /clock
    publish_depth: int = 10
    loop: int = 1  # passes over the bag; 0 = until interrupted (Ctrl-C ends the replay cleanly)


@dataclass
class ReplayResult:
    published: dict[str, int]  # live topic -> messages published
    recorded: dict[str, int]  # live topic -> messages recorded
    pace_input: str | None  # live name
    pace_output: str | None
    pace_timeouts: int
    # recorded topic -> publish(pace input) -> receive, by stamp
    latencies_s: dict[str, list[float]]
    wall_s: float
    settled: str  # why the replay ended
    out: Path | None
    # bag topic -> type that is not installed
    left_out: dict[str, str] = field(default_factory=dict)
    passes: int = 1

    def expected_missing(self) -> int:
        if not self.pace_input or not self.pace_output:
            return 0
        return max(
            0, self.published.get(self.pace_input, 0) - self.recorded.get(self.pace_output, 0)
        )


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    """['a:=b', ...] -> {'/a': '/b'}; the ROS remap syntax users already know."""
    out: dict[str, str] = {}
    for item in items:
        if ":=" not in item:
            raise BagError(f"remap '{item}' is not of the form from:=to")
        a, b = item.split(":=", 1)
        if not a.strip() or not b.strip():
            raise BagError(f"remap '{item}' has an empty side")
        out[normalise_topic(a)] = normalise_topic(b)
    return out


@contextlib.contextmanager
def spinning(executor: Executor | PerNodeExecutors) -> Iterator[None]:
    """Spin ``executor`` in a background thread for the duration of the block.

    The context ending under it (a signal, another thread's shutdown) ends the thread quietly;
    the block's own code notices and unwinds. Any other error is raised here once the block
    has ended without one of its own.
    """
    from rclpy.executors import ExternalShutdownException, ShutdownException

    errors: list[BaseException] = []

    def spin() -> None:
        try:
            executor.spin()
        except (ExternalShutdownException, ShutdownException):
            pass
        except BaseException as err:  # noqa: BLE001 - handed to the caller's thread below
            errors.append(err)

    thread = threading.Thread(target=spin, name="proxmap-spin", daemon=True)
    thread.start()
    failed = True
    try:
        yield
        failed = False
    finally:
        # an error in the block is what the user must see: a failure while stopping, or a
        # callback that tripped over the block's error, must not bury it under another traceback
        try:
            executor.shutdown(timeout_sec=5.0)
            thread.join(timeout=5.0)
        except RuntimeError:
            pass
    if errors and not failed:
        raise errors[0]


class BagReplayer:
    """Publishes a bag through ``node`` and records the answers; ``run()`` blocks until settled.

    The node must be spun by an executor in another thread while ``run()`` runs (see
    ``spinning`` and ``replay_bag``); callbacks only append to buffers under a lock.
    """

    def __init__(
        self,
        node: Node,
        bag: str | Path,
        out: str | Path | None,
        options: ReplayOptions | None = None,
    ) -> None:
        self.node = node
        self.options = options or ReplayOptions()
        if self.options.rate < 0:
            raise BagError(f"rate must be >= 0 (0 = lock-step), got {self.options.rate}")
        self.bag = Path(bag)
        self.out = Path(out) if out is not None else None
        if self.out is not None and self.out.exists():
            raise BagError(f"output '{self.out}' already exists; choose another path or delete it")
        self.remap = {
            normalise_topic(k): normalise_topic(v) for k, v in self.options.remap.items()
        }
        with BagReader(self.bag) as reader:
            self.bag_topics = reader.topics
            self.total = reader.message_count
        play = self.options.play_topics
        if play is None:
            self.play = sorted(self.bag_topics)
        else:
            self.play = [normalise_topic(t) for t in play]
            missing = [t for t in self.play if t not in self.bag_topics]
            if missing:
                raise BagError(
                    f"bag '{self.bag}' has no topic {', '.join(missing)} "
                    f"(it has {', '.join(sorted(self.bag_topics))})"
                )
        self.left_out = self._not_importable(self.play)
        if self.options.pace_input and normalise_topic(self.options.pace_input) in self.left_out:
            topic = normalise_topic(self.options.pace_input)
            raise BagError(
                f"pace input '{topic}' has type {self.left_out[topic]}, which is not installed "
                "here"
            )
        self.play = [t for t in self.play if t not in self.left_out]
        if self.options.loop < 0:
            raise BagError(f"loop must be >= 0 (0 = until interrupted), got {self.options.loop}")
        self.passes = self.options.loop
        self.total = sum(self.bag_topics[t].count for t in self.play) * max(1, self.passes)
        self.record = [normalise_topic(t) for t in self.options.record]
        self.pace_input = self._choose_pace_input()
        self.pace_output = (
            normalise_topic(self.options.pace_output)
            if self.options.pace_output
            else next((t for t in self.record if t != DIAGNOSTICS), None)
        )
        if self.pace_output is not None and self.pace_output not in self.record:
            self.record.append(self.pace_output)
        self.recorder = LiveRecorder(node, self.record)
        self._publishers: dict[str, Publisher] = {}
        self._clock_pub: Publisher | None = None
        self._passes_done = 0

    # --- set-up ----------------------------------------------------------------------------

    def live(self, bag_topic: str) -> str:
        return self.remap.get(bag_topic, bag_topic)

    def _not_importable(self, topics: Sequence[str]) -> dict[str, str]:
        """Topics whose message type cannot be imported here, with the type."""
        out: dict[str, str] = {}
        for topic in topics:
            msgtype = self.bag_topics[topic].msgtype
            try:
                message_class(msgtype)
            except BagError:
                out[topic] = msgtype
        return out

    def left_out_line(self) -> str | None:
        """One line naming the topics left out of live publishing, or None."""
        if not self.left_out:
            return None
        by_type: dict[str, list[str]] = {}
        for topic, msgtype in sorted(self.left_out.items()):
            by_type.setdefault(msgtype, []).append(topic)
        parts = "; ".join(f"{', '.join(t)} ({m})" for m, t in by_type.items())
        return (
            f"not published (message type not installed here): {parts}; "
            "tools that need them read them from the bag file"
        )

    def _choose_pace_input(self) -> str | None:
        if self.options.pace_input:
            topic = normalise_topic(self.options.pace_input)
            if topic not in self.play:
                raise BagError(
                    f"pace input '{topic}' is not among the replayed topics "
                    f"({', '.join(self.play) or 'none'})"
                )
            return topic
        for msgtype in SENSOR_TYPES:
            for t in self.play:
                if self.bag_topics[t].msgtype == msgtype:
                    return t
        return None

    def _create_publishers(self) -> None:
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        from ..ros.qos import STATIC_TF_QOS

        # reliable + volatile matches every subscriber QoS (best-effort subscribers accept it too)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.options.publish_depth,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
        for topic in self.play:
            live = self.live(topic)
            if live in self._publishers:
                continue
            self._publishers[live] = self.node.create_publisher(
                message_class(self.bag_topics[topic].msgtype),
                live,
                STATIC_TF_QOS if normalise_topic(topic) == "/tf_static" else qos,
            )
        if self.options.clock:
            from rosgraph_msgs.msg import Clock

            self._clock_pub = self.node.create_publisher(Clock, "/clock", 10)

    def _wait_matched(self, deadline: float) -> None:
        wanted = dict(self.options.wait_subscribers or {})
        if self.options.wait_subscribers is None and self.pace_input is not None:
            wanted = {self.live(self.pace_input): 1}
        wanted = {normalise_topic(k): v for k, v in wanted.items()}
        unknown = [t for t in wanted if t not in self._publishers]
        if unknown:
            raise BagError(
                f"cannot wait for subscribers of {', '.join(unknown)}: not a replayed topic"
            )
        while True:
            short = [
                f"{t} ({self._publishers[t].get_subscription_count()}/{n} subscribers)"
                for t, n in wanted.items()
                if self._publishers[t].get_subscription_count() < n
            ]
            # side inputs (camera_info next to an image): every subscriber the graph knows must be
            # matched too, or the first messages of that topic are published to nobody
            short += [
                f"{t} ({pub.get_subscription_count()}/{self.node.count_subscribers(t)} "
                "subscribers)"
                for t, pub in self._publishers.items()
                if t not in wanted
                and pub.get_subscription_count() < self.node.count_subscribers(t)
            ]
            short += self.recorder.unmatched()
            if not short:
                return
            if time.monotonic() > deadline:
                raise ReplayError(
                    f"not matched within {self.options.discovery_timeout_s:g} s: "
                    f"{'; '.join(short)}"
                    " (is the node running? a QoS mismatch also prevents matching)"
                )
            # matching happens in the middleware; rclpy offers no event to wait on
            time.sleep(0.02)

    # --- running ---------------------------------------------------------------------------

    def run(self, progress: Callable[[int], None] | None = None) -> ReplayResult:
        """Publish everything, then wait for the outputs to settle; returns what happened."""
        start = time.monotonic()
        deadline = start + self.options.discovery_timeout_s
        self._create_publishers()
        timeout_s = self.options.discovery_timeout_s
        types = self.recorder.discover_types(deadline, timeout_s) if self.record else {}
        self.recorder.subscribe(types)
        self._wait_matched(deadline)
        with self.recorder.writing(self.out, types):
            published, timeouts = self._publish_all(progress)
            expected = published.get(self.live(self.pace_input), 0) if self.pace_input else 0
            settled = self.recorder.settle(
                self.pace_output, expected, self.options.settle_s, self.options.settle_timeout_s
            )
        recorded, latencies = self.recorder.finish()
        return ReplayResult(
            published=published,
            recorded=recorded,
            pace_input=self.live(self.pace_input) if self.pace_input else None,
            pace_output=self.pace_output,
            pace_timeouts=timeouts,
            latencies_s=latencies,
            wall_s=time.monotonic() - start,
            settled=settled,
            out=self.out,
            left_out=dict(self.left_out),
            passes=self._passes_done,
        )

    def _publish_all(self, progress: Callable[[int], None] | None) -> tuple[dict[str, int], int]:
        published = {self.live(t): 0 for t in self.play}
        lock_step = (
            self.options.rate == 0 and self.pace_input is not None and self.pace_output is not None
        )
        pace_stamped = self.pace_input is not None and has_header(
            self.bag_topics[self.pace_input].msgtype
        )
        state = {"timeouts": 0, "lost": 0}
        self._passes_done = 0
        first_ns: int | None = None
        offset_ns = 0  # bag time added per pass to the pacing schedule (not to /clock)
        t0 = time.monotonic()
        try:
            while self.passes == 0 or self._passes_done < self.passes:
                last_ns = None
                with BagReader(self.bag) as reader:
                    for msg in reader.messages(self.play):
                        if first_ns is None:
                            first_ns = msg.timestamp_ns
                        last_ns = msg.timestamp_ns
                        self._publish_one(
                            msg,
                            msg.timestamp_ns + offset_ns - first_ns,
                            t0,
                            lock_step,
                            pace_stamped,
                            published,
                            state,
                        )
                        if progress is not None:
                            progress(1)
                self._passes_done += 1
                if last_ns is None or first_ns is None:
                    break  # nothing to play: looping would spin
                # the next pass starts 1 ms after this one ended, on the wall-clock schedule
                offset_ns += last_ns - first_ns + 1_000_000
        except KeyboardInterrupt:
            if self.passes != 0:
                raise
            # looping until interrupted: Ctrl-C is the normal end; settle and keep the recording
        return published, state["timeouts"]

    def _publish_one(
        self,
        msg: BagMessage,
        elapsed_ns: int,
        t0: float,
        lock_step: bool,
        pace_stamped: bool,
        published: dict[str, int],
        state: dict[str, int],
    ) -> None:
        opts = self.options
        is_pace = msg.topic == self.pace_input
        if opts.rate > 0:
            delay = t0 + elapsed_ns / 1e9 / opts.rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)  # the bag's own spacing, not a wait for the graph
        elif lock_step and is_pace and self.pace_output is not None:
            sent = published[self.live(msg.topic)]
            if not self.recorder.wait_count(
                self.pace_output, sent - state["lost"] - opts.pace_window + 1, opts.pace_timeout_s
            ):
                state["timeouts"] += 1
                state["lost"] += 1
        self._publish(msg, is_pace and pace_stamped, clock_ns=msg.timestamp_ns)
        published[self.live(msg.topic)] += 1

    def _publish(self, msg: BagMessage, remember_stamp: bool, clock_ns: int) -> None:
        if self._clock_pub is not None:
            from rosgraph_msgs.msg import Clock

            clock = Clock()
            set_stamp(clock.clock, clock_ns)
            self._clock_pub.publish(clock)
        if remember_stamp:
            self.recorder.remember_publish(header_stamp_ns(msg.data))
        self._publishers[self.live(msg.topic)].publish(msg.data)


def replay_bag(
    bag: str | Path,
    out: str | Path | None,
    options: ReplayOptions | None = None,
    *,
    nodes: Sequence[Node] = (),
    context: Context | None = None,
    progress: Callable[[int], None] | None = None,
) -> ReplayResult:
    """Replay with a node of our own; ``nodes`` (e.g. a composed chain) share its executor.

    ``rclpy`` must be initialised for ``context`` (the default context when None).
    """
    from rclpy.node import Node

    from ..ros.executors import PerNodeExecutors

    node = Node("proxmap_replay", context=context)
    try:
        replayer = BagReplayer(node, bag, out, options)
        with spinning(PerNodeExecutors([node, *nodes], context=context)):
            return replayer.run(progress)
    finally:
        node.destroy_node()
