"""Closed-loop point-goal navigation in the simulator: the paper's "Navigation Performance".

Pure numpy/torch, no rclpy. The robot senses through the occupancy_mapper's functions, a method
completes the grid through the predictor's ``complete_counts``, the speed comes from the speed
governor's ``core.speed_law``; this package adds only what a navigation experiment needs on top:
a world-frame memory map, a Dijkstra planner on a 0.2 m cost map, the paper's motion rules, the
episodes and SCT.
"""
