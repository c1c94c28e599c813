"""PerNodeExecutors, the way nodes share a process: answers flow, a failing callback ends all."""

from __future__ import annotations

import gc
import os
import sys
import threading
import time

import pytest
import rclpy
from rclpy.node import Node
from std_msgs.msg import Header

from proxmap_ros.bag.replay import spinning
from proxmap_ros.ros.executors import PerNodeExecutors

PING, PONG = f"/executors_test_{os.getpid()}/ping", f"/executors_test_{os.getpid()}/pong"


def echo_and_pinger(context, fail_on: str | None = None):
    echo = Node("echo", context=context)
    pub = echo.create_publisher(Header, PONG, 10)

    def on_ping(msg):
        if msg.frame_id == fail_on:
            raise ValueError(f"refusing {fail_on}")
        pub.publish(msg)

    echo.create_subscription(Header, PING, on_ping, 10)
    pinger = Node("pinger", context=context)
    answers: list[str] = []
    answered = threading.Event()
    pinger.create_subscription(
        Header, PONG, lambda m: (answers.append(m.frame_id), answered.set()), 10
    )
    ping = pinger.create_publisher(Header, PING, 10)
    return echo, pinger, ping, answers, answered


def wait_matched(ping, pinger, timeout=20.0):
    deadline = time.monotonic() + timeout
    while ping.get_subscription_count() < 1 or pinger.count_publishers(PONG) < 1:
        assert time.monotonic() < deadline, "echo and pinger did not match"
        time.sleep(0.05)
    time.sleep(0.3)


def test_nodes_on_their_own_threads_answer_each_other(context):
    echo, pinger, ping, answers, answered = echo_and_pinger(context)
    executors = PerNodeExecutors([echo, pinger], context=context)
    with spinning(executors):
        wait_matched(ping, pinger)
        for k in range(20):  # lock-step: each ping waits for its pong
            answered.clear()
            ping.publish(Header(frame_id=f"m{k}"))
            assert answered.wait(10.0), f"no answer to m{k}"
    assert answers == [f"m{k}" for k in range(20)]
    echo.destroy_node()
    pinger.destroy_node()


def test_a_callback_that_raises_ends_every_node_and_spin_reraises_it(context):
    echo, pinger, ping, answers, answered = echo_and_pinger(context, fail_on="bad")
    executors = PerNodeExecutors([echo, pinger], context=context)
    failure: list[BaseException] = []

    def spin():
        try:
            executors.spin()
        except BaseException as err:  # noqa: BLE001 - what spin() re-raised is the finding
            failure.append(err)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    wait_matched(ping, pinger)
    ping.publish(Header(frame_id="good"))
    assert answered.wait(10.0)
    ping.publish(Header(frame_id="bad"))
    thread.join(timeout=15.0)
    assert not thread.is_alive(), "spin() returned once a callback failed"
    assert (
        len(failure) == 1
        and isinstance(failure[0], ValueError)
        and "refusing bad" in str(failure[0])
    )
    assert answers == ["good"]
    echo.destroy_node()
    pinger.destroy_node()


def test_deployed_nodes_survive_a_raising_callback_and_count_it(context):
    """survive_errors (console scripts, composition): one message is lost, the node goes on."""
    from proxmap_ros.ros.diagnostics import NodeDiagnostics

    echo, pinger, ping, answers, answered = echo_and_pinger(context, fail_on="bad")
    echo.diag = NodeDiagnostics(echo)
    executors = PerNodeExecutors([echo, pinger], context=context, survive_errors=True)
    with spinning(executors):
        wait_matched(ping, pinger)
        for frame in ("good", "bad", "bad", "after"):
            answered.clear()
            ping.publish(Header(frame_id=frame))
            if frame != "bad":
                assert answered.wait(10.0), f"no answer to {frame}"
        assert answers == ["good", "after"]
        assert echo.diag.dropped["callback_error"] == 2
    echo.destroy_node()
    pinger.destroy_node()


def test_executors_built_after_a_stop_signal_shut_the_context_leave_no_error_behind(context):
    """A signal between building the nodes and their executors: the build fails, and nothing
    prints "Exception ignored" when the half-built executor is collected (rclpy 7.1's __del__
    read an attribute its failed __init__ never set)."""
    node = Node("built_before_the_signal", context=context)
    rclpy.try_shutdown(context=context)
    unraisable: list = []
    previous_hook = sys.unraisablehook
    sys.unraisablehook = unraisable.append
    try:
        with pytest.raises(Exception):
            PerNodeExecutors([node], context=context)
        gc.collect()
    finally:
        sys.unraisablehook = previous_hook
    assert unraisable == []
    node.destroy_node()
