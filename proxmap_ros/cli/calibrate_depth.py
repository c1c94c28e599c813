"""``proxmap calibrate-depth BAG``: the depth camera's height, pitch and roll from the floor it
sees.

A wrong mount turns the floor into obstacles without a word (``core.floor_plane`` says how much),
so before fine-tuning or driving on a depth bag, fit the floor: RANSAC per frame on an evenly
spread sample of the bag's frames (``--frames``), the median over the frames whose floor holds
enough of their points, printed as occupancy_mapper parameters and as a YAML snippet. Yaw, x and
y cannot be seen from a floor and are left to the user. Reads the bag file itself (rosbags'
typestore): no ROS graph, no rclpy.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from . import CliError

HELP = (
    "fit the floor plane in a depth bag: camera height, pitch and roll as occupancy_mapper "
    "parameters"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "bag", type=Path, help="rosbag2 directory with a depth Image topic and its CameraInfo"
    )
    parser.add_argument(
        "--image-topic",
        metavar="TOPIC",
        help="depth image topic (default /depth/image_raw, else the bag's first Image topic)",
    )
    parser.add_argument(
        "--camera-info-topic",
        metavar="TOPIC",
        help="CameraInfo topic (default: beside the image topic, else the bag's first)",
    )
    parser.add_argument(
        "--frames", type=int, default=30, help="frames to fit, spread over the bag (default 30)"
    )
    parser.add_argument(
        "--stride", type=int, default=4, help="use every N-th pixel row and column (default 4)"
    )
    parser.add_argument(
        "--inlier",
        type=float,
        default=0.02,
        metavar="M",
        help="RANSAC inlier distance in metres (default 0.02)",
    )
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the result as JSON")


def calibrate_bag(
    bag: Path,
    image_topic: str | None = None,
    info_topic: str | None = None,
    frames: int = 30,
    stride: int = 4,
    inlier_m: float = 0.02,
    seed: int = 0,
) -> dict[str, Any]:
    """The mount the floor of ``bag`` implies (``core.floor_plane.combine_fits``), with the topics,
    the image size and the bag's own ``/tf_static`` mount for the image frame where it has one."""
    import numpy as np

    from ..bag.frames import static_tree
    from ..bag.io import BagReader, typestore
    from ..core.depth_image import decode_depth_message
    from ..core.errors import InputRejected
    from ..core.floor_plane import FloorFit, combine_fits, fit_floor, optical_points
    from ..core.tf_tree import camera_mount
    from .demo import input_topics

    with BagReader(bag) as reader:
        topics = reader.topics
    image_t, info_t = input_topics(topics, "depth", image_topic, info_topic)
    n_images = topics[image_t].count
    if n_images == 0:
        raise CliError(f"bag '{bag}': {image_t} has no messages")
    wanted = set(np.linspace(0, n_images - 1, min(frames, n_images)).round().astype(int).tolist())
    store = typestore()
    rng = np.random.default_rng(seed)
    info = None  # the latest CameraInfo
    fits: list[FloorFit] = []
    refused: dict[str, int] = {}
    frame_id: str | None = None
    size: tuple[int, int] | None = None
    with BagReader(bag) as reader:
        k = -1
        for m in reader.messages([image_t, info_t]):
            if m.topic == info_t:
                info = store.deserialize_cdr(m.data, m.msgtype)
                continue
            k += 1
            if k not in wanted:
                continue
            if info is None:
                refused["camera_info_missing"] = refused.get("camera_info_missing", 0) + 1
                continue
            img = store.deserialize_cdr(m.data, m.msgtype)
            frame_id, size = img.header.frame_id, (int(img.width), int(img.height))
            try:
                depth, (fx, fy, cx, cy) = decode_depth_message(img, info)
            except InputRejected as err:
                refused[err.reason] = refused.get(err.reason, 0) + 1
                continue
            fit = fit_floor(
                optical_points(depth, fx, fy, cx, cy, stride=stride), rng, inlier_m=inlier_m
            )
            if fit is not None:
                fits.append(fit)
    result: dict[str, Any] = {
        "bag": str(bag),
        "image_topic": image_t,
        "camera_info_topic": info_t,
        "image_size": size,
        "frame_id": frame_id,
        "frames_tried": len(wanted),
        "refused": refused,
        **combine_fits(fits),
    }
    t = static_tree(bag).lookup("base_link", frame_id) if frame_id else None
    if t is not None:
        result["tf_static"] = camera_mount(t)
    return result


