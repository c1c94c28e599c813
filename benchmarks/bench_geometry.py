"""What a new sensor geometry costs, and what the rebuild budget leaves of a churning one.

Issue 10, item 7: the mapper's per-geometry tables (a scan's angles and beam count; a camera's K
and image size) make each message cheap, but building them is the expensive part, and it grows
with the beams or pixels. Printed:

- per beam count / image size: time to build the tables and their size (what ``laser.max_beams``,
  ``depth.max_pixels`` and ``cache.max_bytes`` bound);
- a camera whose K changes with every frame at 30 Hz for 3 s, with and without the node's rebuild
  budget (``cache.max_rebuilds_per_s`` 1, bursts of 4): CPU time spent and frames refused.

    .venv/bin/python benchmarks/bench_geometry.py
"""

from __future__ import annotations

import math
import os
import platform
import time

import numpy as np

from proxmap_ros.core.cache import MIB, GeometryCache, tables_nbytes
from proxmap_ros.core.depth import DepthCameraModel, _pixel_rays, depth_to_counts
from proxmap_ros.core.errors import InputRejected
from proxmap_ros.core.laser import LaserModel, _beam_tables


def main() -> int:
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs")
    print(f"{'laser beams':>12} {'build ms':>9} {'MiB':>6}")
    for n in (361, 1081, 4096, 8192):
        started = time.perf_counter()
        tables = _beam_tables(-math.pi / 2, math.pi / (n - 1), n, LaserModel())
        print(
            f"{n:>12} {1e3 * (time.perf_counter() - started):>9.0f} "
            f"{tables_nbytes(tables) / MIB:>6.1f}"
        )
    print(f"{'camera':>12} {'build ms':>9} {'MiB':>6}")
    for w, h in ((160, 160), (640, 480), (1280, 720)):
        started = time.perf_counter()
        rays = _pixel_rays(w / 2, w / 2, (w - 1) / 2, (h - 1) / 2, h, w, DepthCameraModel())
        print(
            f"{f'{w}x{h}':>12} {1e3 * (time.perf_counter() - started):>9.0f} "
            f"{tables_nbytes(rays) / MIB:>6.1f}"
        )

    depth = np.full((480, 640), 1.5, np.float32)
    print("a 640x480 camera whose K changes every frame, 30 Hz for 3 s (90 frames):")
    for label, rate in (("no budget", math.inf), ("budget 1/s, burst 4", 1.0)):
        clock = {"t": 0.0}
        cache = GeometryCache(
            max_bytes=128 * MIB, rebuilds_per_s=rate, burst=4, clock=lambda: clock["t"]
        )
        refused, started = 0, time.process_time()
        for frame in range(90):
            clock["t"] = frame / 30.0
            try:
                depth_to_counts(
                    depth,
                    320.0 + 0.01 * frame,
                    320.0,
                    319.5,
                    239.5,
                    DepthCameraModel(),
                    cache=cache,
                )
            except InputRejected:
                refused += 1
        cpu = time.process_time() - started
        print(
            f"  {label:>20}: {cpu:.2f} s of CPU for 3 s of frames, {cache.builds} builds, "
            f"{refused} refused, "
            f"cache {cache.nbytes / MIB:.0f} MiB"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
