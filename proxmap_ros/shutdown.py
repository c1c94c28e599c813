"""SIGINT and SIGTERM end every program of the package the same way: once, cleanly, no traceback.

launch, systemd and a terminal's Ctrl-C send SIGINT or SIGTERM, often to the whole process group
and often more than once (Ctrl-C hit twice, launch escalating). Python's defaults make that
messy: SIGINT raises ``KeyboardInterrupt`` wherever the main thread happens to be (inside
``destroy_node()`` in a ``finally``: a traceback, and launch reports "exit code -2"), and SIGTERM
kills the process without any clean-up at all.

``handling()`` replaces both with one handler that counts the signal and, the first time only,
calls ``on_first`` (``interrupt`` raises ``KeyboardInterrupt``, so pure-Python work unwinds
through its ``finally`` blocks); later signals are only counted, so clean-up cannot be
interrupted. Enter it *before* ``rclpy.init()``: rclpy's own signal handler (which shuts the
context down, waking every executor) then chains to this one instead of to Python's default.

On leaving the block after a stop signal, both signals are ignored for the rest of the process:
the interpreter's finalization puts SIG_DFL back in place of any Python handler, and a second
SIGINT in those last milliseconds (the predictor's torch threads take a while to go) would kill
the process with -2 after a clean shutdown, after main() had returned 0. Without a signal the
previous handlers come back, so a caller in the same process (a test) keeps its own.

This module imports no rclpy.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
from typing import Callable, Iterator

__all__ = [
    "handling",
    "install",
    "interrupt",
    "ignore",
    "requested",
    "signals_received",
    "worker_init",
    "EXIT_INTERRUPTED",
]

EXIT_INTERRUPTED = 130  # what a shell reports for a program ended by SIGINT (128 + 2)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

_received: list[int] = []


def interrupt() -> None:
    """``on_first`` for code without rclpy's handler: unwind the main thread now."""
    raise KeyboardInterrupt


def ignore() -> None:
    """``on_first`` under rclpy's handler: it already shut the context down and woke the
    executors."""


def install(on_first: Callable[[], None] = interrupt) -> None:
    """Handle SIGINT and SIGTERM from now on (main thread only, as ``signal.signal`` requires)."""

    def handler(signum, frame) -> None:
        _received.append(signum)
        if len(_received) == 1:
            on_first()

    for sig in STOP_SIGNALS:
        signal.signal(sig, handler)


@contextlib.contextmanager
def handling(on_first: Callable[[], None] = interrupt) -> Iterator[None]:
    """``install(on_first)`` for the block; see the module doc for what happens on leaving it."""
    previous = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    _received.clear()
    install(on_first)
    try:
        yield
    finally:
        for sig in STOP_SIGNALS:
            if _received:
                signal.signal(sig, signal.SIG_IGN)
            elif previous[sig] is not None:
                signal.signal(sig, previous[sig])


def requested() -> bool:
    """Whether a stop signal has arrived (a node built after it must not start spinning)."""
    return bool(_received)


def signals_received() -> tuple[int, ...]:
    return tuple(_received)


def worker_init() -> None:
    """Initializer of pool workers: a stop signal to the process group is the parent's to handle.

    Each worker leaves the parent's process group, so that SIGINT or SIGTERM to the group (a
    terminal's Ctrl-C, launch, ``kill -- -PGID``) reaches the parent alone: it unwinds once and
    its ``Pool.terminate`` ends the workers with SIGTERM, whose default they keep. Why not let
    them take the group's signal: forked workers inherit the parent's handler and would each
    print a ``KeyboardInterrupt`` traceback, and a worker killed while it holds the pool's
    task-queue lock (an idle worker waits holding it) deadlocks ``Pool.terminate`` for good. A
    parent killed outright still ends them: their task pipe closes. (systemd's default KillMode
    signals every process of the unit, not a group; there the deadlock remains possible.)

    A forked worker also freezes what it inherited (``gc.freeze``): its collector then never
    runs the finalizers of the parent's objects (rclpy's and torch's among them), which only make
    sense in the parent; one such collection crashed a dataset worker with a segfault after the
    same process had run rclpy nodes.
    """
    gc.freeze()
    os.setpgrp()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
