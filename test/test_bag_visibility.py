"""Visibility-based unknown targets: what no view could see is unknown, what a view saw and the
truth left undecided leaves the loss (``bag.visibility``, ``MotionTruth.seen``,
``LossSpec.seen_unknown_weight``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from proxmap_ros.bag.motion_truth import MotionTruthSettings, motion_truth
from proxmap_ros.bag.visibility import pack, scan_visibility, unpack
from proxmap_ros.core import grid as g
from proxmap_ros.core.laser import LaserModel, scan_to_counts
from proxmap_ros.learning.losses import LossSpec, reconstruction_loss
from proxmap_ros.learning.pairs import load_pair_set, make_batch

GEO = g.PROXIMAL_GRID
WALL_X = 2.0  # a wall across the whole grid, 2 m ahead of the laser
RANGE_MAX = 4.0


def wall_scan(fov_deg: float = 180.0):
    """A 1-degree scan of the wall from the origin; beams that would meet it beyond RANGE_MAX
    return nothing (+inf)."""
    n = int(fov_deg) + 1
    angles = np.radians(np.linspace(-fov_deg / 2, fov_deg / 2, n))
    with np.errstate(divide="ignore"):
        r = WALL_X / np.cos(angles)
    r = np.where((r > 0) & (r <= RANGE_MAX), r, np.inf).astype(np.float32)
    return r, float(angles[0]), float(angles[-1]), math.radians(1.0), 0.05, RANGE_MAX


def cell(x: float, y: float) -> tuple[int, int]:
    i, j, inside = GEO.world_to_cell(x, y)
    assert inside
    return int(i), int(j)


def test_behind_the_wall_and_outside_the_fov_is_unseen_in_front_is_seen():
    scan = wall_scan()
    every = scan_visibility(*scan, LaserModel())
    assert every[cell(1.0, 0.0)] and every[cell(1.9, 0.5)]  # in front of the wall
    assert every[cell(WALL_X + 0.005, 0.0)]  # the cell the beam returns from
    assert not every[cell(2.3, 0.0)] and not every[cell(4.5, -1.0)]  # behind the wall
    # a beam that meets nothing within range clears to range_max: seen up to there
    assert every[cell(0.3, 2.4)]
    crop = scan_visibility(*scan, LaserModel(fov=math.pi / 2))
    assert crop[cell(1.0, 0.0)]
    assert not crop[cell(0.5, 1.5)]  # 72 degrees to the left: outside the 90-degree crop
    assert every[cell(0.5, 1.5)]
    # the laser's counts never know a cell its visibility says it could not see
    counts = scan_to_counts(*scan, LaserModel())
    assert not ((counts != 0) & ~every).any()
    # and the polygon leaves some seen cells undecided (in front of the wall's cells)
    assert (every & (counts == 0)).sum() > 0
    assert np.array_equal(unpack(pack(every), GEO.size), every)


def test_a_target_knows_unknown_where_no_fused_view_could_see():
    scan = wall_scan(fov_deg=90.0)
    counts = scan_to_counts(*scan, LaserModel())
    seen = scan_visibility(*scan, LaserModel()) | (counts != 0)
    # frame 1: the same wall seen from 0.5 m on, turned 60 degrees to the left
    poses = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, math.radians(60)]])
    views = np.stack([counts, counts])
    truth = motion_truth(
        views,
        poses,
        [0, 100_000_000],
        np.ones(2, bool),
        MotionTruthSettings(lateral_m=1.0, lateral_yaw=math.radians(90)),
        visibility=pack(np.stack([seen, seen])),
    )
    assert truth.views[0] == [1]
    mask = truth.seen_mask(0)
    assert mask is not None
    left = cell(1.0, 1.8)  # outside frame 0's 90 degrees, inside frame 1's
    assert not seen[left] and mask[left]
    assert not mask[cell(3.0, 0.0)]  # behind the wall from both poses
    unknown = g.counts_to_class(truth.targets[0]) == g.UNKNOWN
    assert unknown[cell(3.0, 0.0)]
    assert (mask & ~unknown & ~seen).any()  # frame 1 told what frame 0 could not see
    assert not (~mask & ~unknown).any()  # the truth knows nothing no view could see
    # without visibility nothing is said
    assert motion_truth(views, poses, [0, 1], np.ones(2, bool)).seen is None


def test_the_loss_teaches_unknown_only_where_no_view_could_see():
    target = torch.tensor([[[g.FREE, g.UNKNOWN, g.UNKNOWN, g.OCCUPIED]]])
    seen = torch.tensor([[[True, True, False, True]]])
    logits = torch.randn(1, 3, 1, 4, generator=torch.Generator().manual_seed(0))
    per = -torch.log_softmax(logits, 1)[0, :, 0, :]
    l_free, l_unseen, l_occ = per[g.FREE, 0], per[g.UNKNOWN, 2], per[g.OCCUPIED, 3]
    spec = LossSpec(unknown_target_weight=0.5, seen_unknown_weight=0.0)
    got = reconstruction_loss(logits, target, "ce", "classification", spec, None, seen)
    assert got.item() == pytest.approx(((l_free + 0.5 * l_unseen + l_occ) / 2.5).item())
    # pairs without masks: every target-unknown cell weighs unknown_target_weight, as before
    old = reconstruction_loss(logits, target, "ce", "classification", spec)
    l_seen = per[g.UNKNOWN, 1]
    assert old.item() == pytest.approx(((l_free + 0.5 * (l_seen + l_unseen) + l_occ) / 3.0).item())
    assert LossSpec.from_config(spec.to_config()) == spec
    assert not LossSpec(seen_unknown_weight=0.0).plain


def test_seen_masks_travel_with_the_pairs_and_mirror_with_them(tmp_path):
    from proxmap_ros.data.shards import ShardWriter

    rng = np.random.default_rng(0)
    masks = rng.random((3, GEO.size, GEO.size)) < 0.5
    with ShardWriter(tmp_path / "new", {"generator": "test"}) as w:
        for m in masks:
            w.add(np.zeros(GEO.shape, np.int8), np.zeros(GEO.shape, np.int8), seen=pack(m))
    with ShardWriter(tmp_path / "old", {"generator": "test"}) as w:
        w.add(np.zeros(GEO.shape, np.int8), np.zeros(GEO.shape, np.int8))
    assert load_pair_set(tmp_path / "old").seen is None
    pairs = load_pair_set(tmp_path / "new")
    assert pairs.summary["seen_mask"] and pairs.seen is not None
    idx = np.arange(3)
    plain = make_batch(
        pairs.inputs,
        pairs.targets,
        idx,
        "classification",
        False,
        None,
        torch.device("cpu"),
        pairs.seen,
    )
    assert plain.seen is not None and np.array_equal(plain.seen.numpy(), masks)
    flipped = make_batch(
        pairs.inputs,
        pairs.targets,
        idx,
        "classification",
        True,
        np.random.default_rng(1),
        torch.device("cpu"),
        pairs.seen,
    )
    assert flipped.seen is not None
    for k in range(3):
        got = flipped.seen[k].numpy()
        assert np.array_equal(got, masks[k]) or np.array_equal(got, masks[k][::-1])


def test_train_weighs_unseen_cells_by_default_on_pairs_with_seen_masks(tmp_path):
    from proxmap_ros.bag.dataset import GENERATOR, UNSEEN_UNKNOWN_WEIGHT
    from proxmap_ros.cli.train import default_unknown_target_weight
    from proxmap_ros.data.shards import ShardWriter

    for name, manifest in (
        ("old", {"generator": GENERATOR}),
        ("new", {"generator": GENERATOR, "seen_mask": "packbits(axis=-1)"}),
    ):
        with ShardWriter(tmp_path / name, manifest) as w:
            w.add(np.zeros(GEO.shape, np.int8), np.zeros(GEO.shape, np.int8))
    assert default_unknown_target_weight(tmp_path / "old", "proxmap") == 0.0
    assert default_unknown_target_weight(tmp_path / "new", "proxmap") == UNSEEN_UNKNOWN_WEIGHT
    assert default_unknown_target_weight(tmp_path / "new", "reg-mse") == 1.0


def test_the_worse_protocol_objective_takes_the_smaller_mean():
    from proxmap_ros.learning.calibration import _objective

    scores = {
        "free_f1": 0.9,
        "occupied_f1": 0.3,
        "unknown_f1": 0.9,
        "paper_free_f1": 0.8,
        "paper_unknown_f1": 0.9,
        "paper_occupied_f1": 0.1,
    }
    assert _objective(scores, "worse_protocol") == pytest.approx(0.6)
    assert _objective(scores, "both") == pytest.approx(3.9 / 6)
    scores["paper_occupied_f1"] = 0.5
    assert _objective(scores, "worse_protocol") == pytest.approx(0.7)
