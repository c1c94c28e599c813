"""occupancy_mapper: one sensor message in, one observed proximal grid out.

``input: scan`` turns each ``scan`` (sensor_msgs/LaserScan) into evidence counts with
``core.laser``; ``input: depth`` turns each ``depth/image_raw`` (16UC1 mm or 32FC1 m) with its
``depth/camera_info`` into counts with ``core.depth``. Either way ``proxmap/observed``
(nav_msgs/OccupancyGrid, the encoding of docs/interfaces.md) carries the input's stamp in
``frame_id`` (``base_link``): the grid is the sensor's view at the moment it was taken, nothing is
fused over time here, so no odometry or tf is needed.

Sensor mounts follow the message's ``frame_id``: the transform grid frame -> sensor frame from
``/tf_static`` (composed through the static tree by ``core.tf_tree``) where it is known, else the
mount parameters. The live node subscribes to ``/tf_static`` where tf2_msgs is importable (a full
ROS install); the bag tools read it from the bag file and hand it over (``add_static_transforms``).
Only static transforms: a mapper that waits for dynamic tf is one more thing that silently stops.
A frame with no transform while the mount parameters are the defaults is said once (throttled,
after ``core.tf_tree.STATIC_TF_PATIENCE_S`` in which /tf_static may still arrive) and on
``/diagnostics`` (``mount``), never guessed silently. A depth mount that is wrong although
known (a camera 1.35 m up read as the default 0.5 m, level) turns the floor into obstacles; the
node watches the share of the lowest image rows that lands as obstacle (``core.depth.FloorCheck``)
and warns, throttled and under ``floor_check`` on ``/diagnostics``, when most of it does.
Bad input never stops the node: each
refused message is counted by reason on ``/diagnostics`` with a throttled warning, and the next
good message is processed as usual.

CameraInfo is matched to an image by stamp (the nearest within ``depth.camera_info_tolerance``),
else the newest one is used (an image that comes before any CameraInfo waits for the first one, in
a slot of one): drivers publish the two on separate topics, intrinsics rarely change, and
a lost CameraInfo must not cost an image. message_filters is not available on a pip install and
an exact-time synchroniser would drop every frame of a driver that stamps them differently.
"""

from __future__ import annotations

import collections
import time

from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import CameraInfo, Image, LaserScan
from std_msgs.msg import Header

from ..core.cache import GeometryCache
from ..core.depth import DEPTH_PARAMETERS, DepthCameraModel, depth_to_counts
from ..core.depth import lower_image_obstacle_share
from ..core.depth_image import check_image_size, check_intrinsics, decode_depth_message
from ..core.errors import InputRejected
from ..core.floor_check import FloorCheck
from ..core.grid import encode_counts
from ..core.grid_params import GRID_PARAMETERS, geometry_of
from ..core.laser import LASER_PARAMETERS, LaserModel, scan_to_counts
from ..core.params import Param, ParamTable, qos_rows
from ..core.stamps import stamp_ns
from ..core.time_jumps import StampJumpDetector
from ..core.tf_tree import MountResolver, flip_scan, transforms_from_msg
from ..inputs import DEFAULT_INPUT, INPUTS
from ..ros.diagnostics import NodeDiagnostics, TopicMonitor
from ..ros.errors import StartupError
from ..ros.grid_msgs import grid_msg
from ..ros.lifecycle import ManagedNode
from ..ros.parameters import declare_param, declare_table
from ..ros.qos import qos_profile
from ..ros.run import run_node

# Bounded work. The per-geometry tables grow with the beam / pixel count (about 3 kB per beam,
# 40 B per pixel on the paper's grid) and so does the work per message.
#: 8192 beams: every 2D laser on the market (a 0.05 degree, 360 degree scan has 7200)
MAX_BEAMS = 8192
#: 1280x720: the largest depth mode of common robot depth cameras (RealSense D4xx, Orbbec)
MAX_PIXELS = 1280 * 720
#: 128 MiB: several of the largest allowed geometries (about 25-45 MB each) at once
CACHE_MAX_BYTES = 128 << 20
#: a new geometry costs 80-180 ms (640x480) and up to about a second at the limits above; one a
#: second on average (bursts of four: start-up, a second camera) keeps a churning publisher from
#: taking more than a fraction of a core, and its other messages are refused and counted
MAX_REBUILDS_PER_S = 1.0


