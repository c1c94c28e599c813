"""occupancy_mapper: one sensor message in, one observed proximal grid out.

``input: scan`` turns each ``scan`` (sensor_msgs/LaserScan) into evidence counts with
``core.laser``; ``input: depth`` turns each ``depth/image_raw`` (16UC1 mm or 32FC1 m) with its
``depth/camera_info`` into counts with ``core.depth``. Either way ``proxmap/observed``
(nav_msgs/OccupancyGrid, INTERFACES.md encoding) carries the input's stamp in ``frame_id``
(``base_link``): the grid is the sensor's view at the moment it was taken, nothing is fused over
time here, so no odometry or tf is needed.

Sensor poses are parameters rather than tf lookups: a pip install has no tf2, and a mapper that
waits for transforms is one more thing that silently stops. Bad input never stops the node: each
refused message is counted by reason on ``/diagnostics`` with a throttled warning, and the next
good message is processed as usual.

CameraInfo is matched to an image by stamp (the nearest within ``depth.camera_info_tolerance``), else
the newest one is used (an image that comes before any CameraInfo waits for the first one, in a
slot of one): drivers publish the two on separate topics, intrinsics rarely change, and
a lost CameraInfo must not cost an image. message_filters is not available on a pip install and
an exact-time synchroniser would drop every frame of a driver that stamps them differently.
"""

from __future__ import annotations

import collections
import math
import time
from typing import Any, Iterable

from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, LaserScan
from std_msgs.msg import Header

from ..core.depth import DepthCameraModel, check_camera_info, decode_depth_image, depth_to_counts
from ..core.errors import InputRejected
from ..core.grid import encode_counts
from ..core.laser import MODES as LASER_MODES
from ..core.laser import LaserModel, scan_to_counts
from .common import (NodeDiagnostics, StartupError, as_parameters, declare, declare_qos, geometry_parameters,
                     grid_msg, refuse_runtime_changes, run_node)

INPUTS = ("scan", "depth")


def _stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class CameraInfoMatcher:
    """Recent CameraInfo messages; the one for an image is the nearest in stamp, else the newest."""

    def __init__(self, tolerance_s: float, keep: int = 20):
        self.tolerance_ns = int(tolerance_s * 1e9)
        self._infos: collections.deque[CameraInfo] = collections.deque(maxlen=keep)
        self.fallbacks = 0  # images that used the newest CameraInfo, not a stamp match

    def add(self, info: CameraInfo) -> None:
        self._infos.append(info)

    def __len__(self) -> int:
        return len(self._infos)

    def match(self, stamp) -> CameraInfo:
        if not self._infos:
            raise InputRejected("camera_info_missing", "no CameraInfo received yet on depth/camera_info; "
                                                       "the image cannot be back-projected")
        t = _stamp_ns(stamp)
        nearest = min(self._infos, key=lambda info: abs(_stamp_ns(info.header.stamp) - t))
        if abs(_stamp_ns(nearest.header.stamp) - t) <= self.tolerance_ns:
            return nearest
        self.fallbacks += 1
        return self._infos[-1]


