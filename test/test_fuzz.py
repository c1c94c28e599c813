"""A corpus of malformed messages for every input of every node.

Every field of each input type gets NaN, infinities, huge and negative values, empty or
mismatched lengths, wrong encodings and frames, and, for the plan that the governor reads raw,
bytes that are not a Path at all. (Bytes that do not deserialize on a typed subscription never
reach a node: Fast DDS discards them in the middleware, where no node can count them.)
One running node per node type (a laser mapper, a depth mapper, the predictor with the packaged
model, the governor) serves the whole corpus, case after case, as deployed nodes run
(``PerNodeExecutors(survive_errors=True)``, so an error inside rclpy's own take is survived and
counted too). Each case asserts that exactly its drop reason was counted once, or, for the odd
but legal messages, that the node answered as usual; the last test asserts that every node is
still spinning, still serves a good message, shows the same counts on /diagnostics, and that no
command the governor sent was faster than the one it was given (or anything but zero for a
non-finite one).

The nodes run in this process (their own context, each on its own executor thread): the counts
are read from the node objects at once instead of from /diagnostics at 1 Hz, which keeps some
ninety cases within a few seconds.
"""

from __future__ import annotations

import collections
import math
import os
import threading
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time as TimeMsg
from conftest import spin_until, wait_for_subscribers
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CameraInfo, Image, LaserScan
from std_msgs.msg import Header

from proxmap_ros.core.grid import PROXIMAL_GRID as G
from proxmap_ros.core.grid import GridGeometry
from proxmap_ros.ros.executors import PerNodeExecutors
from proxmap_ros.ros.grid_msgs import grid_msg

NAN, INF = math.nan, math.inf
PID = os.getpid()
CMD = (0.5, 0.4)
MAX_PLAN_POSES = 1000
RELIABLE_1000 = {"reliability": "reliable", "depth": 1000}


def _qos(*endpoints) -> dict:
    return {f"qos.{e}.{k}": v for e in endpoints for k, v in RELIABLE_1000.items()}


# --- the running nodes and the test's side ----------------------------------------------------