INPUT = Param(
    "input",
    DEFAULT_INPUT,
    "sensor to map: 'scan' (LaserScan) or 'depth' (Image + CameraInfo)",
    choices=INPUTS,
    read_only=True,
)
#: parameters of either input; every one of the mapper's parameters is fixed at start-up
COMMON_PARAMETERS = (
    ParamTable(
        (
            INPUT,
            Param(
                "frame_id",
                "base_link",
                "frame of the published grid (the robot frame the sensor poses are given in)",
                read_only=True,
            ),
            Param(
                "use_tf_static",
                True,
                "take the sensor mount from /tf_static (frame_id -> the message's frame) where "
                "known, else from the mount parameters",
                read_only=True,
            ),
        )
    )
    + GRID_PARAMETERS
    + ParamTable(
        (
            Param(
                "cache.max_bytes",
                CACHE_MAX_BYTES,
                "memory for the cached per-geometry tables (scan angles or camera K and image "
                "size) [bytes]; least recently used ones are evicted beyond it",
                min_value=0,
                max_value=1 << 40,
                read_only=True,
            ),
            Param(
                "cache.max_rebuilds_per_s",
                MAX_REBUILDS_PER_S,
                "new sensor geometries built per second on average (bursts of 4); messages "
                "needing more are refused as geometry_churn [1/s]",
                min_value=0.001,
                max_value=1e6,
                read_only=True,
            ),
            *qos_rows("observed", "reliable", 1),
        )
    )
)
#: the parameters only one input has: the other input's names do not exist on the node
INPUT_PARAMETERS = {
    "depth": DEPTH_PARAMETERS
    + ParamTable(
        (
            Param(
                "depth.camera_info_tolerance",
                0.05,
                "max stamp difference for a CameraInfo to count as the image's own [s]; "
                "otherwise the newest CameraInfo is used",
                min_value=0.0,
                max_value=10.0,
                read_only=True,
            ),
            Param(
                "depth.max_pixels",
                MAX_PIXELS,
                "images with more pixels (width x height) are refused (image_too_large): their "
                "tables and work grow with the pixel count",
                min_value=1,
                max_value=10**9,
                read_only=True,
            ),
            *qos_rows("depth_image", "best_effort", 5),
            *qos_rows("camera_info", "best_effort", 5),
        )
    ),
    "scan": LASER_PARAMETERS
    + ParamTable(
        (
            Param(
                "laser.max_beams",
                MAX_BEAMS,
                "scans with more beams are refused (too_many_beams): their tables and work grow "
                "with the beam count",
                min_value=2,
                max_value=10**7,
                read_only=True,
            ),
            *qos_rows("scan", "best_effort", 5),
        )
    ),
}
assert set(INPUT_PARAMETERS) == set(INPUTS)
#: every parameter the mapper may have, for the docs: the common ones, then each input's
PARAMETERS = ParamTable(
    COMMON_PARAMETERS.params + INPUT_PARAMETERS["depth"].params + INPUT_PARAMETERS["scan"].params
)


def parameters(input_name: str) -> ParamTable:
    """The parameters a mapper of ``input_name`` declares."""
    return COMMON_PARAMETERS + INPUT_PARAMETERS[input_name]


class CameraInfoMatcher:
    """Recent CameraInfo messages; the one for an image is the nearest in stamp, else the
    newest."""

    def __init__(self, tolerance_s: float, keep: int = 20):
        self.tolerance_ns = int(tolerance_s * 1e9)
        self._infos: collections.deque[CameraInfo] = collections.deque(maxlen=keep)
        self.fallbacks = 0  # images that used the newest CameraInfo, not a stamp match

    def add(self, info: CameraInfo) -> None:
        self._infos.append(info)

    def __len__(self) -> int:
        return len(self._infos)

    def forget_all_but_newest(self) -> None:
        """Time jumped: stamps from before match nothing; the newest still knows the lens."""
        while len(self._infos) > 1:
            self._infos.popleft()

    def match(self, stamp) -> CameraInfo:
        if not self._infos:
            raise InputRejected(
                "camera_info_missing",
                "no CameraInfo received yet on depth/camera_info; "
                "the image cannot be back-projected",
            )
        t = stamp_ns(stamp)
        nearest = min(self._infos, key=lambda info: abs(stamp_ns(info.header.stamp) - t))
        if abs(stamp_ns(nearest.header.stamp) - t) <= self.tolerance_ns:
            return nearest
        self.fallbacks += 1
        return self._infos[-1]


