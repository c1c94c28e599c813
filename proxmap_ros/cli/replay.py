"""``proxmap replay BAG``: publish a bag into the running ROS graph and record what comes back."""

from __future__ import annotations

import argparse
from pathlib import Path

from . import CliError, ros_init

HELP = "replay a rosbag2 bag into the live graph and record output topics into a new MCAP bag"

EPILOG = """\
timing: --rate 1 keeps the bag's timing, --rate 2 plays twice as fast, --rate 0 is lock-step
(each sensor message waits until the chain answered the previous one on the first --topics
topic: as fast as the nodes keep up, nothing lost to full queues).

clock: header stamps replay unchanged; the mapper and predictor work on them alone. The speed
governor's timeouts and ramp follow bag time when you pass --clock and start it with
--ros-args -p use_sim_time:=true (what proxmap demo does), else the wall clock.

example:
  occupancy_mapper --ros-args -p input:=depth &
  proxmap replay bags/sim_living_depth --out out/grids --topics proxmap/observed --rate 0
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EPILOG
    parser.add_argument("bag", type=Path, help="rosbag2 directory (MCAP or SQLite)")
    parser.add_argument(
        "--out", type=Path, help="new MCAP bag to record --topics into (must not exist)"
    )
    parser.add_argument(
        "--topics",
        nargs="+",
        default=[],
        metavar="TOPIC",
        help="live topics to record (the first one paces --rate 0)",
    )
    parser.add_argument(
        "--rate",
        type=float,
        default=1.0,
        help="time scale of the bag (default 1.0); 0 = lock-step, as fast as the chain answers",
    )
    parser.add_argument(
        "--remap",
        nargs="+",
        default=[],
        metavar="FROM:=TO",
        help="publish bag topic FROM as TO, e.g. /scan:=/front/scan",
    )
    parser.add_argument(
        "--play-topics", nargs="+", metavar="TOPIC", help="bag topics to publish (default: all)"
    )
    parser.add_argument(
        "--pace-input",
        metavar="TOPIC",
        help="bag topic that paces --rate 0 (default: the first LaserScan/Image topic)",
    )
    parser.add_argument(
        "--wait",
        nargs="+",
        default=None,
        metavar="TOPIC[=N]",
        help="live topics that need N (default 1) matched subscribers before publishing "
        "(default: the pace input)",
    )
    parser.add_argument("--clock", action="store_true", help="publish the bag's time on /clock")
    parser.add_argument(
        "--loop",
        type=int,
        nargs="?",
        const=0,
        default=1,
        metavar="N",
        help="play the bag N times; --loop alone repeats until Ctrl-C (the recording is kept)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=20.0,
        help="seconds to wait for subscribers and publishers to match (default 20)",
    )
    parser.add_argument(
        "--settle",
        type=float,
        default=1.0,
        help="after the last message, stop once outputs were quiet this long (default 1 s)",
    )


def _wait_spec(items) -> dict[str, int] | None:
    if items is None:
        return None
    out: dict[str, int] = {}
    for item in items:
        topic, _, count = item.partition("=")
        try:
            out[topic] = int(count) if count else 1
        except ValueError as err:
            raise CliError(f"--wait '{item}': N must be an integer") from err
    return out


def options_from_args(args: argparse.Namespace):
    from ..bag.io import normalise_topic
    from ..bag.replay import ReplayOptions, parse_remaps

    if args.rate < 0:
        raise CliError(f"--rate must be >= 0 (0 = lock-step), got {args.rate}")
    if args.loop < 0:
        raise CliError(f"--loop must be >= 0 (alone or 0 = until Ctrl-C), got {args.loop}")
    if args.out is not None and not args.topics:
        raise CliError("--out needs --topics: which live topics should be recorded?")
    wait = _wait_spec(args.wait)
    return ReplayOptions(
        rate=args.rate,
        play_topics=args.play_topics,
        remap=parse_remaps(args.remap),
        record=list(args.topics),
        pace_input=args.pace_input,
        wait_subscribers={normalise_topic(k): v for k, v in wait.items()} if wait else wait,
        discovery_timeout_s=args.timeout,
        settle_s=args.settle,
        clock=args.clock,
        loop=args.loop,
    )


def format_result(result) -> str:
    import numpy as np

    lines = ["published: " + ", ".join(f"{t} {n}" for t, n in sorted(result.published.items()))]
    if result.recorded:
        lines.append(
            "recorded:  " + ", ".join(f"{t} {n}" for t, n in sorted(result.recorded.items()))
        )
    for topic, lat in sorted(result.latencies_s.items()):
        p50, p95 = np.percentile(np.asarray(lat) * 1e3, [50, 95])
        lines.append(
            f"latency {result.pace_input} -> {topic}: p50 {p50:.1f} ms, p95 {p95:.1f} ms "
            f"(n={len(lat)})"
        )
    if result.pace_output:
        lines.append(
            f"unanswered {result.pace_input}: {result.expected_missing()}"
            + (f" ({result.pace_timeouts} lock-step timeouts)" if result.pace_timeouts else "")
        )
    if result.passes != 1:
        lines.append(f"passes: {result.passes}")
    lines.append(f"ended: {result.settled}, after {result.wall_s:.1f} s")
    if result.out is not None:
        lines.append(f"output bag: {result.out}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    import rclpy
    from tqdm import tqdm

    from ..bag.replay import BagReplayer, spinning

    options = options_from_args(args)
    ros_init()
    try:
        from rclpy.node import Node

        from ..ros.executors import StopSafeExecutor

        node = Node("proxmap_replay")
        try:
            replayer = BagReplayer(node, args.bag, args.out, options)
            if replayer.left_out_line():
                print(replayer.left_out_line())
            executor = StopSafeExecutor()
            executor.add_node(node)
            with spinning(executor), tqdm(total=replayer.total, desc="replay", unit="msg") as bar:
                result = replayer.run(bar.update)
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown()
    print(format_result(result))
    return 0
