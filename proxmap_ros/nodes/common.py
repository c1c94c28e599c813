"""Plumbing shared by the three nodes: parameters, QoS, diagnostics, grid messages, main().

Nodes stay thin: they turn messages and parameters into calls of the pure core and back. What
every node needs in the same way lives here once.
"""

from __future__ import annotations

import collections
import contextlib
import copy
import contextvars
import os
import sys
import threading
import time
import traceback
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.executors import ExternalShutdownException, ShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import shutdown
from ..core.errors import InputRejected
from ..core.grid import WIRE_UNKNOWN, GridGeometry
from ..core.stats import LatencyStats, RateMeter, StampAges, StampGaps


class StartupError(Exception):
    """A node cannot start (bad parameter combination, unreadable model...): one line, exit 2."""


# --- parameters ------------------------------------------------------------------------------


def as_parameters(values: dict[str, Any] | Iterable[Parameter] | None) -> list[Parameter]:
    """Parameter overrides given as a dict (composition, tests) or as rclpy Parameters."""
    if values is None:
        return []
    if isinstance(values, dict):
        return [Parameter(name, value=value) for name, value in values.items()]
    return list(values)


_DEFAULTS: contextvars.ContextVar[Mapping[str, Any]] = contextvars.ContextVar(
    "proxmap_parameter_defaults", default={}
)


@contextlib.contextmanager
def parameter_defaults(values: Mapping[str, Any] | None) -> Iterator[None]:
    """Nodes built inside this block take ``values`` as their parameter defaults.

    This is how a chain launcher (composition, the demo) applies what an input implies
    (``inputs.PROFILES``: the laser model's field of view, its model file) without taking the
    last word from the user: unlike ``parameter_overrides``, which rclpy ranks above the command
    line, a default here still loses to ``--ros-args -p`` and ``--params-file``.
    """
    token = _DEFAULTS.set(dict(values or {}))
    try:
        yield
    finally:
        _DEFAULTS.reset(token)


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    min_value=None,
    max_value=None,
    choices: Iterable[str] | None = None,
    read_only: bool = False,
) -> Any:
    """Declare a parameter with a descriptor (shown by ``ros2 param describe``) and return its
    value.

    Numeric ranges go into the descriptor, so rclpy itself refuses out-of-range values at start-up
    and at every later set. ``choices`` are checked here and named in the error. A default given
    by ``parameter_defaults`` replaces ``default``.
    """
    default = _DEFAULTS.get().get(name, default)
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if choices is not None:
        choices = list(choices)
        desc.additional_constraints = "one of: " + ", ".join(choices)
    if min_value is not None or max_value is not None:
        if isinstance(default, bool):
            raise TypeError("ranges make no sense for booleans")
        if isinstance(default, int):
            desc.integer_range = [
                IntegerRange(
                    from_value=int(min_value if min_value is not None else -(2**31)),
                    to_value=int(max_value if max_value is not None else 2**31 - 1),
                    step=0,
                )
            ]
        else:
            desc.floating_point_range = [
                FloatingPointRange(
                    from_value=float(min_value if min_value is not None else -1e300),
                    to_value=float(max_value if max_value is not None else 1e300),
                    step=0.0,
                )
            ]
    try:
        if node.has_parameter(name):  # a managed node configured again after cleanup
            value = node.get_parameter(name).value
        else:
            value = node.declare_parameter(name, default, desc).value
    except Exception as err:  # rclpy raises several types for out-of-range / wrong-type overrides
        raise StartupError(f"parameter '{name}': {err}") from err
    if choices is not None:
        if value not in choices:
            raise StartupError(
                f"parameter '{name}' is {value!r}; it must be one of {', '.join(choices)}"
            )
        _choices_of(node)[name] = tuple(choices)
    return value


def _choices_of(node: Node) -> dict[str, tuple[str, ...]]:
    """The node's choice parameters, checked by one on-set callback at every later set.

    rclpy's descriptors know ranges but not choices: without this, ``ros2 param set /speed_governor
    no_plan_behavior bogus`` would succeed at run time although the same value is refused at
    start-up.
    """
    choices = getattr(node, "_proxmap_choices", None)
    if choices is None:
        choices = node._proxmap_choices = {}

        def check(params) -> SetParametersResult:
            for p in params:
                allowed = choices.get(p.name)
                if allowed is not None and p.value not in allowed:
                    return SetParametersResult(
                        successful=False,
                        reason=f"'{p.name}' is {p.value!r}; it "
                        f"must be one of {', '.join(allowed)}",
                    )
            return SetParametersResult(successful=True)

        node.add_on_set_parameters_callback(check)
    return choices


