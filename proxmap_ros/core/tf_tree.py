"""The static transform tree (``/tf_static``) and sensor mounts from it. Pure numpy, no ROS.

A real robot says where its sensors sit in ``/tf_static`` (robot_state_publisher from the URDF):
``base_link -> laser`` directly, or ``base_link -> camera_link -> camera_depth_optical_frame``
through intermediate frames. The occupancy_mapper needs the sensor frame's pose in its grid frame;
this module composes it through the tree and turns it into the mount parameters the sensor
models take (``LaserModel`` x, y, yaw; ``DepthCameraModel`` x, y, z, roll, pitch, yaw of the
camera body, the optical rotation being applied inside the model). The same functions serve the
bag tools (which read ``/tf_static`` from the bag file) and the node (which subscribes to it
where tf2_msgs is importable), so the two cannot disagree.

Convention (tf2's): a transform ``parent -> child`` is the pose of ``child`` in ``parent``, i.e.
the 4x4 matrix that maps points given in ``child`` into ``parent``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generic, Iterable, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from .transforms import OPTICAL_FROM_BODY

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = [
    "StaticTransform",
    "StaticTree",
    "LaserMount",
    "Mount",
    "MountResolver",
    "matrix_from_tq",
    "rpy_from_matrix",
    "laser_mount",
    "camera_mount",
    "transforms_from_msg",
    "flip_scan",
    "LEVEL_TOLERANCE",
]

#: a laser whose scan plane is tilted more than this (rad) from base_link's x-y plane is not a
#: 2D floor scanner: the mount is still used, but the caller is told
LEVEL_TOLERANCE = math.radians(5.0)

#: the sensor model a mount fills in: ``LaserModel`` or ``DepthCameraModel`` (a dataclass with
#: the mount's fields, x, y, yaw and for a camera z, roll, pitch)
ModelT = TypeVar("ModelT", bound="DataclassInstance")


@dataclass(frozen=True)
class StaticTransform:
    parent: str
    child: str
    matrix: np.ndarray  # 4x4, child -> parent


def matrix_from_tq(translation: Iterable[float], quaternion_xyzw: Iterable[float]) -> np.ndarray:
    """4x4 homogeneous matrix from a translation (x, y, z) and a unit quaternion (x, y, z, w)."""
    x, y, z, w = (float(v) for v in quaternion_xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"quaternion {quaternion_xyzw} is not a rotation")
    x, y, z, w = x / n, y / n, z / n, w / n
    t = np.eye(4)
    t[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    t[:3, 3] = [float(v) for v in translation]
    if not np.isfinite(t).all():
        raise ValueError(f"translation {translation} is not finite")
    return t


def quaternion_from_matrix(rotation: ArrayLike) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of a 3x3 rotation, ``w >= 0`` (the inverse of
    ``matrix_from_tq``)."""
    r = np.asarray(rotation, dtype=np.float64)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s)
    else:
        k = int(np.argmax(np.diag(r)))
        i, j = (k + 1) % 3, (k + 2) % 3
        s = 2.0 * math.sqrt(1.0 + r[k, k] - r[i, i] - r[j, j])
        v = [0.0, 0.0, 0.0]
        v[k] = 0.25 * s
        v[i] = (r[i, k] + r[k, i]) / s
        v[j] = (r[j, k] + r[k, j]) / s
        q = (v[0], v[1], v[2], (r[j, i] - r[i, j]) / s)
    sign = -1.0 if q[3] < 0 else 1.0
    return (sign * float(q[0]), sign * float(q[1]), sign * float(q[2]), sign * float(q[3]))


def rpy_from_matrix(rotation: ArrayLike) -> tuple[float, float, float]:
    """(roll, pitch, yaw) with R = Rz(yaw) Ry(pitch) Rx(roll), the inverse of ``rotation_rpy``."""
    r = np.asarray(rotation, dtype=np.float64)
    pitch = -math.asin(max(-1.0, min(1.0, r[2, 0])))
    roll = math.atan2(r[2, 1], r[2, 2])
    yaw = math.atan2(r[1, 0], r[0, 0])
    return roll, pitch, yaw


def _strip(frame: str) -> str:
    """tf2 ignores a leading '/' (ROS 1 habit); so does this tree."""
    return frame.strip().lstrip("/")


