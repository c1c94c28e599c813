"""Training pairs from a user's own laser or depth bags, split by time with no overlap in space.
No rclpy.

``write_bag_dataset(bags, out)`` writes three datasets in the one dataset format
(``data.shards``): ``out/train``, ``out/val`` and ``out/test``, each pair being a frame's input
grid (the mapper's: a scan at ``fov``, or a depth image; ``bag.sensor_frames`` tells which the
bags hold, and all must hold the same) and its motion ground truth (``bag.motion_truth``), with a
``seen`` mask of the cells some fused view could have seen (``bag.visibility``: what the truth
leaves unknown there is undecided, elsewhere nobody could know it). Only frames with usable
ground truth become pairs.

Split, per bag, by time (the drive's order): the first ``train_fraction`` of the frames is for
training, of which the last ``val_fraction`` is held out for validation (early stopping and
learning-rate schedule only), and the rest of the drive is the test part. A drive revisits
places; a test frame whose pose lies within ``exclusion_m`` of any training or validation pose
(same bag) is dropped, so the test grids show places the model was not trained on (their 5 m
patches may still overlap at the edges: ``exclusion_m`` trades test size for independence, and
the manifest records how many frames it removed). Nothing here looks at the test part to choose
anything.

Or a whole bag goes into one split (``whole``, per bag: ``"train"``, ``"val"`` or ``"test"``):
leave-buildings-out. A time split keeps the building of its test frames in training, and a model
that has learnt a building's corridors scores better there than on a building it never saw,
which is what a user's robot meets; a building held out whole measures that. A whole test bag
keeps every usable frame (no training pose of its own to exclude); a whole training or
validation bag is thinned by motion as the time split's parts are. Bags not named keep the time
split, so one dataset can hold a drive split by time (the Intel drive, whose test part the docs
score) and buildings kept whole.

Training and validation frames are thinned by motion: a frame is kept when the robot has moved
``spacing_m`` or turned ``turn`` since the last kept one. At 10 Hz and 0.4 m/s consecutive scans
are 4 cm apart and nearly the same grid; without thinning a 10-minute drive would be 4000 pairs
that cost an hour of CPU training per epoch and teach what 1000 would. The test part keeps every
frame.

The manifest names each bag by the sha256 of its files, with the frame counts, the ground-truth
settings, the split rule and how the bag was split (``assignment``: ``"time"`` or the split it
went into whole), and lists under ``split_bags`` which bags gave pairs to which split, so a
dataset, and a model trained on it, can be traced back to the drives and buildings it came from.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..core import grid as g
from ..data.shards import ShardWriter
from .errors import BagError
from .motion_truth import MotionTruthSettings
from .selfsup import DEFAULT_FOV, BagPairs, bag_digest, fuse_truth
from .sensor_frames import bag_frames, preflight_frames, truth_settings

__all__ = [
    "SPLITS",
    "SplitSettings",
    "split_by_time",
    "split_whole",
    "write_bag_dataset",
    "GENERATOR",
    "UNSEEN_UNKNOWN_WEIGHT",
]

GENERATOR = "proxmap_ros.bag.dataset"
#: 3: bags may go into one split whole (``assignment``, ``split_bags``); 2: seen masks
VERSION = 3
#: the splits a bag dataset writes, and the ones a bag can go into whole
SPLITS = ("train", "val", "test")
#: ``assignment`` of a bag split by time
TIME_SPLIT = "time"
#: ``proxmap train``'s default ``--unknown-target-weight`` on these pairs: the loss weight of the
#: target-unknown cells no view could see (those a view saw are left out; ``LossSpec``), chosen
#: on the Intel drive's validation split (docs/real_bags.md#fine-tuning)
UNSEEN_UNKNOWN_WEIGHT = 1.0


@dataclass(frozen=True)
class SplitSettings:
    train_fraction: float = 0.7
    val_fraction: float = 0.15  # of the training part, its last frames
    exclusion_m: float = 1.0
    spacing_m: float = 0.2  # train/val frames: kept after this much motion ...
    turn: float = math.radians(15.0)  # ... or this much turning since the last kept one

    def __post_init__(self) -> None:
        if not 0.0 < self.train_fraction < 1.0:
            raise ValueError(f"train fraction must be in (0, 1), got {self.train_fraction}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"val fraction must be in [0, 1), got {self.val_fraction}")
        if not (math.isfinite(self.exclusion_m) and self.exclusion_m >= 0):
            raise ValueError(f"exclusion must be a distance >= 0 m, got {self.exclusion_m}")
        if not (
            math.isfinite(self.spacing_m)
            and self.spacing_m >= 0
            and math.isfinite(self.turn)
            and self.turn >= 0
        ):
            raise ValueError(
                f"spacing ({self.spacing_m} m) and turn ({self.turn} rad) must be >= 0"
            )


def split_by_time(
    poses: np.ndarray, usable: np.ndarray, split: SplitSettings
) -> dict[str, np.ndarray]:
    """Frame indices of train / val / test (module doc) and of the test frames excluded."""
    n = len(poses)
    cut = int(round(split.train_fraction * n))
    val_cut = cut - int(round(split.val_fraction * cut))
    idx = np.arange(n)
    train = thin_by_motion(poses, idx[:val_cut][usable[:val_cut]], split.spacing_m, split.turn)
    val = thin_by_motion(poses, idx[val_cut:cut][usable[val_cut:cut]], split.spacing_m, split.turn)
    thinned = np.setdiff1d(idx[:cut][usable[:cut]], np.concatenate([train, val]))
    test = idx[cut:][usable[cut:]]
    seen = poses[np.concatenate([train, val])][:, :2]
    if len(test) and len(seen) and split.exclusion_m > 0:
        d2 = ((poses[test][:, None, :2] - seen[None]) ** 2).sum(-1).min(axis=1)
        close = d2 <= split.exclusion_m**2
    else:
        close = np.zeros(len(test), bool)
    return {
        "train": train,
        "val": val,
        "test": test[~close],
        "excluded": test[close],
        "thinned": thinned,
    }


def _check_whole(part: str) -> None:
    if part not in SPLITS:
        raise ValueError(f"a bag goes whole into one of {', '.join(SPLITS)}, not {part!r}")


def split_whole(
    poses: np.ndarray, usable: np.ndarray, split: SplitSettings, part: str
) -> dict[str, np.ndarray]:
    """Frame indices as ``split_by_time`` gives them, with the whole bag in ``part`` (module
    doc): thinned by motion into train or val, every usable frame into test."""
    _check_whole(part)
    frames = np.flatnonzero(usable).astype(np.int64)
    empty = np.zeros(0, np.int64)
    parts = {name: empty for name in (*SPLITS, "excluded", "thinned")}
    if part == "test":
        parts["test"] = frames
    else:
        parts[part] = thin_by_motion(poses, frames, split.spacing_m, split.turn)
        parts["thinned"] = np.setdiff1d(frames, parts[part])
    return parts


def thin_by_motion(
    poses: np.ndarray, frames: np.ndarray, spacing_m: float, turn: float
) -> np.ndarray:
    """The frames (in drive order) at least ``spacing_m`` of travel or ``turn`` of heading from
    the last kept one; the first is always kept (module doc)."""
    kept: list[int] = []
    for k in frames:
        if kept:
            j = kept[-1]
            moved = math.hypot(poses[k, 0] - poses[j, 0], poses[k, 1] - poses[j, 1])
            turned = abs(
                math.atan2(
                    math.sin(poses[k, 2] - poses[j, 2]), math.cos(poses[k, 2] - poses[j, 2])
                )
            )
            if moved < spacing_m and turned < turn:
                continue
        kept.append(int(k))
    return np.asarray(kept, dtype=np.int64)


def write_bag_dataset(
    bags: Sequence[str | Path],
    out: str | Path,
    *,
    topic: str | None = None,
    fov: float | None = DEFAULT_FOV,
    split: SplitSettings = SplitSettings(),
    truth: MotionTruthSettings | None = None,
    overwrite: bool = False,
    progress=None,
    command: str | None = None,
    sensor: str | None = None,
    mount: Mapping[str, float] | None = None,
    whole: Sequence[str | None] | None = None,
) -> dict:
    """Pairs from ``bags`` into ``out/{train,val,test}``; returns the summary written to each
    manifest. ``sensor`` ('scan' or 'depth'; default: what the bags hold), ``truth`` (default:
    ``sensor_frames.truth_settings`` of the sensor), ``mount`` a depth camera's mount that
    replaces ``/tf_static`` (``bag.depth_frames``). ``whole[k]``: the split bag ``k`` goes into
    whole, or None for the time split (module doc); None: every bag split by time."""
    out = Path(out)
    t0 = time.monotonic()
    assignment = list(whole) if whole is not None else [None] * len(bags)
    if len(assignment) != len(bags):
        raise ValueError(f"{len(assignment)} whole-bag splits for {len(bags)} bags")
    for part in assignment:
        if part is not None:
            _check_whole(part)  # before any bag is read
    sensors = []
    for bag in bags:  # a bad bag is named before the good ones before it are processed
        sensors.append(preflight_frames(bag, sensor, topic)[0])
    if len(set(sensors)) > 1:
        mixed = ", ".join(f"{b} ({s})" for b, s in zip(bags, sensors))
        raise BagError(f"the bags hold different inputs ({mixed}): make one dataset per input")
    sensor = sensors[0] if sensors else (sensor or "scan")
    if truth is None:
        truth = truth_settings(sensor)
    per_bag: list[tuple[BagPairs, dict[str, np.ndarray]]] = []
    records: list[dict[str, Any]] = []
    for k, bag in enumerate(bags):
        # the split on known poses first: only the frames it keeps get a ground truth fused (a
        # 10 Hz drive thinned to 0.2 m keeps a fraction of its training frames)
        pre: dict[str, np.ndarray] = {}
        part = assignment[k]

        def split_of(poses, known, part=part):
            if part is None:
                return split_by_time(poses, known, split)
            return split_whole(poses, known, split, part)

        def needed(poses, known):
            pre.update(split_of(poses, known))
            return np.concatenate([pre["train"], pre["val"], pre["test"]])

        _, frames = bag_frames(
            bag, sensor, topic, fov=fov, mount=mount, progress=progress, visibility=True
        )
        pairs = fuse_truth(frames, truth, needed(frames.poses, frames.known), progress=progress)
        parts = split_of(pairs.poses, pairs.usable)
        parts["thinned"], parts["excluded"] = pre["thinned"], pre["excluded"]
        per_bag.append((pairs, parts))
        records.append(
            {
                "path": str(bag),
                "sha256": bag_digest(bag),
                "index": k,
                "assignment": TIME_SPLIT if part is None else part,
                "topic": pairs.topic,
                "scans": int(len(pairs.stamps_ns)),
                "usable": int(pairs.usable.sum()),
                "dropped_scans": pairs.dropped,
                "mount": pairs.mount,
                "poses": pairs.trajectory_source,
                "pairs": {name: int(len(v)) for name, v in parts.items()},
                "truth": pairs.truth.summary(pairs.inputs),
            }
        )
    summary = {
        "generator": GENERATOR,
        "version": VERSION,
        "bags": records,
        "split_rule": {
            **asdict(split),
            "how": "per bag by time: first train_fraction of the frames "
            "(its last val_fraction = val), the rest = test, minus test frames within "
            "exclusion_m of any train/val pose; train/val frames thinned to spacing_m of "
            "travel or turn (rad) of heading apart. A bag whose assignment is a split went "
            "into it whole (test: every usable frame; train/val: thinned as above)",
        },
        # which bags (sha256) gave pairs to which split: the buildings a model trained on this
        # has seen, and those it was validated and tested on
        "split_bags": {
            name: [r["sha256"] for r, (_, parts) in zip(records, per_bag) if len(parts[name])]
            for name in SPLITS
        },
        "motion_truth": asdict(truth),
        "input": sensor,
        "input_fov": fov if sensor == "scan" else None,
        "camera_mount": dict(mount) if mount else None,
        # each pair's "seen" array: the cells some fused view could have seen (bag.visibility),
        # 8 cells to a byte along each row; training tells "unknown" from "not decisive" with it
        "seen_mask": "packbits(axis=-1)",
        "protocol": "laser" if sensor == "scan" else "depth",
        "geometry": asdict(g.PROXIMAL_GRID),
        "command": command,
        "seconds": None,
    }
    for name in SPLITS:
        manifest = {**summary, "split": name, "domain": "bags"}
        with ShardWriter(out / name, manifest, overwrite=overwrite) as writer:
            for k, (pairs, parts) in enumerate(per_bag):
                seen = pairs.truth.seen
                assert seen is not None  # asked for with visibility=True
                for i in parts[name]:
                    writer.add(
                        pairs.inputs[i],
                        pairs.truth.targets[i],
                        room_id=np.int32(k),
                        pose=pairs.poses[i].astype(np.float32),
                        pose_index=np.int32(i),
                        seen=seen[i],
                        stamp_ns=np.int64(pairs.stamps_ns[i]),
                        occupied_fraction=np.float32(
                            (g.counts_to_class(pairs.truth.targets[i]) == g.OCCUPIED).mean()
                        ),
                    )
    summary["seconds"] = round(time.monotonic() - t0, 1)
    return summary
