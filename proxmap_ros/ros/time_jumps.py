"""A node's clock jumping, as rclpy reports it: one registration, one callback with the delta.

``ros.lifecycle.ManagedNode`` registers this for every node of the package, so each node only
says what to forget (``on_time_jump``). Thresholds: ``core.time_jumps``.
"""

from __future__ import annotations

from typing import Callable

from rclpy.clock import JumpHandle, JumpThreshold, TimeJump
from rclpy.duration import Duration
from rclpy.node import Node

from ..core.time_jumps import BACKWARD_TOLERANCE_S, FORWARD_JUMP_S


def watch_time_jumps(
    node: Node,
    on_jump: Callable[[float], None],
    backward_s: float = BACKWARD_TOLERANCE_S,
    forward_s: float = FORWARD_JUMP_S,
) -> JumpHandle:
    """Call ``on_jump(delta_s)`` whenever the node's clock steps by more than the thresholds.

    A switch between system and ROS time (``use_sim_time`` set at run time) counts as a jump of
    0 s. Keep the returned handle: the callback lives as long as it does.
    """
    threshold = JumpThreshold(
        min_forward=Duration(nanoseconds=int(forward_s * 1e9)),
        min_backward=Duration(nanoseconds=-int(backward_s * 1e9)),
        on_clock_change=True,
    )

    def post(jump: TimeJump) -> None:
        on_jump(jump.delta.nanoseconds * 1e-9)

    return node.get_clock().create_jump_callback(threshold, post_callback=post)
