"""Procedural indoor simulator and the ProxMaP self-supervised dataset (numpy only, no rclpy).

- ``world``      seeded rooms of oriented boxes and vertical cylinders (domains living, apartment)
- ``render``     depth cameras and 2D lasers by exact vectorised ray casting
- ``freespace``  the reachable-positions map of a world for a robot radius
- ``collect``    the paper's three-view pairs (and the laser and Wei et al. variants)
- ``dataset``    multiprocess generation into ``data.shards`` datasets, regeneration from manifests
- ``pictures``   preview sheets and top-down world plans
- ``simbags``    rosbag2 recordings of a scripted drive (the one module here that imports rclpy)
"""
