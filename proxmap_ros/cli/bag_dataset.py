"""``proxmap bag-dataset BAG... --out DIR``: self-supervised training pairs from your own laser or
depth bags (which one, from the bags' topics: ``bag.sensor_frames``)."""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path

from ..inputs import LASER_FOV_DEG, PAPER_LASER_FOV_DEG, PROFILES, laser_fov_model
from . import CliError

HELP = (
    "training pairs (input grid, motion ground truth) from your own laser or depth bags, split by "
    "time or by whole bags"
)

EPILOG = f"""\
writes DIR/train, DIR/val and DIR/test in the dataset format (data.shards), then fine-tune with
  proxmap train --init models/{PROFILES["scan"].model_file} --data DIR --out runs/mine
(a depth bag: --init models/{PROFILES["depth"].model_file}; --data DIR takes DIR/train and DIR/val)
and score with proxmap evaluate --data DIR/test or proxmap bag-eval.

leave buildings out: --whole SPLIT=NAME,... puts the named bags (by directory name or path) into
one split whole, the others are split by time; --whole SPLIT alone puts every bag there, e.g.
  proxmap bag-dataset intel aces fhw orebro --whole train=aces --whole val=fhw \\
      --whole test=orebro --out DIR      # intel split by time
  proxmap bag-dataset orebro --whole test --out DIR
The manifests list which bags (sha256) went into which split (split_bags).
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.epilog = EPILOG
    parser.add_argument(
        "bags",
        nargs="+",
        type=Path,
        help="rosbag2 directories with odometry or /tf and a LaserScan topic, or a depth Image "
        "(16UC1 or 32FC1) with its CameraInfo",
    )
    parser.add_argument(
        "--out", type=Path, required=True, help="output folder (train/, val/, test/)"
    )
    parser.add_argument(
        "--input",
        choices=tuple(PROFILES),
        help="the bags' sensor (default: scan where a bag has a LaserScan topic, else depth)",
    )
    parser.add_argument(
        "--topic",
        help="LaserScan topic (default /scan) or depth Image topic (default /depth/image_raw); "
        "else the bag's first of the type",
    )
    parser.add_argument(
        "--camera-mount",
        type=Path,
        metavar="FILE",
        help="depth bags: the camera height, pitch and roll of 'proxmap calibrate-depth BAG "
        "--json FILE', used instead of the bag's /tf_static",
    )
    parser.add_argument(
        "--fov",
        type=float,
        default=LASER_FOV_DEG,
        help="laser input field of view in degrees, as the mapper's laser.fov (default: the "
        f"chain's, {LASER_FOV_DEG:g} = every beam, proxmap_ros/inputs.py; "
        f"{PAPER_LASER_FOV_DEG:g} = the paper's crop)",
    )
    parser.add_argument(
        "--train-fraction",
        type=float,
        default=0.7,
        help="first part of each drive for training (default 0.7)",
    )
    parser.add_argument(
        "--val-fraction",
        type=float,
        default=0.15,
        help="last part of the training part held out for validation (default 0.15)",
    )
    parser.add_argument(
        "--exclusion",
        type=float,
        default=1.0,
        metavar="M",
        help="drop test frames within M metres of any training/validation pose (default 1.0)",
    )
    parser.add_argument(
        "--spacing",
        type=float,
        default=0.2,
        metavar="M",
        help="keep a training/validation frame after M metres of travel (default 0.2) ...",
    )
    parser.add_argument(
        "--turn",
        type=float,
        default=15.0,
        metavar="DEG",
        help="... or DEG degrees of turning since the last kept one (default 15; 0 and 0: keep "
        "all)",
    )
    parser.add_argument(
        "--ahead",
        type=float,
        default=2.0,
        metavar="M",
        help="ground truth: frames up to M m ahead (default 2; depth bags also take the frames "
        "up to 1 m behind)",
    )
    parser.add_argument(
        "--lateral",
        type=float,
        default=0.45,
        metavar="M",
        help="ground truth: frames within M m and 45 degrees of the pose (default 0.45)",
    )
    parser.add_argument(
        "--whole",
        action="append",
        default=[],
        metavar="SPLIT[=BAG,...]",
        help="put whole bags into one split (train, val or test): the named bags (directory "
        "name or path as given), or every bag when none is named; repeatable; the rest are "
        "split by time",
    )
    parser.add_argument("--force", action="store_true", help="replace a dataset already in --out")


def whole_assignment(specs: list[str], bags: list[Path]) -> list[str | None]:
    """Per bag, the split it goes into whole (``--whole``), or None for the time split; a
    CliError names a bad split, a name matching no bag and a bag given two splits."""
    from ..bag.dataset import SPLITS

    out: list[str | None] = [None] * len(bags)
    for spec in specs:
        part, _, names = spec.partition("=")
        part = part.strip()
        if part not in SPLITS:
            raise CliError(
                f"--whole {spec!r}: the split must be one of {', '.join(SPLITS)}, not {part!r}"
            )
        wanted = [n.strip() for n in names.split(",") if n.strip()] if names else None
        if wanted is None:
            chosen = list(range(len(bags)))
        else:
            chosen = []
            for name in wanted:
                hits = [
                    k
                    for k, bag in enumerate(bags)
                    if name in (str(bag), bag.name, str(bag).rstrip("/"))
                ]
                if not hits:
                    raise CliError(
                        f"--whole {spec!r}: no bag named {name!r} (bags: "
                        f"{', '.join(b.name for b in bags)})"
                    )
                chosen += hits
        for k in chosen:
            if out[k] is not None and out[k] != part:
                raise CliError(f"--whole: bag {bags[k]} is put into both {out[k]} and {part}")
            out[k] = part
    return out


def main(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from ..bag.dataset import SplitSettings, write_bag_dataset
    from ..bag.io import BagReader
    from ..bag.sensor_frames import preflight_frames, truth_settings
    from .calibrate_depth import read_camera_mount

    if (
        any((args.out / s / "manifest.json").exists() for s in ("train", "val", "test"))
        and not args.force
    ):
        raise CliError(f"{args.out} already holds a bag dataset; pass --force to replace it")
    try:
        split = SplitSettings(
            args.train_fraction,
            args.val_fraction,
            args.exclusion,
            args.spacing,
            math.radians(args.turn),
        )
    except ValueError as err:
        raise CliError(str(err)) from err
    if not 0 <= args.fov <= 360:
        raise CliError(f"--fov must be in [0, 360] degrees, got {args.fov}")
    mount = read_camera_mount(args.camera_mount) if args.camera_mount else None
    whole = whole_assignment(args.whole, list(args.bags))
    total = 0
    sensors: set[str] = set()
    for bag in args.bags:  # every bag checked before any work (BagError: one line)
        found, topic, _ = preflight_frames(bag, args.input, args.topic)
        sensors.add(found)
        with BagReader(bag) as reader:
            total += reader.topics[topic].count
    sensor = sensors.pop() if len(sensors) == 1 else None  # mixed: write_bag_dataset says so
    if mount and sensor != "depth":
        raise CliError("--camera-mount applies to depth bags only")
    try:
        truth = truth_settings(sensor or "scan", ahead_m=args.ahead, lateral_m=args.lateral)
    except ValueError as err:
        raise CliError(str(err)) from err
    unit = "scan" if sensor == "scan" else "frame"
    with tqdm(total=2 * total, desc="bag-dataset", unit=unit) as bar:
        summary = write_bag_dataset(
            args.bags,
            args.out,
            topic=args.topic,
            fov=laser_fov_model(args.fov),
            split=split,
            truth=truth,
            overwrite=args.force,
            progress=bar.update,
            sensor=sensor,
            mount=mount,
            command=" ".join(shlex.quote(a) for a in ["proxmap", *sys.argv[1:]]),
            whole=whole,
        )
    (args.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    for rec in summary["bags"]:
        t = rec["truth"]
        how = "split by time" if rec["assignment"] == "time" else f"whole into {rec['assignment']}"
        print(
            f"{rec['path']} (sha256 {rec['sha256'][:12]}, {how}): {rec['scans']} {unit}s on "
            f"{rec['topic']}, "
            f"{rec['usable']} with usable ground truth; mount {rec['mount']}; poses from "
            f"{rec['poses']}"
        )
        print(
            f"  truth knows {100 * t['truth_known_fraction'].get('mean', 0):.1f}% of the grid on "
            "average "
            f"(input {100 * t.get('input_known_fraction', {}).get('mean', 0):.1f}%), "
            f"{t['views_per_frame'].get('mean', 0):.1f} views per frame"
        )
        p = rec["pairs"]
        print(
            f"  pairs: train {p['train']}, val {p['val']}, test {p['test']} "
            f"({p['excluded']} test frames within {args.exclusion:g} m of a training pose "
            "dropped; "
            f"{p['thinned']} train/val frames within {args.spacing:g} m and {args.turn:g} deg of "
            "the last kept)"
        )
    print(f"wrote {args.out}/train, val, test in {summary['seconds']:.0f} s")
    return 0
