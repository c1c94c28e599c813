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
  degrees, as the laser dataset) and the paper's fused three-view targets for the same pose
  (the evaluation ground truth), plus the world's true free-space map;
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
import heapq
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..core.depth import decode_depth_image, depth_to_counts
from ..core.grid import fuse_views
from ..core.laser import LaserModel, scan_to_counts
from ..core.stamps import set_stamp, split_ns
from ..core.transforms import quaternion_from_yaw
from .collect import CollectionParams
from .freespace import FreeSpaceMap, free_space_map
from .render import CameraSpec, LaserSpec, Renderer
from .world import World, make_world

EPOCH_NS = 1_700_000_000 * 1_000_000_000  # fixed start: every run writes the same bytes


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
    truth_laser_fov_deg: float = 90.0  # the laser dataset's field of view
    name: str = "sim_living"


# --- the path -------------------------------------------------------------------------------


def plan_path(free: FreeSpaceMap, clearance: float) -> np.ndarray:
    """A long collision-free drive between two cells far apart along the floor (the ends of a
    double sweep from the roomiest cell), shortest on the cells with at least ``clearance`` (or
    the most the room offers), then smoothed. Returns (N, 2) world points."""
    clear = free.clearance
    need = clearance
    while True:
        ok = free.free & (clear >= need)
        if ok.sum() > 50 or need <= free.robot_radius + 1e-6:
            break
        need = max(free.robot_radius, need - 0.05)
    roomiest = np.unravel_index(int(np.argmax(np.where(ok, clear, -1.0))), ok.shape)
    # two sweeps: the cell farthest from the roomiest one, then the cell farthest from that
    dist, _ = _dijkstra(ok, roomiest)
    start = np.unravel_index(int(np.argmax(np.where(np.isfinite(dist), dist, -1.0))), ok.shape)
    dist, parent = _dijkstra(ok, start)
    far = np.unravel_index(int(np.argmax(np.where(np.isfinite(dist), dist, -1.0))), ok.shape)
    cells = [far]
    while cells[-1] != start:
        cells.append(parent[cells[-1]])
    cells = np.array(cells[::-1], dtype=np.float64)
    xy = np.stack(
        [
            free.origin_x + (cells[:, 1] + 0.5) * free.resolution,
            free.origin_y + (cells[:, 0] + 0.5) * free.resolution,
        ],
        axis=1,
    )
    # smooth (moving average over ~0.5 m), keeping only versions that stay on free cells
    for window in (21, 11, 5, 1):
        if window == 1:
            return xy
        pad = np.pad(xy, ((window // 2, window // 2), (0, 0)), mode="edge")
        kernel = np.ones(window) / window
        smooth = np.stack([np.convolve(pad[:, k], kernel, mode="valid") for k in (0, 1)], axis=1)
        if free.is_free(smooth[:, 0], smooth[:, 1]).all():
            return smooth
    return xy


def _dijkstra(ok: np.ndarray, start):
    rows, cols = ok.shape
    dist = np.full(ok.shape, np.inf)
    dist[start] = 0.0
    parent = {}
    heap = [(0.0, start)]
    steps = [
        (-1, 0, 1.0),
        (1, 0, 1.0),
        (0, -1, 1.0),
        (0, 1, 1.0),
        (-1, -1, math.sqrt(2)),
        (-1, 1, math.sqrt(2)),
        (1, -1, math.sqrt(2)),
        (1, 1, math.sqrt(2)),
    ]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if d > dist[r, c]:
            continue
        for dr, dc, w in steps:
            rr, cc = r + dr, c + dc
            if 0 <= rr < rows and 0 <= cc < cols and ok[rr, cc] and d + w < dist[rr, cc]:
                dist[rr, cc] = d + w
                parent[(rr, cc)] = (r, c)
                heapq.heappush(heap, (d + w, (rr, cc)))
    return dist, parent


class PathDrive:
    """Constant speed along a polyline; heading along the path (smoothed), twist by difference."""

    def __init__(self, points: np.ndarray, speed: float):
        seg = np.hypot(*np.diff(points, axis=0).T)
        keep = np.r_[True, seg > 1e-9]
        self.points = points[keep]
        self.s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(self.points, axis=0).T))]
        self.length = float(self.s[-1])
        self.speed = speed
        tangents = np.gradient(self.points, self.s, axis=0)
        self.heading = np.unwrap(np.arctan2(tangents[:, 1], tangents[:, 0]))

    def pose(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = np.clip(np.asarray(t, dtype=np.float64) * self.speed, 0.0, self.length)
        x = np.interp(s, self.s, self.points[:, 0])
        y = np.interp(s, self.s, self.points[:, 1])
        yaw = np.interp(s, self.s, self.heading)
        return x, y, yaw

    def twist(self, t: float, dt: float = 0.05) -> tuple[float, float]:
        x0, y0, a0 = self.pose(t)
        x1, y1, a1 = self.pose(t + dt)
        return float(np.hypot(x1 - x0, y1 - y0) / dt), float((a1 - a0) / dt)


# --- messages ---------------------------------------------------------------------------------


def _stamp(header, t_ns: int, frame: str) -> None:
    set_stamp(header.stamp, t_ns)
    header.frame_id = frame


def _odometry(t_ns, pose, twist):
    from nav_msgs.msg import Odometry

    msg = Odometry()
    _stamp(msg.header, t_ns, "odom")
    msg.child_frame_id = "base_link"
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(pose[0]), float(pose[1])
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = quaternion_from_yaw(float(pose[2]))
    msg.twist.twist.linear.x, msg.twist.twist.angular.z = twist
    return msg


def _tf_static(t_ns: int, mounts) -> bytes:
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
        "depth": ("base_link", "camera_depth_optical_frame", optical),
        "scan": ("base_link", "laser", pose_matrix(0.0, 0.0, laser_z)),
    }


