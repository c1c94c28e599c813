"""Depth image decoding, CameraInfo checks, back-projection and height classification."""

from __future__ import annotations

import array
import math

import numpy as np
import pytest
from sensor_msgs.msg import CameraInfo, Image

from proxmap_ros.core.depth import (
    DepthCameraModel,
    check_camera_info,
    decode_depth_image,
    depth_to_counts,
    depth_to_points,
)
from proxmap_ros.core.errors import InputRejected
from proxmap_ros.core.grid import PROXIMAL_GRID, accumulate

RES = PROXIMAL_GRID.resolution


def image_msg(pixels: np.ndarray, encoding: str, big_endian: bool = False, pad: int = 0) -> Image:
    """A real sensor_msgs/Image holding ``pixels`` with ``pad`` bytes of padding per row."""
    dtype = {"16UC1": "u2", "32FC1": "f4"}[encoding]
    raw = pixels.astype((">" if big_endian else "<") + dtype)
    rows = raw.view(np.uint8).reshape(raw.shape[0], -1)
    padded = np.concatenate([rows, np.full((rows.shape[0], pad), 0xAB, dtype=np.uint8)], axis=1)
    msg = Image(
        height=pixels.shape[0],
        width=pixels.shape[1],
        encoding=encoding,
        is_bigendian=int(big_endian),
        step=padded.shape[1],
    )
    msg.data = padded.tobytes()
    return msg


def decode(msg: Image) -> np.ndarray:
    return decode_depth_image(
        msg.data, msg.encoding, msg.height, msg.width, msg.step, msg.is_bigendian
    )


# --- decoding ----------------------------------------------------------------------------------


@pytest.mark.parametrize("big_endian", [False, True])
@pytest.mark.parametrize("pad", [0, 6])
def test_decode_16uc1_millimetres(big_endian, pad):
    mm = np.array([[0, 1, 1500], [65535, 250, 0]], dtype=np.uint16)
    depth = decode(image_msg(mm, "16UC1", big_endian, pad))
    assert depth.dtype == np.float32 and depth.shape == (2, 3)
    assert np.isnan(depth[0, 0]) and np.isnan(depth[1, 2])  # 0 = no reading
    np.testing.assert_allclose(depth[0, 1:], [0.001, 1.5], rtol=1e-6)
    np.testing.assert_allclose(depth[1, :2], [65.535, 0.25], rtol=1e-6)


@pytest.mark.parametrize("big_endian", [False, True])
@pytest.mark.parametrize("pad", [0, 4])
def test_decode_32fc1_metres(big_endian, pad):
    m = np.array([[2.25, np.nan, np.inf, 0.0], [-np.inf, 0.5, 7.0, -1.0]], dtype=np.float32)
    depth = decode(image_msg(m, "32FC1", big_endian, pad))
    assert depth.dtype == np.float32
    assert np.isnan(depth[0, 1:]).all() and np.isnan(depth[1, [0, 3]]).all()
    np.testing.assert_array_equal(depth[0, 0], 2.25)
    np.testing.assert_array_equal(depth[1, 1:3], [0.5, 7.0])


def test_decode_accepts_the_buffer_types_rclpy_gives():
    mm = np.array([[1000, 2000]], dtype=np.uint16)
    raw = mm.astype("<u2").tobytes()
    for data in (
        raw,
        bytearray(raw),
        array.array("B", raw),
        memoryview(raw),
        np.frombuffer(raw, np.uint8),
    ):
        np.testing.assert_allclose(decode_depth_image(data, "16UC1", 1, 2, 4, False), [[1.0, 2.0]])


@pytest.mark.parametrize("encoding", ["rgb8", "mono16", "16SC1", "64FC1", ""])
def test_unsupported_encodings_are_rejected(encoding):
    with pytest.raises(InputRejected) as err:
        decode_depth_image(bytes(16), encoding, 2, 2, 8, False)
    assert err.value.reason == "encoding"


