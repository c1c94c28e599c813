"""Ground truth from the robot's own motion: the paper's self-supervision on a real drive. No
rclpy.

The paper's target for a frame fuses (Eq. 1, ``core.grid.fuse_views``) the centre camera with two
more views of the same patch (0.3 m to the side, turned 30 degrees). A robot that drove on has
such views already: the frames it took a little further along the drive, and the frames taken
close to this pose (when it turned on the spot, or passed again). For each frame this module
fuses the counts of

- the frames taken after it within ``ahead_m`` metres of driving (the floor it was about to see),
- the frames taken before it within ``behind_m`` metres of driving (0 by default, the laser's: a
  laser sees around itself; a forward depth camera 0.5 m up misses the floor of its first half
  metre, which the frames from behind saw, also those taken with the heading the robot had
  before it turned on the spot: issue 16's path views, ``sim.collect``),
- and the *lateral* views: other frames, within ``window_s`` seconds, whose pose lies within
  ``lateral_m`` of this one and whose heading differs by at most ``lateral_yaw`` (the paper's
  side cameras are 0.3 m and 30 degrees away; the defaults admit those),

each resampled into this frame's ``base_link`` grid through the poses (odometry or ``/tf``), with
this frame's own full-sensor counts. ``view_range_m`` (no limit by default, the laser's) keeps of
every other view only the evidence within that distance of its ``base_link`` origin: a stereo
camera's range error grows with the square of the distance (about 5 cm at 4 m, three times that
at 6 m), a dozen views of the same far wall would each add their own scatter, and the drive sees
that wall again from nearer. The frame's own counts stay whole (the target knows at least what
the input knows, as the paper's target holds Cam_Center whole). The
input stays the single frame as the mapper makes it (with its field of view); only the target
gets the other views.

Resampling maps each cell centre of the target grid into the other frame and takes the count of
the cell it lands in (nearest cell, no holes); cells that fall outside the other grid get nothing
from it. A frame whose pose is unknown (outside the odometry's span, or across a gap) gets no
ground truth and is not used as a view.

Why a window in time for lateral views: a drive that passes the same spot minutes later sees it
through accumulated odometry drift and maybe moved furniture; neighbours in time are consistent.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..core import grid as g
from ..core.grid import PROXIMAL_GRID, GridGeometry, fuse_views
from .visibility import pack, unpack

__all__ = [
    "MotionTruthSettings",
    "MotionTruth",
    "relative_pose",
    "resample_counts",
    "select_views",
    "path_length",
    "motion_truth",
    "truth_coverage",
]


@dataclass(frozen=True)
class MotionTruthSettings:
    ahead_m: float = 2.0  # later frames within this much driving count as views
    ahead_spacing_m: float = 0.2  # at least this much driving between two ahead (behind) views
    behind_m: float = 0.0  # earlier frames within this much driving count as views (module doc)
    lateral_m: float = 0.45  # other frames this close to the pose ...
    lateral_yaw: float = math.radians(45.0)  # ... and heading count as lateral views
    window_s: float = 30.0  # lateral views only from this close in time
    max_views: int = 12  # nearest first (in path distance, then in time)
    # each view's evidence counts only this close to its base_link origin [m] (module doc)
    view_range_m: float = math.inf
    # usable: the truth knows at least this share of the grid beyond the input
    min_new_fraction: float = 0.01

    def __post_init__(self) -> None:
        for name in (
            "ahead_m",
            "ahead_spacing_m",
            "behind_m",
            "lateral_m",
            "lateral_yaw",
            "window_s",
            "min_new_fraction",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        if not self.view_range_m > 0:
            raise ValueError(f"view_range_m must be > 0, got {self.view_range_m}")
        if self.max_views < 0:
            raise ValueError(f"max_views must be >= 0, got {self.max_views}")


@dataclass
class MotionTruth:
    # (N, H, W) int8 fused counts (the frame's own counts where no view helped)
    targets: np.ndarray
    views: list[list[int]]  # indices of the frames fused into each target
    usable: np.ndarray  # (N,) bool: pose known, at least one view, and min_new_fraction reached
    settings: MotionTruthSettings
    # (N, H, W / 8) uint8 packed bits (bag.visibility.pack): the cells some fused view could have
    # seen; None when the views' visibility was not given
    seen: np.ndarray | None = None

    def seen_mask(self, k: int) -> np.ndarray | None:
        """(H, W) bool: the cells some view fused into frame ``k``'s target could have seen."""
        if self.seen is None:
            return None
        return unpack(self.seen[k], self.targets.shape[-1])

    def summary(self, inputs: np.ndarray | None = None) -> dict:
        n = len(self.targets)
        out = {
            "frames": n,
            "usable": int(self.usable.sum()),
            "settings": asdict(self.settings),
            "views_per_frame": _stats([len(v) for v, u in zip(self.views, self.usable) if u]),
        }
        tgt = g.counts_to_class(self.targets[self.usable]) != g.UNKNOWN
        out["truth_known_fraction"] = _stats(
            tgt.mean(axis=(1, 2)) if self.usable.any() else np.zeros(0)
        )
        if inputs is not None and self.usable.any():
            inp = g.counts_to_class(inputs[self.usable]) != g.UNKNOWN
            out["input_known_fraction"] = _stats(inp.mean(axis=(1, 2)))
            out["evaluation_fraction"] = _stats((tgt & ~inp).mean(axis=(1, 2)))
        if self.seen is not None and self.usable.any():
            # what the truth leaves unknown, split: no view could see it / a view saw it
            frames = np.flatnonzero(self.usable)
            width = self.targets.shape[-1]
            unseen = [(~unpack(self.seen[k], width) & ~t).mean() for k, t in zip(frames, tgt)]
            out["unknown_unseen_fraction"] = _stats(unseen)
            out["unknown_seen_fraction"] = _stats((~tgt).mean(axis=(1, 2)) - np.asarray(unseen))
        return out