class OccupancyMapperNode(ManagedNode):
    """Sensor messages -> ``proxmap/observed``.

    Constructible in-process for composition, like every node of the package:
    ``OccupancyMapperNode(input='depth')`` or
    ``OccupancyMapperNode(parameter_overrides={'laser.fov': 1.57}, context=ctx)``.
    """

    NODE_NAME = "occupancy_mapper"

    # intrinsics are state (the matcher keeps the recent ones), kept while a managed node is
    # inactive
    LIFECYCLE_OPEN_TOPICS = ("depth/camera_info",)

    def setup(self) -> None:
        """Parameters, the sensor model, the publisher and subscriptions.

        Run by the configure transition (``ros.lifecycle.ManagedNode``).
        """
        self.input = declare_param(self, INPUT)
        table = parameters(self.input)
        values = declare_table(self, table)
        self.frame_id = values["frame_id"]
        self.geometry = geometry_of(values)
        model = LaserModel if self.input == "scan" else DepthCameraModel
        try:
            sensor = table.settings(values, model(geometry=self.geometry))
        except ValueError as err:
            what = "laser" if self.input == "scan" else "camera"
            raise StartupError(f"{what} parameters: {err}") from err
        if self.input == "scan":
            self.laser, self.max_beams = sensor, values["laser.max_beams"]
        else:
            self.camera, self.max_pixels = sensor, values["depth.max_pixels"]
        if self.input == "depth":
            self.camera_infos = CameraInfoMatcher(values["depth.camera_info_tolerance"])
            # the newest image that came before any CameraInfo
            self._waiting_image: Image | None = None
        self.tables = GeometryCache(
            max_bytes=values["cache.max_bytes"],
            rebuilds_per_s=values["cache.max_rebuilds_per_s"],
            what="scan geometry" if self.input == "scan" else "camera geometry",
        )
        self.mounts = self._mount_resolver()

        self.diag = NodeDiagnostics(self, hardware_id=self.input)
        self.stamp_jumps = StampJumpDetector()
        self.pub = self.create_publisher(
            OccupancyGrid, "proxmap/observed", qos_profile(values, "observed")
        )
        if self.input == "scan":
            self.monitor = TopicMonitor(self, self.diag, "scan")
            self.sub = self.create_subscription(
                LaserScan, "scan", self._on_scan, qos_profile(values, "scan")
            )
            source = f"'{self.sub.topic_name}'"
        else:
            self.monitor = TopicMonitor(self, self.diag, "depth_image")
            self.info_monitor = TopicMonitor(self, self.diag, "camera_info")
            self.sub_info = self.create_subscription(
                CameraInfo,
                "depth/camera_info",
                self._on_camera_info,
                qos_profile(values, "camera_info"),
            )
            self.sub = self.create_subscription(
                Image, "depth/image_raw", self._on_image, qos_profile(values, "depth_image")
            )
            self.diag.values["camera_info_fallbacks"] = lambda: self.camera_infos.fallbacks
            # a wrong mount turns the floor into obstacles silently: watched, warned (throttled)
            self.floor_check = FloorCheck()
            self.diag.values["floor_check"] = lambda: self.floor_check.status()
            source = f"'{self.sub.topic_name}' + '{self.sub_info.topic_name}'"
        self.diag.values["input"] = self.input
        self.mount_source = "none yet"
        self.diag.values["mount"] = lambda: self.mount_source
        self.diag.values["tf_static"] = (
            self._subscribe_tf_static() if values["use_tf_static"] else "off (use_tf_static false)"
        )
        self.diag.values.update(self.tables.figures("geometry_cache"))
        self.diag.set_status(DiagnosticStatus.OK, f"waiting for {self.input} input")
        self.get_logger().info(
            f"mapping {source} -> '{self.pub.topic_name}' in '{self.frame_id}', "
            f"{self.geometry.size}x{self.geometry.size} cells of {self.geometry.resolution:.4f} m"
        )

    # -- mounts --

    def _mount_resolver(self) -> MountResolver:
        model: LaserModel | DepthCameraModel
        names: tuple[str, ...]
        if self.input == "scan":
            model, names = self.laser, ("x", "y", "yaw")
        else:
            model, names = self.camera, ("x", "y", "z", "roll", "pitch", "yaw")
        default = type(model)()
        defaults = all(getattr(model, n) == getattr(default, n) for n in names)
        return MountResolver(
            self.frame_id, model, "laser" if self.input == "scan" else "camera", defaults
        )

    def _subscribe_tf_static(self) -> str:
        """Subscribe to /tf_static where its type exists; the diagnostics value says which."""
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            return (
                "not subscribed (tf2_msgs not installed: mount parameters, or bag tools' "
                "/tf_static)"
            )
        from ..ros.qos import STATIC_TF_QOS

        self.sub_tf_static = self.create_subscription(
            TFMessage,
            "/tf_static",
            lambda msg: self.add_static_transforms(transforms_from_msg(msg)),
            STATIC_TF_QOS,
        )
        return "subscribed"

    def add_static_transforms(self, transforms) -> None:
        """Static transforms (``core.tf_tree.StaticTransform``) the mounts are looked up in."""
        self.mounts.add(transforms)

    def _mount(self, frame_id: str):
        mount = self.mounts.resolve_live(frame_id, time.monotonic())
        self.mount_source = mount.source
        if mount.problem:
            self.diag.warn_throttled("mount", mount.problem)
            self.mount_source = f"{mount.source}: {mount.problem}"
        return mount

    # -- callbacks --

    def _stamp_jumped(self, stamp) -> None:
        """The sensor's stamps went back although our clock did not: time jumped all the same."""
        delta = self.stamp_jumps.observe(stamp_ns(stamp))
        if delta is not None:
            self._time_jumped(delta)

    def on_time_jump(self, delta_s: float) -> None:
        """CameraInfo kept for stamp matching is from before the jump (the newest stays)."""
        if self.input == "depth":
            self.camera_infos.forget_all_but_newest()
        self.stamp_jumps.reset()

    def _on_scan(self, msg: LaserScan) -> None:
        self._stamp_jumped(msg.header.stamp)
        self.monitor.on_message(msg.header.stamp)
        mount = self._mount(msg.header.frame_id)
        ranges, angle_min, angle_max = msg.ranges, msg.angle_min, msg.angle_max
        if mount.flipped:
            ranges, angle_min, angle_max = flip_scan(ranges, angle_min, msg.angle_increment)
        self._process(
            msg,
            lambda: scan_to_counts(
                ranges,
                angle_min,
                angle_max,
                msg.angle_increment,
                msg.range_min,
                msg.range_max,
                mount.model,
                cache=self.tables,
                max_beams=self.max_beams,
            ),
        )

    def _on_camera_info(self, info: CameraInfo) -> None:
        self.info_monitor.on_message(info.header.stamp)
        try:  # a garbage K would give an all-unknown grid per image without a word: refuse it here
            check_intrinsics(info.k)
        except InputRejected as err:
            self.diag.input_rate.tick()
            self.diag.reject(InputRejected(err.reason, f"CameraInfo refused: {err.detail}"))
            self.diag.set_status(DiagnosticStatus.WARN, f"dropping input: {err.reason}")
            return
        self.camera_infos.add(info)
        waiting, self._waiting_image = self._waiting_image, None
        if waiting is None:
            return
        if (
            abs(stamp_ns(waiting.header.stamp) - stamp_ns(info.header.stamp))
            <= self.camera_infos.tolerance_ns
        ):
            self._on_image(waiting, replayed=True)
        else:
            self._refuse_waiting(waiting, "the first CameraInfo is not the image's")

    def _refuse_waiting(self, image: Image, why: str) -> None:
        self.diag.input_rate.tick()
        self.diag.reject(
            InputRejected(
                "camera_info_missing",
                f"no CameraInfo for the image of "
                f"{stamp_ns(image.header.stamp) / 1e9:.3f} s on depth/camera_info ({why}); "
                "it cannot be back-projected",
            )
        )
        self.diag.set_status(DiagnosticStatus.WARN, "dropping input: camera_info_missing")

    def _on_image(self, msg: Image, replayed: bool = False) -> None:
        if not replayed:
            self._stamp_jumped(msg.header.stamp)
            self.monitor.on_message(msg.header.stamp)
        if not len(self.camera_infos):
            # The two topics are not ordered with respect to each other: at start-up an image can
            # overtake its CameraInfo. Hold the newest one until the first CameraInfo arrives.
            if self._waiting_image is not None:
                self._refuse_waiting(self._waiting_image, "none received yet")
            self._waiting_image = msg
            return

        def counts():
            check_image_size(msg.width, msg.height, self.max_pixels)
            info = self.camera_infos.match(msg.header.stamp)
            depth, (fx, fy, cx, cy) = decode_depth_message(msg, info)
            model = self._mount(msg.header.frame_id).model
            counts = depth_to_counts(depth, fx, fy, cx, cy, model, cache=self.tables)
            problem = self.floor_check.add(
                *lower_image_obstacle_share(depth, fx, fy, cx, cy, model, cache=self.tables)
            )
            if problem:
                self.diag.warn_throttled("floor_check", problem)
            return counts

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