def refuse_runtime_changes(node: Node, names: Iterable[str]) -> None:
    """Parameters that size buffers, shape sensor models or pick topics are fixed once the node
    runs.

    They are marked read-only in their descriptors, so ``ros2 param describe`` says so and rclpy
    itself refuses every later set ("Trying to set a read-only parameter"). Names the node did
    not declare (the other input's parameters) and names already read-only are skipped.
    """
    for name in names:
        if not node.has_parameter(name):
            continue
        desc = node.describe_parameter(name)
        if desc.read_only:
            continue
        fixed = copy.deepcopy(desc)
        fixed.read_only = True
        node.set_descriptor(name, fixed)


# --- QoS -------------------------------------------------------------------------------------

_RELIABILITY = {
    "reliable": ReliabilityPolicy.RELIABLE,
    "best_effort": ReliabilityPolicy.BEST_EFFORT,
}
_DURABILITY = {
    "volatile": DurabilityPolicy.VOLATILE,
    "transient_local": DurabilityPolicy.TRANSIENT_LOCAL,
}


def declare_qos(
    node: Node, name: str, reliability: str, depth: int, durability: str = "volatile"
) -> QoSProfile:
    """QoS of one endpoint from read-only parameters ``qos.<name>.{reliability,depth,durability}``.

    Defaults follow INTERFACES.md (sensors best effort depth 5; grids reliable depth 1); users who
    hit a QoS mismatch with their driver or RViz change the parameter, not the code.
    """
    rel = declare(
        node,
        f"qos.{name}.reliability",
        reliability,
        f"QoS reliability of '{name}'",
        choices=_RELIABILITY,
        read_only=True,
    )
    dep = declare(
        node,
        f"qos.{name}.depth",
        depth,
        f"QoS history depth of '{name}'",
        min_value=1,
        max_value=1000,
        read_only=True,
    )
    dur = declare(
        node,
        f"qos.{name}.durability",
        durability,
        f"QoS durability of '{name}' (transient_local lets late subscribers get the last message)",
        choices=_DURABILITY,
        read_only=True,
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=dep,
        reliability=_RELIABILITY[rel],
        durability=_DURABILITY[dur],
    )


# --- diagnostics -----------------------------------------------------------------------------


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

    def __init__(self, node: Node, diag: NodeDiagnostics, name: str):
        self._node = node
        self._diag = diag
        self.name = name
        self.rate = RateMeter()
        self.gaps = StampGaps()
        self.ages = StampAges()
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
                f"{prefix}.stamp_age_p50_ms": lambda: age("p50"),
                f"{prefix}.stamp_age_max_ms": lambda: age("max"),
            }
        )

    def on_message(self, stamp) -> int:
        """Record one message by its header stamp; returns how many were lost just before it.

        A loss is logged (throttled) and makes the node's status WARN for a while, like a drop:
        a node that silently misses 43% of its images is not OK."""
        stamp_ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        self.rate.tick()
        self.ages.add((self._node.get_clock().now().nanoseconds - stamp_ns) * 1e-9)
        missed = self.gaps.add(stamp_ns)
        if missed:
            self._diag.note_loss(self.name, missed, self.gaps.lost)
        return missed


# --- grid messages ---------------------------------------------------------------------------


def grid_msg(wire: np.ndarray, geometry: GridGeometry, header) -> OccupancyGrid:
    """An OccupancyGrid with ``wire`` values (int8, grid convention) and the given header."""
    msg = OccupancyGrid()
    msg.header = header
    msg.info.map_load_time = header.stamp
    msg.info.resolution = float(geometry.resolution)
    msg.info.width = geometry.size
    msg.info.height = geometry.size
    msg.info.origin.position.x = float(geometry.origin_x)
    msg.info.origin.position.y = float(geometry.origin_y)
    msg.info.origin.orientation.w = 1.0
    # array.array('b') from bytes is the fast path rclpy accepts without per-element checks
    import array

    msg.data = array.array("b", np.ascontiguousarray(wire, dtype=np.int8).tobytes())
    return msg