class StaticTree:
    """Frames related by static transforms; ``lookup(target, source)`` composes through the tree.

    Later transforms for the same child replace earlier ones (``/tf_static`` is latched and a
    new publisher re-sends its frames). A child with two parents is a tf error; the later wins
    here too, as in tf2.
    """

    def __init__(self, transforms: Iterable[StaticTransform] = ()) -> None:
        self._parent: dict[str, tuple[str, np.ndarray]] = {}
        for t in transforms:
            self.add(t)

    def add(self, transform: StaticTransform) -> None:
        child, parent = _strip(transform.child), _strip(transform.parent)
        if child and parent and child != parent:
            self._parent[child] = (parent, np.asarray(transform.matrix, dtype=np.float64))

    def __len__(self) -> int:
        return len(self._parent)

    def transforms(self) -> list[StaticTransform]:
        return [StaticTransform(parent=p, child=c, matrix=m) for c, (p, m) in self._parent.items()]

    @property
    def frames(self) -> set[str]:
        return set(self._parent) | {p for p, _ in self._parent.values()}

    def _to_root(self, frame: str) -> tuple[list[str], np.ndarray]:
        """Frames from ``frame`` up to its root, and root <- frame."""
        chain = [frame]
        t = np.eye(4)
        while chain[-1] in self._parent and len(chain) <= len(self._parent) + 1:
            parent, m = self._parent[chain[-1]]
            t = m @ t
            chain.append(parent)
        return chain, t

    def lookup(self, target: str, source: str) -> np.ndarray | None:
        """4x4 pose of ``source`` in ``target`` (maps source points into target), or None when the
        two frames are not connected by the tree."""
        target, source = _strip(target), _strip(source)
        if target == source:
            return np.eye(4)
        if target not in self.frames or source not in self.frames:
            return None
        chain_s, root_from_s = self._to_root(source)
        chain_t, root_from_t = self._to_root(target)
        if chain_s[-1] != chain_t[-1]:
            return None
        source_in_target: np.ndarray = np.linalg.inv(root_from_t) @ root_from_s
        return source_in_target


def transforms_from_msg(msg: Any) -> list[StaticTransform]:
    """The transforms of a tf2_msgs/TFMessage, live (rclpy) or decoded by rosbags: both have
    the same field names. A transform with a broken quaternion is left out (its frame then
    counts as unknown, which the caller reports)."""
    out = []
    for ts in msg.transforms:
        tr, q = ts.transform.translation, ts.transform.rotation
        try:
            m = matrix_from_tq((tr.x, tr.y, tr.z), (q.x, q.y, q.z, q.w))
        except ValueError:
            continue
        out.append(StaticTransform(parent=ts.header.frame_id, child=ts.child_frame_id, matrix=m))
    return out


@dataclass(frozen=True)
class LaserMount:
    x: float
    y: float
    yaw: float
    tilt: float  # rad between the scan plane's normal and base_link's +z (0 = level)
    upside_down: bool  # the scan plane's normal points down: beam angles run the other way


def laser_mount(base_from_laser: ArrayLike) -> LaserMount:
    """The 2D mount of a laser frame (its x-y plane is the scan plane) in the grid frame."""
    t = np.asarray(base_from_laser, dtype=np.float64)
    r = t[:3, :3]
    normal_z = float(np.clip(r[2, 2], -1.0, 1.0))
    upside_down = normal_z < 0.0
    tilt = math.acos(abs(normal_z))
    yaw = math.atan2(r[1, 0], r[0, 0])
    return LaserMount(
        x=float(t[0, 3]), y=float(t[1, 3]), yaw=yaw, tilt=tilt, upside_down=upside_down
    )


def camera_mount(base_from_optical: ArrayLike) -> dict[str, float]:
    """``DepthCameraModel`` pose parameters (camera body frame: x forward, pitch > 0 looks down)
    of an optical frame (z forward, x right, y down; REP-103: depth images are stamped in it)."""
    t = np.asarray(base_from_optical, dtype=np.float64)
    body = t[:3, :3] @ OPTICAL_FROM_BODY
    roll, pitch, yaw = rpy_from_matrix(body)
    return {
        "x": float(t[0, 3]),
        "y": float(t[1, 3]),
        "z": float(t[2, 3]),
        "roll": roll,
        "pitch": pitch,
        "yaw": yaw,
    }


def flip_scan(
    ranges: ArrayLike, angle_min: float, angle_increment: float
) -> tuple[np.ndarray, float, float]:
    """A scan from an upside-down laser as the same scan from a level one: beam angles change
    sign, so the beams are reversed and the first angle becomes -(angle_min + (n - 1) inc)."""
    r = np.asarray(ranges)[::-1]
    first = -(angle_min + (len(r) - 1) * angle_increment)
    return r, first, -angle_min