class Rig:
    """The four nodes, a probe node publishing into them, and what they answered."""

    def __init__(self):
        from proxmap_ros.nodes.occupancy_mapper import OccupancyMapperNode
        from proxmap_ros.nodes.predictor import PredictorNode
        from proxmap_ros.nodes.speed_governor import SpeedGovernor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.ns = {k: f"/fuzz_{PID}/{k}" for k in ("scan", "depth", "predictor", "governor")}
        ctx = self.context
        self.nodes = {
            "scan": OccupancyMapperNode(
                f"fuzz_scan_{PID}",
                namespace=self.ns["scan"],
                context=ctx,
                parameter_overrides={"input": "scan", "grid.size": 128, **_qos("scan")},
            ),
            "depth": OccupancyMapperNode(
                f"fuzz_depth_{PID}",
                namespace=self.ns["depth"],
                context=ctx,
                parameter_overrides={"input": "depth", **_qos("depth_image", "camera_info")},
            ),
            "predictor": PredictorNode(
                f"fuzz_predictor_{PID}",
                namespace=self.ns["predictor"],
                context=ctx,
                parameter_overrides={"device": "cpu", "threads": 1, **_qos("input")},
            ),
            "governor": SpeedGovernor(
                f"fuzz_governor_{PID}",
                namespace=self.ns["governor"],
                context=ctx,
                parameter_overrides={
                    "max_scale_increase_rate": 1000.0,
                    "max_plan_poses": MAX_PLAN_POSES,
                    **_qos("cmd_vel_in", "plan", "free_confidence", "odom"),
                },
            ),
        }
        self.executors = PerNodeExecutors(
            list(self.nodes.values()), context=ctx, survive_errors=True
        )
        self.spin_thread = threading.Thread(
            target=self.executors.spin, daemon=True, name="fuzz-nodes"
        )
        self.spin_thread.start()

        self.probe = Node(f"fuzz_probe_{PID}", context=ctx)
        self.probe.test_executor = SingleThreadedExecutor(context=ctx)
        self.probe.test_executor.add_node(self.probe)
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        topics = {
            "scan": [("scan", LaserScan)],
            "depth": [("depth/image_raw", Image), ("depth/camera_info", CameraInfo)],
            "predictor": [("proxmap/observed", OccupancyGrid)],
            "governor": [
                ("cmd_vel_in", Twist),
                ("plan", Path),
                ("proxmap/free_confidence", OccupancyGrid),
                ("odom", Odometry),
            ],
        }
        self.pubs = {
            (k, t): self.probe.create_publisher(m, f"{self.ns[k]}/{t}", reliable)
            for k, entries in topics.items()
            for t, m in entries
        }
        self.grids: dict[str, set[int]] = collections.defaultdict(set)
        for key, topic in (
            ("scan", "proxmap/observed"),
            ("depth", "proxmap/observed"),
            ("predictor", "proxmap/predicted"),
        ):
            self.probe.create_subscription(
                OccupancyGrid,
                f"{self.ns[key]}/{topic}",
                lambda m, k=key: self.grids[k].add(m.header.stamp.sec),
                reliable,
            )
        self.commands: list[Twist] = []  # what the governor sent
        self.probe.create_subscription(
            Twist, f"{self.ns['governor']}/cmd_vel", self.commands.append, reliable
        )
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.probe.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        for pub in self.pubs.values():
            assert wait_for_subscribers(self.probe, pub, timeout=30.0), pub.topic_name

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.diagnostics[status.name] = {kv.key: kv.value for kv in status.values}

    def send(self, key: str, topic: str, msg) -> None:
        self.pubs[(key, topic)].publish(msg)

    def dropped(self, key: str) -> collections.Counter:
        for _ in range(10):  # the node's thread may be adding a key
            try:
                return collections.Counter(dict(self.nodes[key].diag.dropped))
            except RuntimeError:
                time.sleep(0.001)
        raise AssertionError("could not read the drop counts")

    def close(self) -> None:
        self.executors.shutdown()
        self.spin_thread.join(timeout=10)
        for node in self.nodes.values():
            node.destroy_node()
        self.probe.test_executor.shutdown()
        self.probe.destroy_node()
        rclpy.try_shutdown(context=self.context)

    # -- the governor's good inputs, re-sent around each case --

    def feed_governor(self, cmd=CMD) -> None:
        now = self.probe.get_clock().now().to_msg()
        self.send(
            "governor",
            "proxmap/free_confidence",
            grid_msg(np.full(G.shape, 100, np.int8), G, Header(stamp=now, frame_id="base_link")),
        )
        odom = Odometry(header=Header(stamp=now, frame_id="odom"), child_frame_id="base_link")
        odom.pose.pose.orientation.w = 1.0
        self.send("governor", "odom", odom)
        self.send("governor", "plan", path([(0.1 * k, 0.0) for k in range(40)]))
        self.command(*cmd)

    def command(self, vx: float, wz: float, **extra) -> None:
        msg = Twist()
        msg.linear.x, msg.angular.z = vx, wz
        for name, value in extra.items():
            part, axis = name.split("_")
            setattr(getattr(msg, part), axis, value)
        self.send("governor", "cmd_vel_in", msg)


@pytest.fixture(scope="module")
def rig():
    r = Rig()
    yield r
    r.close()


# --- message makers: a good message of each type, then one field spoiled ------------------------


def stamp(sec: int) -> TimeMsg:
    return TimeMsg(sec=sec, nanosec=0)


def scan(sec: int, n: int = 181, **fields) -> LaserScan:
    msg = LaserScan(header=Header(stamp=stamp(sec), frame_id="laser"))
    msg.angle_min, msg.angle_increment = -math.pi / 2, math.pi / 180
    msg.angle_max = msg.angle_min + (n - 1) * msg.angle_increment
    msg.range_min, msg.range_max = 0.05, 20.0
    msg.ranges = [2.0] * n
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg


def camera_info(
    sec: int, f: float = 120.0, width: int = 240, height: int = 180, **fields
) -> CameraInfo:
    msg = CameraInfo(header=Header(stamp=stamp(sec), frame_id="camera_depth_optical_frame"))
    msg.width, msg.height = width, height
    msg.k = [f, 0.0, (width - 1) / 2, 0.0, f, (height - 1) / 2, 0.0, 0.0, 1.0]
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg


