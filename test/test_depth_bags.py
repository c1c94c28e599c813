"""Depth bags on the bag tools' path: the realistic simulated camera, the depth visibility, the
motion truth of a depth drive against the true world, and bag-dataset / bag-eval / a fine-tune
from the README's commands (``bag.depth_frames``, ``bag.sensor_frames``, ``sim.depth_sensor``)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from bag_world import (
    DEPTH_BAG,
    DEPTH_BAND,
    WORLD_FILE,
    description,
    footprint_distance,
    in_band,
    selected,
    shrunk,
)
from conftest import REPO
from test_real_bags import _proxmap

from proxmap_ros.bag.motion_truth import MotionTruthSettings, motion_truth, select_views
from proxmap_ros.bag.selfsup import fuse_truth
from proxmap_ros.bag.sensor_frames import bag_frames, truth_settings
from proxmap_ros.bag.visibility import depth_visibility
from proxmap_ros.core import grid as g
from proxmap_ros.core.depth import DepthCameraModel, depth_to_counts
from proxmap_ros.sim.depth_sensor import StereoDepth, dark_surfaces, surface_ids
from proxmap_ros.sim.render import CameraSpec, Renderer
from proxmap_ros.sim.simbags import SimBagSettings, make_sim_bags
from proxmap_ros.sim.world import world_from_primitives
from proxmap_ros.sim.world_file import world_from_description

GEO = g.PROXIMAL_GRID
RES = GEO.resolution
#: a short drive of the bundled bags' room with the realistic camera (3 s: 30 frames, 1.2 m)
REALISTIC = SimBagSettings(duration_s=3.0, name="real", depth_sensor="realistic")


@pytest.fixture(scope="module")
def realistic_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("realistic")
    return make_sim_bags(out, REALISTIC)


def cell(x: float, y: float) -> tuple[int, int]:
    i, j, inside = GEO.world_to_cell(x, y)
    assert inside
    return int(i), int(j)


# --- the realistic camera -----------------------------------------------------------------------


def test_the_realistic_camera_errs_more_with_range_and_loses_edges_and_dark_surfaces():
    # two walls across the view: a near one on the left half, a far one behind it all
    world = world_from_primitives(
        boxes=[(1.5, 1.0, 0.0, 0.05, 1.0, 0.0, 2.0), (5.0, 0.0, 0.0, 0.05, 6.0, 0.0, 2.0)]
    )
    cam = CameraSpec()
    exact = Renderer(world).depth_image((0.0, 0.0, 0.0), (0.0, 0.0, 0.5, 0.0, 0.0, 0.0), cam)
    mount = (0.0, 0.0, 0.5, 0.0, 0.0, 0.0)
    ids = surface_ids(world, (0.0, 0.0, 0.0), mount, cam, exact)
    rows = slice(60, 76)  # above the floor, below the top of the far wall
    assert (ids[rows, :60] == 0).mean() > 0.9 and (ids[rows, 100:] == 1).mean() > 0.9
    assert (ids[150:] == -1).all()  # the floor just ahead
    sensor = StereoDepth(dark_share=0.0, speckle=0.0)
    none_dark = np.zeros(2, bool)
    depth = sensor.apply(exact, ids, none_dark, np.random.default_rng(1))
    near = (depth - exact)[rows, 10:50][np.isfinite(depth[rows, 10:50])]
    far = (depth - exact)[rows, 110:150][np.isfinite(depth[rows, 110:150])]
    # range error grows with the square of the distance (1.45 m against 4.95 m: ~9x)
    assert 4.0 * np.abs(near).mean() < np.abs(far).mean() < 0.25
    # disparity steps coarsen with the square of the range: ~9 mm at 1.45 m, ~10 cm at 4.95 m
    far_levels = np.unique(depth[rows, 110:150][np.isfinite(depth[rows, 110:150])])
    near_levels = np.unique(depth[rows, 10:50][np.isfinite(depth[rows, 10:50])])
    assert len(near_levels) >= 3 and len(far_levels) >= 2
    assert np.diff(far_levels).min() > 5 * np.diff(near_levels).max()
    # valid range 0.3-6 m: nothing is read outside it
    assert np.nanmin(depth) >= 0.3 and np.nanmax(depth) <= 6.0
    # the near wall's edge: the far wall's pixels just beside it have no reading
    edge = int(np.argmax(ids[70] != 0))  # first column beyond the near wall on row 70
    assert ids[70, edge] == 1 and np.isnan(depth[70, edge]) and np.isfinite(depth[70, edge + 3])
    # a dark surface loses most of its pixels; the same draw gives the same image
    dark = sensor.apply(exact, ids, np.array([True, False]), np.random.default_rng(1))
    assert np.isnan(dark[rows, 10:50]).mean() > 0.5 and np.isnan(depth[rows, 10:50]).mean() < 0.1
    again = sensor.apply(exact, ids, np.array([True, False]), np.random.default_rng(1))
    assert np.array_equal(dark, again, equal_nan=True)
    share = dark_surfaces(world_from_description(description()), 0.15, 0).mean()
    assert 0.05 < share < 0.3


def test_the_bundled_bags_keep_the_ideal_camera_and_their_world_file():
    st = description()["settings"]
    assert "depth_sensor" not in st  # the bundled bags predate the realistic camera
    assert SimBagSettings(**st).depth_sensor == "ideal"
    assert SimBagSettings(**st).description() == st  # a rebuild writes the same settings
    with pytest.raises(ValueError, match="depth_sensor"):
        SimBagSettings(depth_sensor="kinect")


# --- visibility and views ----------------------------------------------------------------------


def test_a_depth_view_sees_the_floor_before_a_wall_not_behind_it_below_the_image_or_in_a_hole():
    world = world_from_primitives(boxes=[(2.0, 0.0, 0.0, 0.02, 0.6, 0.0, 0.8)])  # 1.2 m wide
    cam = CameraSpec()
    fx, fy, cx, cy = cam.intrinsics()
    depth = Renderer(world).depth_image((0.0, 0.0, 0.0), (0.0, 0.0, 0.5, 0.0, 0.0, 0.0), cam)
    model = DepthCameraModel()
    seen = depth_visibility(depth, fx, fy, cx, cy, model)
    assert seen[cell(1.0, 0.0)] and seen[cell(3.0, 1.5)]  # before the wall, beside it
    assert not seen[cell(2.5, 0.0)] and not seen[cell(3.5, 0.2)]  # behind it
    assert not seen[cell(0.2, 0.0)]  # below the image: a camera 0.5 m up misses its first 0.5 m
    assert not seen[cell(1.0, 1.5)]  # 56 degrees to the left: outside the 90-degree view
    holed = depth.copy()
    holed[120:, :] = np.nan  # no reading on the near floor (a dark rug)
    assert not depth_visibility(holed, fx, fy, cx, cy, model)[cell(0.8, 0.0)]
    counts = depth_to_counts(depth, fx, fy, cx, cy, model)
    # what the camera frees it saw (but for floor points in the image's outermost half pixel,
    # which is why the bag tools OR each view's own evidence in), and some seen cells it left
    # undecided (the crease in front of the wall)
    free = counts < 0
    assert (free & ~seen).sum() < 0.02 * free.sum() and (seen & (counts == 0)).sum() > 0


def test_a_depth_truth_takes_the_last_metre_behind_also_from_before_a_turn():
    n = 40
    poses = np.zeros((n, 3))
    poses[:30, 0] = np.arange(30) * 0.1  # 0.1 m a frame along +x
    poses[30:, 0] = poses[29, 0]  # then a turn on the spot to the left
    poses[30:, 2] = np.linspace(0.15, 1.5, 10)
    stamps = np.arange(n) * 100_000_000
    known = np.ones(n, bool)
    laser = MotionTruthSettings(lateral_m=0.0, lateral_yaw=0.0)
    depth = MotionTruthSettings(behind_m=1.0, lateral_m=0.0, lateral_yaw=0.0)
    assert select_views(poses, stamps, known, 20, laser) == [22, 24, 26, 28]  # ahead only
    assert select_views(poses, stamps, known, 20, depth) == [22, 24, 26, 28, 18, 16, 14, 12, 10]
    # after the turn: the frames from before it, with the heading the robot came with
    after = select_views(poses, stamps, known, 39, depth)
    assert after == [27, 25, 23, 21, 19] and all(poses[j, 2] == 0.0 for j in after)


def test_view_range_keeps_the_near_evidence_of_the_other_views_and_the_frame_whole():
    views = np.zeros((2, *GEO.shape), np.int8)
    views[0][cell(4.5, 0.0)] = 3  # the frame's own far reading: the input has it, the truth too
    views[1][cell(1.0, 0.0)] = 3  # the next view, 0.3 m on: near ...
    views[1][cell(4.4, 0.0)] = 3  # ... and far (4.7 m from the frame)
    poses = np.zeros((2, 3))
    poses[1, 0] = 0.3
    stamps, known = [0, 10**8], np.ones(2, bool)
    settings = MotionTruthSettings(view_range_m=3.0, min_new_fraction=0.0)
    target = motion_truth(views, poses, stamps, known, settings).targets[0]
    assert target[cell(1.3, 0.0)] == 3 and target[cell(4.5, 0.0)] == 3
    assert target[cell(4.7, 0.0)] == 0
    unlimited = motion_truth(views, poses, stamps, known, MotionTruthSettings()).targets[0]
    assert unlimited[cell(4.7, 0.0)] == 3


# --- the motion truth of a depth drive against the true world -----------------------------------


def agreement(pairs, world, every: int = 3) -> dict[str, list[int]]:
    """Of the cells the truth claims (every ``every``-th usable frame), and of those it adds to
    the input: occupied within 2 cells
    of a footprint the camera sees as an obstacle, free outside every footprint that stands on
    the floor (shrunk by a cell: the cells a footprint's edge crosses); the depth band of
    ``test_occupancy_mapper_node``."""
    obstacles = selected(world, in_band(*DEPTH_BAND))
    solid = shrunk(selected(world, in_band(DEPTH_BAND[0], DEPTH_BAND[0])), RES)
    out = {k: [0, 0] for k in ("occupied", "free", "added occupied", "added free")}
    for k in np.flatnonzero(pairs.usable)[::every]:
        c = g.counts_to_class(pairs.truth.targets[k])
        added = g.counts_to_class(pairs.inputs[k]) == g.UNKNOWN
        on = footprint_distance(obstacles, pairs.poses[k]) <= 2 * RES
        off = footprint_distance(solid, pairs.poses[k]) > 0
        for name, cells, right in (("occupied", c == g.OCCUPIED, on), ("free", c == g.FREE, off)):
            for key, mask in ((name, cells), (f"added {name}", cells & added)):
                out[key][0] += int((mask & right).sum())
                out[key][1] += int(mask.sum())
    return out


def _share(a: dict, *keys: str) -> float:
    return sum(a[k][0] for k in keys) / sum(a[k][1] for k in keys)


def test_the_bundled_depth_drive_truth_agrees_with_the_true_world():
    sensor, frames = bag_frames(DEPTH_BAG, visibility=True)
    assert (
        sensor == "depth" and frames.mount == "tf_static base_link -> camera_depth_optical_frame"
    )
    pairs = fuse_truth(frames, truth_settings("depth"))
    assert pairs.usable.mean() >= 0.9
    a = agreement(pairs, world_from_description(description()))
    # measured: 100% of the occupied and 100% of the free cells (docs/real_bags.md#depth-bags)
    assert a["added occupied"][1] > 5000 and a["added free"][1] > 100_000
    assert _share(a, "occupied", "free") >= 0.99 and _share(a, "occupied") >= 0.99, a
    assert _share(a, "added occupied") >= 0.99 and _share(a, "added free") >= 0.99, a
    # the views from behind know the first half metre the camera itself never sees
    xs, ys = GEO.cell_centers()
    strip = (xs > 0.0) & (xs < 0.45) & (np.abs(ys) < 0.3)
    u = pairs.usable
    truth = (g.counts_to_class(pairs.truth.targets[u]) != g.UNKNOWN)[:, strip].mean()
    assert (g.counts_to_class(pairs.inputs[u]) != g.UNKNOWN)[:, strip].mean() < 0.05 < 0.5 < truth
    # and what the truth leaves unknown is mostly what no view saw
    s = pairs.truth.summary(pairs.inputs)
    assert s["unknown_unseen_fraction"]["mean"] > 5 * s["unknown_seen_fraction"]["mean"]


def test_a_realistic_depth_drive_truth_agrees_with_the_true_world(realistic_bag):
    world = world_from_description(json.loads(realistic_bag["world"].read_text()))
    sensor, frames = bag_frames(realistic_bag["depth"], visibility=True)
    pairs = fuse_truth(frames, truth_settings("depth"))
    assert sensor == "depth" and pairs.usable.mean() >= 0.8
    a = agreement(pairs, world, every=2)
    # measured on this 3 s drive: 99.96% of all the cells it claims; of the obstacles it adds to
    # the input 99.97% lie on a true surface (docs/real_bags.md#depth-bags: the 10 s drive)
    assert a["added occupied"][1] > 1000 and a["free"][1] > 50_000
    assert _share(a, "occupied", "free") >= 0.99, a
    assert _share(a, "added occupied") >= 0.98 and _share(a, "added free") >= 0.99, a
    # without the 3 m view range the far noise of the other views adds obstacles off the surfaces
    loose = fuse_truth(frames, truth_settings("depth", view_range_m=math.inf))
    assert _share(agreement(loose, world, every=2), "added occupied") < _share(a, "added occupied")


# --- the README's commands on a depth bag -------------------------------------------------------


def test_calibrate_depth_then_bag_dataset_then_a_fine_tune_on_a_depth_bag(realistic_bag, tmp_path):
    bag = realistic_bag["depth"]
    rc, out, err = _proxmap("calibrate-depth", bag, "--json", tmp_path / "mount.json")
    assert rc == 0, err[-2000:]
    assert json.loads((tmp_path / "mount.json").read_text())["height"] == pytest.approx(
        0.5, abs=0.03
    )
    data = tmp_path / "ds"
    rc, out, err = _proxmap(
        "bag-dataset",
        bag,
        "--out",
        data,
        "--spacing",
        "0.1",
        "--camera-mount",
        tmp_path / "mount.json",
    )
    assert rc == 0, err[-2000:]
    assert "frames on /depth/image_raw" in out and "mount parameters (calibrate-depth)" in out
    summary = json.loads((data / "summary.json").read_text())
    assert summary["input"] == "depth" and summary["protocol"] == "depth"
    assert summary["input_fov"] is None and summary["camera_mount"]["z"] == pytest.approx(
        0.5, abs=0.03
    )
    assert summary["motion_truth"]["behind_m"] == 1.0
    from proxmap_ros.learning.pairs import load_pair_set

    train = load_pair_set(data / "train")
    assert len(train.inputs) >= 4 and train.seen is not None
    assert (train.targets != 0).float().mean() > (train.inputs != 0).float().mean()
    model = REPO / "models" / "proxmap.pt"
    rc, out, err = _proxmap(
        "train",
        "--init",
        model,
        "--data",
        data,
        "--out",
        tmp_path / "run",
        "--epochs",
        "1",
        "--max-pairs",
        "8",
        "--val-pairs",
        "2",
        "--quiet",
        "--threads",
        "1",
    )
    assert rc == 0, err[-2000:]
    from proxmap_ros.learning.checkpoint import read_checkpoint

    tuned = read_checkpoint(tmp_path / "run" / "best.pt")
    assert tuned["config"]["training"]["init"]["path"] == str(model)


def test_bag_eval_scores_a_depth_bag_with_the_depth_model(realistic_bag, tmp_path):
    rc, out, err = _proxmap(
        "bag-eval", realistic_bag["depth"], "--out", tmp_path / "eval", "--frames", "1"
    )
    assert rc == 0, err[-2000:]
    report = json.loads((tmp_path / "eval" / "report.json").read_text())
    assert report["input"] == "depth" and report["input_mismatches"] == 0
    assert report["mount"] == "tf_static base_link -> camera_depth_optical_frame"
    assert report["frames_scored"] >= 20
    assert set(report["scores"]) >= {"Nearest known cell", "proxmap.pt"}
    assert report["scores"]["proxmap.pt"]["role"] == "predictor node"
    assert report["truth"]["settings"]["view_range_m"] == 3.0


def test_a_depth_bag_the_tools_cannot_use_is_one_error_line(tmp_path, capsys):
    """(A bag with neither input: ``test_bag_errors``.)"""
    from bag_world import SCAN_BAG

    from proxmap_ros.cli.main import main

    mount = tmp_path / "mount.json"
    mount.write_text(json.dumps({"height": 0.5, "pitch": 0.0, "roll": 0.0}))
    cases = [
        (
            ["bag-dataset", SCAN_BAG, "--input", "depth"],
            "has no sensor_msgs/msg/Image and a "
            "sensor_msgs/msg/CameraInfo topic (it has /cmd_vel_nav",
        ),
        (["bag-dataset", DEPTH_BAG, "--input", "scan"], "has no sensor_msgs/msg/LaserScan topic"),
        (["bag-eval", SCAN_BAG, "--camera-mount", mount], "applies to depth bags only"),
        (
            ["bag-eval", DEPTH_BAG, "--camera-mount", WORLD_FILE],
            "is not a 'proxmap calibrate-depth --json' result with a floor fit",
        ),
        (["bag-dataset", DEPTH_BAG, "--camera-mount", tmp_path / "none.json"], "does not exist"),
    ]
    for argv, want in cases:
        rc = main([str(a) for a in [*argv, "--out", tmp_path / "out"]])
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert rc == 2 and "Traceback" not in err and want in lines[-1], (argv, err[-1500:])
        assert lines[-1].startswith(f"proxmap {argv[0]}: error: ")
        assert (
            not (tmp_path / "out" / "train").exists() and not (tmp_path / "out" / "demo").exists()
        )
