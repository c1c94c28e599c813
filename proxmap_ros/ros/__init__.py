"""The rclpy runtime under the nodes, the bag replay and the real-node runner.

Each module has one job, and none imports ``nodes``, ``bag`` or ``nav``:

- ``parameters``: declaring parameters with descriptors, chain defaults, read-only ones;
- ``qos``: endpoint QoS from parameters;
- ``diagnostics``: ``/diagnostics``, counted drops, per-topic rate, stamp ages and loss;
- ``grid_msgs``: OccupancyGrid to and from the core's wire arrays;
- ``executors``: one executor thread per node;
- ``lifecycle``: ``ManagedNode``, the package's lifecycle-node base;
- ``run``: a node's process from rclpy.init to exit code, its last words on a stop signal;
- ``time_jumps``: the node's clock jumping (rclpy's jump callbacks);
- ``cmd_vel``: the two velocity command types by their parameter names;
- ``errors``: ``StartupError``, importable without rclpy.

Importing this package imports nothing else, so the CLI can reach ``ros.errors`` cheaply.
"""
