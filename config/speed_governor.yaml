# speed_governor parameters (the node's defaults; README explains the speed law).
speed_governor:
  ros__parameters:
    cmd_vel_type: twist        # twist | twist_stamped
    base_frame_id: base_link
    use_tf: true               # use tf2 where installed, else odometry only
    max_grid_cells: 1048576    # larger free-confidence grids (width x height) are refused: 1024x1024
    max_plan_poses: 200000     # longer plans are refused (counted from the bytes before any pose is read)
    lookahead_dist: 2.0        # m
    robot_width: 0.6           # m
    min_scale: 0.2
    full_speed_confidence: 0.9
    unknown_confidence: 0.0
    confidence_aggregation: min
    confidence_percentile: 5.0
    stop_dist: 0.3             # m
    slowdown_dist: 1.0         # m
    occupied_confidence: 0.495
    sensed_only_distance: 0.0  # m; within it only sensed (or remembered sensed) free cells carry full speed; 0 = off
    sensed_only_scale: 0.0     # the most a predicted free cell allows within sensed_only_distance (0: min_scale)
    obstacle_min_cells: 1
    sensed_memory_confidence: 0.9  # a cell only predicted free takes a remembered sensed-free value; 0 = off
    max_scale_increase_rate: 0.5   # 1/s
    max_scale_decrease_rate: 2.0   # 1/s
    scale_angular: true
    fallback_scale: 0.0
    no_plan_behavior: min_scale
    grid_timeout: 1.0          # s
    plan_timeout: 5.0          # s
    odom_timeout: 0.5          # s
    cmd_vel_timeout: 0.5       # s
    memory_time: 10.0          # s of motion; recall unknown corridor cells from recent grids; 0 = off
    qos:
      cmd_vel_in: {reliability: reliable, depth: 5, durability: volatile}
      plan: {reliability: reliable, depth: 1, durability: volatile}
      free_confidence: {reliability: reliable, depth: 1, durability: volatile}
      odom: {reliability: best_effort, depth: 5, durability: volatile}
      cmd_vel: {reliability: reliable, depth: 1, durability: volatile}
      speed_scale: {reliability: reliable, depth: 1, durability: volatile}