@pytest.mark.parametrize(
    "height, width, step, n_bytes",
    [
        (2, 3, 6, 11),  # one byte short of height * step
        (2, 3, 8, 14),  # padded rows: the last row's padding counts too
        (2, 3, 4, 100),  # step shorter than a row of pixels
        (0, 3, 6, 0),
    ],
)
def test_short_or_inconsistent_images_are_rejected(height, width, step, n_bytes):
    with pytest.raises(InputRejected) as err:
        decode_depth_image(bytes(n_bytes), "16UC1", height, width, step, False)
    assert err.value.reason == "image_size"


# --- CameraInfo -----------------------------------------------------------------------------


def camera_info(fx=500.0, fy=400.0, cx=320.0, cy=240.0, width=640, height=480) -> CameraInfo:
    info = CameraInfo(width=width, height=height)
    info.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    return info


def test_camera_info_gives_the_intrinsics():
    info = camera_info()
    assert check_camera_info(info.k, info.width, info.height, 640, 480) == (
        500.0,
        400.0,
        320.0,
        240.0,
    )
    # some drivers leave the size unset; then there is nothing to check it against
    assert check_camera_info(info.k, 0, 0, 320, 240)[0] == 500.0


@pytest.mark.parametrize(
    "k",
    [
        [0.0] * 9,  # an uncalibrated camera
        [0.0, 0.0, 320.0, 0.0, 400.0, 240.0, 0.0, 0.0, 1.0],
        [500.0, 0.0, 320.0, 0.0, -400.0, 240.0, 0.0, 0.0, 1.0],
        [500.0, 0.0, float("nan"), 0.0, 400.0, 240.0, 0.0, 0.0, 1.0],
        [500.0, 0.0, 320.0, 0.0, 400.0, 240.0, 0.0, 0.0],
    ],
)
def test_bad_k_is_rejected(k):
    with pytest.raises(InputRejected) as err:
        check_camera_info(k, 640, 480, 640, 480)
    assert err.value.reason == "camera_info"


def test_camera_info_for_another_image_size_is_rejected():
    info = camera_info()
    with pytest.raises(InputRejected) as err:
        check_camera_info(info.k, info.width, info.height, 320, 240)
    assert err.value.reason == "size_mismatch"


def test_zero_focal_length_is_rejected_by_the_projection_too():
    with pytest.raises(InputRejected) as err:
        depth_to_counts(np.ones((4, 4), np.float32), 0.0, 100.0, 2.0, 2.0)
    assert err.value.reason == "camera_info"


# --- back-projection -------------------------------------------------------------------------


def sparse_depth(values: dict, height=480, width=640) -> np.ndarray:
    depth = np.full((height, width), np.nan, dtype=np.float32)
    for (u, v), d in values.items():
        depth[v, u] = d
    return depth


def test_back_projection_of_hand_computed_pixels():
    fx, fy, cx, cy = 500.0, 400.0, 320.0, 240.0
    # row-major order: (v=240: u=320, u=420), then (v=340, u=320)
    depth = sparse_depth({(320, 240): 2.0, (420, 240): 2.0, (320, 340): 2.0})
    points = depth_to_points(depth, fx, fy, cx, cy, DepthCameraModel())
    expected = [
        [2.0, 0.0, 0.5],  # the principal point looks straight ahead, at camera height
        [2.0, -0.4, 0.5],  # 100 px right of it: 100 / 500 * 2 m to the right (-y)
        [2.0, 0.0, 0.0],  # 100 px below: 100 / 400 * 2 m down, onto the floor
    ]
    np.testing.assert_allclose(points, expected, atol=1e-6)


def test_back_projection_with_a_tilted_and_turned_camera():
    pitch, yaw = 0.3, 0.4  # positive pitch looks down (REP-103)
    model = DepthCameraModel(x=0.2, y=-0.1, z=0.8, pitch=pitch, yaw=yaw)
    depth = sparse_depth({(320, 240): 2.0, (320, 340): 2.0}, 480, 640)
    points = depth_to_points(depth, 500.0, 400.0, 320.0, 240.0, model)
    # the optical axis: body (2, 0, 0) pitched down, then turned left
    reach = 2.0 * math.cos(pitch)
    np.testing.assert_allclose(
        points[0],
        [0.2 + reach * math.cos(yaw), -0.1 + reach * math.sin(yaw), 0.8 - 2.0 * math.sin(pitch)],
        atol=1e-5,
    )
    # 100 px below: body (2, 0, -0.5) before the rotation
    fwd = 2.0 * math.cos(pitch) + (-0.5) * math.sin(pitch)
    np.testing.assert_allclose(
        points[1],
        [
            0.2 + fwd * math.cos(yaw),
            -0.1 + fwd * math.sin(yaw),
            0.8 - 2.0 * math.sin(pitch) - 0.5 * math.cos(pitch),
        ],
        atol=1e-5,
    )


