"""A node's process: rclpy.init, build, spin, an orderly end on a signal or bad start."""

from __future__ import annotations

import os
import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from .. import shutdown
from .errors import StartupError
from .executors import PerNodeExecutors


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
