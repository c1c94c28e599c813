# occupancy_mapper parameters (the node's defaults; edit for your robot).
# Sensor poses are in base_link (REP-103: x forward, y left, z up); angles in radians.
# Parameters of the input that is not selected are ignored.
occupancy_mapper:
  ros__parameters:
    input: depth               # depth (Image + CameraInfo) | scan (LaserScan)
    frame_id: base_link        # frame of the published grid
    use_tf_static: true        # sensor mount from /tf_static (frame_id -> the message's frame) where known
    grid:                      # the paper's grid; the shipped models are trained on it
      size: 256                # cells per side
      extent: 5.0              # m per side
      origin_x: 0.0            # m, near edge of the grid
      origin_y: -2.5           # m, right edge of the grid
    camera:                    # depth camera body frame (x forward), not the optical frame
      x: 0.0
      y: 0.0
      z: 0.5                   # the paper's camera height
      roll: 0.0
      pitch: 0.0               # positive pitches the camera down (REP-103)
      yaw: 0.0
    depth:
      floor_tolerance: 0.05    # m; |z| below this is floor (free)
      max_obstacle_height: 1.0 # m; higher points (ceiling, table tops above the robot) are ignored
      min_range: 0.1           # m, on the depth value
      max_range: 10.0          # m
      floor_fill: true         # free the floor between neighbouring floor pixels; false = points only (paper)
      camera_info_tolerance: 0.05  # s; else the newest CameraInfo is used
      max_pixels: 921600       # larger images (width x height) are refused: 1280x720
    laser:
      x: 0.0
      y: 0.0
      yaw: 0.0
      # fov: rad, centred on the laser's +x; 0 = all beams. Left out on purpose: the launch file
      # sets it from the input's table (proxmap_ros/inputs.py: 0, every beam, chosen on the
      # validation buildings); set it here to crop, e.g. 1.5708 for the paper's 90 degrees.
      mode: polygon            # polygon (visibility polygon) | beams
      polygon_max_gap: 0.2     # m
      inf_clears: true         # REP-117 +inf clears up to range_max
      min_returns: 1           # scans with fewer finite returns are refused (a blinded laser); 0 = off
      max_beams: 8192          # scans with more beams are refused
    cache:                     # per-geometry tables (scan angles, camera K and image size)
      max_bytes: 134217728     # 128 MiB; least recently used tables are evicted beyond it
      max_rebuilds_per_s: 1.0  # new geometries per second (bursts of 4); more are refused
    qos:
      scan: {reliability: best_effort, depth: 5, durability: volatile}
      depth_image: {reliability: best_effort, depth: 5, durability: volatile}
      camera_info: {reliability: best_effort, depth: 5, durability: volatile}
      observed: {reliability: reliable, depth: 1, durability: volatile}  # transient_local for late RViz