def test_invalid_and_out_of_range_pixels_are_left_out():
    model = DepthCameraModel(min_range=0.1, max_range=10.0)
    depth = sparse_depth(
        {(0, 0): 0.05, (1, 0): 10.5, (2, 0): 1.0, (3, 0): 10.0, (4, 0): 0.1}, 4, 8
    )
    points = depth_to_points(depth, 100.0, 100.0, 4.0, 2.0, model)
    np.testing.assert_allclose(points[:, 0], [1.0, 10.0, 0.1], rtol=1e-6)
    # out of range is no evidence, but not a bad image
    far = np.full((4, 8), 20.0, dtype=np.float32)
    assert np.count_nonzero(depth_to_counts(far, 100.0, 100.0, 4.0, 2.0, model)) == 0


def test_images_without_any_valid_pixel_are_rejected():
    for depth in (
        np.full((48, 64), np.nan, np.float32),
        decode(image_msg(np.zeros((48, 64), np.uint16), "16UC1")),
    ):
        with pytest.raises(InputRejected) as err:
            depth_to_counts(depth, 50.0, 50.0, 32.0, 24.0)
        assert err.value.reason == "all_invalid"


# --- a synthetic room: floor, wall, ceiling -----------------------------------------------------

WALL_X = 3.01  # m ahead of the robot; column int(3.01 / res) = 154
CEILING_Z = 1.6  # low enough that the upper rows see it before the wall


def room_depth(height, width, fx, fy, cx, cy, cam_z=0.5) -> np.ndarray:
    """Analytic depth of a level camera facing a wall, with a floor and a ceiling."""
    a = (np.arange(width) - cx) / fx
    b = ((np.arange(height) - cy) / fy)[:, None] + 0.0 * a  # optical y (down) per unit depth
    with np.errstate(divide="ignore"):
        floor = np.where(b > 0, cam_z / b, np.inf)
        ceiling = np.where(b < 0, (CEILING_Z - cam_z) / -b, np.inf)
    # the optical axis is base_link x, so depth along it is the distance ahead
    return np.minimum(np.minimum(floor, ceiling), WALL_X).astype(np.float32)


def _seen_floor(fx, cx, cy, far_margin=None, wall_x=WALL_X):
    """Cells whose floor a level camera at 0.5 m sees in room_depth, away from the view's edges and
    ``far_margin`` short of the wall.

    By default the margin is the last row spacing before the wall (d^2 / (h f)), at least 0.1 m:
    the fill stops where the pixels' interpolated surface does, and the block over the wall's foot
    interpolates short.
    """
    x, y = PROXIMAL_GRID.cell_centers()
    near_floor = 0.5 / (cy / fx)  # where the lowest pixel row meets the floor
    if far_margin is None:
        far_margin = max(0.1, wall_x**2 / (0.5 * fx))
    return (
        (x > near_floor + 0.1)
        & (x < wall_x - far_margin)
        & (np.abs(np.arctan2(y, x)) < math.atan(cx / fx) - 0.05)
    )


