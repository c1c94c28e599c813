"""Test plumbing: ROS isolation, real node processes, spinning with deadlines.

Every test process (and every node process it starts) runs on its own ROS_DOMAIN_ID with
localhost-only discovery, so parallel runs on one machine never see each other's traffic.
"""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent

# Chosen once per pytest run, before rclpy is imported anywhere, inherited by child processes.
if "PROXMAP_TEST_DOMAIN" not in os.environ:
    os.environ["PROXMAP_TEST_DOMAIN"] = str(
        random.Random(os.getpid() ^ int(time.time())).randint(1, 99)
    )
os.environ["ROS_DOMAIN_ID"] = os.environ["PROXMAP_TEST_DOMAIN"]
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")


def executable(name: str) -> str:
    """A console script of this package, from the same environment as the running python."""
    candidate = Path(sys.executable).parent / name
    if candidate.exists():
        return str(candidate)
    found = shutil.which(name)
    if not found:
        pytest.fail(f"console script '{name}' is not installed (pip install -e . first)")
    return found


class NodeProcess:
    """A node started from its console script; stopped with SIGINT, then killed if stubborn."""

    def __init__(
        self,
        name: str,
        params: dict | None = None,
        remaps: dict | None = None,
        extra_args: list[str] | None = None,
        env: dict | None = None,
    ):
        args = [executable(name)] + list(extra_args or [])
        ros_args = []
        for k, v in (params or {}).items():
            if isinstance(v, bool):
                v = "true" if v else "false"
            ros_args += ["-p", f"{k}:={v}"]
        for k, v in (remaps or {}).items():
            ros_args += ["-r", f"{k}:={v}"]
        if ros_args:
            args += ["--ros-args"] + ros_args
        self.args = args
        self.proc = subprocess.Popen(
            args,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
            start_new_session=True,
        )
        self._output: str | None = None

    def stop(self, timeout: float = 10.0) -> str:
        if self._output is not None:
            return self._output
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._output = self.proc.stdout.read() if self.proc.stdout else ""
        return self._output

    def wait(self, timeout: float = 30.0) -> tuple[int, str]:
        """For processes expected to exit by themselves (start-up errors)."""
        try:
            out, _ = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.stop()
            raise
        self._output = out
        return self.proc.returncode, out


@pytest.fixture
def start_node():
    """``start_node('occupancy_mapper', params={...}, remaps={...})`` -> NodeProcess, cleaned
    up."""
    started: list[NodeProcess] = []

    def _start(name, **kwargs) -> NodeProcess:
        p = NodeProcess(name, **kwargs)
        started.append(p)
        return p

    yield _start
    for p in started:
        p.stop()


@pytest.fixture
def context():
    """An rclpy context of the test's own, for nodes built in this process."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def ros_node(context):
    """A plain rclpy node in this test process for publishing and subscribing."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    node = Node(f"proxmap_test_{os.getpid()}", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    node.test_executor = executor  # used by spin_until
    yield node
    executor.shutdown()
    node.destroy_node()


def flatten(tree: dict, prefix: str = "") -> dict:
    """A nested parameter file section as ROS parameter names: {"a": {"b": 1}} -> {"a.b": 1}."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def spin_until(node, predicate, timeout: float = 20.0, step: float = 0.05) -> bool:
    """Spin the test node until ``predicate()`` is true or the deadline passes; never a blind
    sleep."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        node.test_executor.spin_once(timeout_sec=step)
        if predicate():
            return True
    return predicate()


def wait_for_subscribers(node, publisher, count: int = 1, timeout: float = 20.0) -> bool:
    return spin_until(node, lambda: publisher.get_subscription_count() >= count, timeout)


def wait_for_publishers(node, topic: str, count: int = 1, timeout: float = 20.0) -> bool:
    return spin_until(node, lambda: node.count_publishers(topic) >= count, timeout)
