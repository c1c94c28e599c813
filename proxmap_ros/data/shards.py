"""Dataset files: sharded ``.npz`` pairs of int8 count grids plus a JSON manifest.

One format serves the simulator's datasets, datasets cut from a user's bags and training, so a
model never sees data that took a different path. A dataset is a directory::

    manifest.json          generator, version, parameters, seed, shard list (regenerate from it)
    shard-00000.npz        inputs (N, H, W) int8 counts, targets (N, H, W) int8 counts,
                           room_id (N,) int32, pose (N, 3) float32 (x, y, yaw in the world),
                           plus any other per-pair arrays the generator adds
    ...

Counts are the grid module's clipped evidence counts; conversion to classes or probabilities
happens in the consumer through ``core.grid`` so the thresholds live in one place.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from ..core.grid import COUNT_DTYPE

MANIFEST = "manifest.json"
FORMAT_VERSION = 1
REQUIRED_ARRAYS = ("inputs", "targets")


class DatasetError(Exception):
    """A dataset directory is missing, incomplete or not in this format."""


class ShardWriter:
    """Collects pairs and writes fixed-size shards; ``close()`` writes the manifest last, so a
    directory with a manifest is always complete."""

    def __init__(
        self, directory, manifest: dict[str, Any], shard_size: int = 500, overwrite: bool = False
    ):
        self.directory = Path(directory)
        if (self.directory / MANIFEST).exists() and not overwrite:
            raise DatasetError(
                f"{self.directory} already holds a dataset (pass overwrite to replace it)"
            )
        self.directory.mkdir(parents=True, exist_ok=True)
        for old in self.directory.glob("shard-*.npz"):
            old.unlink()
        self.manifest = dict(manifest)
        self.shard_size = shard_size
        self._pending: list[dict[str, np.ndarray]] = []
        self._shards: list[dict[str, Any]] = []

    def add(self, input_counts, target_counts, **meta) -> None:
        pair = {
            "inputs": np.asarray(input_counts, dtype=COUNT_DTYPE),
            "targets": np.asarray(target_counts, dtype=COUNT_DTYPE),
        }
        pair.update({k: np.asarray(v) for k, v in meta.items()})
        self._pending.append(pair)
        if len(self._pending) >= self.shard_size:
            self._flush()

    def add_shard_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Write a block of pairs that a worker process already stacked, as its own shard."""
        self._flush()
        self._write(arrays)

    def _flush(self) -> None:
        if not self._pending:
            return
        keys = self._pending[0].keys()
        self._write({k: np.stack([p[k] for p in self._pending]) for k in keys})
        self._pending = []

    def _write(self, arrays: dict[str, np.ndarray]) -> None:
        name = f"shard-{len(self._shards):05d}.npz"
        # allow_pickle named, so that mypy does not match the arrays against it: shards hold
        # numbers only
        np.savez_compressed(self.directory / name, allow_pickle=False, **arrays)
        self._shards.append({"file": name, "count": int(len(arrays["inputs"]))})

    def close(self) -> Path:
        self._flush()
        manifest = dict(self.manifest)
        manifest["format_version"] = FORMAT_VERSION
        manifest["shards"] = self._shards
        manifest["num_pairs"] = sum(s["count"] for s in self._shards)
        path = self.directory / MANIFEST
        path.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        return path

    def __enter__(self) -> "ShardWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()


def dataset_dirs(directories: str | Path | Sequence[str | Path]) -> list[str | Path]:
    """One dataset directory or several, as a list (training mixes them, validation pools them)."""
    return [directories] if isinstance(directories, (str, Path)) else list(directories)


def read_manifest(directory) -> dict[str, Any]:
    path = Path(directory) / MANIFEST
    if not path.is_file():
        raise DatasetError(f"{directory} is not a dataset: no {MANIFEST}")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DatasetError(f"{path} is not valid JSON: {err}") from err
    if manifest.get("format_version") != FORMAT_VERSION or "shards" not in manifest:
        raise DatasetError(
            f"{path}: unsupported dataset format {manifest.get('format_version')!r}"
        )
    return manifest


def iter_shards(directory) -> Iterator[dict[str, np.ndarray]]:
    directory = Path(directory)
    for shard in read_manifest(directory)["shards"]:
        path = directory / shard["file"]
        try:
            with np.load(path) as npz:
                arrays = {k: npz[k] for k in npz.files}
        except (OSError, ValueError) as err:
            raise DatasetError(f"cannot read shard {path}: {err}") from err
        missing = [k for k in REQUIRED_ARRAYS if k not in arrays]
        if missing:
            raise DatasetError(f"shard {path} lacks arrays {missing}")
        yield arrays


def load_dataset(directory) -> dict[str, np.ndarray]:
    """All shards concatenated: ``{"inputs": (N,H,W) int8, "targets": ..., meta arrays...}``."""
    parts = list(iter_shards(directory))
    if not parts:
        raise DatasetError(f"{directory} holds no pairs")
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