@pytest.mark.parametrize(
    "height, width, fx, min_dense",
    [(240, 320, 300.0, 1000), (480, 640, 525.0, 1000), (97, 131, 80.0, 0)],
)
@pytest.mark.parametrize("floor_fill", [False, True])
def test_floor_wall_and_ceiling_are_classified_by_height(height, width, fx, min_dense, floor_fill):
    cx, cy = (width - 1) / 2, (height - 1) / 2
    depth = room_depth(height, width, fx, fx, cx, cy)
    c = depth_to_counts(depth, fx, fx, cx, cy, DepthCameraModel(floor_fill=floor_fill))
    wall_col = int(WALL_X / RES)
    occupied = np.argwhere(c > 0)
    # only the wall, no ceiling
    assert occupied.size and set(occupied[:, 1].tolist()) == {wall_col}
    assert c[128, wall_col] > 0
    free = np.argwhere(c < 0)
    assert free[:, 1].max() < wall_col  # floor only in front of the wall
    x, _ = PROXIMAL_GRID.cell_centers()
    seen_floor = _seen_floor(fx, cx, cy, far_margin=0.1)
    assert (c[seen_floor] <= 0).all()
    # floor pixels thin out with distance (rows land d^2 / (h f) apart); where they are denser
    # than the cells, every floor cell in view is free
    dense = seen_floor & (x < math.sqrt(RES * 0.5 * fx))
    assert dense.sum() >= min_dense and (c[dense] < 0).all()
    assert (c[seen_floor] < 0).mean() > 0.15
    assert (c[:, wall_col + 1 :] == 0).all()  # nothing behind the wall


def test_ceiling_counts_as_obstacle_only_below_the_height_limit():
    height, width, fx = 240, 320, 300.0
    cx, cy = (width - 1) / 2, (height - 1) / 2
    depth = room_depth(height, width, fx, fx, cx, cy)
    low = depth_to_counts(depth, fx, fx, cx, cy, DepthCameraModel(max_obstacle_height=1.0))
    high = depth_to_counts(depth, fx, fx, cx, cy, DepthCameraModel(max_obstacle_height=3.0))
    wall_col = int(WALL_X / RES)
    assert (low[:, :wall_col] > 0).sum() == 0
    assert (high[:, :wall_col] > 0).sum() > 50  # the ceiling seen from below


def test_floor_tolerance_separates_floor_from_low_obstacles():
    depth = sparse_depth({(4, 3): 2.0}, 6, 8)  # one pixel looking 0.04 m above the floor
    fy = 100.0
    cy = 3.0 - 0.46 / 2.0 * fy  # so that the pixel's ray drops 0.46 m over 2 m
    counts = depth_to_counts(depth, 100.0, fy, 4.0, cy, DepthCameraModel(floor_tolerance=0.05))
    assert counts.min() == -1 and counts.max() == 0
    counts = depth_to_counts(depth, 100.0, fy, 4.0, cy, DepthCameraModel(floor_tolerance=0.03))
    assert counts.max() == 1 and counts.min() == 0


def test_counts_are_the_clipped_totals_of_the_points():
    """The fast binning equals core.grid.accumulate over the classified points."""
    height, width, fx = 240, 320, 300.0
    cx, cy = (width - 1) / 2, (height - 1) / 2
    model = DepthCameraModel(pitch=0.2, yaw=-0.3, y=0.4, floor_fill=False)
    depth = room_depth(height, width, fx, fx, cx, cy)
    points = depth_to_points(depth, fx, fx, cx, cy, model)
    keep = points[:, 2] <= model.max_obstacle_height
    i, j, _ = PROXIMAL_GRID.world_to_cell(points[keep, 0], points[keep, 1])
    expected = accumulate(i, j, np.where(np.abs(points[keep, 2]) < model.floor_tolerance, -1, 1))
    counts = depth_to_counts(depth, fx, fx, cx, cy, model)
    assert np.count_nonzero(expected) > 1000
    # the two routes round a point on a cell border differently (float32 cells vs float64 metres)
    differ = counts != expected
    assert differ.sum() <= 0.001 * np.count_nonzero(expected)
    assert np.abs(counts[differ].astype(int) - expected[differ]).max(initial=0) <= 1
    assert counts.min() == -10 and counts.max() == 10


def test_repeated_frames_use_their_own_intrinsics():
    height, width = 120, 160
    depth = room_depth(height, width, 150.0, 150.0, 79.5, 59.5)
    first = depth_to_counts(depth, 150.0, 150.0, 79.5, 59.5)
    np.testing.assert_array_equal(depth_to_counts(depth, 150.0, 150.0, 79.5, 59.5), first)
    assert not np.array_equal(depth_to_counts(depth, 120.0, 150.0, 79.5, 59.5), first)


def test_bad_model_settings_are_refused():
    with pytest.raises(ValueError):
        DepthCameraModel(floor_tolerance=1.5, max_obstacle_height=1.0)
    with pytest.raises(ValueError):
        DepthCameraModel(min_range=5.0, max_range=1.0)


