"""The bundled sample bags: a small room with boxes, seen by a laser and by a depth camera.

``sample_world()`` is the one place the world comes from; swap it for the simulator's world
and ``proxmap bags make`` renders the same bags from that instead. A world only has to offer
``cast(origins, directions)`` (distance along unit rays to the first surface, inf where none),
``describe()`` (a JSON-able description, saved next to the bags so tests know where the
obstacles are) and ``footprints()`` (obstacle rectangles on the floor, in the world frame).

Frames: the world frame is the bags' ``odom`` frame (the robot starts inside it, not at its
origin); ``base_link`` follows REP-103; the laser (``laser``) and the depth camera
(``camera_depth_optical_frame``) sit where the mapper's default parameters put them, so the
bags replay through a default ``occupancy_mapper`` without extra parameters.
"""

from __future__ import annotations

import array
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from ..core.transforms import BODY_FROM_OPTICAL, quaternion_from_yaw, rotation_rpy

__all__ = ["BoxRoom", "SampleSensors", "sample_world", "trajectory", "make_sample_bags",
           "SCAN_BAG", "DEPTH_BAG", "WORLD_FILE"]

SCAN_BAG = "sample_scan"
DEPTH_BAG = "sample_depth"
WORLD_FILE = "sample_world.json"
EPOCH_NS = 1_700_000_000 * 1_000_000_000  # fixed start time: every run writes the same stamps and data