def check_grid_cells(msg: OccupancyGrid, max_cells: int) -> None:
    """Refuse a grid larger than ``max_cells`` (``grid_too_large``) before any of its data is
    read."""
    cells = int(msg.info.width) * int(msg.info.height)
    if cells > max_cells:
        raise InputRejected(
            "grid_too_large",
            f"grid is {msg.info.width}x{msg.info.height} = {cells} cells, "
            f"more than the {max_cells} allowed (max_grid_cells)",
        )


def grid_from_msg(msg: OccupancyGrid) -> tuple[np.ndarray, GridGeometry]:
    """(wire values (H, W) int8, geometry) of a square, axis-aligned grid, else InputRejected."""
    info = msg.info
    if info.width != info.height or info.width == 0:
        raise InputRejected(
            "grid_shape",
            f"grid is {info.width}x{info.height}; a non-empty square grid is required",
        )
    if len(msg.data) != info.width * info.height:
        raise InputRejected(
            "grid_shape",
            f"grid data has {len(msg.data)} cells, header says {info.width}x{info.height}",
        )
    q = info.origin.orientation
    origin = info.origin.position
    # finiteness first: NaN compares false, so a NaN orientation would pass the rotation test
    if not all(np.isfinite(v) for v in (origin.x, origin.y, origin.z, q.x, q.y, q.z, q.w)):
        raise InputRejected(
            "grid_origin",
            f"grid origin ({origin.x}, {origin.y}, {origin.z}) or its orientation is not finite",
        )
    if abs(q.x) > 1e-6 or abs(q.y) > 1e-6 or abs(q.z) > 1e-6:
        raise InputRejected(
            "grid_rotated", "grid origin is rotated; only axis-aligned grids are supported"
        )
    if not (info.resolution > 0 and np.isfinite(info.resolution)):
        raise InputRejected(
            "grid_resolution", f"grid resolution {info.resolution} is not positive"
        )
    geometry = GridGeometry(
        size=int(info.width),
        resolution=float(info.resolution),
        origin_x=float(origin.x),
        origin_y=float(origin.y),
    )
    wire = np.frombuffer(np.asarray(msg.data, dtype=np.int8).tobytes(), dtype=np.int8)
    low, high = int(wire.min()), int(wire.max())
    if low < WIRE_UNKNOWN or high > 100:
        # OccupancyGrid values are -1 or 0..100; anything else would wrap or read as certainty
        # downstream (a free confidence of 102, an occupancy of -27), so the grid is refused whole
        raise InputRejected(
            "grid_values",
            f"grid holds values in [{low}, {high}]; OccupancyGrid cells "
            "must be -1 (unknown) or 0..100",
        )
    return wire.reshape(geometry.shape), geometry


def geometry_parameters(node: Node) -> GridGeometry:
    """The grid geometry parameters every grid-producing node shares (defaults: the paper's
    grid)."""
    from ..core.grid import PROXIMAL_GRID as d

    size = declare(
        node,
        "grid.size",
        d.size,
        "cells per side of the square grid",
        min_value=8,
        max_value=4096,
        read_only=True,
    )
    extent = declare(
        node,
        "grid.extent",
        d.extent,
        "side length of the grid [m]",
        min_value=0.1,
        max_value=100.0,
        read_only=True,
    )
    origin_x = declare(
        node,
        "grid.origin_x",
        d.origin_x,
        "base_link x of the grid's near edge [m]",
        min_value=-100.0,
        max_value=100.0,
        read_only=True,
    )
    origin_y = declare(
        node,
        "grid.origin_y",
        d.origin_y,
        "base_link y of the grid's right edge [m]",
        min_value=-100.0,
        max_value=100.0,
        read_only=True,
    )
    return GridGeometry(size=size, resolution=extent / size, origin_x=origin_x, origin_y=origin_y)


# --- executors -------------------------------------------------------------------------------