# --- floor fill ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "height, width, fx", [(160, 160, 80.0), (240, 320, 300.0), (97, 131, 80.0)]
)
def test_floor_fill_frees_the_whole_seen_floor_and_changes_nothing_else(height, width, fx):
    """Rows of floor points land up to 20 cells apart at 3 m; the fill closes every gap between
    them."""
    cx, cy = (width - 1) / 2, (height - 1) / 2
    depth = room_depth(height, width, fx, fx, cx, cy)
    points_only = depth_to_counts(depth, fx, fx, cx, cy, DepthCameraModel(floor_fill=False))
    filled = depth_to_counts(depth, fx, fx, cx, cy, DepthCameraModel(floor_fill=True))
    seen = _seen_floor(fx, cx, cy)
    assert (points_only[seen] < 0).mean() < 0.75  # striped without the fill
    assert (filled[seen] < 0).all()
    added = filled != points_only
    # only empty cells, -1 each
    assert (points_only[added] == 0).all() and (filled[added] == -1).all()
    wall_col = int(WALL_X / RES)
    # the wall's bottom rows do not open the floor behind it
    assert (filled[:, wall_col + 1 :] == 0).all()
    np.testing.assert_array_equal(filled > 0, points_only > 0)


def test_floor_fill_leaves_the_floor_behind_an_obstacle_unknown():
    """A 0.3 m high box 1.5-1.8 m ahead hides the floor behind it: none of that is filled."""
    height, width, fx = 240, 320, 300.0
    cx, cy = (width - 1) / 2, (height - 1) / 2
    depth = room_depth(height, width, fx, fx, cx, cy).astype(np.float64)
    a = (np.arange(width) - cx) / fx
    b = ((np.arange(height) - cy) / fx)[:, None] + 0.0 * a
    half_width, near, far, top = 0.4, 1.5, 1.8, 0.3
    # a ray at depth d is at height 0.5 - b d and lateral -a d; it meets the front face at d = near
    front = (np.abs(a * near) <= half_width) & (0.5 - b * near <= top) & (0.5 - b * near >= 0.0)
    # over the top it meets the lid (z = top) between near and far
    with np.errstate(divide="ignore"):
        d_lid = np.where(b > 0, (0.5 - top) / b, np.inf)
    lid = (d_lid > near) & (d_lid <= far) & (np.abs(a * d_lid) <= half_width)
    depth = np.where(front, np.minimum(depth, near), depth)
    depth = np.where(lid & ~front, np.minimum(depth, d_lid), depth).astype(np.float32)
    c = depth_to_counts(depth, fx, fx, cx, cy, DepthCameraModel(floor_fill=True))
    x, y = PROXIMAL_GRID.cell_centers()
    # the floor shadow behind the box: beyond it, within the rays that pass over the lid's far edge
    shadow = (
        (x > far + 0.05)
        & (np.abs(y) < half_width * x / far - 0.05)
        & (x < min(far * 0.5 / (0.5 - top), WALL_X) - 0.05)
    )
    assert shadow.sum() > 500
    assert (c[shadow] == 0).all()
    # from the lowest row on
    in_front = (x > 0.5 / (cy / fx) + 0.03) & (x < near - 0.05) & (np.abs(y) < 0.3)
    assert (c[in_front] < 0).all()
    face = (np.abs(x - near) < RES) & (np.abs(y) < half_width - 0.05)
    assert (c[face] > 0).mean() > 0.9


