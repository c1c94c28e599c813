"""Generator version 2 (cluttered living rooms) and the per-pair laser draws: old manifests keep
their worlds, the living targets carry the occupied share version 2 was made for, and the
laser's field of view, step, range and noise are drawn inside their ranges."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from proxmap_ros.sim.collect import (
    CollectionParams,
    collect_room_yaw,
    draw_laser,
    spurious_returns,
)
from proxmap_ros.sim.render import LaserSpec
from proxmap_ros.sim.world import GENERATOR_VERSION, SUPPORTED_VERSIONS, WorldError, make_world

MODELS = Path(__file__).resolve().parents[1] / "models" / "datasets"


def test_version_1_manifests_still_name_their_worlds():
    """Every bundled version-1 manifest's world digests come back from make_world(version=1),
    and its parameters (which predate world_version) read as version 1."""
    manifests = [
        MODELS / "fill" / "living_depth_test" / "manifest.json",
        MODELS / "living_laser_train" / "manifest.json",
    ]
    for path in manifests:
        m = json.loads(path.read_text())
        assert m["generator_version"] == 1
        params = CollectionParams.from_dict(m["params"])
        assert params.world_version == 1
        for room, digest in list(m["world_digests"].items())[:2]:
            assert make_world(m["domain"], int(room), params.seed, 1).digest() == digest, path


def test_version_2_changes_living_rooms_only():
    assert GENERATOR_VERSION == 2 and set(SUPPORTED_VERSIONS) == {1, 2}
    assert (
        make_world("living", 4, version=2).digest() != make_world("living", 4, version=1).digest()
    )
    assert (
        make_world("apartment", 0, version=2).digest()
        == make_world("apartment", 0, version=1).digest()
    )
    with pytest.raises(WorldError, match="version"):
        make_world("living", 0, version=99)
    w = make_world("living", 4)
    assert {"stool", "partition"} & set(w.furniture) or len(w.furniture) > 20


def _occupied_share(version: int) -> tuple[float, float]:
    params = CollectionParams(world_version=version, scale=0.15)
    occ = known = cells = 0
    for room in (0, 3, 7, 12):
        for yaw in (0, 4):
            arrays = collect_room_yaw("living", room, yaw, params)["arrays"]
            if arrays is None:
                continue
            t = arrays["targets"]
            occ += int((t > 0).sum())
            known += int((t != 0).sum())
            cells += t.size
    return occ / known, occ / cells


def test_cluttered_living_rooms_reach_the_occupied_share():
    """Version 2's targets: >= 5% of the known cells occupied (v1: ~2.6%). Over all 256 x 256
    cells the share rises from ~1.0% to ~1.5% (docs/results.md: a 0.5 m camera sees obstacle
    sides as lines one cell thick, so the all-cells share cannot reach AI2THOR's estimated 7%)."""
    v2_known, v2_all = _occupied_share(2)
    v1_known, v1_all = _occupied_share(1)
    assert v2_known >= 0.05
    assert v2_all >= 1.3 * v1_all and v2_known >= 1.8 * v1_known


def test_laser_draws_stay_in_their_ranges_and_cover_both_ends():
    params = CollectionParams(sensor="laser", laser_randomize=True)
    rng = np.random.default_rng(3)
    draws = [draw_laser(params, rng) for _ in range(400)]
    fov = np.array([d.spec.fov_deg for d in draws])
    step = np.array([d.spec.fov_deg / (d.spec.beams - 1) for d in draws])
    rmax = np.array([d.spec.range_max for d in draws])
    assert fov.min() == 90.0 and fov.max() == 360.0 and 0.1 < (fov == 90.0).mean() < 0.3
    assert ((fov > 100) & (fov < 350)).mean() > 0.4  # and in between
    assert step.min() >= 0.25 - 1e-9 and step.max() <= 1.0 + 0.02 and step.std() > 0.1
    assert rmax.min() >= 3.5 and rmax.max() <= 12.0 and rmax.std() > 1.0
    sig = np.array([d.noise.laser_sigma for d in draws])
    drop = np.array([d.noise.laser_dropout for d in draws])
    assert 0 <= sig.min() and sig.max() <= 0.03 and 0 <= drop.min() and drop.max() <= 0.05
    assert max(d.spurious for d in draws) <= 0.01


def test_spurious_returns_are_short_of_the_true_range():
    spec = LaserSpec(360.0, 1441, 0.05, 8.0)
    ranges = np.full(1441, 5.0, np.float32)
    ranges[::2] = np.inf
    out = spurious_returns(ranges, spec, 0.2, np.random.default_rng(0))
    changed = out != ranges
    assert 0.1 < changed.mean() < 0.3
    assert (out[changed] >= 0.05).all() and (out[changed][::1] <= 8.0).all()
    assert (out[1::2][changed[1::2]] <= 5.0).all()  # a return is never beyond the true one


def test_a_randomized_laser_pair_uses_one_drawn_sensor_and_a_clean_target():
    params = CollectionParams(sensor="laser", laser_randomize=True, scale=0.05)
    res = collect_room_yaw("living", 18, 0, params)
    assert res["arrays"] is not None
    t, i = res["arrays"]["targets"], res["arrays"]["inputs"]
    assert ((t != 0).sum(axis=(1, 2)) >= (i != 0).sum(axis=(1, 2)) * 0.9).all()
    again = collect_room_yaw("living", 18, 0, params)["arrays"]
    np.testing.assert_array_equal(again["inputs"], i)  # deterministic per pose
