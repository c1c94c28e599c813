"""Cost of a long plan in the speed governor: reading it, and each velocity command after it.

Issue 10, item 8: 20,000 poses at 1 Hz left 0.62 s gaps in cmd_vel and 100,000 poses 2.97 s,
because rclpy turned each Path into Python objects pose by pose on the governor's only thread.
The governor now subscribes the plan raw and reads the positions from the CDR bytes
(``core.path_cdr.read_path``), and indexes the plan once (``speed_law.PlanIndex``), so a command
sweeps only the plan near the robot. Printed per plan length (p50 over repeats):

- ``rclpy``: ``rclpy.serialization.deserialize_message`` (what the subscription used to do)
- ``read``: ``read_path`` on the same bytes
- ``index``: building the PlanIndex (once per plan)
- ``step``: ``Governor.decide`` for an odom-frame plan (per command; the law itself included)
- ``step_whole``: the law on the whole plan, as each command used to cost

    .venv/bin/python benchmarks/bench_plan.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.serialization import deserialize_message, serialize_message

from proxmap_ros.core import speed_law as law
from proxmap_ros.core.governor import Governor, GovernorSettings
from proxmap_ros.core.grid import PROXIMAL_GRID as G
from proxmap_ros.core.path_cdr import read_path


def plan_bytes(n: int) -> bytes:
    path = Path()
    path.header.frame_id = "odom"
    for k in range(n):
        p = PoseStamped()
        p.header.frame_id = "odom"
        p.pose.position.x, p.pose.position.y = 0.05 * k, 0.3 * np.sin(0.01 * k)
        p.pose.orientation.w = 1.0
        path.poses.append(p)
    return serialize_message(path)


def p50(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        times.append(time.perf_counter() - started)
    return 1e3 * float(np.median(times))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} CPUs, "
        f"{platform.processor() or 'unknown CPU'}"
    )
    wire = np.full(G.shape, 95, np.int8)
    print(
        f"{'poses':>8} {'rclpy ms':>9} {'read ms':>8} {'index ms':>9} {'step ms':>8} "
        f"{'step_whole ms':>14}"
    )
    for n in (1_000, 20_000, 100_000):
        data = plan_bytes(n)
        rclpy_ms = p50(lambda: deserialize_message(data, Path), max(1, args.repeats // 2))
        read_ms = p50(lambda: read_path(data, 10**6), args.repeats)
        xy = read_path(data, 10**6).xy
        index_ms = p50(lambda: law.PlanIndex(xy), args.repeats)
        gov = Governor(GovernorSettings())
        pose = (0.05 * n / 2, 0.3 * np.sin(0.01 * n / 2), 0.0)
        gov.odom(0.0, 0, "odom", pose)
        gov.grid(0.0, 0, wire, G)
        gov.plan(0.0, "odom", xy)
        step_ms = p50(lambda: gov.decide(0.01, 0), args.repeats * 4)
        whole_ms = p50(lambda: law.evaluate(wire, G, xy - pose[:2]), args.repeats)
        print(
            f"{n:>8} {rclpy_ms:>9.1f} {read_ms:>8.2f} {index_ms:>9.2f} {step_ms:>8.2f} "
            f"{whole_ms:>14.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