@dataclass(frozen=True)
class Mount(Generic[ModelT]):
    """The sensor model to use for one frame_id, where its mount came from, and any doubt."""

    model: ModelT  # the sensor model with the mount filled in
    source: str  # 'tf_static base_link -> laser' | 'parameters' | 'parameters (default; ...)'
    flipped: bool = False  # upside-down laser: use flip_scan on the readings
    problem: str | None = None  # one line for a throttled warning and /diagnostics
    missing: bool = False  # no transform to the grid frame: /tf_static may still be on its way


#: How long a live node keeps quiet about a frame with no transform. /tf_static is transient
#: local, but its publisher can match a few hundred ms after the sensor topic does, so the first
#: scans of a correct robot may come before their mount; tf2's static listener has the same gap.
STATIC_TF_PATIENCE_S = 2.0


class MountResolver(Generic[ModelT]):
    """Which mount a sensor message's ``frame_id`` gets: ``/tf_static`` first, else parameters.

    The occupancy_mapper owns one; the bag tools fill its tree from the bag file, the live node
    from a ``/tf_static`` subscription where tf2_msgs is importable. A frame equal to the grid
    frame carries no mount information, so the parameters apply without a word. A frame with
    no transform to the grid frame falls back to the parameters; when those are the defaults
    too, that is almost certainly wrong on a real robot, so ``problem`` says so.
    """

    def __init__(
        self, grid_frame: str, model: ModelT, kind: str, parameters_are_defaults: bool
    ) -> None:
        if kind not in ("laser", "camera"):
            raise ValueError(f"kind must be 'laser' or 'camera', got {kind!r}")
        self.grid_frame = _strip(grid_frame)
        self.model = model
        self.kind = kind
        self.defaults = parameters_are_defaults
        self.tree = StaticTree()
        self._cache: dict[str, Mount[ModelT]] = {}
        self._first_missing: dict[str, float] = {}  # frame -> when it was first asked for

    def add(self, transforms: Iterable[StaticTransform]) -> None:
        for t in transforms:
            self.tree.add(t)
        self._cache.clear()

    def resolve(self, frame_id: str) -> Mount[ModelT]:
        mount = self._cache.get(frame_id)
        if mount is None:
            mount = self._cache[frame_id] = self._resolve(_strip(frame_id))
        return mount

    def resolve_live(
        self, frame_id: str, now_s: float, patience_s: float = STATIC_TF_PATIENCE_S
    ) -> Mount[ModelT]:
        """``resolve`` for a node whose ``/tf_static`` may still be arriving.

        A frame with no transform keeps the parameters' mount (what the grid uses either way)
        but carries no ``problem`` until ``patience_s`` has passed since the frame was first
        asked for: a mount that arrives in that time is used without a warning having been
        given. A bag already holds its whole tree, so the bag tools call ``resolve``.
        """
        mount = self.resolve(frame_id)
        if not mount.missing:
            return mount
        first = self._first_missing.setdefault(frame_id, now_s)
        if now_s - first >= patience_s:
            return mount
        return dataclasses.replace(
            mount, source=f"{mount.source}, waiting for /tf_static", problem=None
        )

    def _resolve(self, frame: str) -> Mount[ModelT]:
        if frame == self.grid_frame:
            return Mount(self.model, "parameters")
        t = self.tree.lookup(self.grid_frame, frame) if frame else None
        if t is None:
            if not self.defaults:
                return Mount(self.model, "parameters")
            what = f"frame '{frame}'" if frame else "an empty frame_id"
            params = "laser.x/y/yaw" if self.kind == "laser" else "camera.x/y/z/roll/pitch/yaw"
            return Mount(
                self.model,
                f"parameters (defaults; no transform {self.grid_frame} -> {frame or '?'})",
                missing=True,
                problem=f"{what} has no transform to '{self.grid_frame}' in /tf_static and the "
                f"{params} parameters are the defaults: the grid assumes the default mount",
            )
        source = f"tf_static {self.grid_frame} -> {frame}"
        if self.kind == "laser":
            m = laser_mount(t)
            model = dataclasses.replace(self.model, x=m.x, y=m.y, yaw=m.yaw)
            problem = None
            if m.tilt > LEVEL_TOLERANCE:
                problem = (
                    f"laser frame '{frame}' is tilted {math.degrees(m.tilt):.1f} degrees from the "
                    f"'{self.grid_frame}' x-y plane; the scan is mapped as if level"
                )
            return Mount(model, source, flipped=m.upside_down, problem=problem)
        return Mount(dataclasses.replace(self.model, **camera_mount(t)), source)
