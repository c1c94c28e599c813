"""Endpoint QoS from read-only parameters, so a mismatch with a driver is fixed without code.

The rows themselves (``qos.<endpoint>.{reliability,depth,durability}``) are in each node's
parameter table, made by ``core.params.qos_rows``; this module turns their values into rclpy's
``QoSProfile``.
"""

from __future__ import annotations

from typing import Any, Mapping

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


_RELIABILITY = {
    "reliable": ReliabilityPolicy.RELIABLE,
    "best_effort": ReliabilityPolicy.BEST_EFFORT,
}
_DURABILITY = {
    "volatile": DurabilityPolicy.VOLATILE,
    "transient_local": DurabilityPolicy.TRANSIENT_LOCAL,
}


#: /tf_static as tf2's static broadcaster offers it and its listener takes it: transient local, so
#: a node that subscribes late (tf2's listener, the mapper) still gets the mounts, reliable, and
#: 100 kept as tf2's static listener keeps (it matches volatile subscribers too)
STATIC_TF_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def qos_profile(values: Mapping[str, Any], endpoint: str) -> QoSProfile:
    """The QoS of ``endpoint`` from the declared values of its ``qos.<endpoint>.*`` rows."""
    prefix = f"qos.{endpoint}."
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(values[prefix + "depth"]),
        reliability=_RELIABILITY[values[prefix + "reliability"]],
        durability=_DURABILITY[values[prefix + "durability"]],
    )
