"""Path views: targets that know the depth camera's blind floor just ahead of the robot.

A rendered world where the truth of the strip is known (a low box 0.25-0.35 m ahead, which the
robot's own camera, 0.5 m up with a 90 degree field of view, cannot see), the rule that picks the
usable views, the near-field figures, the manifest and the command line.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from proxmap_ros.cli.main import main as proxmap
from proxmap_ros.core import grid as g
from proxmap_ros.data.shards import load_dataset, read_manifest
from proxmap_ros.sim.collect import (
    CollectionParams,
    RoomContext,
    collect_room_yaw,
    usable_path_views,
)
from proxmap_ros.sim.dataset import dataset_digest, generate, regenerate
from proxmap_ros.sim.freespace import free_space_map
from proxmap_ros.sim.nearfield import known_fractions, region_masks
from proxmap_ros.sim.render import Renderer
from proxmap_ros.sim.world import world_from_primitives

#: a box 0.1 m high, 0.25-0.35 m ahead of a robot at the origin facing +x: its top is seen from
#: 0.5 m up only beyond x = 0.4 m, so the robot's camera misses it and the floor before it
STRIP_BOX = (0.3, 0.0, 0.0, 0.05, 0.05, 0.0, 0.1)
GEO = g.PROXIMAL_GRID


def _cells(x0, x1, y0, y1):
    i0, j0, _ = GEO.world_to_cell(x0, y0)
    i1, j1, _ = GEO.world_to_cell(x1, y1)
    return slice(int(i0), int(i1) + 1), slice(int(j0), int(j1) + 1)


BOX_CELLS = _cells(0.26, 0.34, -0.04, 0.04)
FLOOR_BEFORE = _cells(0.06, 0.2, -0.04, 0.04)  # between the robot's centre and the box


def _box_seen(classes) -> bool:
    """The box's cells are occupied where seen (a 160 pixel camera 1 m away hits them in
    stripes) and never free."""
    box = classes[BOX_CELLS]
    return bool((box == g.OCCUPIED).sum() >= 4 and not (box == g.FREE).any())


def _pair(boxes, params):
    world = world_from_primitives(boxes=boxes)
    ctx = RoomContext(
        world,
        Renderer(world),
        free_space_map(world, params.robot_radius),
        np.array([[0.0, 0.0]]),
        np.radians([0.0]),
    )
    out = collect_room_yaw("custom", 0, 0, params, ctx)
    assert out["stats"]["kept"] == 1
    return out["arrays"]


def test_a_box_in_the_blind_strip_is_known_only_with_a_view_from_behind():
    without = _pair([STRIP_BOX], CollectionParams())
    with_path = _pair([STRIP_BOX], CollectionParams(path_views=(-1.0,), keep_views=True))
    inp = without["inputs"][0]
    np.testing.assert_array_equal(inp, with_path["inputs"][0])  # the input does not change
    assert (inp[BOX_CELLS] == 0).all() and (inp[FLOOR_BEFORE] == 0).all()
    # the paper's three cameras all stand at x = 0: their target misses the box and the floor
    assert (without["targets"][0][BOX_CELLS] == 0).all()
    assert (without["targets"][0][FLOOR_BEFORE] == 0).all()
    # the view from 1 m behind sees both, and the target keeps what it saw
    classes = g.counts_to_class(with_path["targets"][0])
    assert _box_seen(classes) and (classes[FLOOR_BEFORE] == g.FREE).all()
    assert with_path["path_views"][0].tolist() == [True]
    # the stored views still fuse to the target (Eq. 1 of input, sides and the path view)
    np.testing.assert_array_equal(
        with_path["targets"][0], g.fuse_views(inp, *with_path["views"][0])
    )
    near = known_fractions(with_path["targets"][0])
    assert (
        near["corridor_0.5"] > 0.8 > 0.1 > known_fractions(without["targets"][0])["corridor_0.5"]
    )


def test_a_view_from_behind_a_wall_is_skipped_and_a_turned_one_sees_the_strip():
    # a wall 0.45 m behind the robot: no robot stands 0.5 or 1 m behind with this heading, but
    # one that came from 1 m to the right, facing left, and turned on the spot can have
    wall = (-0.5, 0.0, 0.0, 0.05, 5.5, 0.0, 2.5)
    straight = CollectionParams(path_views=(-1.0, -0.5), keep_views=True)
    arrays = _pair([STRIP_BOX, wall], straight)
    assert arrays["path_views"][0].tolist() == [False, False]
    assert (arrays["targets"][0][BOX_CELLS] == 0).all()
    assert not arrays["views"][0][2:].any()  # the unusable views' slots hold no evidence
    turned = CollectionParams(path_views=(-1.0,), path_turns_deg=(90.0,))
    np.testing.assert_allclose(
        turned.path_mounts(), [(-1.0, 0.0, 0.0), (0.0, -1.0, math.radians(90.0))], atol=1e-12
    )
    arrays = _pair([STRIP_BOX, wall], turned)
    assert arrays["path_views"][0].tolist() == [False, True]
    classes = g.counts_to_class(arrays["targets"][0])
    assert _box_seen(classes) and (classes[FLOOR_BEFORE] == g.FREE).all()


def test_usable_views_are_those_where_the_robot_fits():
    world = world_from_primitives(boxes=[(-1.0, 0.0, 0.0, 0.1, 0.1, 0.0, 0.5)])
    free = free_space_map(world, 0.2)
    params = CollectionParams(path_views=(-1.0, -0.5, 1.0), path_turns_deg=(45.0,))
    # behind: -1.0 blocked by the box, turned by 45 degrees it is clear; -0.5 and ahead are free
    assert usable_path_views(free, (0.0, 0.0, 0.0), params) == [False, True, True, True, True]
    # turned round, the box is ahead of the pose: the view 1 m ahead is the blocked one
    assert usable_path_views(free, (0.0, 0.0, math.pi), params) == [True, True, True, True, False]
    assert usable_path_views(free, (0.0, 0.0, 0.0), CollectionParams()) == []


@pytest.mark.parametrize(
    "changes",
    [
        {"path_views": (0.0,)},
        {"path_views": (float("nan"),)},
        {"path_views": (1.0,), "path_turns_deg": (45.0,)},
        {"sensor": "wei", "path_views": (-1.0,)},
    ],
)
def test_bad_path_views_are_refused(changes):
    with pytest.raises(ValueError):
        CollectionParams(**changes)


def test_near_field_regions_on_hand_made_grids():
    masks = region_masks()
    counts = np.zeros(GEO.shape, dtype=np.int8)
    assert set(known_fractions(counts).values()) == {0.0}
    counts[masks["corridor_0.5"]] = -3
    f = known_fractions(counts)
    assert f["corridor_0.5"] == 1.0 and 0.45 < f["corridor_1"] < 0.55
    # the corridor is the robot's 0.4 m of the band's 5 m
    assert f["band_0.5"] == pytest.approx(masks["corridor_0.5"].sum() / masks["band_0.5"].sum())
    assert 0.07 < f["band_0.5"] < 0.09
    x, _ = GEO.cell_centers()
    assert (x[masks["band_1"]] < 1.0).all() and masks["band_1"].sum() == 51 * 256


# the digest of this set as main made it before path views existed (commit bbae204): manifests
# without the new fields must keep regenerating bit for bit
OLD_SET = CollectionParams(scale=0.05, world_version=1)
OLD_DIGEST = "48e192e9d006d28d"


def test_a_manifest_without_path_views_regenerates_as_before(tmp_path):
    generate(tmp_path / "new", "living", "train", OLD_SET, workers=1, progress=False, rooms=[20])
    assert dataset_digest(tmp_path / "new") == OLD_DIGEST
    old = tmp_path / "old"
    old.mkdir()
    manifest = json.loads((tmp_path / "new" / "manifest.json").read_text())
    for key in ("path_views", "path_turns_deg"):
        del manifest["params"][key]
    (old / "manifest.json").write_text(json.dumps(manifest))
    again = regenerate(old, tmp_path / "again", workers=1, progress=False)
    assert again["params"]["path_views"] == [] and dataset_digest(tmp_path / "again") == OLD_DIGEST


def test_path_views_keep_the_poses_and_inputs_and_add_to_the_targets(tmp_path):
    base = dict(scale=0.05, world_version=1)
    a = generate(tmp_path / "a", "living", "train", CollectionParams(**base), 1, False, rooms=[20])
    params = CollectionParams(**base, path_views=(-1.0, -0.5, 1.0), path_turns_deg=(90.0, -90.0))
    b = generate(tmp_path / "b", "living", "train", params, 1, False, rooms=[20])
    da, db = load_dataset(tmp_path / "a"), load_dataset(tmp_path / "b")
    np.testing.assert_array_equal(da["inputs"], db["inputs"])
    np.testing.assert_array_equal(da["pose_index"], db["pose_index"])
    np.testing.assert_array_equal(da["occupied_fraction"], db["occupied_fraction"])
    assert db["path_views"].shape == (len(db["inputs"]), 7) and db["path_views"].any()
    assert "path_views" not in da
    assert b["params"]["path_views"] == [-1.0, -0.5, 1.0]
    na, nb = a["stats"]["near_field"], b["stats"]["near_field"]
    assert na["input"] == nb["input"] and na["pairs"] == nb["pairs"] == len(db["inputs"])
    for region in ("corridor_0.5", "band_0.5", "corridor_1", "band_1"):
        assert nb["target"][region] > na["target"][region]
    assert nb["target"]["corridor_0.5"] > 0.5 > 0.2 > na["target"]["corridor_0.5"]


def test_cli_gives_new_sets_path_views_unless_told_and_reports_the_strip(tmp_path, capsys):
    common = ["dataset", "generate", "--domain", "living", "--split", "val", "--rooms", "18"]
    common += ["--scale", "0.02", "--workers", "1", "--no-progress"]
    assert proxmap(common + ["--out", str(tmp_path / "pv")]) == 0
    assert "target known: corridor 0-0.5 m" in capsys.readouterr().out
    params = read_manifest(tmp_path / "pv")["params"]
    assert params["path_views"] == [-1.0, -0.5, 1.0, 2.0]
    assert params["path_turns_deg"] == [45.0, -45.0, 90.0, -90.0]
    assert proxmap(common + ["--out", str(tmp_path / "paper"), "--no-path-views"]) == 0
    assert read_manifest(tmp_path / "paper")["params"]["path_views"] == []
    capsys.readouterr()
    assert proxmap(["dataset", "stats", str(tmp_path / "pv"), "--recount"]) == 0
    out = capsys.readouterr().out
    assert "path views [-1.0, -0.5, 1.0, 2.0]" in out and "band 0-1 m" in out
    wei = common + ["--sensor", "wei", "--path-views=-1", "--out", str(tmp_path / "w")]
    assert proxmap(wei) == 2 and "path_views apply" in capsys.readouterr().err
