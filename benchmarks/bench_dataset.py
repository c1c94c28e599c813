"""Simulator dataset speed: per-pose cost of each sensor, and a timed small generation.

    .venv/bin/python benchmarks/bench_dataset.py            # per-pose p50/p95, extrapolated
    .venv/bin/python benchmarks/bench_dataset.py --scale 0.05 --workers 2   # also time a real run

Target: the default living train + test depth sets (about 8000 pairs) in <= 15 min on
2 cores. Per-pose figures are single-process; the extrapolation divides by the worker count.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from proxmap_ros.sim.collect import CollectionParams, collect_room_yaw, default_scale, room_context
from proxmap_ros.sim.dataset import generate
from proxmap_ros.sim.world import split_rooms


def per_pose_seconds(sensor: str, rooms=(3, 21), poses_per_room: int = 25) -> np.ndarray:
    """Seconds per considered pose (render three views + counts + fusion), one process."""
    out = []
    for room in rooms:
        params = CollectionParams(sensor=sensor)
        ctx = room_context("living", room, params)
        ctx.positions = ctx.positions[:poses_per_room]
        for yaw_index in (0, 3):
            t = time.perf_counter()
            r = collect_room_yaw("living", room, yaw_index, params, ctx)
            n = max(r["stats"]["poses"], 1)
            out += [(time.perf_counter() - t) / n] * n
    return np.array(out)


def default_pose_count(domain: str, split: str) -> int:
    params = CollectionParams()
    total = sum(len(room_context(domain, r, params).positions) for r in split_rooms(domain, split))
    return int(total * 8 * default_scale(domain, split))


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--scale", type=float, default=0.0, help="also generate living train+test at this scale"
    )
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    model = [
        line.split(":", 1)[1].strip()
        for line in Path("/proc/cpuinfo").read_text().splitlines()
        if line.startswith("model name")
    ]
    print(f"cpu: {model[0] if model else platform.machine()}")
    poses = default_pose_count("living", "train") + default_pose_count("living", "test")
    print(f"default living train+test: {poses} poses considered")
    for sensor in ("depth", "laser", "wei"):
        s = per_pose_seconds(sensor)
        est = poses * s.mean() / args.workers / 60
        print(
            f"{sensor:5s}: per pose p50 {1e3 * np.percentile(s, 50):.1f} ms, p95 "
            f"{1e3 * np.percentile(s, 95):.1f} ms"
            f" -> default living train+test ~{est:.1f} min on {args.workers} workers"
        )
    if args.scale > 0:
        with tempfile.TemporaryDirectory() as tmp:
            total_pairs, total_s = 0, 0.0
            for split in ("train", "test"):
                scale = default_scale("living", split) * args.scale
                t = time.perf_counter()
                m = generate(
                    Path(tmp) / split,
                    "living",
                    split,
                    CollectionParams(scale=scale),
                    workers=args.workers,
                    progress=False,
                )
                total_s += time.perf_counter() - t
                total_pairs += m["num_pairs"]
            print(
                f"generated living train+test depth at scale {args.scale}: {total_pairs} pairs in "
                f"{total_s:.1f} s "
                f"-> full size ~{total_s / args.scale / 60:.1f} min "
                f"({total_pairs / args.scale:.0f} pairs)"
            )


if __name__ == "__main__":
    main()
