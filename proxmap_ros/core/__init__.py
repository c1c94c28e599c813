"""Pure numpy core: no rclpy, no torch. Everything here is shared by the nodes, the simulator,
the dataset generator and the bag tools, so training and deployment run the same code."""
