"""A laser bag as self-supervised pairs: each scan's input grid and its motion ground truth. No
rclpy.

``bag_pairs(bag)`` reads the bag file (scans decoded with rosbags' typestore), turns every scan
into counts with ``core.laser`` exactly as the occupancy_mapper does (the mount from the bag's
``/tf_static`` through the static tree, the same ``MountResolver``), takes each scan's pose from
the bag's odometry (or ``/tf``) and fuses the motion ground truth (``motion_truth``). Two counts
per scan: the *input* with the mapper's field of view (what the predictor sees live: by default
the chain's, ``inputs.LASER_FOV_DEG``: every beam, so the two are one grid), and the *view* with
every beam (what the scan contributes to other frames' targets and its own: the robot did see it).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.errors import InputRejected
from ..core.grid import COUNT_DTYPE, PROXIMAL_GRID, GridGeometry
from ..core.laser import LaserModel, scan_to_counts
from ..core.stamps import stamp_ns
from ..core.tf_tree import MountResolver, flip_scan
from ..inputs import LASER_FOV_DEG, laser_fov_model
from .frames import Trajectory, poses, static_tree
from .io import BagError, BagReader, typestore
from .motion_truth import MotionTruth, MotionTruthSettings, motion_truth
from .visibility import pack, scan_visibility

__all__ = [
    "BagPairs",
    "BagScans",
    "bag_pairs",
    "bag_scans",
    "fuse_truth",
    "bag_digest",
    "DEFAULT_FOV",
    "SCAN_TYPE",
]

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
#: the chain's laser field of view (``inputs.LASER_FOV_DEG``), as ``proxmap demo`` maps: None =
#: every beam (``LaserModel.fov``)
DEFAULT_FOV = laser_fov_model(LASER_FOV_DEG)


@dataclass
class BagPairs:
    bag: Path
    topic: str
    stamps_ns: np.ndarray  # (N,) header stamps of the scans used
    inputs: np.ndarray  # (N, H, W) int8, the mapper's grid
    views: np.ndarray  # (N, H, W) int8, every beam
    poses: np.ndarray  # (N, 3) odometry pose at each stamp (NaN where unknown)
    known: np.ndarray  # (N,) bool, pose known
    truth: MotionTruth
    mount: str
    trajectory_source: str
    # scans refused by reason (as the mapper)
    dropped: dict[str, int] = field(default_factory=dict)

    @property
    def usable(self) -> np.ndarray:
        return self.truth.usable


def bag_digest(bag: str | Path) -> str:
    """sha256 over the bag's storage files (names and bytes): names a bag by content."""
    from .io import _bag_dir

    directory = _bag_dir(Path(bag))
    h = hashlib.sha256()
    for f in sorted(p for p in directory.iterdir() if p.is_file() and p.name != "metadata.yaml"):
        h.update(f.name.encode())
        with open(f, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    return h.hexdigest()


def scan_topic(topics: dict, topic: str | None, path) -> str:
    """The bag's LaserScan topic by ``io.pick_topic``'s rule (the named one, else ``/scan``, else
    the first)."""
    from .io import pick_topic

    why = "; motion ground truth is built from laser scans"
    return pick_topic(topics, SCAN_TYPE, f"bag '{path}'", topic, "/scan", why=why)


def poses_at(
    bag, trajectory: Trajectory, stamps: np.ndarray, topic: str, what: str = "scan"
) -> tuple[np.ndarray, np.ndarray]:
    """(poses (N, 3), NaN where unknown; known (N,) bool) at the stamps; BagError with
    ``coverage_error``'s line when the trajectory covers none of them."""
    p = np.full((len(stamps), 3), np.nan)
    for k, s in enumerate(stamps):
        pose = trajectory.at(int(s))
        if pose is not None:
            p[k] = pose
    known = np.isfinite(p).all(axis=1)
    if not known.any():
        raise BagError(coverage_error(bag, trajectory, stamps, topic, what))
    return p, known


def coverage_error(
    bag, trajectory: Trajectory, stamps: np.ndarray, topic: str, what: str = "scan"
) -> str:
    """The one line for poses that cover none of the ``what`` (scan, image) stamps."""
    span = (
        f"{trajectory.stamps_ns[0] / 1e9:.3f}-{trajectory.stamps_ns[-1] / 1e9:.3f} s"
        if len(trajectory)
        else "empty"
    )
    return (
        f"bag '{bag}': the {trajectory.source} poses ({span}) cover none of the "
        f"{len(stamps)} {what} stamps on {topic} "
        f"({stamps.min() / 1e9:.3f}-{stamps.max() / 1e9:.3f} s)"
    )


@dataclass
class BagScans:
    """Every usable scan of a laser bag as grids, with its pose: what the motion ground truth is
    fused from (``fuse_truth``)."""

    bag: Path
    topic: str
    stamps_ns: np.ndarray  # (N,) header stamps of the scans used
    inputs: np.ndarray  # (N, H, W) int8, the mapper's grid
    views: np.ndarray  # (N, H, W) int8, every beam
    poses: np.ndarray  # (N, 3) odometry pose at each stamp (NaN where unknown)
    known: np.ndarray  # (N,) bool, pose known
    mount: str
    trajectory_source: str
    dropped: dict[str, int]  # scans refused by reason (as the mapper)
    # (N, H, W / 8) packed bits (bag.visibility): what each scan could have seen, where asked for
    visibility: np.ndarray | None = None


def bag_scans(
    bag: str | Path,
    topic: str | None = None,
    fov: float | None = DEFAULT_FOV,
    laser: LaserModel = LaserModel(),
    geometry: GridGeometry = PROXIMAL_GRID,
    base_frame: str = "base_link",
    progress=None,
    limit: int | None = None,
    visibility: bool = False,
) -> BagScans:
    """Inputs, views and poses of every scan of a laser bag (module doc); ``visibility``: also
    each scan's visibility (``bag.visibility``). ``progress(1)`` is called per scan read.

    Raises ``BagError`` when the bag has no usable scans, no odometry/``/tf``, or odometry that
    covers none of the scan stamps (naming both spans).
    """
    bag = Path(bag)
    with BagReader(bag) as reader:
        topics = reader.topics
    topic = scan_topic(topics, topic, bag)
    trajectory: Trajectory = poses(bag, base_frame=base_frame)
    tree = static_tree(bag)
    base_model = LaserModel(
        x=laser.x,
        y=laser.y,
        yaw=laser.yaw,
        fov=None,
        inf_clears=laser.inf_clears,
        mode=laser.mode,
        polygon_max_gap=laser.polygon_max_gap,
        geometry=geometry,
    )
    defaults = (laser.x, laser.y, laser.yaw) == (0.0, 0.0, 0.0)
    resolver = MountResolver(base_frame, base_model, "laser", defaults)
    resolver.add(tree.transforms())
    store = typestore()
    stamps: list[int] = []
    inputs: list[np.ndarray] = []
    views: list[np.ndarray] = []
    seen: list[np.ndarray] = []
    dropped: dict[str, int] = {}
    mount_text = "none"
    with BagReader(bag) as reader:
        for m in reader.messages([topic]):
            if limit is not None and len(stamps) >= limit:
                break
            msg = store.deserialize_cdr(m.data, SCAN_TYPE)
            mount = resolver.resolve(msg.header.frame_id)
            mount_text = mount.source + (f" ({mount.problem})" if mount.problem else "")
            ranges, a0, a1 = np.asarray(msg.ranges), msg.angle_min, msg.angle_max
            if mount.flipped:
                ranges, a0, a1 = flip_scan(ranges, a0, msg.angle_increment)
            args = (ranges, a0, a1, msg.angle_increment, msg.range_min, msg.range_max)
            try:
                view = scan_to_counts(*args, mount.model)
                inp = view if fov is None else scan_to_counts(*args, _with_fov(mount.model, fov))
            except InputRejected as err:
                dropped[err.reason] = dropped.get(err.reason, 0) + 1
                continue
            finally:
                if progress is not None:
                    progress(1)
            stamps.append(stamp_ns(msg.header.stamp))
            inputs.append(inp)
            views.append(view)
            if visibility:
                seen.append(pack(scan_visibility(*args, mount.model) | (view != 0)))
    if not stamps:
        raise BagError(
            f"bag '{bag}': no usable scan on {topic}"
            + (f" (refused: {dropped})" if dropped else "")
        )
    st = np.asarray(stamps, dtype=np.int64)
    p, known = poses_at(bag, trajectory, st, topic)
    return BagScans(
        bag=bag,
        topic=topic,
        stamps_ns=st,
        inputs=np.stack(inputs).astype(COUNT_DTYPE),
        views=np.stack(views).astype(COUNT_DTYPE),
        poses=p,
        known=known,
        mount=mount_text,
        trajectory_source=trajectory.source,
        dropped=dropped,
        visibility=np.stack(seen) if visibility else None,
    )


def fuse_truth(
    scans: BagScans,
    settings: MotionTruthSettings = MotionTruthSettings(),
    frames=None,
    geometry: GridGeometry = PROXIMAL_GRID,
    progress=None,
) -> BagPairs:
    """The motion ground truth of ``scans`` (``motion_truth``; of the indices ``frames`` only,
    when given: the others are not usable). ``progress(1)`` is called per frame."""
    truth = motion_truth(
        scans.views,
        np.nan_to_num(scans.poses),
        scans.stamps_ns,
        scans.known,
        settings,
        inputs=scans.inputs,
        geometry=geometry,
        progress=progress,
        frames=frames,
        visibility=scans.visibility,
    )
    return BagPairs(
        bag=scans.bag,
        topic=scans.topic,
        stamps_ns=scans.stamps_ns,
        inputs=scans.inputs,
        views=scans.views,
        poses=scans.poses,
        known=scans.known,
        truth=truth,
        mount=scans.mount,
        trajectory_source=scans.trajectory_source,
        dropped=scans.dropped,
    )


def bag_pairs(
    bag: str | Path,
    topic: str | None = None,
    fov: float | None = DEFAULT_FOV,
    laser: LaserModel = LaserModel(),
    settings: MotionTruthSettings = MotionTruthSettings(),
    geometry: GridGeometry = PROXIMAL_GRID,
    base_frame: str = "base_link",
    progress=None,
    limit: int | None = None,
    truth_frames=None,
    visibility: bool = False,
) -> BagPairs:
    """Inputs, views, poses and motion ground truth of every scan of a laser bag (module doc):
    ``bag_scans`` then ``fuse_truth``.

    ``truth_frames(poses, known)`` -> indices: fuse the ground truth of these scans only (the
    others are not usable), e.g. the frames a thinned split will keep. ``visibility``: also say
    which cells of each target some fused view could have seen (``MotionTruth.seen``,
    ``bag.visibility``), so that a loss can tell "nobody could see it" from "nothing decisive".

    ``progress(n)`` is called per scan read and per target fused (2 N calls in all).
    Raises ``BagError`` as ``bag_scans``.
    """
    scans = bag_scans(
        bag, topic, fov, laser, geometry, base_frame, progress, limit, visibility=visibility
    )
    frames = None if truth_frames is None else truth_frames(scans.poses, scans.known)
    return fuse_truth(scans, settings, frames, geometry, progress)


def _with_fov(model: LaserModel, fov: float | None) -> LaserModel:
    import dataclasses

    return dataclasses.replace(model, fov=fov)
