"""Cost of one speed-law evaluation: p50/p95 of ``core.speed_law.evaluate`` per cmd_vel message.

The governor evaluates the law once per incoming command (typically 20 Hz, nav2's controller
default), so the law must stay far below the 50 ms command period; the target is <= 5 ms p50 on
2 CPU cores for the paper's 256 x 256 grid, a 2 m lookahead and a 0.6 m wide robot.

Cases: a straight plan, a curving plan with 5 cm pose spacing (nav2's planners), and the curve
with a wider robot and longer lookahead (more cells), all on a noisy confidence grid.

    .venv/bin/python benchmarks/bench_speed.py [--repeats 500]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from proxmap_ros.core import speed_law as law
from proxmap_ros.core.grid import PROXIMAL_GRID as G

TARGET_P50_MS = 5.0


def confidence_grid(seed: int = 0) -> np.ndarray:
    """Mostly confident free space with noisy, unknown and occupied patches."""
    rng = np.random.default_rng(seed)
    wire = np.clip(rng.normal(85, 10, G.shape), 0, 100).astype(np.int8)
    wire[rng.random(G.shape) < 0.05] = -1
    wire[100:140, 180:200] = 5
    return wire


def curve(length: float = 6.0, spacing: float = 0.05, radius: float = 3.0) -> np.ndarray:
    s = np.arange(0.0, length, spacing)
    return np.stack([radius * np.sin(s / radius), radius * (1 - np.cos(s / radius))], axis=1)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=500)
    args = parser.parse_args()
    wire = confidence_grid()
    straight = np.stack([np.arange(0.0, 6.0, 0.05), np.zeros(120)], axis=1)
    cases = [
        ("straight, 2 m, 0.6 m wide", straight, law.SpeedLawParams()),
        ("curve, 2 m, 0.6 m wide", curve(), law.SpeedLawParams()),
        ("curve, 2 m, 0.6 m, percentile", curve(), law.SpeedLawParams(aggregation="percentile")),
        (
            "curve, 4 m, 1.0 m wide",
            curve(),
            law.SpeedLawParams(lookahead=4.0, robot_width=1.0, slowdown_distance=2.0),
        ),
    ]
    print(
        f"speed law on {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"numpy {np.__version__}; {args.repeats} evaluations per case, grid {G.size}x{G.size}"
    )
    ok = True
    for name, path, params in cases:
        d = law.evaluate(wire, G, path, params)  # warm-up
        times = np.empty(args.repeats)
        for k in range(args.repeats):
            t0 = time.perf_counter()
            law.evaluate(wire, G, path, params)
            times[k] = time.perf_counter() - t0
        p50, p95 = np.percentile(times, 50) * 1e3, np.percentile(times, 95) * 1e3
        print(
            f"  {name:32s} p50 {p50:6.3f} ms  p95 {p95:6.3f} ms  ({d.cells} cells, scale "
            f"{d.target:.2f}, "
            f"{d.reason})"
        )
        if name.startswith("curve, 2 m, 0.6 m wide"):
            ok = p50 <= TARGET_P50_MS
    print(f"target p50 <= {TARGET_P50_MS} ms for the default case: {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
