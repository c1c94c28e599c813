"""Training pairs: loading a dataset's int8 counts and cutting them into encoded batches.

Pairs stay int8 counts in memory; a batch is encoded on the fly by the same ``encode_inputs`` the
predictor uses, so training and inference cannot drift apart. Pairs from bags may carry a
``seen`` mask (``bag.visibility``: the cells some view of the target could have seen, packed 8
cells to a byte along each row), which the loss uses to tell "nobody could know" from "not
decided"; older datasets have none and train as before.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from ..core import grid as g
from ..data.shards import DatasetError, load_dataset, read_manifest
from .variants import encode_inputs, encode_targets, mirror_left_right


def dataset_geometry(manifest: dict[str, Any], size: int) -> g.GridGeometry:
    geo = manifest.get("geometry")
    if isinstance(geo, dict) and {"size", "resolution"} <= set(geo):
        return g.GridGeometry(
            size=int(geo["size"]),
            resolution=float(geo["resolution"]),
            origin_x=float(geo.get("origin_x", 0.0)),
            origin_y=float(geo.get("origin_y", -geo["size"] * geo["resolution"] / 2)),
        )
    if size == g.PROXIMAL_GRID.size:
        return g.PROXIMAL_GRID
    return g.GridGeometry.from_extent(size, g.PROXIMAL_GRID.extent)


@dataclass
class PairSet:
    inputs: torch.Tensor  # (N, H, W) int8 counts
    targets: torch.Tensor  # (N, H, W) int8 counts
    seen: torch.Tensor | None  # (N, H, W / 8) uint8 packed bits, or None (module doc)
    summary: dict[str, Any]


def load_pair_set(directory: str | Path, limit: int | None = None) -> PairSet:
    """The pairs of a dataset directory, with their ``seen`` masks where it has them."""
    data = load_dataset(directory)
    manifest = read_manifest(directory)
    inputs, targets = data["inputs"], data["targets"]
    if inputs.shape != targets.shape or inputs.ndim != 3 or inputs.shape[1] != inputs.shape[2]:
        raise DatasetError(
            f"{directory}: inputs {inputs.shape} and targets {targets.shape} are not "
            f"matching stacks of square grids"
        )
    seen = data.get("seen")
    if seen is not None and seen.shape != (*inputs.shape[:2], (inputs.shape[2] + 7) // 8):
        raise DatasetError(
            f"{directory}: seen masks {seen.shape} do not match the grids {inputs.shape}"
        )
    if limit is not None:
        inputs, targets = inputs[:limit], targets[:limit]
        seen = None if seen is None else seen[:limit]
    summary = {
        "path": str(directory),
        "pairs": int(len(inputs)),
        "generator": manifest.get("generator"),
        "split": manifest.get("split"),
        "protocol": manifest.get("protocol") or manifest.get("sensor"),
        "seen_mask": seen is not None,
    }
    summary["geometry"] = dataset_geometry(manifest, inputs.shape[1])
    return PairSet(
        torch.from_numpy(inputs),
        torch.from_numpy(targets),
        None if seen is None else torch.from_numpy(np.ascontiguousarray(seen, dtype=np.uint8)),
        summary,
    )


def load_pairs(
    directory: str | Path, limit: int | None = None
) -> tuple[torch.Tensor, torch.Tensor, dict[str, Any]]:
    """(inputs, targets) int8 tensors (N, H, W) and a summary of the dataset for the config."""
    pairs = load_pair_set(directory, limit)
    return pairs.inputs, pairs.targets, pairs.summary


def epoch_batches(
    n: int, batch: int, epoch: int, seed: int, rank: int, world: int
) -> list[np.ndarray]:
    """This rank's shuffled batches of one epoch; every rank gets the same number of batches."""
    order = np.random.default_rng([seed, epoch]).permutation(n)
    per_rank = n // world
    mine = order[rank * per_rank : (rank + 1) * per_rank]
    return [mine[k : k + batch] for k in range(0, len(mine) - batch + 1, batch)] or [mine]


class Batch(NamedTuple):
    x: torch.Tensor  # encoded inputs
    y: torch.Tensor  # encoded targets
    raw: torch.Tensor  # the input counts
    seen: torch.Tensor | None  # (N, H, W) bool, where the pairs carry seen masks


def make_batch(
    inputs: torch.Tensor,
    targets: torch.Tensor,
    idx: np.ndarray,
    task: str,
    augment: bool,
    rng: np.random.Generator | None,
    device: torch.device,
    seen: torch.Tensor | None = None,
) -> Batch:
    """Encoded (inputs, targets) of pairs ``idx`` on ``device``, the raw input counts and, with
    ``seen`` (packed masks of all pairs), the batch's unpacked masks; with ``augment``, each pair
    mirrored left/right at random (``rng``), its mask with it."""
    x, y = inputs[idx], targets[idx]
    s = None if seen is None else unpack_seen(seen[idx], x.shape[-1])
    if augment:
        if rng is None:
            raise ValueError("augmenting a batch needs an rng")
        flip = torch.from_numpy(rng.random(len(idx)) < 0.5)
        if flip.any():
            x, y = x.clone(), y.clone()
            x[flip] = mirror_left_right(x[flip])
            y[flip] = mirror_left_right(y[flip])
            if s is not None:
                s[flip] = mirror_left_right(s[flip])
    x, y = x.to(device), y.to(device)
    return Batch(
        encode_inputs(x, task), encode_targets(y, task), x, None if s is None else s.to(device)
    )


def unpack_seen(bits: torch.Tensor, width: int) -> torch.Tensor:
    """(N, H, W / 8) packed seen masks -> (N, H, W) bool (``bag.visibility.pack``'s layout)."""
    return torch.from_numpy(
        np.unpackbits(bits.numpy(), axis=-1, count=width).astype(bool, copy=False)
    )
