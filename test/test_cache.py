"""core.cache: per-geometry tables bounded in bytes, and a rebuild budget against churning
geometries. A fake clock steps time, so nothing sleeps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from proxmap_ros.core.cache import GeometryCache, RebuildBudget, tables_nbytes
from proxmap_ros.core.depth import DepthCameraModel, check_image_size, depth_to_counts
from proxmap_ros.core.errors import InputRejected


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class Tables:
    def __init__(self, n: int):
        self.a = np.zeros(n, dtype=np.uint8)


def test_least_recently_used_tables_are_evicted_to_stay_within_the_byte_budget():
    cache = GeometryCache(max_bytes=250)
    built = []

    def get(key, n=100):
        return cache.get(key, lambda: built.append(key) or Tables(n))

    get("a"), get("b")
    assert cache.nbytes == 200 and len(cache) == 2
    get("a")  # a is now the most recently used
    get("c")  # 300 > 250: b goes
    assert "b" not in cache and "a" in cache and "c" in cache and cache.evictions == 1
    assert cache.nbytes == 200 and built == ["a", "b", "c"]
    big = get("huge", 1000)  # larger than the whole budget: used once, not kept
    assert tables_nbytes(big) == 1000 and "huge" not in cache and cache.uncached == 1
    assert cache.nbytes <= cache.max_bytes


def test_a_geometry_that_changes_with_every_message_is_refused_beyond_the_budget():
    clock = Clock()
    cache = GeometryCache(rebuilds_per_s=1.0, burst=2, clock=clock)
    cache.get(1, lambda: Tables(1))
    cache.get(2, lambda: Tables(1))
    with pytest.raises(InputRejected) as err:
        cache.get(3, lambda: Tables(1))
    assert err.value.reason == "geometry_churn" and cache.refused == 1 and cache.builds == 2
    # hits cost nothing
    assert cache.get(1, lambda: pytest.fail("cached tables are not rebuilt")) is not None
    clock.t += 1.0  # one more rebuild a second
    cache.get(3, lambda: Tables(1))
    with pytest.raises(InputRejected):
        cache.get(4, lambda: Tables(1))
    assert cache.builds == 3


def test_the_rebuild_budget_refills_at_its_rate_up_to_its_burst():
    clock = Clock()
    budget = RebuildBudget(2.0, burst=3, clock=clock)
    assert [budget.take() for _ in range(4)] == [True, True, True, False]
    clock.t += 0.5
    assert [budget.take(), budget.take()] == [True, False]
    clock.t += 100.0
    assert sum(budget.take() for _ in range(10)) == 3
    assert all(RebuildBudget(math.inf).take() for _ in range(100))
    with pytest.raises(ValueError):
        RebuildBudget(0.0)


def test_a_camera_whose_k_drifts_every_frame_costs_one_rebuild_a_second():
    clock = Clock()
    cache = GeometryCache(rebuilds_per_s=1.0, burst=1, clock=clock, what="camera geometry")
    depth = np.full((24, 32), 1.5, np.float32)
    refused = 0
    for frame in range(30):  # 30 frames in one second, each with another focal length
        clock.t = frame / 30.0
        try:
            depth_to_counts(
                depth, 20.0 + 0.01 * frame, 20.0, 15.5, 11.5, DepthCameraModel(), cache=cache
            )
        except InputRejected as err:
            assert err.reason == "geometry_churn"
            refused += 1
    assert cache.builds == 1 and refused == 29


def test_images_beyond_the_pixel_limit_are_refused():
    check_image_size(1280, 720, 1280 * 720)
    check_image_size(10**5, 10**5, None)
    with pytest.raises(InputRejected) as err:
        check_image_size(4000, 3000, 1280 * 720)
    assert err.value.reason == "image_too_large" and "depth.max_pixels" in err.value.detail
