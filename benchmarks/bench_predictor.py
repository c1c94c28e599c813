"""End to end: LaserScan in -> ``proxmap/predicted`` out, through occupancy_mapper and predictor.

Both nodes run as their own processes from their console scripts, pinned to ``--cores`` CPUs, as
on a robot; this script plays a laser driver (the bundled bag's scans, re-stamped, looped) at a
fixed rate and times each scan's publish to the arrival of the predicted grid with its stamp.

Phases:
1. ``--rate`` (10 Hz) for ``--duration`` (60 s): p50/p95 latency, grids skipped by the predictor
   (from its /diagnostics), grids lost anywhere, RSS of both nodes at start and end.
2. a sweep of higher rates (``--sweep``, ``--sweep-duration`` each): the highest input rate with
   no skipped and no lost grid.

Targets (default model, 2 CPU cores): p50 <= 50 ms, p95 <= 80 ms at 10 Hz, zero skipped
over 60 s, memory steady.

    .venv/bin/python benchmarks/bench_predictor.py [--duration 60] [--model models/proxmap.pt]
    .venv/bin/python benchmarks/bench_predictor.py --duration 600 --sweep ''   # memory over 10 min

Without a trained default model, ``--fresh`` times an untrained network of the default
architecture (``build_model`` defaults); weights do not change the cost.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
P50_TARGET_MS = 50.0
P95_TARGET_MS = 80.0

# Isolate this run's ROS graph before rclpy is imported (children inherit it).
os.environ.setdefault("ROS_DOMAIN_ID", str(random.randint(100, 200)))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")


def rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status", encoding="utf-8") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def console_script(name: str) -> str:
    candidate = Path(sys.executable).parent / name
    found = str(candidate) if candidate.exists() else shutil.which(name)
    if not found:
        sys.exit(f"bench_predictor: console script '{name}' not found (pip install -e . first)")
    return found


class NodeProcess:
    def __init__(
        self, name: str, params: dict, cores: set[int], log: Path, ros_args: tuple[str, ...] = ()
    ):
        args = [console_script(name), "--ros-args", *ros_args]
        for k, v in params.items():
            args += ["-p", f"{k}:={str(v).lower() if isinstance(v, bool) else v}"]
        self.name = name
        self.log = log
        self._out = open(log, "w", encoding="utf-8")
        self.proc = subprocess.Popen(
            args,
            stdout=self._out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            preexec_fn=lambda: os.sched_setaffinity(0, cores),
        )

    def check_alive(self) -> None:
        if self.proc.poll() is not None:
            sys.exit(
                f"bench_predictor: {self.name} exited "
                f"({self.proc.returncode}):\n{self.log.read_text()}"
            )

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._out.close()


def load_scans(bag: Path):
    from proxmap_ros.bag.codec import deserialize
    from proxmap_ros.bag.io import BagReader

    with BagReader(bag) as reader:
        return [deserialize(m.data, m.msgtype) for m in reader.messages(["/scan"])]


class Driver:
    """The benchmark's own node: publishes scans, times predicted grids, reads the predictor's
    diagnostics."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import OccupancyGrid
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import LaserScan

        rclpy.init()
        self.node = rclpy.create_node("bench_predictor")
        self.pub = self.node.create_publisher(LaserScan, "scan", qos_profile_sensor_data)
        self._lock = threading.Lock()
        self.sent: dict[int, float] = {}
        self.latencies: list[float] = []
        self.received = 0
        self.diagnostics: dict[str, str] = {}
        self.node.create_subscription(OccupancyGrid, "proxmap/predicted", self._on_predicted, 50)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 50)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def _on_predicted(self, msg) -> None:
        now = time.perf_counter()
        key = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self._lock:
            sent = self.sent.pop(key, None)
            if sent is not None:
                self.latencies.append(now - sent)
                self.received += 1

    def _on_diagnostics(self, msg) -> None:
        for status in msg.status:
            if status.name == "predictor":
                with self._lock:
                    self.diagnostics = {kv.key: kv.value for kv in status.values}

    def wait_for_chain(self, timeout: float, processes) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for p in processes:
                p.check_alive()
            if (
                self.pub.get_subscription_count() >= 1
                and self.node.count_publishers("proxmap/predicted") >= 1
                and "skipped_grids" in self.diagnostics
            ):
                return
            time.sleep(0.1)  # waiting for other processes to come up; nothing to spin on here
        sys.exit(
            "bench_predictor: the mapper/predictor chain did not come up within "
            f"{timeout:.0f} s (scan subscribers {self.pub.get_subscription_count()}, predicted "
            f"publishers {self.node.count_publishers('proxmap/predicted')}, predictor diagnostics "
            f"{'seen' if self.diagnostics else 'not seen'})"
        )

    def skipped(self) -> int:
        with self._lock:
            return int(self.diagnostics.get("skipped_grids", "0"))

    def run(self, scans, rate: float, duration: float, on_progress=None) -> dict:
        """Publish at ``rate`` for ``duration``; returns latencies (s), sent, received, skipped,
        lost."""
        with self._lock:
            self.latencies, self.received, self.sent = [], 0, {}
        skipped0 = self.skipped()
        period = 1.0 / rate
        n = max(1, int(round(duration * rate)))
        start = time.perf_counter()
        for k in range(n):
            target = start + k * period
            delay = target - time.perf_counter()
            if delay > 0:
                time.sleep(delay)  # the driver's own clock
            scan = scans[k % len(scans)]
            stamp_ns = time.time_ns()
            scan.header.stamp.sec, scan.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            with self._lock:
                self.sent[stamp_ns] = time.perf_counter()
            self.pub.publish(scan)
            if on_progress is not None:
                on_progress()
        # let the last answers and one diagnostics period arrive
        deadline = time.perf_counter() + 3.0
        while time.perf_counter() < deadline:
            with self._lock:
                if not self.sent:
                    break
            time.sleep(0.01)
        time.sleep(1.2)
        skipped = self.skipped() - skipped0
        with self._lock:
            return {
                "latencies": list(self.latencies),
                "sent": n,
                "received": self.received,
                "skipped": skipped,
                "lost": len(self.sent),
                "diag": dict(self.diagnostics),
            }

    def close(self) -> None:
        import rclpy

        self.executor.shutdown(timeout_sec=5)
        self.node.destroy_node()
        rclpy.try_shutdown()


