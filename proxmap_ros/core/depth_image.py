"""A depth image's payload and its CameraInfo, decoded and checked before any back-projection.

Both arrive from drivers that disagree on conventions (16UC1 millimetres or 32FC1 metres, 0 or
NaN for "no reading", padded rows) or are simply wrong (an all-zero K from an uncalibrated
camera), so every refusal here is an ``InputRejected`` with a reason the mapper counts.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .errors import InputRejected

__all__ = [
    "ENCODINGS",
    "FOCAL_LENGTH_RANGE_PX",
    "check_camera_info",
    "check_image_size",
    "check_intrinsics",
    "decode_depth_image",
    "decode_depth_message",
]

ENCODINGS = ("16UC1", "32FC1")

_MM_TO_M = np.float32(0.001)


def decode_depth_image(
    data: Any,  # the message's bytes-like data, or an array of it
    encoding: str,
    height: int,
    width: int,
    step: int,
    is_bigendian: bool,
) -> np.ndarray:
    """A sensor_msgs/Image payload as (height, width) float32 metres, NaN where invalid.

    16UC1 is millimetres with 0 = no reading; 32FC1 is metres with NaN/+-inf = no reading
    (REP-118), and 0 or negative metres, which some drivers write for "no reading", too.
    ``step`` (bytes per row, may include padding) and the byte order are honoured.
    """
    if encoding not in ENCODINGS:
        raise InputRejected(
            "encoding",
            f"depth encoding {encoding!r} is not supported (use {' or '.join(ENCODINGS)})",
        )
    bpp = 2 if encoding == "16UC1" else 4
    height, width, step = int(height), int(width), int(step)
    if height <= 0 or width <= 0:
        raise InputRejected("image_size", f"image is {width}x{height}")
    if step < width * bpp:
        raise InputRejected(
            "image_size", f"step {step} is shorter than a row of {width} {encoding} pixels"
        )
    buf = (
        np.frombuffer(data, dtype=np.uint8)
        if not isinstance(data, np.ndarray)
        else data.reshape(-1).view(np.uint8)
    )
    if buf.size < height * step:
        raise InputRejected(
            "image_size",
            f"{buf.size} bytes of data for a {width}x{height} image "
            f"with step {step} (needs {height * step})",
        )
    order = ">" if is_bigendian else "<"
    dtype = np.dtype(f"{order}u2" if bpp == 2 else f"{order}f4")
    pixels = np.ndarray((height, width), dtype=dtype, buffer=buf, offset=0, strides=(step, bpp))
    if bpp == 2:
        depth = pixels.astype(np.float32)
        depth *= _MM_TO_M
        depth[pixels == 0] = np.nan
        return depth
    depth = pixels.astype(np.float32)
    # zero or negative depth is no measurement either (several drivers write 0 for "no reading")
    depth[~(depth > 0.0) | (depth == np.inf)] = np.nan
    return depth


#: focal lengths a real camera can have, in pixels. Below 1 px a pixel spans more than 45 degrees
#: (fx = 1e-30 sends every ray off to infinity: an all-unknown grid without a word); above 1e6 px
#: a 640-pixel image would see less than 0.04 degrees. Outside this, K is garbage, not a lens.
FOCAL_LENGTH_RANGE_PX = (1.0, 1e6)


Intrinsics = tuple[float, float, float, float]


def check_intrinsics(k: ArrayLike) -> Intrinsics:
    """(fx, fy, cx, cy) of a CameraInfo K, or InputRejected('camera_info') if no camera has it."""
    return check_camera_info(k, 0, 0, 0, 0)


def check_camera_info(
    k: ArrayLike, width: int, height: int, image_width: int, image_height: int
) -> Intrinsics:
    """(fx, fy, cx, cy) from CameraInfo K (row-major 3x3), checked against the image it serves.

    A CameraInfo whose width/height are 0 (unset by some drivers) is not checked for size.
    """
    m = np.asarray(k, dtype=np.float64).ravel()
    if m.size != 9 or not np.isfinite(m).all():
        raise InputRejected("camera_info", f"K must be 9 finite numbers, got {m.size} values")
    fx, fy, cx, cy = float(m[0]), float(m[4]), float(m[2]), float(m[5])
    if fx <= 0.0 or fy <= 0.0:
        raise InputRejected(
            "camera_info",
            f"focal lengths fx={fx}, fy={fy} must be positive "
            "(an all-zero K means the camera is uncalibrated)",
        )
    if not (
        FOCAL_LENGTH_RANGE_PX[0] <= fx <= FOCAL_LENGTH_RANGE_PX[1]
        and FOCAL_LENGTH_RANGE_PX[0] <= fy <= FOCAL_LENGTH_RANGE_PX[1]
    ):
        raise InputRejected(
            "camera_info",
            f"focal lengths fx={fx:g}, fy={fy:g} px are outside "
            f"[{FOCAL_LENGTH_RANGE_PX[0]:g}, {FOCAL_LENGTH_RANGE_PX[1]:g}] px: "
            "no real camera has them (K is garbage)",
        )
    if (int(width), int(height)) != (0, 0) and (int(width), int(height)) != (
        int(image_width),
        int(image_height),
    ):
        raise InputRejected(
            "size_mismatch",
            f"CameraInfo is for {width}x{height} but the image is {image_width}x{image_height}",
        )
    return fx, fy, cx, cy


def check_image_size(width: int, height: int, max_pixels: int | None) -> None:
    """Refuse an image whose per-geometry tables and per-frame work would stall the node."""
    if max_pixels is not None and int(width) * int(height) > max_pixels:
        raise InputRejected(
            "image_too_large",
            f"image is {width}x{height} = {int(width) * int(height)} pixels, "
            f"more than the {max_pixels} allowed (depth.max_pixels)",
        )


def decode_depth_message(image: Any, info: Any) -> tuple[np.ndarray, Intrinsics]:
    """(depth in metres, (fx, fy, cx, cy)) of a sensor_msgs/Image and the CameraInfo that serves
    it: any objects with those messages' fields (rclpy's, or rosbags' decoded ones), so that the
    node, the bag reader and calibrate-depth refuse the same inputs for the same reasons."""
    intrinsics = check_camera_info(info.k, info.width, info.height, image.width, image.height)
    depth = decode_depth_image(
        image.data, image.encoding, image.height, image.width, image.step, image.is_bigendian
    )
    return depth, intrinsics