class OccupancyMapperNode(Node):
    """Sensor messages -> ``proxmap/observed``.

    Constructible in-process for composition, like every node of the package:
    ``OccupancyMapperNode(input='depth')`` or
    ``OccupancyMapperNode(parameter_overrides={'laser.fov': 1.57}, context=ctx)``.
    """

    def __init__(self, node_name: str = "occupancy_mapper", *, namespace: str | None = None, context=None,
                 parameter_overrides: dict[str, Any] | Iterable[Parameter] | None = None, **parameters: Any):
        super().__init__(node_name, namespace=namespace, context=context,
                         parameter_overrides=as_parameters(parameter_overrides) + as_parameters(parameters))
        self.input = declare(self, "input", "depth", "sensor to map: 'scan' (LaserScan) or 'depth' (Image + CameraInfo)",
                             choices=INPUTS, read_only=True)
        self.frame_id = declare(self, "frame_id", "base_link",
                                "frame of the published grid (the robot frame the sensor poses are given in)",
                                read_only=True)
        self.geometry = geometry_parameters(self)
        if self.input == "scan":
            self.laser = self._laser_parameters()
        else:
            self.camera = self._camera_parameters()
            tolerance = declare(self, "depth.camera_info_tolerance", 0.05,
                                "max stamp difference for a CameraInfo to count as the image's own [s]; "
                                "otherwise the newest CameraInfo is used", min_value=0.0, max_value=10.0)
            self.camera_infos = CameraInfoMatcher(tolerance)
            self._waiting_image: Image | None = None  # the newest image that came before any CameraInfo
        refuse_runtime_changes(self, ["input", "frame_id", "depth.camera_info_tolerance"])

        observed_qos = declare_qos(self, "observed", "reliable", 1)
        self.diag = NodeDiagnostics(self, hardware_id=self.input)
        self.pub = self.create_publisher(OccupancyGrid, "proxmap/observed", observed_qos)
        if self.input == "scan":
            scan_qos = declare_qos(self, "scan", "best_effort", 5)
            self.sub = self.create_subscription(LaserScan, "scan", self._on_scan, scan_qos)
            source = f"'{self.sub.topic_name}'"
        else:
            image_qos = declare_qos(self, "depth_image", "best_effort", 5)
            info_qos = declare_qos(self, "camera_info", "best_effort", 5)
            self.sub_info = self.create_subscription(CameraInfo, "depth/camera_info", self._on_camera_info, info_qos)
            self.sub = self.create_subscription(Image, "depth/image_raw", self._on_image, image_qos)
            self.diag.values["camera_info_fallbacks"] = lambda: self.camera_infos.fallbacks
            source = f"'{self.sub.topic_name}' + '{self.sub_info.topic_name}'"
        self.diag.values["input"] = self.input
        self.diag.set_status(DiagnosticStatus.OK, f"waiting for {self.input} input")
        self.get_logger().info(f"mapping {source} -> '{self.pub.topic_name}' in '{self.frame_id}', "
                               f"{self.geometry.size}x{self.geometry.size} cells of {self.geometry.resolution:.4f} m")

    # -- parameters --

    def _laser_parameters(self) -> LaserModel:
        d = LaserModel()
        x = declare(self, "laser.x", d.x, "laser origin in base_link, x [m]", min_value=-10.0, max_value=10.0)
        y = declare(self, "laser.y", d.y, "laser origin in base_link, y [m]", min_value=-10.0, max_value=10.0)
        yaw = declare(self, "laser.yaw", d.yaw, "laser heading in base_link [rad]", min_value=-math.pi, max_value=math.pi)
        fov = declare(self, "laser.fov", 0.0, "use only beams within this field of view, centred on the laser's "
                      "+x [rad]; 0 = every beam (models/proxmap_laser.pt is trained on 90-360 degree scans; "
                      "the paper's robot: 1.5708)", min_value=0.0, max_value=2 * math.pi)
        mode = declare(self, "laser.mode", d.mode, "free space: 'polygon' (visibility polygon, no gaps at range) or "
                       "'beams' (only the cells the beams cross)", choices=LASER_MODES)
        gap = declare(self, "laser.polygon_max_gap", d.polygon_max_gap,
                      "adjacent beams whose ranges differ by less than this bound a free wedge [m]",
                      min_value=0.0, max_value=100.0)
        inf_clears = declare(self, "laser.inf_clears", d.inf_clears,
                             "REP-117: a +inf reading (no return) clears the beam up to range_max")
        refuse_runtime_changes(self, ["laser.x", "laser.y", "laser.yaw", "laser.fov", "laser.mode",
                                      "laser.polygon_max_gap", "laser.inf_clears"])
        try:
            return LaserModel(x=x, y=y, yaw=yaw, fov=fov if fov > 0.0 else None, inf_clears=inf_clears,
                              mode=mode, polygon_max_gap=gap, geometry=self.geometry)
        except ValueError as err:
            raise StartupError(f"laser parameters: {err}") from err

    def _camera_parameters(self) -> DepthCameraModel:
        d = DepthCameraModel()
        pose = {}
        for axis in ("x", "y", "z"):
            pose[axis] = declare(self, f"camera.{axis}", getattr(d, axis),
                                 f"camera body frame origin in base_link, {axis} [m]", min_value=-10.0, max_value=10.0)
        for angle in ("roll", "pitch", "yaw"):
            pose[angle] = declare(self, f"camera.{angle}", getattr(d, angle),
                                  f"camera body frame (x forward, not optical) {angle} in base_link [rad]",
                                  min_value=-math.pi, max_value=math.pi)
        floor = declare(self, "depth.floor_tolerance", d.floor_tolerance,
                        "points within this height of the floor (z = 0 in base_link) are free floor [m]",
                        min_value=0.0, max_value=1.0)
        top = declare(self, "depth.max_obstacle_height", d.max_obstacle_height,
                      "points higher than this are ignored (ceiling, things the robot passes under) [m]",
                      min_value=0.0, max_value=10.0)
        min_range = declare(self, "depth.min_range", d.min_range, "depth values below this are ignored [m]",
                            min_value=0.0, max_value=100.0)
        max_range = declare(self, "depth.max_range", d.max_range, "depth values above this are ignored [m]",
                            min_value=0.0, max_value=100.0)
        fill = declare(self, "depth.floor_fill", d.floor_fill,
                       "also free the floor between neighbouring floor pixels (the image samples the floor "
                       "in rows that land several cells apart at range); false = floor points only, as the paper")
        names = [f"camera.{k}" for k in pose] + ["depth.floor_tolerance", "depth.max_obstacle_height",
                                                 "depth.min_range", "depth.max_range", "depth.floor_fill"]
        refuse_runtime_changes(self, names)
        try:
            return DepthCameraModel(**pose, floor_tolerance=floor, max_obstacle_height=top,
                                    min_range=min_range, max_range=max_range, floor_fill=fill,
                                    geometry=self.geometry)
        except ValueError as err:
            raise StartupError(f"camera parameters: {err}") from err

    # -- callbacks --

    def _on_scan(self, msg: LaserScan) -> None:
        self._process(msg, lambda: scan_to_counts(msg.ranges, msg.angle_min, msg.angle_max, msg.angle_increment,
                                                  msg.range_min, msg.range_max, self.laser))

    def _on_camera_info(self, info: CameraInfo) -> None:
        self.camera_infos.add(info)
        waiting, self._waiting_image = self._waiting_image, None
        if waiting is None:
            return
        if abs(_stamp_ns(waiting.header.stamp) - _stamp_ns(info.header.stamp)) <= self.camera_infos.tolerance_ns:
            self._on_image(waiting)
        else:
            self._refuse_waiting(waiting, "the first CameraInfo is not the image's")

    def _refuse_waiting(self, image: Image, why: str) -> None:
        self.diag.input_rate.tick()
        self.diag.reject(InputRejected("camera_info_missing", f"no CameraInfo for the image of "
                                       f"{_stamp_ns(image.header.stamp) / 1e9:.3f} s on depth/camera_info ({why}); "
                                       "it cannot be back-projected"))
        self.diag.set_status(DiagnosticStatus.WARN, "dropping input: camera_info_missing")

    def _on_image(self, msg: Image) -> None:
        if not len(self.camera_infos):
            # The two topics are not ordered with respect to each other: at start-up an image can
            # overtake its CameraInfo. Hold the newest one until the first CameraInfo arrives.
            if self._waiting_image is not None:
                self._refuse_waiting(self._waiting_image, "none received yet")
            self._waiting_image = msg
            return

        def counts():
            info = self.camera_infos.match(msg.header.stamp)
            fx, fy, cx, cy = check_camera_info(info.k, info.width, info.height, msg.width, msg.height)
            depth = decode_depth_image(msg.data, msg.encoding, msg.height, msg.width, msg.step,
                                       bool(msg.is_bigendian))
            return depth_to_counts(depth, fx, fy, cx, cy, self.camera)
        self._process(msg, counts)

    def _process(self, msg, make_counts) -> None:
        started = time.perf_counter()
        self.diag.input_rate.tick()
        try:
            counts = make_counts()
        except InputRejected as err:
            self.diag.reject(err)
            self.diag.set_status(DiagnosticStatus.WARN, f"dropping input: {err.reason}")
            return
        header = Header(stamp=msg.header.stamp, frame_id=self.frame_id)
        self.pub.publish(grid_msg(encode_counts(counts), self.geometry, header))
        self.diag.output_rate.tick()
        self.diag.latency.add(time.perf_counter() - started)
        if self.diag.level != DiagnosticStatus.OK or self.diag.output_rate.total == 1:
            self.diag.set_status(DiagnosticStatus.OK, f"mapping {self.input}")


def main(args=None) -> int:
    return run_node(OccupancyMapperNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
