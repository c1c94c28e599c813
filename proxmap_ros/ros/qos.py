"""Endpoint QoS from read-only parameters, so a mismatch with a driver is fixed without code."""

from __future__ import annotations

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .parameters import declare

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