def test_floor_fill_on_a_tilted_camera_fills_its_footprint():
    """A camera 1.5 m up, tilted 30 degrees down (the Wei et al. low camera), sees a floor
    trapezoid."""
    height, width, fx = 160, 160, 80.0
    cx, cy = (width - 1) / 2, (height - 1) / 2
    model = DepthCameraModel(z=1.5, pitch=math.radians(30.0), floor_fill=True)
    rays = model.base_from_optical()[:3, :3] @ np.stack(
        np.broadcast_arrays(
            ((np.arange(width) - cx) / fx)[None, :], ((np.arange(height) - cy) / fx)[:, None], 1.0
        )
    ).reshape(3, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(rays[2] < 0, 1.5 / -rays[2], np.inf)  # metres along the (a, b, 1) ray = depth
    depth = np.minimum(t, 20.0).reshape(height, width).astype(np.float32)
    points_only = depth_to_counts(
        depth, fx, fx, cx, cy, DepthCameraModel(z=1.5, pitch=math.radians(30.0), floor_fill=False)
    )
    filled = depth_to_counts(depth, fx, fx, cx, cy, model)
    assert filled.max() == 0 and points_only.max() == 0
    assert (filled < 0).sum() > 1.5 * (points_only < 0).sum()
    # every cell between the floor points of the image's rows and columns is free: no holes inside
    i, j = np.nonzero(points_only < 0)
    x, y = PROXIMAL_GRID.cell_centers()
    inner = (x > x[i, j].min() + 0.2) & (x < 4.5) & (np.abs(y) < 0.5 * x)
    assert inner.sum() > 1000 and (filled[inner] < 0).all()


@pytest.mark.parametrize("angle_deg", [35.0, 60.0, -70.0])
def test_floor_fill_does_not_open_the_floor_behind_a_slanted_wall(angle_deg):
    """Seen at a slant, a wall's foot (within the floor tolerance) fills whole blocks of pixels
    whose depths vary along the wall; only floor in front of the surface they see may be filled."""
    height, width, fx = 160, 160, 80.0
    cx, cy = (width - 1) / 2, (height - 1) / 2
    theta, distance = math.radians(angle_deg), 1.8  # wall: x cos(theta) + y sin(theta) = distance
    a = ((np.arange(width) - cx) / fx)[None, :]  # base_link direction per unit depth: (1, -a, -b)
    b = ((np.arange(height) - cy) / fx)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        toward = math.cos(theta) - a * math.sin(theta)
        wall = np.where(toward > 0, distance / toward, np.inf) + 0.0 * b
        floor = np.where(b > 0, 0.5 / b, np.inf) + 0.0 * a
    depth = np.minimum(np.minimum(wall, floor), 9.0).astype(np.float32)
    c = depth_to_counts(depth, fx, fx, cx, cy, DepthCameraModel(floor_fill=True))
    x, y = PROXIMAL_GRID.cell_centers()
    beyond = x * math.cos(theta) + y * math.sin(theta) - distance  # > 0 behind the wall's face
    assert (c[beyond < -0.3] < 0).sum() > 2000  # the floor in front is filled ...
    assert not (c[beyond > 0.5 * RES] < 0).any()  # ... and nothing behind the face


@pytest.mark.parametrize("f", [1e-30, 0.5, 2e6, float("nan")])
def test_camera_info_with_an_absurd_focal_length_is_refused(f):
    from proxmap_ros.core.depth import check_intrinsics

    with pytest.raises(InputRejected) as err:
        check_intrinsics([f, 0.0, 79.5, 0.0, 80.0, 79.5, 0.0, 0.0, 1.0])
    assert err.value.reason == "camera_info"
    assert check_intrinsics([1.0, 0.0, 79.5, 0.0, 1e6, 79.5, 0.0, 0.0, 1.0]) == (
        1.0,
        1e6,
        79.5,
        79.5,
    )


def test_the_message_decoder_refuses_what_the_node_refuses_and_reads_what_it_reads():
    """``decode_depth_message`` is the one decoder of the node, the bag reader and
    calibrate-depth: a CameraInfo for another image size is refused, a matching one is read."""
    from types import SimpleNamespace

    from proxmap_ros.core.depth_image import decode_depth_message

    mm = np.full((4, 6), 1500, dtype="<u2")
    image = SimpleNamespace(
        data=mm.tobytes(), encoding="16UC1", height=4, width=6, step=12, is_bigendian=False
    )
    k = [300.0, 0.0, 3.0, 0.0, 300.0, 2.0, 0.0, 0.0, 1.0]
    depth, intrinsics = decode_depth_message(image, SimpleNamespace(k=k, width=6, height=4))
    assert intrinsics == (300.0, 300.0, 3.0, 2.0)
    assert np.allclose(depth, 1.5)
    with pytest.raises(InputRejected) as err:
        decode_depth_message(image, SimpleNamespace(k=k, width=8, height=4))
    assert err.value.reason == "size_mismatch"
