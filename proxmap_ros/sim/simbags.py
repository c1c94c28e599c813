"""Bags from the simulator: a robot driving a planned path through a test room.

``make_sim_bags(out_dir)`` writes two rosbag2 MCAP bags and a ground-truth file:

- ``<name>_depth``: ``/depth/image_raw`` (16UC1 mm) + ``/depth/camera_info`` (the dataset's
  160 x 160, 90 degree camera, 0.5 m up at base_link's origin, frame
  ``camera_depth_optical_frame``), ``/odom``, ``/cmd_vel_nav``, ``/plan``, and ``/tf_static``
  (base_link -> camera_depth_optical_frame, with the REP-103 optical rotation);
- ``<name>_scan``: ``/scan`` (270 degrees, 1081 beams, 0.3 m up at base_link's origin, frame
  ``laser``), the same odometry, command and plan topics, and ``/tf_static`` (base_link -> laser);
- ``<name>_truth.npz``: per sensor frame the stamp, the robot's pose in ``odom``, the input
  counts the occupancy_mapper should produce (depth defaults; laser with ``laser.fov`` = 90
  degrees, the paper's crop, as the laser dataset: the chain's default keeps all 270) and the
  paper's fused three-view targets for the same pose (the evaluation ground truth), plus the
  world's true free-space map;
- ``<name>_world.json``: the world (oriented obstacle footprints in ``odom``) and the settings.

``odom`` is the world frame. Sensor mounting matches the occupancy_mapper's defaults, so the
bags replay through a default mapper (``input:=depth`` for the depth bag), and ``/tf_static``
says the same, as a real robot's bag does: a mapper that looks the sensor frame up finds it
(without it, it warns that the frame has no transform). ``/tf_static`` is one TFMessage at the
first stamp, serialised with rosbags' typestore (tf2_msgs has no pip wheel). This is the one
module of ``sim`` that imports rclpy (for the message classes and their serialiser).
"""

from __future__ import annotations

import array
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Sequence

import numpy as np

from ..core.depth import decode_depth_image, depth_to_counts
from ..core.grid import fuse_views
from ..core.laser import LaserModel, scan_to_counts
from ..core.stamps import set_stamp, split_ns
from ..core.transforms import quaternion_from_yaw
from ..inputs import PAPER_LASER_FOV_DEG
from .collect import CollectionParams
from .depth_sensor import DEPTH_SENSORS, StereoDepth, dark_surfaces, surface_ids
from .drive import PathDrive, plan_path
from .freespace import free_space_map
from .render import CameraSpec, LaserSpec, Renderer
from .world import make_world
from .world_file import world_description

if TYPE_CHECKING:
    from geometry_msgs.msg import TransformStamped, Twist
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMsg
    from sensor_msgs.msg import CameraInfo, Image, LaserScan

EPOCH_NS = 1_700_000_000 * 1_000_000_000  # fixed start: every run writes the same bytes
#: the plan ahead of the robot: a pose every 0.4 s of the drive, 10 s ahead
PLAN_TIMES = np.arange(0.0, 10.0, 0.4)


@dataclass(frozen=True)
class SimBagSettings:
    domain: str = "living"
    room: int = 21  # a test room: never seen in training
    seed: int = 0
    # the bundled bags were recorded in version 1's room 21; pinned, so that a newer generator
    # does not change them (make_world keeps every supported version)
    world_version: int = 1
    duration_s: float = 10.0
    speed: float = 0.4  # m/s along the path
    sensor_rate_hz: float = 10.0
    odom_rate_hz: float = 20.0
    plan_rate_hz: float = 1.0
    path_clearance: float = 0.45  # m from obstacles where the room allows it
    laser_fov_deg: float = 270.0
    laser_beams: int = 1081
    laser_range_max: float = 20.0
    # the truth's crop: the paper's 90 degrees, as the laser dataset (the bundled bags' truth)
    truth_laser_fov_deg: float = PAPER_LASER_FOV_DEG
    name: str = "sim_living"
    # "ideal": the renderer's exact depth (the bundled bags); "realistic": a RealSense / OAK-D
    # class camera (``sim.depth_sensor.StereoDepth``: noise, quantisation, missing pixels)
    depth_sensor: str = "ideal"

    def __post_init__(self) -> None:
        if self.depth_sensor not in DEPTH_SENSORS:
            choices = ", ".join(DEPTH_SENSORS)
            raise ValueError(f"depth_sensor must be one of {choices}, got {self.depth_sensor!r}")

    def description(self) -> dict:
        """The settings as the world file records them; ``depth_sensor`` only where it is not
        the ideal camera, so that the bundled bags' world file stays the same bytes."""
        d = asdict(self)
        if self.depth_sensor == "ideal":
            del d["depth_sensor"]
        return d


