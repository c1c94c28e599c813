"""The bag layer's error types, in a module of its own so callers can import it cheaply.

``cli.main`` names ``BagError`` among the errors that are one line and exit 2; importing it from
here needs neither rosbags nor rclpy beyond what ``proxmap_ros.bag`` itself loads.
"""

__all__ = ["BagError", "ReplayError"]


class BagError(Exception):
    """A bag cannot be read or written: missing, not rosbag2/MCAP, existing output, unknown
    type."""


class ReplayError(BagError):
    """The live graph did not come up (no subscriber / publisher matched before the deadline)."""