class PerNodeExecutors:
    """Spins each node on its own SingleThreadedExecutor, each in its own thread.

    This is how several nodes share a process (composition, the demo, an in-process replay). Why
    not rclpy's MultiThreadedExecutor: in rclpy 7.1 (Jazzy) it leaves ready callbacks waiting.
    ``benchmarks/bench_executors.py`` on the 2-core development machine: a node that only echoes
    answered with p50 109 ms, max 1.1 s on one MultiThreadedExecutor shared with the sender, and
    p50 33 ms, p95 561 ms, max 2.0 s on its own in another process. One single-threaded executor
    per node answered with p50 0.9 ms, max 2.1 ms. The nodes still run side by
    side (the model's forward pass releases the GIL, so it does not stall the mapper), and each
    node's callbacks stay serial, as they were written.

    ``spin()`` blocks until ``shutdown()`` or the context ends. A callback that raises ends all
    of them, and ``spin()`` re-raises its exception, as ``rclpy.spin`` would; unless
    ``survive_errors``, which deployed nodes use: then the error costs that one message (counted
    as ``dropped.callback_error`` on the node's diagnostics, logged throttled) and spinning goes
    on. rclpy itself can raise while taking a message (a pybind11 conversion error seen here with
    NaN-carrying messages, rclpy issue 848), before any callback of ours could catch it.
    """

    def __init__(self, nodes: Sequence[Node] = (), context=None, survive_errors: bool = False):
        self._context = context
        self._survive = survive_errors
        self._executors: list[SingleThreadedExecutor] = []
        self._threads: list[threading.Thread] = []
        self._error: BaseException | None = None
        self._done = threading.Event()
        self._stopping = False
        for node in nodes:
            self.add_node(node)

    def add_node(self, node: Node) -> None:
        executor = SingleThreadedExecutor(context=self._context)
        executor.add_node(node)
        self._executors.append(executor)

    def _spin_one(self, executor: SingleThreadedExecutor) -> None:
        try:
            if not self._survive:
                executor.spin()
            else:
                node = executor.get_nodes()[0]
                while node.context.ok() and not self._stopping:
                    try:
                        executor.spin_once(timeout_sec=0.2)
                    except (ExternalShutdownException, ShutdownException, KeyboardInterrupt):
                        raise
                    except Exception as err:  # noqa: BLE001 - one message lost, the node goes on
                        if self._stopping or not node.context.ok():
                            # shutting down: rclpy fails on the dying context, that is no news
                            break
                        report_callback_error(node, err)
        except (ExternalShutdownException, ShutdownException):
            pass
        except BaseException as err:  # noqa: BLE001 - handed to spin() in the caller's thread
            if self._error is None:
                self._error = err
        finally:
            self._done.set()  # one ended: spin() decides whether the rest should

    def spin(self) -> None:
        self._threads = [
            threading.Thread(
                target=self._spin_one,
                args=(e,),
                daemon=True,
                name=f"spin-{e.get_nodes()[0].get_name()}",
            )
            for e in self._executors
        ]
        for thread in self._threads:
            thread.start()
        try:
            while any(t.is_alive() for t in self._threads):
                self._done.wait(timeout=0.5)  # a timeout keeps the main thread open to SIGINT
                self._done.clear()
                if self._error is not None:
                    break
        finally:
            self.shutdown()
        if self._error is not None:
            raise self._error

    def shutdown(self, timeout_sec: float | None = 5.0) -> None:
        self._stopping = True
        for executor in self._executors:
            executor.shutdown(timeout_sec=timeout_sec)
        for thread in self._threads:
            # spin() may be stopped before it started every thread (an error right at start-up):
            # joining one that never started would raise and hide that error
            if thread is not threading.current_thread() and thread.ident is not None:
                thread.join(timeout=timeout_sec)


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


# --- lifecycle (managed nodes) ---------------------------------------------------------------


