"""``proxmap bags make``: (re)write the bundled simulator bags (``proxmap_ros.sim.simbags``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..sim.depth_sensor import DEPTH_SENSORS
from . import CliError

HELP = "make the bundled simulator bags (bags/sim_living_scan, bags/sim_living_depth)"


def _default_directory() -> Path:
    # the checkout's bags/ (this file is proxmap_ros/cli/bags.py); installed copies are read-only
    return Path(__file__).resolve().parents[2] / "bags"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION")
    make = sub.add_parser(
        "make",
        help="render a scripted drive through a simulator test room into rosbag2 MCAP bags",
        description="Drive a planned path through living test room 21 "
        "(proxmap_ros.sim.simbags.make_sim_bags) and write sim_living_scan "
        "(LaserScan + Odometry + cmd_vel_nav + plan), sim_living_depth "
        "(16UC1 Image + CameraInfo + the same), sim_living_truth.npz (the "
        "occupancy_mapper's counts and the three-view targets per frame) and "
        "sim_living_world.json.",
    )
    make.add_argument(
        "--out",
        type=Path,
        default=None,
        help="directory to write into (default: the checkout's bags/)",
    )
    make.add_argument("--force", action="store_true", help="replace existing bags")
    make.add_argument(
        "--duration", type=float, default=None, help="seconds of robot motion (default 10)"
    )
    make.add_argument(
        "--depth-sensor",
        choices=DEPTH_SENSORS,
        default="ideal",
        help="ideal: the renderer's exact depth (the bundled bags); realistic: a RealSense / "
        "OAK-D class camera (range noise growing with distance, disparity quantisation, no "
        "reading beyond 0.3-6 m, at depth edges and on dark surfaces: sim/depth_sensor.py)",
    )
    make.add_argument(
        "--name",
        default=None,
        help="bag name prefix (default sim_living; sim_living_real with --depth-sensor realistic, "
        "so that the bundled bags are not replaced)",
    )


def main(args: argparse.Namespace) -> int:
    if getattr(args, "action", None) != "make":
        raise CliError("say what to do: 'proxmap bags make' (see --help)")
    from tqdm import tqdm

    from ..sim.simbags import SimBagSettings, frame_count, make_sim_bags

    values: dict = {"depth_sensor": args.depth_sensor}
    if args.duration is not None:
        values["duration_s"] = args.duration
    if args.name or args.depth_sensor != "ideal":
        values["name"] = args.name or f"{SimBagSettings().name}_real"
    settings = SimBagSettings(**values)
    if not settings.duration_s > 0:
        raise CliError(f"--duration must be positive, got {settings.duration_s}")
    directory = args.out or _default_directory()
    # BagError if they exist
    with tqdm(total=frame_count(settings), desc="rendering", unit="frame") as bar:
        paths = make_sim_bags(directory, settings, progress=bar.update, force=args.force)
    for name, path in paths.items():
        size = (
            sum(f.stat().st_size for f in path.iterdir()) if path.is_dir() else path.stat().st_size
        )
        print(f"{name}: {path} ({size / 1e6:.1f} MB)")
    return 0