@dataclass(frozen=True)
class BoxRoom:
    """A closed rectangular room (walls as thin boxes) with axis-aligned boxes on or above the floor."""

    length: float = 8.0  # room interior along world x [m]
    width: float = 6.0  # along world y [m]
    height: float = 2.6  # ceiling [m]
    boxes: tuple[tuple[str, tuple[float, ...]], ...] = (
        # name, (xmin, ymin, zmin, xmax, ymax, zmax) in the world frame [m]
        ("box_ahead", (3.0, 2.6, 0.0, 3.6, 3.4, 0.8)),
        ("box_right", (4.6, 0.9, 0.0, 5.4, 1.7, 1.2)),
        ("box_left", (4.2, 4.4, 0.0, 4.8, 5.1, 0.5)),
        ("crate_far", (6.2, 2.2, 0.0, 6.8, 2.9, 0.6)),
        ("high_shelf", (6.9, 3.2, 1.3, 7.9, 4.6, 1.6)),  # above the robot: the depth model ignores it
    )
    wall_thickness: float = 0.1

    def _solids(self) -> np.ndarray:
        t, L, W, H = self.wall_thickness, self.length, self.width, self.height
        walls = [(-t, -t, 0.0, 0.0, W + t, H), (L, -t, 0.0, L + t, W + t, H),
                 (-t, -t, 0.0, L + t, 0.0, H), (-t, W, 0.0, L + t, W + t, H)]
        return np.array(walls + [b for _, b in self.boxes], dtype=np.float64)

    def footprints(self) -> list[tuple[str, tuple[float, float, float, float]]]:
        """(name, (xmin, ymin, xmax, ymax)) of every obstacle a robot at floor level can hit."""
        t, L, W = self.wall_thickness, self.length, self.width
        out = [("wall_west", (-t, -t, 0.0, W + t)), ("wall_east", (L, -t, L + t, W + t)),
               ("wall_south", (-t, -t, L + t, 0.0)), ("wall_north", (-t, W, L + t, W + t))]
        out += [(name, (b[0], b[1], b[3], b[4])) for name, b in self.boxes if b[2] <= 1.0]
        return out

    def describe(self) -> dict[str, Any]:
        return {"kind": "box_room", "frame": "odom", "length": self.length, "width": self.width,
                "height": self.height,
                "boxes": [{"name": n, "min": list(b[:3]), "max": list(b[3:])} for n, b in self.boxes],
                "footprints": [{"name": n, "xmin": f[0], "ymin": f[1], "xmax": f[2], "ymax": f[3]}
                               for n, f in self.footprints()]}

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Distance along each unit ray to the first floor, ceiling, wall or box surface (inf: none)."""
        o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        o = np.broadcast_to(o, d.shape)
        best = np.full(d.shape[0], np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            for plane_z, sign in ((0.0, -1.0), (self.height, 1.0)):
                t = (plane_z - o[:, 2]) / d[:, 2]
                ok = (sign * d[:, 2] > 1e-12) & (t > 0)
                best = np.where(ok & (t < best), t, best)
            inv = 1.0 / d
            for box in self._solids():
                t1 = (box[:3] - o) * inv
                t2 = (box[3:] - o) * inv
                near = np.nanmax(np.minimum(t1, t2), axis=1)
                far = np.nanmin(np.maximum(t1, t2), axis=1)
                hit = (near <= far) & (near > 0)
                best = np.where(hit & (near < best), near, best)
        return best


def sample_world() -> BoxRoom:
    """THE world of the sample bags (replace this function to render another world)."""
    return BoxRoom()


@dataclass(frozen=True)
class SampleSensors:
    """Sensor placement and settings of the sample bags (the mapper's defaults where they overlap)."""

    duration_s: float = 5.0
    sensor_rate_hz: float = 10.0
    odom_rate_hz: float = 20.0
    plan_rate_hz: float = 1.0
    # laser: Hokuyo-like 270 degree scan at base_link's origin, 0.2 m up
    laser_z: float = 0.2
    laser_beams: int = 1081
    laser_fov: float = math.radians(270.0)
    laser_range_min: float = 0.05
    laser_range_max: float = 20.0
    laser_noise_m: float = 0.005
    # depth camera: 0.5 m up, looking forward (DepthCameraModel defaults), 90 degree horizontal FOV
    camera_z: float = 0.5
    width: int = 240
    height: int = 180
    hfov: float = math.radians(90.0)
    depth_max_m: float = 10.0
    seed: int = 7
    intrinsics: tuple[float, float, float, float] = field(init=False)

    def __post_init__(self) -> None:
        fx = (self.width / 2.0) / math.tan(self.hfov / 2.0)
        object.__setattr__(self, "intrinsics", (fx, fx, (self.width - 1) / 2.0, (self.height - 1) / 2.0))


def trajectory(t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """World pose (x, y, yaw) and twist (v, omega) of the robot at time t [s]: a gentle left arc
    that starts facing ``box_ahead`` and stays clear of every obstacle."""
    v, omega = 0.25, 0.12
    x0, y0, yaw0 = 0.8, 3.0, 0.0
    t = np.asarray(t, dtype=np.float64)
    r = v / omega
    yaw = yaw0 + omega * t
    x = x0 + r * (np.sin(yaw) - math.sin(yaw0))
    y = y0 - r * (np.cos(yaw) - math.cos(yaw0))
    return x, y, yaw, v, omega


def render_scan(world, pose, sensors: SampleSensors, rng: np.random.Generator) -> np.ndarray:
    x, y, yaw = pose
    angles = -sensors.laser_fov / 2 + np.arange(sensors.laser_beams) * (sensors.laser_fov / (sensors.laser_beams - 1))
    dirs = np.stack([np.cos(yaw + angles), np.sin(yaw + angles), np.zeros_like(angles)], axis=1)
    ranges = world.cast(np.array([x, y, sensors.laser_z]), dirs)
    ranges = ranges + rng.normal(0.0, sensors.laser_noise_m, ranges.shape)
    ranges[ranges > sensors.laser_range_max] = np.inf  # REP-117: no return within range
    return ranges.astype(np.float32)


def render_depth(world, pose, sensors: SampleSensors) -> np.ndarray:
    """16UC1 depth in millimetres (0 = no return), pinhole optical frame, z = depth."""
    fx, fy, cx, cy = sensors.intrinsics
    x, y, yaw = pose
    u, v = np.meshgrid(np.arange(sensors.width), np.arange(sensors.height))
    optical = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u, dtype=np.float64)], axis=-1).reshape(-1, 3)
    world_from_body = rotation_rpy(0.0, 0.0, yaw)
    rays = optical @ (world_from_body @ BODY_FROM_OPTICAL).T  # z-depth 1 per ray, not unit length
    norms = np.linalg.norm(rays, axis=1)
    distance = world.cast(np.array([x, y, sensors.camera_z]), rays / norms[:, None])
    depth = distance / norms  # along the optical axis
    depth_mm = np.rint(depth * 1000.0)
    depth_mm[~np.isfinite(depth) | (depth > sensors.depth_max_m)] = 0
    return depth_mm.reshape(sensors.height, sensors.width).astype(np.uint16)


