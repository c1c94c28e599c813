"""Motion ground truth: the frames further along the drive, moved into this frame's grid, fused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from bag_world import SCAN_BAG, footprint_distance, in_band, laser_height, selected, world
from test_real_bags import INTEL, intel_slice, needs_intel

from proxmap_ros.bag.io import BagError, BagReader, BagWriter, typestore
from proxmap_ros.bag.motion_truth import (
    MotionTruthSettings,
    relative_pose,
    resample_counts,
    select_views,
)
from proxmap_ros.bag.selfsup import bag_pairs
from proxmap_ros.core import grid as g
from proxmap_ros.inputs import PAPER_LASER_FOV_DEG

#: LaserModel.fov of the paper's crop (the chain's default is every beam)
PAPER_FOV = math.radians(PAPER_LASER_FOV_DEG)


def test_resampling_moves_evidence_by_the_relative_pose():
    geo = g.PROXIMAL_GRID
    counts = np.zeros(geo.shape, np.int8)
    counts[128, 100] = 5  # a hit 100 cells ahead of frame b
    # frame b is one metre ahead of frame a: the hit is 1 m further from a
    shifted = resample_counts(counts, relative_pose((0, 0, 0), (1.0, 0, 0)), geo)
    i, j = np.argwhere(shifted == 5)[0]
    assert i == 128 and abs(j - (100 + round(1.0 / geo.resolution))) <= 1
    # b at (2, 0) turned left by 90 degrees: a hit 1 m ahead of b is at (2, 1) in a
    block = np.zeros(geo.shape, np.int8)
    block[124:132, 47:55] = 5  # about 1 m ahead of b, on its axis
    turned = resample_counts(block, relative_pose((0, 0, 0), (2.0, 0, math.pi / 2)), geo)
    x, y = geo.cell_centers()
    hit = turned == 5
    assert hit.sum() > 40
    assert abs(x[hit].mean() - 2.0) < 0.05 and abs(y[hit].mean() - 1.0) < 0.05


def test_views_are_the_next_metres_of_the_drive_and_close_poses_nearby_in_time():
    n = 40
    poses = np.zeros((n, 3))
    poses[:, 0] = np.arange(n) * 0.1  # 0.1 m per frame along +x
    poses[30:, 0] = poses[29, 0]  # the robot stops and turns on the spot
    poses[30:, 2] = np.linspace(0.05, 1.5, 10)
    stamps = np.arange(n) * 100_000_000
    known = np.ones(n, bool)
    s = MotionTruthSettings(ahead_m=1.0, ahead_spacing_m=0.2, lateral_yaw=math.radians(30))
    views = select_views(poses, stamps, known, 0, s)
    assert views[:5] == [2, 4, 6, 8, 10]  # ahead, 0.2 m apart, up to 1 m; then the lateral ones
    assert all(poses[j, 0] <= 1.0 + 1e-9 for j in views)
    turning = select_views(poses, stamps, known, 30, s)
    assert turning and all(abs(poses[j, 2] - poses[30, 2]) <= math.radians(30) for j in turning)
    known[1:] = False
    assert select_views(poses, stamps, known, 0, s) == []


def test_on_the_simulator_drive_the_motion_truth_agrees_with_the_true_map():
    # input at the paper's 90 degree crop (of the bag's 270): the truth has the most to add there
    pairs = bag_pairs(SCAN_BAG, fov=PAPER_FOV)
    assert pairs.usable.mean() >= 0.9
    h = laser_height()
    walls = selected(world(), in_band(h, h))
    agree = {"occupied": [0, 0], "free": [0, 0]}
    for k in np.flatnonzero(pairs.usable)[::5]:
        d = footprint_distance(walls, pairs.poses[k])
        c = g.counts_to_class(pairs.truth.targets[k])
        new = g.counts_to_class(pairs.inputs[k]) == g.UNKNOWN  # what the truth adds to the input
        occ, free = (c == g.OCCUPIED) & new, (c == g.FREE) & new
        agree["occupied"][0] += int((d[occ] <= 1.5 * g.PROXIMAL_GRID.resolution).sum())
        agree["occupied"][1] += int(occ.sum())
        agree["free"][0] += int((d[free] > 0).sum())
        agree["free"][1] += int(free.sum())
    # measured: occupied 100%, free 99.7% of the cells the truth claims beyond the input
    assert agree["occupied"][1] > 1000 and agree["occupied"][0] / agree["occupied"][1] >= 0.98, (
        agree
    )
    assert agree["free"][1] > 10000 and agree["free"][0] / agree["free"][1] >= 0.99, agree
    gained = (g.counts_to_class(pairs.truth.targets) != g.UNKNOWN).mean() - (
        g.counts_to_class(pairs.inputs) != g.UNKNOWN
    ).mean()
    assert gained > 0.1


@needs_intel
def test_on_the_intel_drive_most_frames_get_a_truth_that_knows_more_than_the_input(tmp_path):
    pairs = bag_pairs(intel_slice(tmp_path / "intel", 120), fov=PAPER_FOV)  # of 180 degrees
    assert (
        pairs.mount == "tf_static base_link -> laser"
        and pairs.trajectory_source == "odometry /odom"
    )
    summary = pairs.truth.summary(pairs.inputs)
    assert summary["usable"] >= 100
    assert summary["truth_known_fraction"]["mean"] > summary["input_known_fraction"]["mean"] + 0.1


@needs_intel
def test_odometry_that_misses_the_scans_is_one_error_naming_both_spans(tmp_path):
    store = typestore()
    out = tmp_path / "late_odom"
    with BagReader(INTEL) as bag, BagWriter(out) as w:
        for k, m in enumerate(bag.messages(["/scan", "/odom"])):
            if k > 80:
                break
            if m.topic == "/odom":
                odom = store.deserialize_cdr(m.data, m.msgtype)
                odom.header.stamp.sec += 100_000  # odometry from another day
                w.write(
                    m.topic, m.msgtype, m.timestamp_ns, bytes(store.serialize_cdr(odom, m.msgtype))
                )
            else:
                w.write_message(m)
    with pytest.raises(
        BagError, match=r"odometry /odom poses \(1000.*cover none of the .* scan stamps on /scan"
    ):
        bag_pairs(out)
