"""proxmap_ros: ProxMaP proximal occupancy prediction for ROS 2 robots.

Layout (each subpackage is importable without rclpy unless noted):

- ``core``      grid geometry and constants, sensor models, the speed law (numpy only)
- ``data``      dataset shard files shared by the simulator, the bag tools and training
- ``sim``       procedural indoor worlds, rendering, three-camera dataset collection
- ``learning``  UNet and its variants, training, evaluation, inference (torch)
- ``bag``       rosbag2 MCAP reading/writing and live replay (rclpy for replay only)
- ``nodes``     the three thin rclpy nodes and their shared plumbing
- ``cli``       the ``proxmap`` umbrella command
"""

__version__ = "0.1.0"
