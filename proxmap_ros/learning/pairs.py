"""Training pairs: loading a dataset's int8 counts and cutting them into encoded batches.

Pairs stay int8 counts in memory; a batch is encoded on the fly by the same ``encode_inputs`` the
predictor uses, so training and inference cannot drift apart.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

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


def load_pairs(
    directory: str | Path, limit: int | None = None
) -> tuple[torch.Tensor, torch.Tensor, dict[str, Any]]:
    """(inputs, targets) int8 tensors (N, H, W) and a summary of the dataset for the config."""
    data = load_dataset(directory)
    manifest = read_manifest(directory)
    inputs, targets = data["inputs"], data["targets"]
    if inputs.shape != targets.shape or inputs.ndim != 3 or inputs.shape[1] != inputs.shape[2]:
        raise DatasetError(
            f"{directory}: inputs {inputs.shape} and targets {targets.shape} are not "
            f"matching stacks of square grids"
        )
    if limit is not None:
        inputs, targets = inputs[:limit], targets[:limit]
    summary = {
        "path": str(directory),
        "pairs": int(len(inputs)),
        "generator": manifest.get("generator"),
        "split": manifest.get("split"),
        "protocol": manifest.get("protocol") or manifest.get("sensor"),
    }
    summary["geometry"] = dataset_geometry(manifest, inputs.shape[1])
    return torch.from_numpy(inputs), torch.from_numpy(targets), summary


def epoch_batches(
    n: int, batch: int, epoch: int, seed: int, rank: int, world: int
) -> list[np.ndarray]:
    """This rank's shuffled batches of one epoch; every rank gets the same number of batches."""
    order = np.random.default_rng([seed, epoch]).permutation(n)
    per_rank = n // world
    mine = order[rank * per_rank : (rank + 1) * per_rank]
    return [mine[k : k + batch] for k in range(0, len(mine) - batch + 1, batch)] or [mine]


def make_batch(
    inputs: torch.Tensor,
    targets: torch.Tensor,
    idx: np.ndarray,
    task: str,
    augment: bool,
    rng: np.random.Generator | None,
    device: torch.device,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Encoded (inputs, targets) of pairs ``idx`` on ``device``, and the raw input counts; with
    ``augment``, each pair mirrored left/right at random (``rng``)."""
    x, y = inputs[idx], targets[idx]
    if augment:
        if rng is None:
            raise ValueError("augmenting a batch needs an rng")
        flip = torch.from_numpy(rng.random(len(idx)) < 0.5)
        if flip.any():
            x, y = x.clone(), y.clone()
            x[flip] = mirror_left_right(x[flip])
            y[flip] = mirror_left_right(y[flip])
    x, y = x.to(device), y.to(device)
    return encode_inputs(x, task), encode_targets(y, task), x
