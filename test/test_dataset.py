"""Simulator datasets: deterministic bytes, manifest round trip, splits, the CLI verb."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from proxmap_ros.cli.main import main as proxmap
from proxmap_ros.core import grid as g
from proxmap_ros.data.shards import DatasetError, load_dataset, read_manifest
from proxmap_ros.sim.collect import CollectionParams
from proxmap_ros.sim.dataset import dataset_digest, generate, regenerate
from proxmap_ros.sim.world import GENERATOR_VERSION, LIVING_TEST_ROOMS

# the dataset machinery on version 1's rooms (version 2's clutter keeps fewer poses at this scale;
# its worlds are tested in test_sim_v2.py)
SMALL = CollectionParams(scale=0.04, keep_views=True, world_version=1)


def file_hashes(directory):
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(directory.glob("shard-*.npz"))
    }


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "living_test"
    manifest = generate(out, "living", "test", SMALL, workers=1, progress=False, rooms=[20, 21])
    return out, manifest


def test_dataset_holds_pairs_of_counts_with_metadata(small_set):
    out, manifest = small_set
    data = load_dataset(out)
    n = manifest["num_pairs"]
    assert n > 10 and data["inputs"].shape == (n, 256, 256) and data["inputs"].dtype == np.int8
    assert data["targets"].shape == (n, 256, 256)
    assert set(np.unique(data["room_id"])) <= {20, 21}
    assert data["pose"].shape == (n, 3)
    # the target is the paper's fusion of the centre view (the input) and the two side views
    assert data["views"].shape == (n, 2, 256, 256)
    for k in range(0, n, 5):
        np.testing.assert_array_equal(
            data["targets"][k], g.fuse_views(data["inputs"][k], *data["views"][k])
        )
    assert (data["targets"] != 0).sum() > (data["inputs"] != 0).sum()
    assert (data["occupied_fraction"] <= SMALL.max_occupied_fraction).all()
    assert manifest["generator_version"] == SMALL.world_version == 1 and GENERATOR_VERSION == 2
    assert manifest["params"]["side_offset"] == 0.3 and manifest["sensor"] == "depth"
    s = manifest["stats"]
    assert s["kept"] == n == s["poses"] - s["sides_blocked"] - s["too_occupied"] - s["rejected"]


def test_regenerating_from_the_manifest_gives_the_same_bytes(small_set, tmp_path):
    out, manifest = small_set
    # other worker count, too
    again = regenerate(out, tmp_path / "again", workers=2, progress=False)
    assert again["num_pairs"] == manifest["num_pairs"]
    assert dataset_digest(tmp_path / "again") == dataset_digest(out)
    assert file_hashes(tmp_path / "again") == file_hashes(out)


def test_manifest_of_another_generator_version_is_refused(small_set, tmp_path):
    out, _ = small_set
    copy = tmp_path / "old"
    copy.mkdir()
    m = json.loads((out / "manifest.json").read_text())
    m["generator_version"] = GENERATOR_VERSION + 100
    (copy / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DatasetError, match="cannot be rebuilt"):
        regenerate(copy, tmp_path / "x", progress=False)


def test_existing_dataset_is_not_overwritten_unless_asked(small_set, tmp_path):
    out, manifest = small_set
    with pytest.raises(DatasetError, match="already holds"):
        generate(out, "living", "test", SMALL, workers=1, progress=False, rooms=[20])
    target = tmp_path / "replace"
    generate(target, "living", "test", SMALL, workers=1, progress=False, rooms=[21])
    generate(
        target, "living", "test", SMALL, workers=1, progress=False, rooms=[20], overwrite=True
    )
    assert set(np.unique(load_dataset(target)["room_id"])) == {20}
    assert not list(tmp_path.glob(".replace.*"))  # temporary and old copies are gone


def test_laser_dataset(tmp_path):
    m = generate(
        tmp_path / "laser",
        "living",
        "val",
        CollectionParams(sensor="laser", scale=0.03),
        workers=1,
        progress=False,
        rooms=[18],
    )
    data = load_dataset(tmp_path / "laser")
    assert m["num_pairs"] == len(data["inputs"]) > 0
    classes = g.counts_to_class(data["targets"])
    assert (classes == g.FREE).any() and (classes == g.OCCUPIED).any()


def test_cli_generate_preview_and_world(tmp_path, capsys):
    out = tmp_path / "cli"
    rc = proxmap(
        [
            "dataset",
            "generate",
            "--domain",
            "apartment",
            "--split",
            "test",
            "--rooms",
            "1",
            "--scale",
            "0.02",
            "--out",
            str(out),
            "--workers",
            "1",
            "--no-progress",
        ]
    )
    assert rc == 0
    m = read_manifest(out)
    assert m["domain"] == "apartment" and m["params"]["noise"] == "auto" and m["rooms"] == [1]
    assert (
        proxmap(["dataset", "preview", str(out), "--out", str(tmp_path / "p.png"), "--pairs", "2"])
        == 0
    )
    assert (
        proxmap(
            [
                "dataset",
                "world",
                "--domain",
                "living",
                "--room",
                "3",
                "--out",
                str(tmp_path / "w.png"),
            ]
        )
        == 0
    )
    for name in ("p.png", "w.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    capsys.readouterr()
    assert (
        proxmap(
            [
                "dataset",
                "generate",
                "--domain",
                "apartment",
                "--split",
                "train",
                "--out",
                str(tmp_path / "no"),
            ]
        )
        == 2
    )
    assert "test only" in capsys.readouterr().err


def test_default_split_rooms_are_the_test_rooms(small_set):
    from proxmap_ros.sim.dataset import build_manifest

    m = build_manifest("living", "test", SMALL, LIVING_TEST_ROOMS)
    assert m["rooms"] == list(range(20, 30)) and len(m["world_digests"]) == 10


def test_floor_fill_is_recorded_and_manifests_from_before_it_regenerate_without_it(
    small_set, tmp_path
):
    out, manifest = small_set
    assert manifest["params"]["depth_floor_fill"] is True
    old = dict(manifest["params"])
    del old["depth_floor_fill"]  # a manifest written before the fill existed
    assert CollectionParams.from_dict(old).depth_floor_fill is False
    # the fill only adds free cells: the same poses without it have the same obstacles, less free
    plain = generate(
        tmp_path / "plain",
        "living",
        "test",
        CollectionParams(scale=0.04, keep_views=True, depth_floor_fill=False, world_version=1),
        workers=1,
        progress=False,
        rooms=[20],
    )
    filled, points_only = load_dataset(out), load_dataset(tmp_path / "plain")
    assert plain["params"]["depth_floor_fill"] is False
    in_room = np.flatnonzero(filled["room_id"] == 20)
    row_of_pose = {int(filled["pose_index"][i]): int(i) for i in in_room}
    both = [
        (row_of_pose[int(p)], k)
        for k, p in enumerate(points_only["pose_index"])
        if int(p) in row_of_pose
    ]
    assert len(both) >= 3
    for a, b in ((filled["inputs"][i], points_only["inputs"][k]) for i, k in both):
        np.testing.assert_array_equal(a > 0, b > 0)
        assert (a < 0).sum() > 1.5 * (b < 0).sum()