def percentiles_ms(latencies):
    import numpy as np

    if not latencies:
        return float("nan"), float("nan")
    a = 1e3 * np.asarray(latencies)
    return float(np.percentile(a, 50)), float(np.percentile(a, 95))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--duration", type=float, default=60.0, help="seconds at --rate (default 60)"
    )
    parser.add_argument(
        "--rate", type=float, default=10.0, help="input rate of the main phase [Hz]"
    )
    parser.add_argument(
        "--sweep",
        default="15,20,25,30,40,50",
        help="comma-separated higher rates to try for the highest sustained rate ('' = none)",
    )
    parser.add_argument(
        "--sweep-duration", type=float, default=10.0, help="seconds per sweep rate"
    )
    parser.add_argument(
        "--model", default=None, help="model file (default: the packaged models/proxmap.pt)"
    )
    parser.add_argument(
        "--fresh",
        action="store_true",
        help="time an untrained network of the default architecture instead of a trained model",
    )
    parser.add_argument(
        "--cores", type=int, default=2, help="CPUs the nodes are pinned to (default 2)"
    )
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="the predictor's threads parameter (default 1: on 2 shared cores more threads only "
        "contend)",
    )
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda", "auto"))
    parser.add_argument(
        "--backend",
        default="torch",
        choices=("torch", "onnxruntime"),
        help="the predictor's backend parameter",
    )
    parser.add_argument(
        "--bag", default=str(REPO / "bags" / "sim_living_scan"), help="bag whose /scan is played"
    )
    args = parser.parse_args(argv)

    from tqdm import tqdm

    from proxmap_ros.nodes.predictor import default_model_path

    available = sorted(os.sched_getaffinity(0))
    cores = set(available[: args.cores])
    work = Path(tempfile.mkdtemp(prefix="bench_predictor_"))
    if args.fresh:
        from proxmap_ros.learning.checkpoint import save_checkpoint
        from proxmap_ros.learning.variants import build_model

        model = save_checkpoint(
            work / "fresh.pt", *build_model("proxmap", name="fresh-default-arch")
        )
    else:
        model = Path(args.model) if args.model else default_model_path()
        if not model.is_file():
            print(
                f"bench_predictor: model '{model}' does not exist; pass --model or --fresh",
                file=sys.stderr,
            )
            return 2
    scans = load_scans(Path(args.bag))
    print(
        f"model {model}; {len(scans)} scans from {args.bag}; nodes pinned to CPUs {sorted(cores)} "
        f"of {os.cpu_count()}; predictor threads {args.threads}; ROS_DOMAIN_ID "
        f"{os.environ['ROS_DOMAIN_ID']}"
    )

    mapper = NodeProcess("occupancy_mapper", {"input": "scan"}, cores, work / "mapper.log")
    predictor = NodeProcess(
        "predictor",
        {
            "model": str(model),
            "device": args.device,
            "threads": args.threads,
            "backend": args.backend,
        },
        cores,
        work / "predictor.log",
    )
    driver = None
    rows = []
    try:
        driver = Driver()
        driver.wait_for_chain(120.0, [mapper, predictor])
        driver.run(scans, args.rate, 2.0)  # warm the whole chain (discovery, first allocations)
        rss_start = (rss_mib(mapper.proc.pid), rss_mib(predictor.proc.pid))
        total = int(round(args.duration * args.rate))
        # (seconds into the run, predictor RSS MiB), 10 samples
        trace: list[tuple[float, float]] = []

        def progress(bar=None):
            bar.update()
            if bar.n % max(1, total // 10) == 0:
                trace.append((bar.n / args.rate, rss_mib(predictor.proc.pid)))

        with tqdm(total=total, desc=f"{args.rate:g} Hz", unit="scan", leave=False) as bar:
            main_phase = driver.run(
                scans, args.rate, args.duration, on_progress=lambda: progress(bar)
            )
        rss_end = (rss_mib(mapper.proc.pid), rss_mib(predictor.proc.pid))
        rows.append((args.rate, main_phase))
        sustained = args.rate if main_phase["skipped"] == 0 and main_phase["lost"] == 0 else None
        for rate in [float(r) for r in args.sweep.split(",") if r.strip()]:
            predictor.check_alive()
            with tqdm(
                total=int(round(args.sweep_duration * rate)),
                desc=f"{rate:g} Hz",
                unit="scan",
                leave=False,
            ) as bar:
                phase = driver.run(scans, rate, args.sweep_duration, on_progress=bar.update)
            rows.append((rate, phase))
            if phase["skipped"] == 0 and phase["lost"] == 0:
                sustained = rate if sustained is None or rate > sustained else sustained
            else:
                break  # higher rates only skip more
    finally:
        if driver is not None:
            driver.close()
        predictor.stop()
        mapper.stop()

    diag = main_phase["diag"]
    print(
        f"\nend to end LaserScan -> proxmap/predicted, model {diag.get('model', '?')} on "
        f"{diag.get('device', '?')} "
        f"with {diag.get('backend', '?')}; load average at the end {os.getloadavg()[0]:.2f} "
        f"(other processes compete for the {len(cores)} CPUs)"
    )
    print(
        f"{'rate Hz':>8} {'sent':>6} {'out':>6} {'skipped':>8} {'lost':>5} {'p50 ms':>8} "
        f"{'p95 ms':>8}"
    )
    for rate, phase in rows:
        p50, p95 = percentiles_ms(phase["latencies"])
        print(
            f"{rate:8g} {phase['sent']:6d} {phase['received']:6d} {phase['skipped']:8d} "
            f"{phase['lost'] - phase['skipped']:5d} "
            f"{p50:8.1f} {p95:8.1f}"
        )
    p50, p95 = percentiles_ms(main_phase["latencies"])
    print(
        f"\nat {args.rate:g} Hz for {args.duration:g} s: p50 {p50:.1f} ms (target <= "
        f"{P50_TARGET_MS:g}), "
        f"p95 {p95:.1f} ms (target <= {P95_TARGET_MS:g}), skipped {main_phase['skipped']}, "
        f"lost {main_phase['lost'] - main_phase['skipped']}"
    )
    print(
        f"predictor's own figures: inference p50 {diag.get('inference_p50_ms')} ms, p95 "
        f"{diag.get('inference_p95_ms')} ms; receive->publish p50 {diag.get('processing_p50_ms')} "
        "ms, "
        f"p95 {diag.get('processing_p95_ms')} ms"
    )
    print(
        f"highest sustained rate without skipping: "
        f"{'none of the rates tried' if sustained is None else f'{sustained:g} Hz'}"
        f" (tried {', '.join(f'{r:g}' for r, _ in rows)} Hz)"
    )
    print(
        f"RSS mapper {rss_start[0]:.1f} -> {rss_end[0]:.1f} MiB, predictor {rss_start[1]:.1f} -> "
        f"{rss_end[1]:.1f} MiB over {args.duration:g} s"
    )
    print(
        "predictor RSS during the run: "
        + ", ".join(f"{t:.0f} s {m:.1f}" for t, m in trace)
        + " MiB"
    )
    ok = p50 <= P50_TARGET_MS and p95 <= P95_TARGET_MS and main_phase["skipped"] == 0
    print("targets met" if ok else "targets NOT met")
    with contextlib.suppress(OSError):
        shutil.rmtree(work)
    return 0


if __name__ == "__main__":
    sys.exit(main())