# --- messages ---------------------------------------------------------------------------------
# What the simulator publishes, as the bags and the sim_robot node both send it. The message
# packages are imported on use, so that the world files and settings load without them.

ODOM_FRAME = "odom"  # the world frame: odometry is perfect
BASE_FRAME = "base_link"
CAMERA_FRAME = "camera_depth_optical_frame"
LASER_FRAME = "laser"


def set_header(header: Any, t_ns: int, frame: str) -> None:
    """Stamp a std_msgs/Header with ``t_ns`` (nanoseconds) in ``frame``."""
    set_stamp(header.stamp, t_ns)
    header.frame_id = frame


def odometry_msg(t_ns: int, pose: Sequence[float], twist: tuple[float, float]) -> Odometry:
    """nav_msgs/Odometry of ``base_link`` at ``pose`` (x, y, yaw) in ``odom``, moving at
    ``twist`` (v, w)."""
    from nav_msgs.msg import Odometry

    msg = Odometry()
    set_header(msg.header, t_ns, ODOM_FRAME)
    msg.child_frame_id = BASE_FRAME
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(pose[0]), float(pose[1])
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = quaternion_from_yaw(float(pose[2]))
    msg.twist.twist.linear.x, msg.twist.twist.angular.z = twist
    return msg


def twist_msg(twist: tuple[float, float]) -> Twist:
    """geometry_msgs/Twist of (v, w)."""
    from geometry_msgs.msg import Twist

    msg = Twist()
    msg.linear.x, msg.angular.z = twist
    return msg


