"""Live ROS message types <-> the CDR bytes rosbag2 stores, through rclpy itself.

rclpy's serialiser is the one the middleware uses, so bytes made here hold exactly what a
publisher would have put on the wire and what ``ros2 bag record`` would have stored, with one
difference: ``serialize`` zeroes the CDR alignment padding. rclpy leaves those bytes as whatever
was in memory (the padding after a frame_id, say), so without this, a bag made twice from the
same values could differ in its bytes.
"""

from __future__ import annotations

import functools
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
            raise BagError(
                f"'{msgtype}' is not a ROS 2 type name like 'sensor_msgs/msg/LaserScan'"
            )
        package, kind, name = parts
        try:
            cls = getattr(importlib.import_module(f"{package}.{kind}"), name)
        except (ImportError, AttributeError) as err:
            raise BagError(f"message type '{msgtype}' is not installed: {err}") from err
        _CLASSES[msgtype] = cls
    return cls


def serialize(msg: Any) -> bytes:
    """CDR bytes of ``msg`` with zeroed padding (types rosbags does not know keep rclpy's
    bytes)."""
    from rclpy.serialization import serialize_message

    data = serialize_message(msg)
    store = _typestore()
    msgtype = _type_name(type(msg))
    if store is None or msgtype not in store.fielddefs:
        return data
    # rosbags writes every padding byte as zero; the values round-trip exactly
    return bytes(store.serialize_cdr(store.deserialize_cdr(data, msgtype), msgtype))


def _type_name(cls: type) -> str:
    """rclpy class -> 'pkg/msg/Name' (its module is pkg.msg._name)."""
    package, kind = cls.__module__.split(".")[:2]
    return f"{package}/{kind}/{cls.__name__}"


@functools.cache
def _typestore():
    """rosbags' Jazzy types, built once; None where rosbags is not installed (a colcon build)."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        return None
    return get_typestore(Stores.ROS2_JAZZY)


def deserialize(data: bytes, msgtype: str) -> Any:
    from rclpy.serialization import deserialize_message

    return deserialize_message(bytes(data), message_class(msgtype))
