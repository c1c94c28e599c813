"""A node's process: rclpy.init, build, spin, an orderly end on a signal or bad start."""

from __future__ import annotations

import os
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .. import shutdown
from .errors import StartupError
from .executors import PerNodeExecutors


def run_node(make_node: Callable[[], Node], args=None, executor_factory=None) -> int:
    """rclpy.init -> build -> spin -> clean shutdown; a StartupError is one line and exit 2.

    SIGINT and SIGTERM, once or repeatedly, to the process or its group (launch, systemd), end
    it with exit code 0 and no traceback. The first one runs the node's ``before_exit()`` while
    the context still lives (the governor sends a zero command: a base without its own command
    timeout must not keep the last one), then shuts the context down, which ends the spin; later
    ones are only counted, so the clean-up is not interrupted. rclpy's own signal handler is not
    installed, since it would shut the context down before the zero could go out.
    """
    built: list[Node] = []

    def stop() -> None:
        say_goodbye(built)
        rclpy.try_shutdown()

    with shutdown.handling(stop):
        return _run_node(make_node, args, executor_factory, built)


def say_goodbye(nodes: list[Node]) -> None:
    """Each node's last words while its context lives (``ManagedNode.before_exit``), once."""
    for node in nodes:
        hook = getattr(node, "before_exit", None)
        if hook is not None and node.context.ok():
            try:
                hook()
            except Exception as err:  # noqa: BLE001 - going away anyway: say so, do not raise
                print(f"[{node.get_name()}] could not finish before exit: {err}", file=sys.stderr)
    nodes.clear()


def _run_node(make_node: Callable[[], Node], args, executor_factory, built: list[Node]) -> int:
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        if shutdown.requested():  # stopped before rclpy could notice
            return 0
        node = make_node()
        built.append(node)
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
        say_goodbye(built)  # an exception, or the spin ended by itself
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
