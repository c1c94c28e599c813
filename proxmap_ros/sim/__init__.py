"""Procedural indoor simulator and the ProxMaP self-supervised dataset (numpy only, no rclpy).

- ``world``      seeded rooms of oriented boxes and vertical cylinders (domains living, apartment)
- ``render``     depth cameras and 2D lasers by exact vectorised ray casting
- ``freespace``  the reachable-positions map of a world for a robot radius
- ``collect``    the paper's three-view pairs (and the laser and Wei et al. variants)
- ``dataset``    multiprocess generation into ``data.shards`` datasets, regeneration from manifests
- ``pictures``   preview sheets and top-down world plans
- ``world_file`` a world as JSON, beside the bags and for the sim_robot node
- ``drive``      the bags' scripted drive along a long collision-free path
- ``simbags``    rosbag2 recordings of that drive, and the messages the simulator publishes (the
  one module here that imports rclpy's message classes)
- ``lockstep``   the sim_robot node's loop in simulated time: what is due, what it waits for
"""