# --- messages --------------------------------------------------------------------------------

def _stamp(msg, t_ns: int) -> None:
    msg.sec, msg.nanosec = divmod(int(t_ns), 1_000_000_000)


def _odometry(t_ns: int, t: float):
    from nav_msgs.msg import Odometry
    x, y, yaw, v, omega = trajectory(t)
    msg = Odometry()
    _stamp(msg.header.stamp, t_ns)
    msg.header.frame_id = "odom"
    msg.child_frame_id = "base_link"
    msg.pose.pose.position.x, msg.pose.pose.position.y = float(x), float(y)
    q = quaternion_from_yaw(float(yaw))
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = q
    msg.twist.twist.linear.x = v
    msg.twist.twist.angular.z = omega
    return msg


def _cmd_vel(t: float):
    from geometry_msgs.msg import Twist
    _, _, _, v, omega = trajectory(t)
    msg = Twist()
    msg.linear.x = v
    msg.angular.z = omega
    return msg


def _plan(t_ns: int, t: float, horizon_s: float = 10.0):
    """The path ahead (what a planner would publish): the rest of the arc, in odom."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg
    msg = PathMsg()
    _stamp(msg.header.stamp, t_ns)
    msg.header.frame_id = "odom"
    times = t + np.arange(0.0, horizon_s, 0.4)
    xs, ys, yaws, _, _ = trajectory(times)
    for x, y, yaw in zip(xs, ys, yaws):
        p = PoseStamped()
        p.header = msg.header
        p.pose.position.x, p.pose.position.y = float(x), float(y)
        q = quaternion_from_yaw(float(yaw))
        p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w = q
        msg.poses.append(p)
    return msg


def _scan_msg(t_ns: int, ranges: np.ndarray, sensors: SampleSensors):
    from sensor_msgs.msg import LaserScan
    msg = LaserScan()
    _stamp(msg.header.stamp, t_ns)
    msg.header.frame_id = "laser"
    msg.angle_min = -sensors.laser_fov / 2
    msg.angle_max = sensors.laser_fov / 2
    msg.angle_increment = sensors.laser_fov / (sensors.laser_beams - 1)
    msg.scan_time = 1.0 / sensors.sensor_rate_hz
    msg.time_increment = 0.0
    msg.range_min = sensors.laser_range_min
    msg.range_max = sensors.laser_range_max
    msg.ranges = array.array("f", ranges.astype(np.float32).tobytes())
    return msg


def camera_info_msg(t_ns: int, sensors: SampleSensors, frame_id: str = "camera_depth_optical_frame"):
    from sensor_msgs.msg import CameraInfo
    fx, fy, cx, cy = sensors.intrinsics
    msg = CameraInfo()
    _stamp(msg.header.stamp, t_ns)
    msg.header.frame_id = frame_id
    msg.width, msg.height = sensors.width, sensors.height
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    return msg


def depth_image_msg(t_ns: int, depth_mm: np.ndarray, frame_id: str = "camera_depth_optical_frame"):
    from sensor_msgs.msg import Image
    msg = Image()
    _stamp(msg.header.stamp, t_ns)
    msg.header.frame_id = frame_id
    msg.height, msg.width = depth_mm.shape
    msg.encoding = "16UC1"
    msg.is_bigendian = 0
    msg.step = depth_mm.shape[1] * 2
    msg.data = depth_mm.astype("<u2").tobytes()
    return msg


def _timeline(sensors: SampleSensors) -> Iterator[tuple[int, str]]:
    """(time offset ns, what) in time order; sensor frames at 0, 1/rate, ..."""
    events = []
    for name, rate in (("sensor", sensors.sensor_rate_hz), ("odom", sensors.odom_rate_hz),
                       ("plan", sensors.plan_rate_hz)):
        n = int(round(sensors.duration_s * rate))
        events += [(int(round(k * 1e9 / rate)), name) for k in range(n)]
    order = {"odom": 0, "plan": 1, "sensor": 2}
    return iter(sorted(events, key=lambda e: (e[0], order[e[1]])))


def make_sample_bags(directory: str | Path, *, sensors: SampleSensors | None = None,
                     world_factory: Callable[[], Any] = sample_world, progress=None) -> dict[str, Path]:
    """Write ``sample_scan`` and ``sample_depth`` (and the world description) into ``directory``.

    Existing bags are not overwritten (``BagError``); delete them to regenerate.
    """
    from .codec import serialize
    from .io import BagError, BagWriter

    sensors = sensors or SampleSensors()
    world = world_factory()
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = {SCAN_BAG: directory / SCAN_BAG, DEPTH_BAG: directory / DEPTH_BAG}
    for p in paths.values():
        if p.exists():
            raise BagError(f"'{p}' already exists; delete it to regenerate the sample bags")
    rng = np.random.default_rng(sensors.seed)
    with BagWriter(paths[SCAN_BAG]) as scan_bag, BagWriter(paths[DEPTH_BAG]) as depth_bag:
        for offset, what in _timeline(sensors):
            t_ns = EPOCH_NS + offset
            t = offset / 1e9
            if what == "odom":
                data = serialize(_odometry(t_ns, t))
                for bag in (scan_bag, depth_bag):
                    bag.write("/odom", "nav_msgs/msg/Odometry", t_ns, data)
                data = serialize(_cmd_vel(t))
                for bag in (scan_bag, depth_bag):
                    bag.write("/cmd_vel_nav", "geometry_msgs/msg/Twist", t_ns, data)
            elif what == "plan":
                data = serialize(_plan(t_ns, t))
                for bag in (scan_bag, depth_bag):
                    bag.write("/plan", "nav_msgs/msg/Path", t_ns, data)
            else:
                x, y, yaw, _, _ = trajectory(t)
                pose = (float(x), float(y), float(yaw))
                ranges = render_scan(world, pose, sensors, rng)
                scan_bag.write("/scan", "sensor_msgs/msg/LaserScan", t_ns, serialize(_scan_msg(t_ns, ranges, sensors)))
                depth_bag.write("/depth/camera_info", "sensor_msgs/msg/CameraInfo", t_ns,
                                serialize(camera_info_msg(t_ns, sensors)))
                depth_bag.write("/depth/image_raw", "sensor_msgs/msg/Image", t_ns,
                                serialize(depth_image_msg(t_ns, render_depth(world, pose, sensors))))
                if progress is not None:
                    progress(1)
    description = {"world": world.describe(),
                   "sensors": {k: v for k, v in sensors.__dict__.items()},
                   "bags": {SCAN_BAG: ["/scan", "/odom", "/cmd_vel_nav", "/plan"],
                            DEPTH_BAG: ["/depth/image_raw", "/depth/camera_info", "/odom", "/cmd_vel_nav", "/plan"]},
                   "note": "odom is the world frame; base_link follows trajectory(); made by 'proxmap bags make'"}
    (directory / WORLD_FILE).write_text(json.dumps(description, indent=1) + "\n")
    return paths


def frame_count(sensors: SampleSensors | None = None) -> int:
    sensors = sensors or SampleSensors()
    return int(round(sensors.duration_s * sensors.sensor_rate_hz))
