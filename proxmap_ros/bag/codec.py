"""Live ROS message types <-> the CDR bytes rosbag2 stores, through rclpy itself.

rclpy's serialiser is the one the middleware uses, so bytes made here are exactly what a
publisher would have put on the wire and what ``ros2 bag record`` would have stored.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["message_class", "serialize", "deserialize"]

_CLASSES: dict[str, type] = {}


def message_class(msgtype: str) -> type:
    """'sensor_msgs/msg/LaserScan' -> the rclpy message class (imported on first use)."""
    cls = _CLASSES.get(msgtype)
    if cls is None:
        from .io import BagError
        parts = msgtype.split("/")
        if len(parts) != 3 or not all(parts):
            raise BagError(f"'{msgtype}' is not a ROS 2 type name like 'sensor_msgs/msg/LaserScan'")
        package, kind, name = parts
        try:
            cls = getattr(importlib.import_module(f"{package}.{kind}"), name)
        except (ImportError, AttributeError) as err:
            raise BagError(f"message type '{msgtype}' is not installed: {err}") from err
        _CLASSES[msgtype] = cls
    return cls


def serialize(msg: Any) -> bytes:
    from rclpy.serialization import serialize_message
    return serialize_message(msg)


def deserialize(data: bytes, msgtype: str) -> Any:
    from rclpy.serialization import deserialize_message
    return deserialize_message(bytes(data), message_class(msgtype))
