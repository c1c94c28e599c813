"""A timing stand-in for a 10-minute 10 Hz laser drive: the Intel Lab bag with every scan repeated
along the odometry interpolated between it and the next (``--per-scan`` frames per scan, 6000 scans
by default), so that ``proxmap bag-dataset`` meets as many scans and ground-truth views per frame
as a real dense drive (consecutive poses ~0.1 m apart). The grids are the Intel scans', not new
measurements: for timing only (scripts/intel_finetune.sh), never for scores.

    python scripts/dense_timing_bag.py ../shared/data/intel_lab/intel --out /tmp/intel_dense
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from proxmap_ros.bag.io import BagReader, BagWriter, typestore  # noqa: E402
from proxmap_ros.core.transforms import quaternion_from_yaw, yaw_from_quaternion  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("bag", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--scans", type=int, default=6000)
    args = ap.parse_args(argv)
    store = typestore()
    with BagReader(args.bag) as bag:
        msgs = list(bag.messages())
    scans = [m for m in msgs if m.topic == "/scan"]
    odoms = [store.deserialize_cdr(m.data, m.msgtype) for m in msgs if m.topic == "/odom"]
    per = max(1, math.ceil(args.scans / len(scans)))
    stamp = lambda h: h.stamp.sec * 1_000_000_000 + h.stamp.nanosec  # noqa: E731

    def pose(o):
        return (
            o.pose.pose.position.x,
            o.pose.pose.position.y,
            yaw_from_quaternion(*(getattr(o.pose.pose.orientation, c) for c in "xyzw")),
        )

    odoms.sort(key=lambda o: stamp(o.header))
    written = 0
    with BagWriter(args.out) as w:
        for m in msgs:
            if m.topic == "/tf_static":
                w.write_message(m)
        for k, (scan_m, o0, o1) in enumerate(zip(scans, odoms, odoms[1:])):
            scan = store.deserialize_cdr(scan_m.data, scan_m.msgtype)
            t0, t1 = stamp(o0.header), stamp(o1.header)
            (x0, y0, a0), (x1, y1, a1) = pose(o0), pose(o1)
            da = math.atan2(math.sin(a1 - a0), math.cos(a1 - a0))
            for j in range(per):
                if written >= args.scans:
                    break
                f = j / per
                t = int(t0 + f * (t1 - t0))
                o0.header.stamp.sec, o0.header.stamp.nanosec = divmod(t, 1_000_000_000)
                scan.header.stamp.sec, scan.header.stamp.nanosec = divmod(t, 1_000_000_000)
                o0.pose.pose.position.x, o0.pose.pose.position.y = (
                    x0 + f * (x1 - x0),
                    y0 + f * (y1 - y0),
                )
                q = quaternion_from_yaw(a0 + f * da)
                (
                    o0.pose.pose.orientation.x,
                    o0.pose.pose.orientation.y,
                    o0.pose.pose.orientation.z,
                    o0.pose.pose.orientation.w,
                ) = q
                w.write(
                    "/odom",
                    "nav_msgs/msg/Odometry",
                    t,
                    bytes(store.serialize_cdr(o0, "nav_msgs/msg/Odometry")),
                )
                w.write(
                    "/scan", scan_m.msgtype, t, bytes(store.serialize_cdr(scan, scan_m.msgtype))
                )
                written += 1
    print(f"{args.out}: {written} scans ({per} per Intel scan)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
