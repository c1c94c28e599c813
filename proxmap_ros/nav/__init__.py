"""Closed-loop point-goal navigation in the simulator: the paper's "Navigation Performance".

Pure numpy/torch, no rclpy. The robot senses through the occupancy_mapper's functions, a method
completes the grid through the predictor's ``complete_counts``, the speed comes from the speed
governor's ``core.speed_law``; this package adds only what a navigation experiment needs on top:
a world-frame memory map, a Dijkstra planner on a 0.2 m cost map, the paper's motion rules, the
episodes and SCT.

- ``params``       the settings of an episode (``NavParams``)
- ``rooms``        the settings' worlds and what an episode needs of each (``RoomNav``)
- ``planner``      the memory map, the 0.2 m cost map, Dijkstra and the waypoint rule
- ``motion``       the paper's motion rules, the goal test, the first contact with the world
- ``methods``      the methods under test: sensing and completion
- ``episode``      one episode's loop, the reference run for SCT, episode sampling
- ``experiment``   many episodes in parallel, tables and figures
- ``closed_loop``  the pieces the sim_robot node drives in continuous time
"""
