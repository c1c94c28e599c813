"""One executor thread per node, so a slow node (the predictor) never starves the others."""

from __future__ import annotations

import threading
from typing import Sequence

from rclpy.executors import ExternalShutdownException, ShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from .diagnostics import report_callback_error


class StopSafeExecutor(SingleThreadedExecutor):
    """rclpy's SingleThreadedExecutor, safe to build while a stop signal ends the process.

    A SIGINT or SIGTERM between building the nodes and building their executors shuts the
    context down first (``shutdown.handling`` asks rclpy to). rclpy 7.1's ``Executor.__init__``
    then fails on that context before it sets ``_sigint_gc``, and its ``__del__`` reads the
    missing attribute: "Exception ignored ... AttributeError" on stderr after an otherwise clean
    stop (seen once in clean-clone CI, ``test_signals``). The class default makes that
    ``__del__`` a no-op; the error from ``__init__`` still reaches the caller.
    """

    _sigint_gc = None  # type: ignore[assignment]  # rclpy types it as always set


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
        executor = StopSafeExecutor(context=self._context)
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
