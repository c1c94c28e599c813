"""A long soak of the deployed chain: memory, CPU, drops, latency, and recovery from clock jumps.

Four processes from their console scripts, all on simulated time (``use_sim_time``): a depth
occupancy_mapper, a laser occupancy_mapper (namespace ``/laser``), the predictor (depth model)
and the speed_governor. This script plays the robot: the bundled bags' depth images (30 Hz) and
scans (15 Hz), re-stamped and looped, odometry at 50 Hz, a plan at 1 Hz, velocity commands at
20 Hz and ``/clock`` at 100 Hz. ``--jumps`` times in the run, ``/clock`` jumps back by
``--jump-back`` seconds, as ``ros2 bag play --loop --clock`` or a simulator reset does.

Every minute it prints, per node, RSS and CPU, the dropped and skipped counts from
``/diagnostics`` (by reason), and the end-to-end latency (image publish -> predicted grid) at
p50/p95/p99; after each jump, the time until the governor's scale is back. A JSON report goes to
``--out``.

Targets: RSS growth under 5 MiB per node over the run, zero unexplained drops, and driving again
within ``grid_timeout + 1 s`` of each jump.

    .venv/bin/python benchmarks/soak.py                       # 20 minutes, 10 jumps
    .venv/bin/python benchmarks/soak.py --minutes 3 --jumps 2 # a short look
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import random
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "benchmarks"))

os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(100, 200)))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")

from bench_predictor import NodeProcess, rss_mib  # noqa: E402

TICKS = os.sysconf("SC_CLK_TCK")
#: reasons a node may drop input for during a clock jump, by design (the rest are unexplained)
JUMP_REASONS = ("clock_jump", "stamp_older", "time_jump", "stale")
GRID_TIMEOUT_S = 1.0


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat", encoding="utf-8") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


class Process(NodeProcess):
    """One node from its console script on simulated time, in a session of its own."""

    def __init__(self, label: str, script: str, params: dict, log_dir: Path, ns: str = ""):
        super().__init__(
            script,
            {"use_sim_time": True, **params},
            set(range(os.cpu_count() or 1)),
            log_dir / f"{label}.log",
            ("-r", f"__ns:={ns}") if ns else (),
        )
        self.label = label

    def alive(self) -> bool:
        return self.proc.poll() is None


def load_bag(path: Path, topics: list[str]) -> dict[str, list]:
    from proxmap_ros.bag.codec import deserialize
    from proxmap_ros.bag.io import BagReader

    out: dict[str, list] = {t: [] for t in topics}
    with BagReader(path) as reader:
        for m in reader.messages(topics):
            out[m.topic].append(deserialize(m.data, m.msgtype))
    return out


class Robot:
    """The script's own node: sensors, odometry, plan, commands and /clock; listens to outputs."""

    def __init__(self, jump_back_s: float):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import OccupancyGrid, Odometry, Path as PathMsg
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_sensor_data
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import CameraInfo, Image, LaserScan
        from std_msgs.msg import Float32

        rclpy.init()
        self.node = rclpy.create_node("soak_robot")
        n = self.node
        sensor = qos_profile_sensor_data
        self.pubs = {
            "image": n.create_publisher(Image, "depth/image_raw", sensor),
            "info": n.create_publisher(CameraInfo, "depth/camera_info", sensor),
            "scan": n.create_publisher(LaserScan, "/laser/scan", sensor),
            "odom": n.create_publisher(Odometry, "odom", sensor),
            "plan": n.create_publisher(PathMsg, "plan", 1),
            "cmd": n.create_publisher(Twist, "cmd_vel_in", 5),
            "clock": n.create_publisher(Clock, "/clock", 10),
        }
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from tf2_msgs.msg import TFMessage

        latched = QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.tf_static = n.create_publisher(TFMessage, "/tf_static", latched)
        self.types = {"Clock": Clock, "Odometry": Odometry, "Path": PathMsg, "Twist": Twist}
        self.jump_back_ns = int(jump_back_s * 1e9)
        self.lock = threading.Lock()
        # sim time = wall + offset, starting at 1e9 s (a stamp's sec is an int32)
        self.offset_ns = 1_000_000_000 * 1_000_000_000 - time.time_ns()
        self.sent_wall: dict[int, float] = {}
        self.latencies: list[float] = []
        self.scales: list[tuple[float, float]] = []  # (wall, scale)
        self.diag: dict[str, dict[str, str]] = {}
        n.create_subscription(OccupancyGrid, "proxmap/predicted", self._on_predicted, 50)
        n.create_subscription(Float32, "proxmap/speed_scale", self._on_scale, 50)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(n)
        threading.Thread(target=self.executor.spin, daemon=True).start()

    def now_ns(self) -> int:
        return time.time_ns() + self.offset_ns

    def jump(self) -> None:
        with self.lock:
            self.offset_ns -= self.jump_back_ns

    def stamp(self, header, t_ns: int, frame: str | None = None) -> None:
        header.stamp.sec, header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        if frame is not None:
            header.frame_id = frame

    def _on_predicted(self, msg) -> None:
        key = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self.lock:
            sent = self.sent_wall.pop(key, None)
            if sent is not None:
                self.latencies.append(time.monotonic() - sent)

    def _on_scale(self, msg) -> None:
        with self.lock:
            self.scales.append((time.monotonic(), float(msg.data)))

    def _on_diag(self, msg) -> None:
        with self.lock:
            for status in msg.status:
                self.diag[status.name] = {kv.key: kv.value for kv in status.values}