def _stats(values) -> dict:
    v = np.asarray(values, dtype=np.float64)
    if not len(v):
        return {"n": 0}
    return {
        "n": int(len(v)),
        "mean": round(float(v.mean()), 4),
        "p10": round(float(np.percentile(v, 10)), 4),
        "p50": round(float(np.percentile(v, 50)), 4),
        "p90": round(float(np.percentile(v, 90)), 4),
    }


def relative_pose(pose_a, pose_b) -> tuple[float, float, float]:
    """Pose of frame b in frame a (both planar poses x, y, yaw in one world frame)."""
    ax, ay, ayaw = (float(v) for v in pose_a)
    bx, by, byaw = (float(v) for v in pose_b)
    c, s = math.cos(ayaw), math.sin(ayaw)
    dx, dy = bx - ax, by - ay
    return (
        c * dx + s * dy,
        -s * dx + c * dy,
        math.atan2(math.sin(byaw - ayaw), math.cos(byaw - ayaw)),
    )


@functools.lru_cache(maxsize=8)
def _axes(geometry: GridGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Cell-centre coordinates along the columns (x) and the rows (y), made once per geometry."""
    x = geometry.origin_x + (np.arange(geometry.size) + 0.5) * geometry.resolution
    y = geometry.origin_y + (np.arange(geometry.size) + 0.5) * geometry.resolution
    x.setflags(write=False)
    y.setflags(write=False)
    return x, y


def resample_counts(
    counts_b: np.ndarray, b_in_a, geometry: GridGeometry = PROXIMAL_GRID
) -> np.ndarray:
    """Frame b's grid counts expressed on frame a's grid (``b_in_a``: pose of b in a), nearest
    cell; cells of a that fall outside b's grid get 0."""
    return _gather(counts_b, _resample_index(b_in_a, geometry), geometry)


def _resample_index(b_in_a, geometry: GridGeometry) -> np.ndarray:
    """(H, W) flat index into b's grid of each of a's cells (H * W: outside b's grid).

    The map from a's cells into b's grid is affine and separable: b's column index of a's cell
    (i, j) is u[j] + v[i] for two 256-vectors, so a frame costs two outer sums, a floor and a
    gather (a drive of 6000 scans at 10 Hz resamples ~70000 views).
    """
    x, y = _axes(geometry)
    bx, by, byaw = b_in_a
    c, s = math.cos(byaw), math.sin(byaw)
    res, size = geometry.resolution, geometry.size
    # a's cell centres in b's frame, in b's cell units: xb = c dx + s dy, yb = -s dx + c dy;
    # in place, in float64 (the flat index of a 256 x 256 grid is exact there)
    col = np.add.outer(s * (y - by) / res, (c * (x - bx) - geometry.origin_x) / res)
    np.floor(col, out=col)
    row = np.add.outer((c * (y - by) - geometry.origin_y) / res, (-s * (x - bx)) / res)
    np.floor(row, out=row)
    outside = (col < 0) | (col >= size) | (row < 0) | (row >= size)
    row *= size
    row += col
    row[outside] = size * size
    return row.astype(np.int64)


def _gather(grid_b: np.ndarray, flat: np.ndarray, geometry: GridGeometry) -> np.ndarray:
    size = geometry.size
    grid_b = np.asarray(grid_b)
    dtype = g.COUNT_DTYPE if grid_b.dtype != bool else bool
    padded = np.zeros(size * size + 1, dtype=dtype)
    padded[:-1] = grid_b.astype(dtype, copy=False).ravel()
    return padded[flat]


@functools.lru_cache(maxsize=8)
def _far_cells(geometry: GridGeometry, view_range_m: float) -> np.ndarray | None:
    """(H, W) bool: the cells beyond ``view_range_m`` of the grid's origin (None: no limit)."""
    if not math.isfinite(view_range_m):
        return None
    x, y = _axes(geometry)
    far = np.hypot(x[None, :], y[:, None]) > view_range_m
    far.setflags(write=False)
    return far


def _near(counts: np.ndarray, far: np.ndarray | None) -> np.ndarray:
    """``counts`` with the cells of ``far`` cleared (``view_range_m``)."""
    return counts if far is None else np.where(far, np.zeros((), counts.dtype), counts)


def path_length(poses: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Distance driven up to each frame (steps into or out of an unknown pose count 0)."""
    step = np.zeros(len(poses))
    step[1:] = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    step[~known] = 0.0
    return np.cumsum(step)


def select_views(
    poses: np.ndarray,
    stamps_ns: np.ndarray,
    known: np.ndarray,
    k: int,
    settings: MotionTruthSettings,
    path: np.ndarray | None = None,
) -> list[int]:
    """Indices of the frames fused into frame ``k``'s target (module doc), nearest first.
    ``path`` (``path_length``) may be passed in by callers that select for every frame."""
    if not known[k]:
        return []
    if path is None:
        path = path_length(poses, known)
    # ahead: later frames up to ahead_m of driving, spaced by ahead_spacing_m (at 10 Hz a 2 m
    # stretch holds dozens of nearly identical frames; spacing keeps max_views spread over it)
    chosen: list[int] = []
    last = path[k]
    for j in range(k + 1, len(poses)):
        if path[j] - path[k] > settings.ahead_m + 1e-9:
            break
        if known[j] and path[j] - last >= settings.ahead_spacing_m - 1e-9:
            chosen.append(j)
            last = path[j]
    # behind: earlier frames up to behind_m of driving, spaced the same way, nearest first
    last = path[k]
    for j in range(k - 1, -1, -1) if settings.behind_m > 0 else ():
        if path[k] - path[j] > settings.behind_m + 1e-9:
            break
        if known[j] and last - path[j] >= settings.ahead_spacing_m - 1e-9:
            chosen.append(j)
            last = path[j]
    # lateral: close in pose and in time, nearest in time first (vectorised: at 10 Hz the
    # window holds ~600 frames)
    t = stamps_ns / 1e9
    cand = np.flatnonzero(known & (np.abs(t - t[k]) <= settings.window_s))
    cand = cand[(cand != k) & ~np.isin(cand, chosen)]
    d = np.hypot(poses[cand, 0] - poses[k, 0], poses[cand, 1] - poses[k, 1])
    dyaw = np.abs(
        np.arctan2(np.sin(poses[cand, 2] - poses[k, 2]), np.cos(poses[cand, 2] - poses[k, 2]))
    )
    near = cand[(d <= settings.lateral_m) & (dyaw <= settings.lateral_yaw)]
    near = near[np.lexsort((near, np.abs(t[near] - t[k])))]
    chosen += [int(j) for j in near]
    return chosen[: settings.max_views]


def motion_truth(
    view_counts: np.ndarray,
    poses: np.ndarray,
    stamps_ns: ArrayLike,
    known: np.ndarray,
    settings: MotionTruthSettings = MotionTruthSettings(),
    inputs: np.ndarray | None = None,
    geometry: GridGeometry = PROXIMAL_GRID,
    progress=None,
    frames=None,
    visibility: np.ndarray | None = None,
) -> MotionTruth:
    """Targets for every frame: fuse_views of its own ``view_counts`` and those of its views.

    ``view_counts`` (N, H, W): each frame's counts as the views see (usually the full sensor);
    ``poses`` (N, 3) planar poses in the odometry frame, ``known`` (N,) whether each pose is
    known; ``inputs`` (the single-frame inputs) decide which targets are usable. ``frames``
    (indices): fuse only these targets (the rest keep their own counts and are not usable), for
    callers that will use only some (a thinned training split, the scored part of a drive); every
    frame still serves as a view. ``progress(1)`` is called once per frame either way.
    ``visibility`` (N, H, W / 8) packed bits (``bag.visibility``): each frame's own visibility;
    given, ``seen`` is the union of the visibilities of the views fused into each target.
    """
    view_counts = np.asarray(view_counts)
    poses = np.asarray(poses, dtype=np.float64)
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    known = np.asarray(known, dtype=bool)
    n = len(view_counts)
    targets = np.array(view_counts, dtype=g.COUNT_DTYPE, copy=True)
    views: list[list[int]] = []
    usable = np.zeros(n, dtype=bool)
    seen = None if visibility is None else np.array(visibility, dtype=np.uint8, copy=True)
    cells = geometry.size * geometry.size
    path = path_length(poses, known)
    far = _far_cells(geometry, settings.view_range_m)
    wanted = (
        np.ones(n, bool)
        if frames is None
        else np.isin(np.arange(n), np.asarray(frames, dtype=np.int64))
    )
    for k in range(n):
        chosen = select_views(poses, stamps, known, k, settings, path) if wanted[k] else []
        views.append(chosen)
        if chosen:
            index = [_resample_index(relative_pose(poses[k], poses[j]), geometry) for j in chosen]
            others = [
                _gather(_near(view_counts[j], far), f, geometry) for j, f in zip(chosen, index)
            ]
            targets[k] = fuse_views(view_counts[k], *others)
            if seen is not None and visibility is not None:
                mask = unpack(visibility[k], geometry.size)
                for j, f in zip(chosen, index):
                    mask |= _gather(unpack(visibility[j], geometry.size), f, geometry)
                seen[k] = pack(mask)
            base = inputs[k] if inputs is not None else view_counts[k]
            new = (g.counts_to_class(targets[k]) != g.UNKNOWN) & (
                g.counts_to_class(base) == g.UNKNOWN
            )
            usable[k] = new.sum() >= settings.min_new_fraction * cells
        if progress is not None:
            progress(1)
    return MotionTruth(targets=targets, views=views, usable=usable, settings=settings, seen=seen)


def truth_coverage(truth: MotionTruth) -> float:
    """Mean share of the grid the usable targets know (free or occupied)."""
    if not truth.usable.any():
        return 0.0
    return float((g.counts_to_class(truth.targets[truth.usable]) != g.UNKNOWN).mean())
