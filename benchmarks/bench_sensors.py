"""Sensor models' per-message cost: p50/p95 of depth image -> counts and LaserScan -> counts.

Targets (on 2 CPU cores): a 640x480 16UC1 depth image -> grid <= 5 ms p50 (decoding
included), a 1081-beam 270 degree scan -> grid <= 2 ms p50. The first call of each geometry
builds its cached tables; that one-off cost is printed separately and not in the percentiles.

    .venv/bin/python benchmarks/bench_sensors.py [--repeats 300]
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import numpy as np

from proxmap_ros.core.depth import DepthCameraModel, decode_depth_image, depth_to_counts
from proxmap_ros.core.laser import LaserModel, scan_to_counts

DEPTH_TARGET_MS = 5.0
SCAN_TARGET_MS = 2.0


def room_depth_image(height=480, width=640, fx=525.0, fy=525.0, seed=0) -> bytes:
    """16UC1 bytes of a level camera at 0.5 m facing a wall 3.5 m away over a floor, 2%
    dropouts."""
    cx, cy = (width - 1) / 2, (height - 1) / 2
    a = (np.arange(width) - cx) / fx
    b = ((np.arange(height) - cy) / fy)[:, None] + 0.0 * a
    with np.errstate(divide="ignore"):
        floor = np.where(b > 0, 0.5 / b, np.inf)
    depth = np.minimum(floor, 3.5 + 0.5 * np.sin(3 * a))  # a wavy wall
    mm = np.rint(depth * 1000).astype(np.uint16)
    mm[np.random.default_rng(seed).random(mm.shape) < 0.02] = 0
    return mm.astype("<u2").tobytes()


def room_scan(n=1081, fov_deg=270.0):
    """Ranges of a laser in a 6 m x 4 m room, 1 m from the back wall, centred sideways."""
    inc = math.radians(fov_deg) / (n - 1)
    amin = -math.radians(fov_deg) / 2
    ang = amin + inc * np.arange(n)
    c, s = np.cos(ang), np.sin(ang)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, 5.0 / c, np.where(c < 0, -1.0 / c, np.inf))
        ty = np.where(s != 0, 2.0 / np.abs(s), np.inf)
    r = np.minimum(tx, ty).astype(np.float32)
    r[::97] = np.nan  # a few dropouts
    return r, amin, amin + inc * (n - 1), inc


def cpu_name() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as info:
            for line in info:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def percentiles(fn, repeats: int):
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    times = np.empty(repeats)
    for k in range(repeats):
        t0 = time.perf_counter()
        fn()
        times[k] = time.perf_counter() - t0
    return 1e3 * first, 1e3 * np.percentile(times, 50), 1e3 * np.percentile(times, 95)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=300)
    args = parser.parse_args()

    print(
        f"machine: {cpu_name()}, {os.cpu_count()} CPUs visible, "
        f"numpy {np.__version__}, python {platform.python_version()}"
    )
    data = room_depth_image()
    rows = []
    for fill in (True, False):
        cam = DepthCameraModel(floor_fill=fill)

        def depth_frame(cam=cam):
            depth = decode_depth_image(data, "16UC1", 480, 640, 1280, False)
            return depth_to_counts(depth, 525.0, 525.0, 319.5, 239.5, cam)

        rows.append(
            (f"depth 640x480 16UC1, floor_fill={str(fill).lower()}", depth_frame, DEPTH_TARGET_MS)
        )
    ranges, amin, amax, inc = room_scan()
    for mode in ("polygon", "beams"):
        model = LaserModel(mode=mode)
        rows.append(
            (
                f"scan 1081 beams 270 deg, mode={mode}",
                lambda model=model: scan_to_counts(ranges, amin, amax, inc, 0.05, 30.0, model),
                SCAN_TARGET_MS,
            )
        )

    ok = True
    for name, fn, target in rows:
        first, p50, p95 = percentiles(fn, args.repeats)
        met = p50 <= target
        ok &= met
        print(
            f"{name:42s} p50 {p50:6.2f} ms  p95 {p95:6.2f} ms  (target p50 <= {target:.0f} ms: "
            f"{'met' if met else 'MISSED'}; first call incl. tables {first:.1f} ms)"
        )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
