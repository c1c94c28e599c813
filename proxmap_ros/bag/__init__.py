"""rosbag2 MCAP bags: raw reading/writing (``io``, no rclpy), message (de)serialisation through
rclpy (``codec``), live replay (``replay``, rclpy) with its recording side (``recorder``). The
bundled bags come from the simulator (``proxmap_ros.sim.simbags``)."""

from .io import BagError, BagMessage, BagReader, BagWriter, TopicInfo

__all__ = ["BagError", "BagMessage", "BagReader", "BagWriter", "TopicInfo"]