def image(
    sec: int, width: int = 240, height: int = 180, encoding: str = "16UC1", value=1500, **fields
) -> Image:
    msg = Image(header=Header(stamp=stamp(sec), frame_id="camera_depth_optical_frame"))
    msg.width, msg.height, msg.encoding = width, height, encoding
    dtype = {"16UC1": "<u2", "32FC1": "<f4"}.get(encoding, "<u2")
    pixels = np.full((max(height, 0), max(width, 0)), value, dtype=dtype)
    msg.step = width * pixels.itemsize
    msg.data = pixels.tobytes()
    for name, val in fields.items():
        setattr(msg, name, val)
    return msg


def occupancy(
    sec: int, value: int = 50, geometry: GridGeometry = G, frame: str = "base_link", **info
) -> OccupancyGrid:
    msg = grid_msg(
        np.full(geometry.shape, value, np.int8), geometry, Header(stamp=stamp(sec), frame_id=frame)
    )
    for name, val in info.items():
        target = msg.info
        *path_, last = name.split(".")
        for part in path_:
            target = getattr(target, part)
        setattr(target, last, val)
    return msg


def path(xy, frame: str = "base_link") -> Path:
    msg = Path(header=Header(frame_id=frame))
    for x, y in xy:
        p = PoseStamped(header=msg.header)
        p.pose.position.x, p.pose.position.y = float(x), float(y)
        p.pose.orientation.w = 1.0
        msg.poses.append(p)
    return msg


def odometry(x=0.0, y=0.0, q=(0.0, 0.0, 0.0, 1.0), child="base_link") -> Odometry:
    msg = Odometry(header=Header(frame_id="odom"), child_frame_id=child)
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = q
    return msg