def main(args: argparse.Namespace) -> int:
    if not args.bag.exists():
        raise CliError(f"bag '{args.bag}' does not exist")
    if args.frames < 1 or args.stride < 1 or not args.inlier > 0:
        raise CliError("--frames and --stride must be at least 1, --inlier positive")
    r = calibrate_bag(
        args.bag, args.image_topic, args.camera_info_topic, args.frames, args.stride, args.inlier
    )
    if args.json:
        args.json.write_text(json.dumps(r, indent=1) + "\n")
    if not r.get("frames_used"):
        raise CliError(
            f"bag '{args.bag}': no floor plane found in the {r['frames_tried']} frames tried on "
            f"{r['image_topic']}"
            + (f" (refused: {r['refused']})" if r["refused"] else "")
            + "; is the floor in view?"
        )
    print(format_result(r))
    return 0


def read_camera_mount(path: Path) -> dict[str, float]:
    """The camera mount (``z``, ``pitch``, ``roll``) of a ``--json`` result of this command, for
    the bag tools' ``--camera-mount``; one ``CliError`` line for a file that is not one."""
    try:
        r = json.loads(Path(path).read_text())
        mount = {"z": float(r["height"]), "pitch": float(r["pitch"]), "roll": float(r["roll"])}
    except FileNotFoundError as err:
        raise CliError(f"--camera-mount '{path}' does not exist") from err
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise CliError(
            f"--camera-mount '{path}' is not a 'proxmap calibrate-depth --json' result with a "
            f"floor fit (height, pitch, roll): {type(err).__name__}: {err}"
        ) from err
    if not all(math.isfinite(v) for v in mount.values()):
        raise CliError(f"--camera-mount '{path}': the fit is not finite ({mount})")
    return mount


def format_result(r: dict[str, Any]) -> str:
    deg = math.degrees
    w, h = r["image_size"]
    lines = [
        f"calibrate-depth: {r['bag']}: floor found in {r['frames_used']} of {r['frames_tried']} "
        "frames of "
        f"{r['image_topic']} ({w}x{h}, frame {r['frame_id']}; median "
        f"{100 * r['inlier_fraction']:.0f}% of "
        "the points on it)",
        f"  camera height {r['height']:.3f} m (+- {r['height_mad']:.3f}), pitch "
        f"{deg(r['pitch']):.2f} deg "
        f"(+- {deg(r['pitch_mad']):.2f}; positive looks down), roll {deg(r['roll']):.2f} deg "
        f"(+- {deg(r['roll_mad']):.2f})",
        "  yaw, x and y are not observable from the floor: keep yours",
        "occupancy_mapper parameters:",
        f"  --ros-args -p camera.z:={r['height']:.3f} -p camera.pitch:={r['pitch']:.4f} "
        f"-p camera.roll:={r['roll']:.4f}",
        "YAML:",
        "occupancy_mapper:",
        "  ros__parameters:",
        f"    camera.z: {r['height']:.3f}",
        f"    camera.pitch: {r['pitch']:.4f}",
        f"    camera.roll: {r['roll']:.4f}",
    ]
    tf = r.get("tf_static")
    if tf:
        off = (
            abs(tf["z"] - r["height"]) > 0.05
            or abs(tf["pitch"] - r["pitch"]) > math.radians(2)
            or abs(tf["roll"] - r["roll"]) > math.radians(2)
        )
        lines.append(
            f"the bag's /tf_static mounts {r['frame_id']} at height {tf['z']:.3f} m, pitch "
            f"{deg(tf['pitch']):.2f} deg, roll {deg(tf['roll']):.2f} deg"
            + (
                "; it DISAGREES with the floor, and the mapper takes /tf_static over these "
                "parameters "
                "(fix the robot's URDF, or run the mapper with use_tf_static:=false)"
                if off
                else "; it agrees with the floor"
            )
        )
    return "\n".join(lines)