def path_msg(
    t_ns: int, xs: Iterable[float], ys: Iterable[float], yaws: Iterable[float]
) -> PathMsg:
    """nav_msgs/Path in ``odom`` through the poses (xs, ys, yaws), every pose stamped ``t_ns``."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg

    msg = PathMsg()
    set_header(msg.header, t_ns, ODOM_FRAME)
    for x, y, yaw in zip(xs, ys, yaws):
        p = PoseStamped()
        p.header = msg.header
        p.pose.position.x, p.pose.position.y = float(x), float(y)
        q = quaternion_from_yaw(float(yaw))
        p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w = q
        msg.poses.append(p)
    return msg


def scan_msg(t_ns: int, ranges: np.ndarray, spec: LaserSpec, rate: float) -> LaserScan:
    """sensor_msgs/LaserScan of ``ranges`` [m] from the laser ``spec``, one scan per 1/``rate``
    seconds."""
    from sensor_msgs.msg import LaserScan

    msg = LaserScan()
    set_header(msg.header, t_ns, LASER_FRAME)
    msg.angle_min, msg.angle_max, msg.angle_increment = (
        spec.angle_min,
        spec.angle_max,
        spec.angle_increment,
    )
    msg.scan_time = 1.0 / rate
    msg.range_min, msg.range_max = spec.range_min, spec.range_max
    msg.ranges = array.array("f", np.asarray(ranges, dtype=np.float32).tobytes())
    return msg


def camera_info_msg(t_ns: int, spec: CameraSpec) -> CameraInfo:
    """sensor_msgs/CameraInfo of the pinhole camera ``spec`` (no distortion)."""
    from sensor_msgs.msg import CameraInfo

    fx, fy, cx, cy = spec.intrinsics()
    msg = CameraInfo()
    set_header(msg.header, t_ns, CAMERA_FRAME)
    msg.width, msg.height = spec.width, spec.height
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = spec.k_matrix()
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def image_msg(t_ns: int, depth: np.ndarray) -> Image:
    """sensor_msgs/Image of a depth image: 16UC1 of uint16 millimetres (``depth_to_mm``, as a
    TurtleBot's camera driver sends it), or 32FC1 of float metres (NaN or inf = no return,
    REP-118; the renderer's depth to float32, without the millimetre rounding)."""
    from sensor_msgs.msg import Image

    depth = np.asarray(depth)
    millimetres = depth.dtype == np.uint16
    pixels = depth.astype("<u2" if millimetres else "<f4")
    msg = Image()
    set_header(msg.header, t_ns, CAMERA_FRAME)
    msg.height, msg.width = pixels.shape
    msg.encoding = "16UC1" if millimetres else "32FC1"
    msg.is_bigendian = 0
    msg.step = pixels.shape[1] * pixels.itemsize
    msg.data = pixels.tobytes()
    return msg


def transform_msg(t_ns: int, parent: str, child: str, xyz, quaternion) -> TransformStamped:
    """geometry_msgs/TransformStamped of ``child`` in ``parent``: translation ``xyz``, rotation
    ``quaternion`` (x, y, z, w)."""
    from geometry_msgs.msg import TransformStamped

    t = TransformStamped()
    set_header(t.header, t_ns, parent)
    t.child_frame_id = child
    tr, q = t.transform.translation, t.transform.rotation
    tr.x, tr.y, tr.z = (float(v) for v in xyz)
    q.x, q.y, q.z, q.w = (float(v) for v in quaternion)
    return t


def mount_msg(camera_z: float, laser_z: float, sensor: str) -> TransformStamped:
    """The static transform of the sensor's mount (``sensor_mounts``; sensor depth or scan), as
    robot_state_publisher sends it on /tf_static."""
    from ..core.tf_tree import quaternion_from_matrix

    parent, child, matrix = sensor_mounts(camera_z, laser_z)[sensor]
    return transform_msg(0, parent, child, matrix[:3, 3], quaternion_from_matrix(matrix[:3, :3]))


def _tf_static(t_ns: int, mounts: Iterable[tuple[str, str, np.ndarray]]) -> bytes:
    """CDR bytes of a tf2_msgs/TFMessage of ``(parent, child, 4x4 child -> parent)`` mounts,
    through rosbags' typestore (tf2_msgs has no pip wheel, so rclpy cannot make one here)."""
    from ..bag.io import typestore
    from ..core.tf_tree import quaternion_from_matrix

    ts = typestore()
    T = ts.types
    sec, nanosec = split_ns(t_ns)
    transforms = []
    for parent, child, m in mounts:
        x, y, z = (float(v) for v in m[:3, 3])
        qx, qy, qz, qw = quaternion_from_matrix(m[:3, :3])
        transforms.append(
            T["geometry_msgs/msg/TransformStamped"](
                header=T["std_msgs/msg/Header"](
                    stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                    frame_id=parent,
                ),
                child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
                ),
            )
        )
    msg = T["tf2_msgs/msg/TFMessage"](transforms=transforms)
    return bytes(ts.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))


def sensor_mounts(camera_z: float, laser_z: float) -> dict[str, tuple[str, str, np.ndarray]]:
    """The bags' static transforms: the camera's optical frame and the laser at base_link's
    origin, ``camera_z`` / ``laser_z`` up (what the truth and the mapper's defaults assume)."""
    from ..core.transforms import BODY_FROM_OPTICAL, pose_matrix

    optical = pose_matrix(0.0, 0.0, camera_z)
    optical[:3, :3] = optical[:3, :3] @ BODY_FROM_OPTICAL
    return {
        "depth": (BASE_FRAME, CAMERA_FRAME, optical),
        "scan": (BASE_FRAME, LASER_FRAME, pose_matrix(0.0, 0.0, laser_z)),
    }


def depth_to_mm(depth: np.ndarray, max_m: float = 10.0) -> np.ndarray:
    """Metres to the millimetres of a 16UC1 image; no return (NaN, inf, beyond ``max_m``) is 0."""
    mm = np.rint(np.nan_to_num(depth, nan=0.0) * 1000.0)
    mm[~np.isfinite(depth) | (depth > max_m)] = 0
    return mm.astype(np.uint16)