def truncated(msg) -> bytes:
    """The message's own bytes cut in half: not a message any more (rclpy cannot take it)."""
    data = serialize_message(msg)
    return data[: len(data) // 2]


# --- the corpus -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    node: str  # scan | depth | predictor | governor
    name: str
    send: Callable[[Rig, int], None]  # (rig, stamp seconds of this case)
    reason: str | None  # the drop reason counted, or None: legal, the node answers as usual
    answer: Callable[[int], int] = lambda sec: sec  # stamp of the grid a legal message gets


def spoiled(msg, **fields):
    """``msg`` with fields set after it was made (sizes that its data does not have)."""
    for name, value in fields.items():
        setattr(msg, name, value)
    return msg


def _on(node: str, topic: str, make) -> Callable[[Rig, int], None]:
    return lambda rig, sec: rig.send(node, topic, make(sec))


def _image_after_info(
    make_info, image_sec_offset: int = 0, **image_fields
) -> Callable[[Rig, int], None]:
    def send(rig: Rig, sec: int) -> None:
        rig.send("depth", "depth/camera_info", make_info(sec))
        rig.send("depth", "depth/image_raw", image(sec + image_sec_offset, **image_fields))

    return send


SCAN_CASES = [
    Case("scan", name, _on("scan", "scan", make), reason)
    for name, make, reason in [
        ("angle_increment zero", lambda s: scan(s, angle_increment=0.0), "angle_increment"),
        ("angle_increment nan", lambda s: scan(s, angle_increment=NAN), "angle_increment"),
        ("angle_increment inf", lambda s: scan(s, angle_increment=INF), "angle_increment"),
        ("angle_min nan", lambda s: scan(s, angle_min=NAN), "angle_increment"),
        ("angle_max inf", lambda s: scan(s, angle_max=INF), "angle_increment"),
        ("angle_max -inf", lambda s: scan(s, angle_max=-INF), "angle_increment"),
        ("range_min nan", lambda s: scan(s, range_min=NAN), "range_limits"),
        ("range_min negative", lambda s: scan(s, range_min=-1.0), "range_limits"),
        ("range_max below range_min", lambda s: scan(s, range_max=0.01), "range_limits"),
        ("range_max nan", lambda s: scan(s, range_max=NAN), "range_limits"),
        ("range_max -inf", lambda s: scan(s, range_max=-INF), "range_limits"),
        ("ranges empty", lambda s: scan(s, ranges=[]), "ranges_length"),
        ("ranges twice as long", lambda s: scan(s, ranges=[2.0] * 362), "ranges_length"),
        ("ranges short", lambda s: scan(s, ranges=[2.0] * 90), "ranges_length"),
        ("angle_max huge", lambda s: scan(s, angle_max=1e30), "ranges_length"),
        ("ranges all nan", lambda s: scan(s, ranges=[NAN] * 181), "all_invalid"),
        ("ranges all -inf", lambda s: scan(s, ranges=[-INF] * 181), "all_invalid"),
        ("ranges all negative", lambda s: scan(s, ranges=[-2.0] * 181), "all_invalid"),
        ("ranges all huge", lambda s: scan(s, ranges=[1e30] * 181), "all_invalid"),
        ("ranges all below range_min", lambda s: scan(s, ranges=[0.01] * 181), "all_invalid"),
        ("ranges all +inf: blinded", lambda s: scan(s, ranges=[INF] * 181), "no_returns"),
        ("too many beams", lambda s: scan(s, n=8193), "too_many_beams"),
        # odd but legal: mapped as usual
        ("some ranges nan", lambda s: scan(s, ranges=[2.0, NAN] * 90 + [2.0]), None),
        (
            "clockwise",
            lambda s: scan(
                s, angle_min=math.pi / 2, angle_increment=-math.pi / 180, angle_max=-math.pi / 2
            ),
            None,
        ),
        ("intensities of another length", lambda s: scan(s, intensities=[1.0] * 7), None),
        (
            "time_increment and scan_time nan",
            lambda s: scan(s, time_increment=NAN, scan_time=-1.0),
            None,
        ),
        ("frame_id empty", lambda s: scan(s, header=Header(stamp=stamp(s), frame_id="")), None),
        (
            "increment over 2 pi",
            lambda s: scan(s, n=3, angle_min=0.0, angle_increment=7.0, angle_max=14.0),
            None,
        ),
    ]
]

ONE = lambda sec: 1  # noqa: E731 - images stamped 1 s, mapped with the CameraInfo of 1 s
SAME = lambda sec: sec  # noqa: E731

DEPTH_CASES = [
    Case("depth", name, send, reason, answer)
    for name, send, reason, answer in [
        (
            "encoding rgb8",
            _on("depth", "depth/image_raw", lambda s: image(1, encoding="rgb8")),
            "encoding",
            ONE,
        ),
        (
            "encoding empty",
            _on("depth", "depth/image_raw", lambda s: image(1, encoding="")),
            "encoding",
            ONE,
        ),
        (
            "encoding 16uc1 lower case",
            _on("depth", "depth/image_raw", lambda s: image(1, encoding="16uc1")),
            "encoding",
            ONE,
        ),
        (
            "width 0",
            _on("depth", "depth/image_raw", lambda s: image(1, width=0)),
            "size_mismatch",
            ONE,
        ),
        (
            "height 0",
            _on("depth", "depth/image_raw", lambda s: image(1, height=0)),
            "size_mismatch",
            ONE,
        ),
        (
            "width 0, CameraInfo without size",
            _image_after_info(lambda s: camera_info(s, width=0, height=0), 0, width=0),
            "image_size",
            SAME,
        ),
        (
            "step short",
            _on("depth", "depth/image_raw", lambda s: image(1, step=100)),
            "image_size",
            ONE,
        ),
        (
            "data short",
            _on("depth", "depth/image_raw", lambda s: image(1, data=b"\0" * 1000)),
            "image_size",
            ONE,
        ),
        (
            "data empty",
            _on("depth", "depth/image_raw", lambda s: image(1, data=b"")),
            "image_size",
            ONE,
        ),
        (
            "huge size claimed",
            _on(
                "depth",
                "depth/image_raw",
                lambda s: spoiled(image(1, width=2, height=2), width=100000, height=100000),
            ),
            "image_too_large",
            ONE,
        ),
        (
            "32FC1 all nan",
            _on("depth", "depth/image_raw", lambda s: image(1, encoding="32FC1", value=NAN)),
            "all_invalid",
            ONE,
        ),
        (
            "32FC1 all inf",
            _on("depth", "depth/image_raw", lambda s: image(1, encoding="32FC1", value=INF)),
            "all_invalid",
            ONE,
        ),
        (
            "32FC1 all negative",
            _on("depth", "depth/image_raw", lambda s: image(1, encoding="32FC1", value=-1.0)),
            "all_invalid",
            ONE,
        ),
        (
            "16UC1 all zero",
            _on("depth", "depth/image_raw", lambda s: image(1, value=0)),
            "all_invalid",
            ONE,
        ),
        (
            "size other than CameraInfo's",
            _on("depth", "depth/image_raw", lambda s: image(1, width=120, height=90)),
            "size_mismatch",
            ONE,
        ),
        (
            "K zero",
            _on("depth", "depth/camera_info", lambda s: camera_info(s, k=[0.0] * 9)),
            "camera_info",
            ONE,
        ),
        (
            "K nan",
            _on("depth", "depth/camera_info", lambda s: camera_info(s, f=NAN)),
            "camera_info",
            ONE,
        ),
        (
            "K inf",
            _on("depth", "depth/camera_info", lambda s: camera_info(s, f=INF)),
            "camera_info",
            ONE,
        ),
        (
            "focal length 1e-30",
            _on("depth", "depth/camera_info", lambda s: camera_info(s, f=1e-30)),
            "camera_info",
            ONE,
        ),
        (
            "focal length 1e30",
            _on("depth", "depth/camera_info", lambda s: camera_info(s, f=1e30)),
            "camera_info",
            ONE,
        ),
        (
            "focal length negative",
            _on("depth", "depth/camera_info", lambda s: camera_info(s, f=-120.0)),
            "camera_info",
            ONE,
        ),
        (
            "principal point nan",
            _on(
                "depth",
                "depth/camera_info",
                lambda s: camera_info(s, k=[120.0, 0, NAN, 0, 120.0, 89.5, 0, 0, 1]),
            ),
            "camera_info",
            ONE,
        ),
        # odd but legal: the image is mapped (its CameraInfo carries the same stamp)
        (
            "16UC1 big-endian",
            _on(
                "depth",
                "depth/image_raw",
                lambda s: image(
                    1, is_bigendian=1, data=np.full((180, 240), 1500, ">u2").tobytes()
                ),
            ),
            None,
            ONE,
        ),
        (
            "rows padded",
            _on(
                "depth",
                "depth/image_raw",
                lambda s: image(1, step=500, data=np.full((180, 250), 1500, "<u2").tobytes()),
            ),
            None,
            ONE,
        ),
        (
            "32FC1 half nan",
            _on(
                "depth",
                "depth/image_raw",
                lambda s: image(
                    1,
                    encoding="32FC1",
                    value=1.5,
                    data=np.where(np.arange(240 * 180).reshape(180, 240) % 2, np.nan, 1.5)
                    .astype("<f4")
                    .tobytes(),
                ),
            ),
            None,
            ONE,
        ),
        (
            "CameraInfo D, R, P nan and a bogus model",
            _image_after_info(
                lambda s: camera_info(
                    s, d=[NAN] * 5, r=[NAN] * 9, p=[NAN] * 12, distortion_model="bogus"
                )
            ),
            None,
            SAME,
        ),
        (
            "CameraInfo without size",
            _image_after_info(lambda s: camera_info(s, width=0, height=0)),
            None,
            SAME,
        ),
        (
            "image stamp far from every CameraInfo",
            _image_after_info(lambda s: camera_info(s), 10_000),
            None,
            lambda sec: sec + 10_000,
        ),
    ]
]

PREDICTOR_CASES = [
    Case(
        "predictor",
        name,
        _on("predictor", "proxmap/observed", make),
        reason,
        (lambda sec: -5) if name == "negative stamp" else SAME,
    )
    for name, make, reason in [
        ("not square", lambda s: occupancy(s, **{"width": 255}), "grid_shape"),
        ("width 0", lambda s: occupancy(s, **{"width": 0, "height": 0}), "grid_shape"),
        (
            "data short",
            lambda s: occupancy(
                s, geometry=GridGeometry.from_extent(64, 5.0), **{"width": 65, "height": 65}
            ),
            "grid_shape",
        ),
        ("rotated", lambda s: occupancy(s, **{"origin.orientation.z": 0.7}), "grid_rotated"),
        (
            "orientation nan",
            lambda s: occupancy(s, **{"origin.orientation.x": NAN}),
            "grid_origin",
        ),
        ("resolution zero", lambda s: occupancy(s, resolution=0.0), "grid_resolution"),
        ("resolution nan", lambda s: occupancy(s, resolution=NAN), "grid_resolution"),
        ("resolution negative", lambda s: occupancy(s, resolution=-0.02), "grid_resolution"),
        ("resolution inf", lambda s: occupancy(s, resolution=INF), "grid_resolution"),
        ("origin nan", lambda s: occupancy(s, **{"origin.position.x": NAN}), "grid_origin"),
        ("origin inf", lambda s: occupancy(s, **{"origin.position.y": -INF}), "grid_origin"),
        (
            "orientation w inf",
            lambda s: occupancy(s, **{"origin.orientation.w": INF}),
            "grid_origin",
        ),
        ("value 101", lambda s: occupancy(s, value=101), "grid_values"),
        ("value -2", lambda s: occupancy(s, value=-2), "grid_values"),
        ("value 127", lambda s: occupancy(s, value=127), "grid_values"),
        ("value -128", lambda s: occupancy(s, value=-128), "grid_values"),
        (
            "huge size claimed",
            lambda s: occupancy(
                s, geometry=GridGeometry.from_extent(8, 5.0), **{"width": 60000, "height": 60000}
            ),
            "grid_too_large",
        ),
        (
            "other frame, other geometry",
            lambda s: occupancy(s, geometry=GridGeometry.from_extent(128, 5.0), frame="odom"),
            "frame_geometry",
        ),
        # odd but legal: predicted
        (
            "another size: resampled",
            lambda s: occupancy(s, geometry=GridGeometry.from_extent(128, 5.0)),
            None,
        ),
        ("origin far away", lambda s: occupancy(s, **{"origin.position.x": 1e12}), None),
        ("frame_id empty, mapper's geometry", lambda s: occupancy(s, frame=""), None),
        (
            "orientation w 2 (not unit)",
            lambda s: occupancy(s, **{"origin.orientation.w": 2.0}),
            None,
        ),
        ("all unknown", lambda s: occupancy(s, value=-1), None),
        (
            "negative stamp",
            lambda s: spoiled(
                occupancy(s), header=Header(stamp=TimeMsg(sec=-5), frame_id="base_link")
            ),
            None,
        ),
    ]
]


def _gov(topic: str, make) -> Callable[[Rig, int], None]:
    def send(rig: Rig, sec: int) -> None:
        rig.send("governor", topic, make())
        rig.command(*CMD)

    return send


def _send_cmd(rig: Rig, components: dict) -> None:
    vx, wz = components.pop("linear_x", CMD[0]), components.pop("angular_z", CMD[1])
    rig.command(vx, wz, **components)


GOVERNOR_CASES = [
    Case("governor", name, send, reason)
    for name, send, reason in [
        ("cmd linear.x nan", lambda r, s: _send_cmd(r, {"linear_x": NAN}), "nonfinite_cmd_vel"),
        ("cmd angular.z inf", lambda r, s: _send_cmd(r, {"angular_z": INF}), "nonfinite_cmd_vel"),
        ("cmd linear.y -inf", lambda r, s: _send_cmd(r, {"linear_y": -INF}), "nonfinite_cmd_vel"),
        ("cmd angular.x nan", lambda r, s: _send_cmd(r, {"angular_x": NAN}), "nonfinite_cmd_vel"),
        (
            "grid in map",
            _gov("proxmap/free_confidence", lambda: occupancy(0, value=100, frame="map")),
            "grid_frame",
        ),
        (
            "grid not square",
            _gov("proxmap/free_confidence", lambda: occupancy(0, value=100, **{"width": 255})),
            "grid_shape",
        ),
        (
            "grid data short",
            _gov(
                "proxmap/free_confidence",
                lambda: occupancy(
                    0,
                    value=100,
                    geometry=GridGeometry.from_extent(64, 5.0),
                    **{"width": 65, "height": 65},
                ),
            ),
            "grid_shape",
        ),
        (
            "grid rotated",
            _gov(
                "proxmap/free_confidence",
                lambda: occupancy(0, value=100, **{"origin.orientation.z": 0.7}),
            ),
            "grid_rotated",
        ),
        (
            "grid resolution nan",
            _gov("proxmap/free_confidence", lambda: occupancy(0, value=100, resolution=NAN)),
            "grid_resolution",
        ),
        (
            "grid resolution negative",
            _gov("proxmap/free_confidence", lambda: occupancy(0, value=100, resolution=-1.0)),
            "grid_resolution",
        ),
        (
            "grid origin nan",
            _gov(
                "proxmap/free_confidence",
                lambda: occupancy(0, value=100, **{"origin.position.x": NAN}),
            ),
            "grid_origin",
        ),
        (
            "grid value 102 (would read certainly free)",
            _gov("proxmap/free_confidence", lambda: occupancy(0, value=102)),
            "grid_values",
        ),
        (
            "grid value -27",
            _gov("proxmap/free_confidence", lambda: occupancy(0, value=-27)),
            "grid_values",
        ),
        (
            "grid huge size claimed",
            _gov(
                "proxmap/free_confidence",
                lambda: occupancy(
                    0,
                    value=100,
                    geometry=GridGeometry.from_extent(8, 5.0),
                    **{"width": 60000, "height": 60000},
                ),
            ),
            "grid_too_large",
        ),
        (
            "plan position nan",
            _gov("plan", lambda: path([(0.0, 0.0), (NAN, 0.0)])),
            "plan_nonfinite",
        ),
        ("plan position inf", _gov("plan", lambda: path([(0.0, INF)])), "plan_nonfinite"),
        (
            "plan too long",
            _gov("plan", lambda: path([(0.01 * k, 0.0) for k in range(MAX_PLAN_POSES + 1)])),
            "plan_too_long",
        ),
        (
            "plan bytes truncated",
            _gov("plan", lambda: truncated(path([(0.0, 0.0)] * 3))),
            "plan_malformed",
        ),
        (
            "plan bytes of another encapsulation",
            _gov("plan", lambda: b"\x00\x42\x00\x00" + serialize_message(path([(0.0, 0.0)]))[4:]),
            "plan_encoding",
        ),
        ("odom position nan", _gov("odom", lambda: odometry(x=NAN)), "odom_nonfinite"),
        (
            "odom quaternion zero",
            _gov("odom", lambda: odometry(q=(0.0, 0.0, 0.0, 0.0))),
            "odom_quaternion",
        ),
        (
            "odom quaternion long",
            _gov("odom", lambda: odometry(q=(0.0, 0.0, 2.0, 2.0))),
            "odom_quaternion",
        ),
        (
            "odom quaternion nan",
            _gov("odom", lambda: odometry(q=(0.0, 0.0, NAN, 1.0))),
            "odom_quaternion",
        ),
        (
            "odom of another child frame",
            _gov("odom", lambda: odometry(child="laser")),
            "odom_child_frame",
        ),
        # odd but legal: commands keep being answered, none faster than given
        ("cmd huge", lambda r, s: _send_cmd(r, {"linear_x": 1e300, "angular_z": -1e300}), None),
        ("cmd negative", lambda r, s: _send_cmd(r, {"linear_x": -0.5}), None),
        ("plan empty", _gov("plan", lambda: path([])), None),
        (
            "plan in an unrelatable frame",
            _gov("plan", lambda: path([(0.0, 0.0), (1.0, 0.0)], frame="map")),
            None,
        ),
        ("plan far away", _gov("plan", lambda: path([(1e300, 1e300), (-1e300, 1e300)])), None),
        ("plan one pose", _gov("plan", lambda: path([(0.5, 0.0)])), None),
        (
            "grid stamped long ago",
            _gov("proxmap/free_confidence", lambda: occupancy(0, value=100)),
            None,
        ),
        (
            "grid far away",
            _gov(
                "proxmap/free_confidence",
                lambda: occupancy(0, value=100, **{"origin.position.x": 1e300}),
            ),
            None,
        ),
        ("odom far away", _gov("odom", lambda: odometry(x=1e300, y=-1e300)), None),
    ]
]

CASES = SCAN_CASES + DEPTH_CASES + PREDICTOR_CASES + GOVERNOR_CASES
CORPUS = collections.Counter(c.node for c in CASES)


def _answered(rig: Rig, case: Case, sec: int) -> Callable[[], bool]:
    if case.node == "governor":
        n = len(rig.commands)
        return lambda: len(rig.commands) > n
    stamp_sec = case.answer(sec)
    return lambda: stamp_sec in rig.grids[case.node]


_SEC = iter(range(100, 10**6))


@pytest.mark.parametrize("case", CASES, ids=[f"{c.node}: {c.name}" for c in CASES])
def test_a_malformed_message_is_dropped_and_counted_once(rig, case):
    if case.node == "governor":
        rig.feed_governor()
    if case.node == "depth" and not rig.grids["depth"]:
        rig.send("depth", "depth/camera_info", camera_info(1))  # the images' own CameraInfo
        rig.send("depth", "depth/image_raw", image(1))
        assert spin_until(rig.probe, lambda: 1 in rig.grids["depth"], 30.0), (
            "the depth mapper maps nothing"
        )
        rig.grids["depth"].discard(1)
    sec = next(_SEC)
    before = rig.dropped(case.node)
    answered = _answered(rig, case, sec)
    case.send(rig, sec)
    if case.reason is None:
        assert spin_until(rig.probe, answered, 20.0), "a legal message was not answered"
        rig.grids[case.node].discard(case.answer(sec))
        assert rig.dropped(case.node) == before, "a legal message was counted as dropped"
        return
    assert spin_until(
        rig.probe, lambda: rig.dropped(case.node)[case.reason] > before[case.reason], 10.0
    ), f"no dropped.{case.reason}: {dict(rig.dropped(case.node) - before)}"
    assert rig.dropped(case.node) - before == collections.Counter({case.reason: 1})
    assert not answered() or case.node == "governor", "a dropped message was answered"


def test_every_node_survived_the_corpus_counts_it_on_diagnostics_and_never_sped_up(rig):
    print(
        f"fuzz corpus: {len(CASES)} malformed or odd messages: "
        + ", ".join(f"{k} {n}" for k, n in sorted(CORPUS.items()))
    )
    assert rig.spin_thread.is_alive(), "a node's executor died"
    # each node still serves a good message
    rig.send("scan", "scan", scan(99_001))
    rig.send("depth", "depth/camera_info", camera_info(99_002))
    rig.send("depth", "depth/image_raw", image(99_002))
    rig.send("predictor", "proxmap/observed", occupancy(99_003))
    assert spin_until(
        rig.probe,
        lambda: (
            99_001 in rig.grids["scan"]
            and 99_002 in rig.grids["depth"]
            and 99_003 in rig.grids["predictor"]
        ),
        30.0,
    )
    n = len(rig.commands)
    rig.feed_governor()
    assert spin_until(rig.probe, lambda: len(rig.commands) > n, 10.0)
    # /diagnostics shows what the nodes counted, and at least the corpus's drops
    expected = collections.defaultdict(collections.Counter)
    for c in CASES:
        if c.reason:
            expected[c.node][c.reason] += 1

    def shown() -> bool:
        for key, node in rig.nodes.items():
            values = rig.diagnostics.get(node.get_name(), {})
            counts = rig.dropped(key)
            if any(
                values.get(f"dropped.{r}") != str(counts[r]) or counts[r] < k
                for r, k in expected[key].items()
            ):
                return False
        return True

    assert spin_until(rig.probe, shown, 10.0), {
        k: rig.diagnostics.get(n.get_name()) for k, n in rig.nodes.items()
    }
    # the governor: every command out is finite and no faster than a command it was given (the
    # inputs were 0.5 / 0.4, -0.5 and 1e300 / -1e300: an output between 0.5 and 1e299 was made up),
    # and the non-finite ones were answered with zeros
    outputs = list(rig.commands)
    assert len(outputs) > len(GOVERNOR_CASES)
    for out in outputs:
        components = (
            out.linear.x,
            out.linear.y,
            out.linear.z,
            out.angular.x,
            out.angular.y,
            out.angular.z,
        )
        assert all(math.isfinite(c) for c in components), out
        assert abs(out.linear.x) <= CMD[0] + 1e-9 or 1e299 <= abs(out.linear.x) <= 1e300, out
        assert abs(out.angular.z) <= CMD[1] + 1e-9 or 1e299 <= abs(out.angular.z) <= 1e300, out
        assert out.linear.y == out.linear.z == out.angular.x == out.angular.y == 0.0, out
    nonfinite = sum(1 for c in GOVERNOR_CASES if c.reason == "nonfinite_cmd_vel")
    zeros = sum(1 for out in outputs if out.linear.x == 0.0 and out.angular.z == 0.0)
    assert zeros >= nonfinite
    assert any(0.0 < out.linear.x <= CMD[0] for out in outputs), (
        "the governor never let the robot move at all"
    )