def _twist(twist):
    from geometry_msgs.msg import Twist

    msg = Twist()
    msg.linear.x, msg.angular.z = twist
    return msg


def _plan(t_ns, drive: PathDrive, t: float, horizon_s: float = 10.0):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg

    msg = PathMsg()
    _stamp(msg.header, t_ns, "odom")
    xs, ys, yaws = drive.pose(t + np.arange(0.0, horizon_s, 0.4))
    for x, y, yaw in zip(xs, ys, yaws):
        p = PoseStamped()
        p.header = msg.header
        p.pose.position.x, p.pose.position.y = float(x), float(y)
        q = quaternion_from_yaw(float(yaw))
        p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w = q
        msg.poses.append(p)
    return msg


def _scan(t_ns, ranges, spec: LaserSpec, rate):
    from sensor_msgs.msg import LaserScan

    msg = LaserScan()
    _stamp(msg.header, t_ns, "laser")
    msg.angle_min, msg.angle_max, msg.angle_increment = (
        spec.angle_min,
        spec.angle_max,
        spec.angle_increment,
    )
    msg.scan_time = 1.0 / rate
    msg.range_min, msg.range_max = spec.range_min, spec.range_max
    msg.ranges = array.array("f", np.asarray(ranges, dtype=np.float32).tobytes())
    return msg


def _camera_info(t_ns, spec: CameraSpec):
    from sensor_msgs.msg import CameraInfo

    fx, fy, cx, cy = spec.intrinsics()
    msg = CameraInfo()
    _stamp(msg.header, t_ns, "camera_depth_optical_frame")
    msg.width, msg.height = spec.width, spec.height
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = spec.k_matrix()
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def _image(t_ns, depth_mm: np.ndarray):
    from sensor_msgs.msg import Image

    msg = Image()
    _stamp(msg.header, t_ns, "camera_depth_optical_frame")
    msg.height, msg.width = depth_mm.shape
    msg.encoding = "16UC1"
    msg.is_bigendian = 0
    msg.step = depth_mm.shape[1] * 2
    msg.data = depth_mm.astype("<u2").tobytes()
    return msg


def depth_to_mm(depth: np.ndarray, max_m: float = 10.0) -> np.ndarray:
    mm = np.rint(np.nan_to_num(depth, nan=0.0) * 1000.0)
    mm[~np.isfinite(depth) | (depth > max_m)] = 0
    return mm.astype(np.uint16)


def world_description(world: World, world_version: int = 1) -> dict:
    """Obstacle footprints (oriented boxes and circles, in odom) a robot at floor level hits."""
    boxes = [
        {
            "kind": k,
            "cx": b[0],
            "cy": b[1],
            "yaw": b[2],
            "hx": b[3],
            "hy": b[4],
            "z0": b[5],
            "z1": b[6],
        }
        for b, k in zip(world.boxes.tolist(), world.box_kinds)
    ]
    cyls = [
        {"kind": k, "cx": c[0], "cy": c[1], "r": c[2], "z0": c[3], "z1": c[4]}
        for c, k in zip(world.cylinders.tolist(), world.cylinder_kinds)
    ]
    return {
        "kind": "sim_world",
        "frame": "odom",
        "domain": world.domain,
        "room_id": world.room_id,
        "generator_version": world_version,
        "digest": world.digest(),
        "ceiling": world.ceiling,
        "floor_rects": world.floor_rects.tolist(),
        "boxes": boxes,
        "cylinders": cyls,
    }