# --- the recording ------------------------------------------------------------------------------


def make_sim_bags(
    out_dir, settings: SimBagSettings | None = None, progress=None, force: bool = False
) -> dict[str, Path]:
    """Write the depth bag, the scan bag, the truth .npz and the world .json into ``out_dir``.

    Existing outputs are refused (``BagError``) unless ``force``.
    """
    import shutil

    from ..bag.codec import serialize
    from ..bag.io import BagError, BagWriter

    st = settings or SimBagSettings()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {
        "depth": out_dir / f"{st.name}_depth",
        "scan": out_dir / f"{st.name}_scan",
        "truth": out_dir / f"{st.name}_truth.npz",
        "world": out_dir / f"{st.name}_world.json",
    }
    for p in paths.values():
        if p.exists():
            if not force:
                raise BagError(
                    f"'{p}' already exists; pass force (--force) to regenerate the simulator bags"
                )
            shutil.rmtree(p) if p.is_dir() else p.unlink()

    params = CollectionParams()
    world = make_world(st.domain, st.room, st.seed, st.world_version)
    renderer = Renderer(world)
    free = free_space_map(
        world,
        params.robot_radius,
        params.free_map_resolution,
        params.max_obstacle_height,
        params.floor_tolerance,
    )
    drive = PathDrive(plan_path(free, st.path_clearance), st.speed)
    duration = min(st.duration_s, drive.length / st.speed)
    cam = params.camera()
    fx, fy, cx, cy = cam.intrinsics()
    laser = LaserSpec(
        st.laser_fov_deg, st.laser_beams, 0.05, st.laser_range_max, params.laser_height
    )
    truth_fov = math.radians(st.truth_laser_fov_deg)
    stereo = StereoDepth() if st.depth_sensor == "realistic" else None
    dark = dark_surfaces(world, stereo.dark_share, st.seed) if stereo is not None else None
    left, right = params.side_poses()
    views = ((0.0, 0.0, 0.0), left, right)

    events = []
    for what, rate in (
        ("odom", st.odom_rate_hz),
        ("plan", st.plan_rate_hz),
        ("sensor", st.sensor_rate_hz),
    ):
        n = int(math.floor(duration * rate + 1e-9))
        events += [(int(round(k * 1e9 / rate)), what) for k in range(n)]
    order = {"odom": 0, "plan": 1, "sensor": 2}
    events.sort(key=lambda e: (e[0], order[e[1]]))

    truth: dict[str, list[Any]] = {
        k: []
        for k in ("stamp_ns", "pose", "depth_input", "depth_target", "laser_input", "laser_target")
    }
    mounts = sensor_mounts(params.camera_z, params.laser_height)
    frame = -1
    with BagWriter(paths["depth"]) as depth_bag, BagWriter(paths["scan"]) as scan_bag:
        for bag, kind in ((depth_bag, "depth"), (scan_bag, "scan")):
            bag.write(
                "/tf_static",
                "tf2_msgs/msg/TFMessage",
                EPOCH_NS,
                _tf_static(EPOCH_NS, [mounts[kind]]),
            )
        for offset, what in events:
            t_ns = EPOCH_NS + offset
            t = offset / 1e9
            x, y, yaw = (float(v) for v in drive.pose(t))
            pose = (x, y, yaw)
            if what == "odom":
                tw = drive.twist(t)
                odom, cmd = serialize(odometry_msg(t_ns, pose, tw)), serialize(twist_msg(tw))
                for bag in (depth_bag, scan_bag):
                    bag.write("/odom", "nav_msgs/msg/Odometry", t_ns, odom)
                    bag.write("/cmd_vel_nav", "geometry_msgs/msg/Twist", t_ns, cmd)
                continue
            if what == "plan":
                data = serialize(path_msg(t_ns, *drive.pose(t + PLAN_TIMES)))
                depth_bag.write("/plan", "nav_msgs/msg/Path", t_ns, data)
                scan_bag.write("/plan", "nav_msgs/msg/Path", t_ns, data)
                continue
            depth_views, laser_views = [], []
            frame += 1
            for k, (vx, vy, vyaw) in enumerate(views):
                mount = (vx, vy, params.camera_z, 0.0, 0.0, vyaw)
                depth = renderer.depth_image(pose, mount, cam)
                if stereo is not None and dark is not None:
                    ids = surface_ids(world, pose, mount, cam, depth)
                    rng = np.random.default_rng([st.seed, st.room, frame, k])
                    depth = stereo.apply(depth, ids, dark, rng)
                mm = depth_to_mm(depth, params.max_range)
                if k == 0:
                    depth_bag.write(
                        "/depth/camera_info",
                        "sensor_msgs/msg/CameraInfo",
                        t_ns,
                        serialize(camera_info_msg(t_ns, cam)),
                    )
                    depth_bag.write(
                        "/depth/image_raw",
                        "sensor_msgs/msg/Image",
                        t_ns,
                        serialize(image_msg(t_ns, mm)),
                    )
                metres = decode_depth_image(
                    mm.astype("<u2").tobytes(),
                    "16UC1",
                    cam.height,
                    cam.width,
                    cam.width * 2,
                    False,
                )
                depth_views.append(
                    depth_to_counts(
                        metres, fx, fy, cx, cy, params.depth_model(x=vx, y=vy, yaw=vyaw)
                    )
                )
                ranges = renderer.laser_scan(pose, (vx, vy, vyaw), laser)
                if k == 0:
                    scan_bag.write(
                        "/scan",
                        "sensor_msgs/msg/LaserScan",
                        t_ns,
                        serialize(scan_msg(t_ns, ranges, laser, st.sensor_rate_hz)),
                    )
                model = LaserModel(
                    x=vx,
                    y=vy,
                    yaw=vyaw,
                    fov=truth_fov,
                    mode=params.laser_mode,
                    polygon_max_gap=params.laser_polygon_max_gap,
                )
                laser_views.append(scan_to_counts(ranges, *laser.as_received(), model))
            truth["stamp_ns"].append(t_ns)
            truth["pose"].append(pose)
            truth["depth_input"].append(depth_views[0])
            truth["depth_target"].append(fuse_views(*depth_views))
            truth["laser_input"].append(laser_views[0])
            truth["laser_target"].append(fuse_views(*laser_views))
            if progress is not None:
                progress(1)
    fm = free.to_arrays()
    arrays: dict[str, Any] = {
        "stamp_ns": np.array(truth["stamp_ns"], dtype=np.int64),
        "pose": np.array(truth["pose"], dtype=np.float64),
        **{
            k: np.stack(truth[k])
            for k in ("depth_input", "depth_target", "laser_input", "laser_target")
        },
        **{f"free_{k}": v for k, v in fm.items()},
    }
    np.savez_compressed(paths["truth"], **arrays)
    description = {
        "world": world_description(world, st.world_version),
        "settings": st.description(),
        "sensors": {
            "camera": asdict(cam),
            "camera_z": params.camera_z,
            **({"depth_sensor": asdict(stereo)} if stereo is not None else {}),
            "camera_frame": CAMERA_FRAME,
            "laser": asdict(laser),
            "laser_frame": LASER_FRAME,
            "truth": "inputs/targets as occupancy_mapper counts in base_link; laser with "
            "laser.fov = "
            f"{st.truth_laser_fov_deg} deg; targets fuse Cam_Center and Cam_Left/Right "
            "(0.3 m, 30 deg outward) as the datasets do",
        },
        "path": {"length_m": drive.length, "duration_s": duration, "speed": st.speed},
        "bags": {
            paths["depth"].name: [
                "/depth/image_raw",
                "/depth/camera_info",
                "/odom",
                "/cmd_vel_nav",
                "/plan",
                "/tf_static",
            ],
            paths["scan"].name: ["/scan", "/odom", "/cmd_vel_nav", "/plan", "/tf_static"],
        },
        "note": "odom is the world frame; made by proxmap_ros.sim.simbags.make_sim_bags",
    }
    paths["world"].write_text(json.dumps(description, indent=1) + "\n")
    return paths


def frame_count(settings: SimBagSettings | None = None) -> int:
    st = settings or SimBagSettings()
    return int(math.floor(st.duration_s * st.sensor_rate_hz + 1e-9))
