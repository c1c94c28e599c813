"""Header stamps as integer nanoseconds, for every message representation the package meets.

rclpy's ``builtin_interfaces/Time``, rosbags' deserialised messages and the simulator's own all
carry ``sec`` and ``nanosec``; integer nanoseconds compare and subtract exactly, where float
seconds lose the nanoseconds of a 2026 epoch stamp.
"""

from __future__ import annotations

from typing import Any

NS_PER_S = 1_000_000_000


def stamp_ns(stamp: Any) -> int:
    """``sec * 1e9 + nanosec`` of any object with those two fields."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def split_ns(t_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of integer nanoseconds, as a stamp's two fields want them."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    return sec, nanosec


def set_stamp(stamp: Any, t_ns: int) -> None:
    """Write integer nanoseconds into a stamp object's ``sec`` and ``nanosec`` fields."""
    stamp.sec, stamp.nanosec = split_ns(t_ns)