def play(robot: Robot, bags: dict[str, list], stop: threading.Event) -> None:
    """Publish every stream at its rate until ``stop``; one loop, rates from a wall schedule."""
    images, infos, scans = bags["/depth/image_raw"], bags["/depth/camera_info"], bags["/scan"]
    t = robot.types
    periods = {
        "clock": 0.01,
        "odom": 0.02,
        "cmd": 0.05,
        "image": 1 / 30,
        "scan": 1 / 15,
        "plan": 1.0,
    }
    due = {k: time.monotonic() for k in periods}
    count = collections.Counter()
    from geometry_msgs.msg import PoseStamped

    plan = t["Path"]()

    for i in range(30):
        ps = PoseStamped()
        ps.header.frame_id = "base_link"
        ps.pose.position.x = 0.1 * i
        ps.pose.orientation.w = 1.0
        plan.poses.append(ps)
    while not stop.is_set():
        now = time.monotonic()
        for name, period in periods.items():
            if now < due[name]:
                continue
            due[name] += period
            if due[name] < now:  # fell behind: skip, do not burst
                due[name] = now + period
            t_ns = robot.now_ns()
            if name == "clock":
                msg = t["Clock"]()
                msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
            elif name == "odom":
                msg = t["Odometry"]()
                robot.stamp(msg.header, t_ns, "odom")
                msg.child_frame_id = "base_link"
                msg.pose.pose.orientation.w = 1.0
            elif name == "cmd":
                msg = t["Twist"]()
                msg.linear.x = 0.3
            elif name == "plan":
                msg = plan
                robot.stamp(msg.header, t_ns, "base_link")
            elif name == "image":
                k = count["image"] % len(images)
                info = infos[k % len(infos)]
                robot.stamp(info.header, t_ns)
                robot.pubs["info"].publish(info)
                msg = images[k]
                robot.stamp(msg.header, t_ns)
                with robot.lock:
                    robot.sent_wall[t_ns] = now
                    if len(robot.sent_wall) > 2000:  # grids that never came back
                        robot.sent_wall.pop(next(iter(robot.sent_wall)))
            else:
                msg = scans[count["scan"] % len(scans)]
                robot.stamp(msg.header, t_ns)
            robot.pubs[name].publish(msg)
            count[name] += 1
        time.sleep(0.002)