def world_from_description(description: dict) -> World:
    """The ``World`` back from ``world_description`` (or a whole ``<name>_world.json``): the same
    primitives, kinds and floor, so ``digest()`` matches the recorded one. The world's sensor-noise
    flag is not part of the description (False)."""
    w = description.get("world", description)
    boxes = np.array(
        [[b[k] for k in ("cx", "cy", "yaw", "hx", "hy", "z0", "z1")] for b in w["boxes"]],
        dtype=np.float64,
    ).reshape(-1, 7)
    cyls = np.array(
        [[c[k] for k in ("cx", "cy", "r", "z0", "z1")] for c in w["cylinders"]], dtype=np.float64
    ).reshape(-1, 5)
    seed = int(description.get("settings", {}).get("seed", 0))
    return World(
        domain=w["domain"],
        room_id=int(w["room_id"]),
        seed=seed,
        boxes=boxes,
        box_kinds=[b["kind"] for b in w["boxes"]],
        cylinders=cyls,
        cylinder_kinds=[c["kind"] for c in w["cylinders"]],
        floor_rects=np.asarray(w["floor_rects"], dtype=np.float64).reshape(-1, 4),
        ceiling=float(w["ceiling"]),
    )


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

    truth = {
        k: []
        for k in ("stamp_ns", "pose", "depth_input", "depth_target", "laser_input", "laser_target")
    }
    mounts = sensor_mounts(params.camera_z, params.laser_height)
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
                odom, cmd = serialize(_odometry(t_ns, pose, tw)), serialize(_twist(tw))
                for bag in (depth_bag, scan_bag):
                    bag.write("/odom", "nav_msgs/msg/Odometry", t_ns, odom)
                    bag.write("/cmd_vel_nav", "geometry_msgs/msg/Twist", t_ns, cmd)
                continue
            if what == "plan":
                data = serialize(_plan(t_ns, drive, t))
                depth_bag.write("/plan", "nav_msgs/msg/Path", t_ns, data)
                scan_bag.write("/plan", "nav_msgs/msg/Path", t_ns, data)
                continue
            depth_views, laser_views = [], []
            for k, (vx, vy, vyaw) in enumerate(views):
                depth = renderer.depth_image(pose, (vx, vy, params.camera_z, 0.0, 0.0, vyaw), cam)
                mm = depth_to_mm(depth, params.max_range)
                if k == 0:
                    depth_bag.write(
                        "/depth/camera_info",
                        "sensor_msgs/msg/CameraInfo",
                        t_ns,
                        serialize(_camera_info(t_ns, cam)),
                    )
                    depth_bag.write(
                        "/depth/image_raw",
                        "sensor_msgs/msg/Image",
                        t_ns,
                        serialize(_image(t_ns, mm)),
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
                        serialize(_scan(t_ns, ranges, laser, st.sensor_rate_hz)),
                    )
                model = LaserModel(
                    x=vx,
                    y=vy,
                    yaw=vyaw,
                    fov=truth_fov,
                    mode=params.laser_mode,
                    polygon_max_gap=params.laser_polygon_max_gap,
                )
                # the message carries float32 angles and limits: map what the node will receive
                a_min, a_max, a_inc, r_min, r_max = (
                    float(np.float32(v))
                    for v in (
                        laser.angle_min,
                        laser.angle_max,
                        laser.angle_increment,
                        laser.range_min,
                        laser.range_max,
                    )
                )
                laser_views.append(
                    scan_to_counts(ranges, a_min, a_max, a_inc, r_min, r_max, model)
                )
            truth["stamp_ns"].append(t_ns)
            truth["pose"].append(pose)
            truth["depth_input"].append(depth_views[0])
            truth["depth_target"].append(fuse_views(*depth_views))
            truth["laser_input"].append(laser_views[0])
            truth["laser_target"].append(fuse_views(*laser_views))
            if progress is not None:
                progress(1)
    fm = free.to_arrays()
    np.savez_compressed(
        paths["truth"],
        stamp_ns=np.array(truth["stamp_ns"], dtype=np.int64),
        pose=np.array(truth["pose"], dtype=np.float64),
        depth_input=np.stack(truth["depth_input"]),
        depth_target=np.stack(truth["depth_target"]),
        laser_input=np.stack(truth["laser_input"]),
        laser_target=np.stack(truth["laser_target"]),
        **{f"free_{k}": v for k, v in fm.items()},
    )
    description = {
        "world": world_description(world, st.world_version),
        "settings": asdict(st),
        "sensors": {
            "camera": asdict(cam),
            "camera_z": params.camera_z,
            "camera_frame": "camera_depth_optical_frame",
            "laser": asdict(laser),
            "laser_frame": "laser",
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
