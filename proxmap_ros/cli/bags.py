"""``proxmap bags make``: (re)write the bundled sample bags from the sample world."""

from __future__ import annotations

import argparse
from pathlib import Path

from . import CliError

HELP = "make the bundled sample bags (bags/sample_scan, bags/sample_depth)"


def _default_directory() -> Path:
    # the checkout's bags/ (this file is proxmap_ros/cli/bags.py); installed copies are read-only
    return Path(__file__).resolve().parents[2] / "bags"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION")
    make = sub.add_parser("make", help="render the sample world into rosbag2 MCAP bags",
                          description="Render the sample world (proxmap_ros.bag.samples.sample_world) into "
                                      "sample_scan (LaserScan + Odometry + cmd_vel_nav + plan) and sample_depth "
                                      "(16UC1 Image + CameraInfo + the same) plus sample_world.json.")
    make.add_argument("--out", type=Path, default=None,
                      help="directory to write into (default: the checkout's bags/)")
    make.add_argument("--force", action="store_true", help="replace existing sample bags")
    make.add_argument("--duration", type=float, default=None, help="seconds of robot motion (default 5)")


def main(args: argparse.Namespace) -> int:
    if getattr(args, "action", None) != "make":
        raise CliError("say what to do: 'proxmap bags make' (see --help)")
    import shutil

    from tqdm import tqdm

    from ..bag.samples import DEPTH_BAG, SCAN_BAG, WORLD_FILE, SampleSensors, frame_count, make_sample_bags

    directory = args.out or _default_directory()
    sensors = SampleSensors() if args.duration is None else SampleSensors(duration_s=args.duration)
    if sensors.duration_s <= 0:
        raise CliError(f"--duration must be positive, got {sensors.duration_s}")
    existing = [directory / n for n in (SCAN_BAG, DEPTH_BAG) if (directory / n).exists()]
    if existing and not args.force:
        raise CliError(f"{', '.join(map(str, existing))} already exist; pass --force to replace them")
    for path in existing:
        shutil.rmtree(path)
    (directory / WORLD_FILE).unlink(missing_ok=True)
    with tqdm(total=frame_count(sensors), desc="rendering", unit="frame") as bar:
        paths = make_sample_bags(directory, sensors=sensors, progress=bar.update)
    for name, path in paths.items():
        size = sum(f.stat().st_size for f in path.iterdir())
        print(f"{name}: {path} ({size / 1e6:.1f} MB)")
    print(f"world: {directory / WORLD_FILE}")
    from ..sim.simbags import make_sim_bags  # a scripted drive through a simulator test room
    for name, path in make_sim_bags(directory, force=args.force).items():
        print(f"simulator {name}: {path}")
    return 0
