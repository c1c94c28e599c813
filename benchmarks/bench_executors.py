"""How long a ready callback waits under each way of spinning nodes: prints answer latencies.

Why this exists: the chain used one rclpy ``MultiThreadedExecutor`` for every node of a process,
and lock-step replays through it crawled (a trivial echo took ~300 ms a message). This measures
the answer time of a node that only echoes, lock-step (one message in flight), for:

- ``multi, one process``: replay node and echo on one MultiThreadedExecutor (the old chain);
- ``per-node, one process``: each on its own SingleThreadedExecutor thread (``PerNodeExecutors``);
- ``multi, two processes`` / ``single, two processes``: the echo in a child process, spun by a
  MultiThreadedExecutor (the old predictor main) or by ``rclpy.spin``.

    .venv/bin/python benchmarks/bench_executors.py [--messages 200]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time

import numpy as np

ECHO_IN, ECHO_OUT = f"/bench_exec_{os.getpid()}/ping", f"/bench_exec_{os.getpid()}/pong"


def make_echo(context=None):
    from rclpy.node import Node
    from std_msgs.msg import Header

    node = Node("bench_echo", context=context)
    pub = node.create_publisher(Header, ECHO_OUT, 10)
    node.create_subscription(Header, ECHO_IN, pub.publish, 10)
    return node


def echo_process(kind: str) -> None:
    """Child: an echo spun by ``kind`` until killed."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

    rclpy.init()
    node = make_echo()
    try:
        if kind == "multi":
            executor = MultiThreadedExecutor(num_threads=2)
            executor.add_node(node)
            executor.spin()
        else:
            rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


class Pinger:
    """Publishes one Header, waits for its echo, repeats; the answer times are the figures."""

    def __init__(self, context=None):
        from rclpy.node import Node
        from std_msgs.msg import Header

        self.node = Node("bench_pinger", context=context)
        self.pub = self.node.create_publisher(Header, ECHO_IN, 10)
        self.node.create_subscription(Header, ECHO_OUT, self._on_pong, 10)
        self._answered = threading.Event()
        self.Header = Header

    def _on_pong(self, _msg) -> None:
        self._answered.set()

    def wait_matched(self, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.pub.get_subscription_count() < 1 or self.node.count_publishers(ECHO_OUT) < 1:
            if time.monotonic() > deadline:
                raise SystemExit("bench_executors: error: the echo did not appear within 20 s")
            time.sleep(0.05)
        time.sleep(0.5)  # the pong subscription matches a moment after the graph shows it

    def run(self, messages: int, timeout_s: float = 5.0) -> tuple[np.ndarray, int]:
        latencies, lost = [], 0
        for _ in range(messages):
            self._answered.clear()
            sent = time.monotonic()
            self.pub.publish(self.Header())
            if self._answered.wait(timeout_s):
                latencies.append(time.monotonic() - sent)
            else:
                lost += 1
        return np.asarray(latencies), lost


def in_process(kind: str, messages: int):
    import rclpy
    from rclpy.executors import MultiThreadedExecutor

    from proxmap_ros.bag.replay import spinning
    from proxmap_ros.ros.executors import PerNodeExecutors

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        echo, pinger = make_echo(context), Pinger(context)
        if kind == "multi":
            executor = MultiThreadedExecutor(num_threads=3, context=context)
            executor.add_node(echo)
            executor.add_node(pinger.node)
        else:
            executor = PerNodeExecutors([echo, pinger.node], context=context)
        with spinning(executor):
            pinger.wait_matched()
            result = pinger.run(messages)
        echo.destroy_node()
        pinger.node.destroy_node()
        return result
    finally:
        rclpy.try_shutdown(context=context)


def two_processes(kind: str, messages: int):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from proxmap_ros.bag.replay import spinning

    child = subprocess.Popen(
        [sys.executable, __file__, "--echo", kind, "--topic-prefix", ECHO_IN.rsplit("/", 1)[0]]
    )
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        pinger = Pinger(context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(pinger.node)
        with spinning(executor):
            pinger.wait_matched()
            result = pinger.run(messages)
        pinger.node.destroy_node()
        return result
    finally:
        child.terminate()
        child.wait(timeout=10)
        rclpy.try_shutdown(context=context)


def main(argv=None) -> int:
    global ECHO_IN, ECHO_OUT
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--messages", type=int, default=200, help="lock-step messages per variant")
    # child mode
    parser.add_argument("--echo", choices=("multi", "single"), help=argparse.SUPPRESS)
    parser.add_argument("--topic-prefix", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.messages < 1:
        parser.error("--messages must be >= 1")
    if args.topic_prefix:
        ECHO_IN, ECHO_OUT = f"{args.topic_prefix}/ping", f"{args.topic_prefix}/pong"
    if args.echo:
        echo_process(args.echo)
        return 0
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import platform

    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"{args.messages} lock-step messages per variant; answer latency in ms"
    )
    print(f"{'variant':28s} {'p50':>8s} {'p95':>8s} {'max':>8s} {'lost':>5s}")
    variants = [
        ("multi, one process", lambda: in_process("multi", args.messages)),
        ("per-node, one process", lambda: in_process("per-node", args.messages)),
        ("multi, two processes", lambda: two_processes("multi", args.messages)),
        ("single, two processes", lambda: two_processes("single", args.messages)),
    ]
    for name, run in variants:
        latencies, lost = run()
        ms = 1e3 * latencies if latencies.size else np.array([np.nan])
        print(
            f"{name:28s} {np.percentile(ms, 50):8.2f} {np.percentile(ms, 95):8.2f} "
            f"{ms.max():8.2f} {lost:5d}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