class ManagedNode:
    """Turns one of the package's nodes into a lifecycle (managed) node, as a thin layer.

    Each node class does all of its set-up in ``setup()`` (its constructor only calls it), so
    ``managed(cls)`` puts this mixin in front of ``cls`` and ``rclpy.lifecycle.LifecycleNode``
    behind it: the constructor then makes a node in ``unconfigured`` that offers the lifecycle
    services (``<node>/change_state``, ``<node>/get_state``, ...), and the transitions do what a
    managed node should:

    - configure: ``setup()`` (parameters, the model, publishers, subscriptions, timers), so a
      bad parameter or model fails the transition (and, under autostart, stops the process with
      one line and exit 2, as before);
    - activate: input is processed and published; while not active every subscription created in
      ``setup()`` drops its messages, counted, except that the node's ``on_inactive_message``
      sees them (the governor answers each cmd_vel_in with a zero: it passes zero); tf and the
      node's ``LIFECYCLE_OPEN_TOPICS`` (state such as the governor's plan) stay open;
    - deactivate: back to dropping; ``on_deactivated()`` runs (the governor sends one zero now);
    - cleanup / shutdown: every publisher, subscription, timer, service, client and parameter
      callback that ``setup()`` created is destroyed, and ``teardown()`` stops the node's own
      threads; parameters stay declared with their values (rclpy cannot undeclare read-only
      ones), so a new configure reads them again.

    Parameter ``autostart`` (read-only, default true) configures and activates the node inside
    its constructor, so console scripts, the composition and every test behave as unmanaged
    nodes did; ``autostart:=false`` leaves it unconfigured for launch or nav2's
    lifecycle_manager (README, "Managed nodes").
    """

    _ENTITIES = (
        ("publishers", "destroy_publisher"),
        ("subscriptions", "destroy_subscription"),
        ("timers", "destroy_timer"),
        ("services", "destroy_service"),
        ("clients", "destroy_client"),
        ("guards", "destroy_guard_condition"),
    )

    def __init__(self, *args: Any, **kwargs: Any):
        self._configuring = False  # setup() runs only inside on_configure
        self._active = False
        self._created: list[tuple[str, Any]] = []
        self._created_callbacks: list[Callable] = []
        self.configure_error: BaseException | None = None
        self.inactive_messages = 0
        super().__init__(*args, **kwargs)  # the node class's constructor; its setup() call waits
        self._answer_invalid_transitions()
        self.autostart = declare(
            self,
            "autostart",
            True,  # type: ignore[arg-type]
            "configure and activate at start-up (false: wait for a lifecycle manager)",
            read_only=True,
        )
        if self.autostart:
            self.start()
        else:
            self.get_logger().info(
                "unconfigured: waiting for a lifecycle manager (autostart is false)"
            )

    def _answer_invalid_transitions(self) -> None:
        """A ChangeState request for a transition the current state lacks gets success=false.

        rclpy 7.1 raises inside the service callback instead, so the caller (a lifecycle manager,
        a script) waited for an answer that never came, and the executor counted a callback error.
        """
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        service = self._service_change_state  # type: ignore[attr-defined]
        original = service.callback

        def change_state(request, response):
            try:
                return original(request, response)
            except _rclpy.RCLError:
                response.success = False
                return response

        service.callback = change_state

    @property
    def lifecycle_state(self) -> str:
        """'unconfigured', 'inactive', 'active' or 'finalized' (a transition's name in between)."""
        return self._state_machine.current_state[1]  # type: ignore[attr-defined]

    def start(self) -> None:
        """Configure and activate now; the configure error is raised (StartupError: exit 2)."""
        from rclpy.lifecycle import TransitionCallbackReturn

        configured = self.trigger_configure()  # type: ignore[attr-defined]
        if configured != TransitionCallbackReturn.SUCCESS:
            raise self.configure_error or StartupError("configure failed")
        self.trigger_activate()  # type: ignore[attr-defined]

    def setup(self) -> None:
        if self._configuring:
            super().setup()  # type: ignore[misc]

    def create_subscription(self, msg_type, topic, callback, *args: Any, **kwargs: Any):
        # the node's own inputs; rclpy's (/clock, parameter events) stay open, and so do the
        # topics that carry state rather than work (tf, a node's LIFECYCLE_OPEN_TOPICS): a latched
        # /tf_static or a plan sent once while inactive must not be lost by the time of activation
        open_topics = ("/tf", "/tf_static", "tf", "tf_static") + tuple(
            getattr(self, "LIFECYCLE_OPEN_TOPICS", ())
        )
        if self._configuring and topic not in open_topics:
            inner = callback

            def callback(msg, _topic=topic):
                if self._active:
                    return inner(msg)
                self.inactive_messages += 1
                hook = getattr(self, "on_inactive_message", None)
                if hook is not None:
                    hook(_topic, msg)

        create = super().create_subscription  # type: ignore[misc]
        return create(msg_type, topic, callback, *args, **kwargs)

    # -- transitions --

    def on_configure(self, state):
        from rclpy.lifecycle import TransitionCallbackReturn

        before = {attr: set(getattr(self, attr)) for attr, _ in self._ENTITIES}
        callbacks = list(self._on_set_parameters_callbacks)  # type: ignore[attr-defined]
        self.configure_error = None
        self._configuring = True
        try:
            self.setup()
        except Exception as err:  # noqa: BLE001 - the transition fails; autostart re-raises it
            self.configure_error = err
            ok = False
        else:
            ok = True
        finally:
            self._configuring = False
            self._created = [
                (destroy, entity)
                for attr, destroy in self._ENTITIES
                for entity in getattr(self, attr)
                if entity not in before[attr]
            ]
            self._created_callbacks = [  # type: ignore[attr-defined]
                c for c in self._on_set_parameters_callbacks if c not in callbacks
            ]
        if ok:
            if isinstance(getattr(self, "diag", None), NodeDiagnostics):
                self.diag.values["lifecycle"] = lambda: self.lifecycle_state
                self.diag.values["inactive_messages"] = lambda: self.inactive_messages
            return TransitionCallbackReturn.SUCCESS
        if not getattr(self, "autostart", False):  # under autostart the caller reports it, once
            self.get_logger().error(f"configure failed: {self.configure_error}")
        self._release()
        return TransitionCallbackReturn.FAILURE

    def on_activate(self, state):
        from rclpy.lifecycle import TransitionCallbackReturn

        self._active = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state):
        from rclpy.lifecycle import TransitionCallbackReturn

        self._active = False
        hook = getattr(self, "on_deactivated", None)
        if hook is not None:
            hook()
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state):
        from rclpy.lifecycle import TransitionCallbackReturn

        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        from rclpy.lifecycle import TransitionCallbackReturn

        if self._active:
            self.on_deactivate(state)
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state):
        from rclpy.lifecycle import TransitionCallbackReturn

        self._active = False
        self._release()
        return TransitionCallbackReturn.SUCCESS  # back to unconfigured, ready to configure again

    def _release(self) -> None:
        """Undo what setup() created (see the class doc)."""
        self._active = False
        teardown = getattr(self, "teardown", None)
        if teardown is not None:
            teardown()
        for destroy, entity in reversed(self._created):
            getattr(self, destroy)(entity)
        for callback in self._created_callbacks:
            self.remove_on_set_parameters_callback(callback)  # type: ignore[attr-defined]
        self._created, self._created_callbacks = [], []
        if hasattr(self, "_proxmap_choices"):
            del self._proxmap_choices  # its callback was one of those just removed