def recovery_after(scales: list[tuple[float, float]], jump_wall: float, horizon: float) -> float:
    """Seconds after a jump until the scale is back to its level before it (nan: never)."""
    before = [s for w, s in scales if jump_wall - 3.0 <= w < jump_wall]
    level = 0.9 * (np.median(before) if before else 1.0)
    after = [(w, s) for w, s in scales if jump_wall <= w <= jump_wall + horizon]
    if not after:
        return float("nan")
    if all(s >= level for _, s in after):
        return 0.0
    low = next(w for w, s in after if s < level)
    back = next((w for w, s in after if w > low and s >= level), None)
    return float("nan") if back is None else back - jump_wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--jumps", type=int, default=10, help="clock jumps back, evenly spaced")
    ap.add_argument("--jump-back", type=float, default=10.0, help="seconds per jump")
    ap.add_argument("--out", type=Path, default=REPO / "out" / "soak")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    depth = load_bag(
        REPO / "bags" / "sim_living_depth",
        ["/depth/image_raw", "/depth/camera_info", "/tf_static"],
    )
    scan = load_bag(REPO / "bags" / "sim_living_scan", ["/scan", "/tf_static"])
    bags = {**depth, "/scan": scan["/scan"]}
    robot = Robot(args.jump_back)
    for mounts in depth["/tf_static"] + scan["/tf_static"]:  # the robot's sensor mounts
        robot.tf_static.publish(mounts)
    procs = [
        Process("mapper_depth", "occupancy_mapper", {"input": "depth"}, args.out),
        Process(
            "mapper_scan",
            "occupancy_mapper",
            {"input": "scan", "laser.fov": 0.0},
            args.out,
            ns="/laser",
        ),
        Process("predictor", "predictor", {"threads": 1}, args.out),
        Process("speed_governor", "speed_governor", {}, args.out),
    ]
    stop = threading.Event()
    player = threading.Thread(target=play, args=(robot, bags, stop), daemon=True)
    player.start()
    duration = 60.0 * args.minutes
    start = time.monotonic()
    jump_at = [start + duration * (k + 1) / (args.jumps + 1) for k in range(args.jumps)]
    jumps_done: list[float] = []
    minutes: list[dict] = []
    first_rss = {}
    last_cpu = {p.label: (start, cpu_seconds(p.proc.pid)) for p in procs}
    next_report = start + 60.0
    print(
        f"soak: {args.minutes:g} min, {args.jumps} jumps of {args.jump_back:g} s; "
        f"logs in {args.out}",
        flush=True,
    )
    try:
        while time.monotonic() - start < duration:
            time.sleep(0.2)
            now = time.monotonic()
            if jump_at and now >= jump_at[0]:
                jump_at.pop(0)
                robot.jump()
                jumps_done.append(now)
            dead = [p.label for p in procs if not p.alive()]
            if dead:
                print(f"soak: {', '.join(dead)} exited; see the logs in {args.out}")
                return 1
            if now >= next_report:
                next_report += 60.0
                row = report_minute(robot, procs, last_cpu, first_rss, now - start)
                minutes.append(row)
    finally:
        stop.set()
        for p in procs:
            p.stop()
    recoveries = [recovery_after(robot.scales, j, 30.0) for j in jumps_done]
    growth = (
        {p.label: minutes[-1]["rss_mib"][p.label] - first_rss[p.label] for p in procs}
        if minutes
        else {}
    )
    summary = {
        "minutes": args.minutes,
        "jumps": len(jumps_done),
        "recovery_s": recoveries,
        "rss_growth_mib": growth,
        "per_minute": minutes,
        "machine": f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}",
    }
    (args.out / "soak.json").write_text(json.dumps(summary, indent=1))
    print(
        "recovery after each jump [s]: "
        + ", ".join("never" if np.isnan(r) else f"{r:.2f}" for r in recoveries)
    )
    print("RSS growth [MiB]: " + ", ".join(f"{k} {v:+.1f}" for k, v in growth.items()))
    worst = max((r for r in recoveries if not np.isnan(r)), default=0.0)
    ok = (
        all(not np.isnan(r) for r in recoveries)
        and worst <= GRID_TIMEOUT_S + 1.0
        and all(v < 5.0 for v in growth.values())
    )
    print(
        f"targets ({'met' if ok else 'missed'}): recovery <= {GRID_TIMEOUT_S + 1.0:g} s, "
        "RSS growth < 5 MiB"
    )
    return 0


def report_minute(robot: Robot, procs, last_cpu, first_rss, elapsed: float) -> dict:
    with robot.lock:
        lat = np.array(robot.latencies) * 1e3
        robot.latencies.clear()
        diag = {k: dict(v) for k, v in robot.diag.items()}
    row: dict = {
        "t_min": round(elapsed / 60.0, 1),
        "rss_mib": {},
        "cpu_pct": {},
        "dropped": {},
        "e2e_ms": {},
    }
    for p in procs:
        rss = rss_mib(p.proc.pid)
        first_rss.setdefault(p.label, rss)
        t0, c0 = last_cpu[p.label]
        t1, c1 = time.monotonic(), cpu_seconds(p.proc.pid)
        last_cpu[p.label] = (t1, c1)
        row["rss_mib"][p.label] = round(rss, 1)
        row["cpu_pct"][p.label] = round(100.0 * (c1 - c0) / max(t1 - t0, 1e-9), 1)
    for name, values in diag.items():
        dropped = {
            k[len("dropped.") :]: int(v) for k, v in values.items() if k.startswith("dropped.")
        }
        if "skipped_grids" in values:
            dropped["skipped_grids"] = int(values["skipped_grids"])
        row["dropped"][name] = dropped
    if len(lat):
        row["e2e_ms"] = {
            q: round(float(np.percentile(lat, int(q[1:]))), 1) for q in ("p50", "p95", "p99")
        }
    unexplained = {
        n: {r: c for r, c in d.items() if r not in JUMP_REASONS} for n, d in row["dropped"].items()
    }
    print(
        f"[{row['t_min']:5.1f} min] RSS "
        + " ".join(f"{k} {v:.0f}" for k, v in row["rss_mib"].items())
        + " MiB | CPU "
        + " ".join(f"{k} {v:.0f}%" for k, v in row["cpu_pct"].items())
        + f" | e2e {row['e2e_ms']} | drops {unexplained}",
        flush=True,
    )
    return row


if __name__ == "__main__":
    sys.exit(main())
