# predictor parameters (the node's defaults). `model` is left out: by default the node loads the
# packaged models/proxmap.pt from the share directory; set it here or with the launch argument.
predictor:
  ros__parameters:
    # model: /path/to/model.pt
    device: auto               # cpu | cuda | auto
    threads: 0                 # torch intra-op threads; 0 = torch's default (1 is steadier on 2 shared cores)
    backend: torch             # torch | onnxruntime (see `proxmap export-onnx`)
    publish_confidence: true   # also publish proxmap/free_confidence
    resample_mismatched: true  # resample grids of another geometry onto the model's grid and back
    frame_id: base_link
    max_grid_cells: 1048576    # larger grids (width x height) are refused: 1024x1024
    resample:                  # resampler tables, one per grid geometry
      cache_max_bytes: 67108864  # 64 MiB; least recently used ones are evicted beyond it
      max_rebuilds_per_s: 1.0  # new geometries per second (bursts of 4); more are refused
    confidence:                # proxmap/free_confidence (docs/speed_governor.md)
      sensed_free_min: 90      # a cell sensed free by one point; ten points: 100
      predicted_free_max: 89   # cap on predicted free cells (never above a sensed one)
      predicted_obstacles_stop: false  # predicted obstacles read as unknown (slow), only sensed ones stop
    grid: {size: 256, extent: 5.0, origin_x: 0.0, origin_y: -2.5}
    qos:
      input: {reliability: reliable, depth: 5, durability: volatile}
      predicted: {reliability: reliable, depth: 1, durability: volatile}
      free_confidence: {reliability: reliable, depth: 1, durability: volatile}