_MANAGED: dict[type, type] = {}


def managed(cls: type[Node]) -> type[Node]:
    """The lifecycle-node version of one of the package's node classes (see ``ManagedNode``)."""
    if issubclass(cls, ManagedNode):
        return cls
    if cls not in _MANAGED:
        from rclpy.lifecycle import LifecycleNode

        _MANAGED[cls] = type(
            cls.__name__,
            (ManagedNode, cls, LifecycleNode),
            {
                "__module__": cls.__module__,
                "__qualname__": cls.__qualname__,
                "__doc__": f"{cls.__doc__}\n\nManaged: see ``common.ManagedNode``.",
            },
        )
    return _MANAGED[cls]


# --- main ------------------------------------------------------------------------------------


def run_node(make_node: Callable[[], Node], args=None, executor_factory=None) -> int:
    """rclpy.init -> build -> spin -> clean shutdown; a StartupError is one line and exit 2.

    SIGINT and SIGTERM, once or repeatedly, to the process or its group (launch, systemd), end
    it with exit code 0 and no traceback: rclpy's handler shuts the context down, which ends the
    spin, and ``shutdown.handling`` keeps Python from raising ``KeyboardInterrupt`` in the middle
    of the clean-up.
    """
    # before rclpy.init, so that rclpy's handler chains to it
    with shutdown.handling(shutdown.ignore):
        return _run_node(make_node, args, executor_factory)


def _run_node(make_node: Callable[[], Node], args, executor_factory) -> int:
    rclpy.init(args=args)
    node = None
    try:
        if shutdown.requested():  # stopped before rclpy could notice
            return 0
        if isinstance(make_node, type) and hasattr(make_node, "setup"):
            # a lifecycle node; it configures itself under autostart
            make_node = managed(make_node)
        node = make_node()
        if shutdown.requested():  # stopped while the node was being built (a model loading)
            return 0
        if executor_factory is not None:
            executor = executor_factory()
            executor.add_node(node)
            executor.spin()
        else:
            PerNodeExecutors([node], survive_errors=True).spin()
    except StartupError as err:
        # the node may have failed inside its constructor: name it after the console script then
        name = node.get_name() if node is not None else os.path.basename(sys.argv[0] or "proxmap")
        print(f"[{name}] error: {err}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if not shutdown.requested():
            raise
        # the context was shut down under a constructor that was still creating endpoints
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
