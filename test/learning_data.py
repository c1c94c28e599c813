"""Tiny synthetic datasets for the learning tests: rectangular rooms seen by a short, narrow
"sensor" (the input) and by a longer, wider one (the target), in the dataset shard format."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from proxmap_ros.core import grid as g
from proxmap_ros.data.shards import ShardWriter

TINY = g.GridGeometry.from_extent(64, 2.5)


def room_pair(rng: np.random.Generator, size: int = 64) -> tuple[np.ndarray, np.ndarray]:
    target = np.zeros((size, size), dtype=np.int8)
    i0, i1 = sorted(rng.integers(4, size - 4, 2) + np.array([0, 8]))
    j1 = int(rng.integers(size // 2, size - 2))
    i1 = min(i1, size - 3)
    target[i0 : i1 + 1, 0:j1] = -5  # floor
    target[i0, 0 : j1 + 1] = 6  # side walls
    target[i1, 0 : j1 + 1] = 6
    target[i0 : i1 + 1, j1] = 6  # far wall
    ii, jj = np.indices((size, size))
    centre = size / 2
    seen = (jj < size * rng.uniform(0.3, 0.6)) & (np.abs(ii - centre) < 0.5 * jj + 3)
    observed = np.where(seen, target, 0).astype(np.int8)
    observed[(observed < 0)] = -2  # weaker floor evidence from one view
    return observed, target


def write_rooms(directory: Path, pairs: int, seed: int, size: int = 64) -> Path:
    rng = np.random.default_rng(seed)
    geometry = g.GridGeometry.from_extent(size, 2.5)
    manifest = {
        "generator": "test rooms",
        "seed": seed,
        "split": directory.name,
        "geometry": {
            "size": geometry.size,
            "resolution": geometry.resolution,
            "origin_x": geometry.origin_x,
            "origin_y": geometry.origin_y,
        },
    }
    with ShardWriter(directory, manifest, shard_size=16) as writer:
        for k in range(pairs):
            observed, target = room_pair(rng, size)
            writer.add(observed, target, room_id=np.int32(k % 5), pose=np.zeros(3, np.float32))
    return directory
