"""Training pairs: loading a dataset's int8 counts and cutting them into encoded batches.

Pairs stay int8 counts in memory; a batch is encoded on the fly by the same ``encode_inputs`` the
predictor uses, so training and inference cannot drift apart. Pairs from bags may carry a
``seen`` mask (``bag.visibility``: the cells some view of the target could have seen, packed 8
cells to a byte along each row), which the loss uses to tell "nobody could know" from "not
decided"; older datasets have none and train as before.

Training may draw on several datasets at once (``load_mix``, ``mix_order``): the simulator's
pairs and the motion-truth pairs of real drives, each with a sampling share. The two kinds say
"unknown" for different reasons, and one loss serves both because each pair gets a seen mask
that says which: a simulator target leaves unknown what none of its views could see (all of its
cells count as unseen: "unknown" is the answer to learn there), a bag dataset's pairs carry
their own masks, and a bag dataset written before masks existed counts as seen everywhere (its
unknown cells are the drive's gaps, which the loss leaves out, as it did on those sets alone).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, Sequence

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
    # a mix (``load_mix``): the pairs of source k are the k-th block of ``sizes`` pairs, drawn
    # with sampling share ``shares[k]``; one source: the whole set, share 1
    sizes: tuple[int, ...] = ()
    shares: tuple[float, ...] = (1.0,)

    def __post_init__(self) -> None:
        if not self.sizes:
            self.sizes = (int(len(self.inputs)),)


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


def source_kind(summary: dict[str, Any]) -> str:
    """``"bags"`` for a motion-truth dataset of real drives, ``"simulator"`` otherwise."""
    from ..bag.dataset import GENERATOR  # here, not at import: the bag tools import rosbags

    return "bags" if summary.get("generator") == GENERATOR else "simulator"


def mix_shares(sizes: Sequence[int], weights: Sequence[float] | None) -> tuple[float, ...]:
    """Sampling shares from mix weights (normalised to sum 1); None: in proportion to the
    sources' sizes, i.e. every pair as often as any other (plain concatenation)."""
    if weights is None:
        weights = [float(n) for n in sizes]
    if len(weights) != len(sizes):
        raise ValueError(f"{len(weights)} mix weights for {len(sizes)} datasets")
    if any(not (w >= 0) for w in weights) or not sum(weights) > 0:
        raise ValueError(f"mix weights must be >= 0 with a positive sum, got {list(weights)}")
    total = float(sum(weights))
    return tuple(round(float(w) / total, 6) for w in weights)


def load_mix(
    directories: Sequence[str | Path],
    weights: Sequence[float] | None = None,
    limit: int | None = None,
) -> PairSet:
    """The pairs of several datasets as one ``PairSet``, each source with its sampling share
    (``mix_shares``) and seen masks made to agree (module doc); ``limit``: the first N pairs of
    each source. One directory: ``load_pair_set``'s set."""
    if not directories:
        raise DatasetError("no dataset directories given")
    sets = [load_pair_set(d, limit) for d in directories]
    sizes = tuple(int(len(p.inputs)) for p in sets)
    for d, n in zip(directories, sizes):
        if n == 0:
            raise DatasetError(f"{d} holds no pairs")
    shares = mix_shares(sizes, weights)
    kinds = [source_kind(p.summary) for p in sets]
    geometry = sets[0].summary["geometry"]
    for d, p in zip(directories[1:], sets[1:]):
        if p.inputs.shape[1:] != sets[0].inputs.shape[1:] or not p.summary["geometry"].matches(
            geometry
        ):
            raise DatasetError(f"{d} has another grid geometry than {directories[0]}")
    masks = any(p.seen is not None for p in sets) or ("bags" in kinds and "simulator" in kinds)
    seen = None
    if masks:
        parts = []
        for p, kind in zip(sets, kinds):
            if p.seen is not None:
                parts.append(p.seen)
            else:  # simulator: nobody saw its unknown; an old bag set: undecided everywhere
                shape = (len(p.inputs), p.inputs.shape[1], (p.inputs.shape[2] + 7) // 8)
                parts.append(torch.full(shape, 255 if kind == "bags" else 0, dtype=torch.uint8))
        seen = torch.cat(parts)
    summaries = []
    for d, p, kind, share in zip(directories, sets, kinds, shares):
        summary = {k: v for k, v in p.summary.items() if k != "geometry"}
        summary.update(kind=kind, share=share, **_provenance(d))
        summaries.append(summary)
    if len(sets) == 1:
        summary = dict(sets[0].summary)
    else:
        summary = {
            "path": " + ".join(str(d) for d in directories),
            "pairs": int(sum(sizes)),
            "generator": "mix",
            "split": sets[0].summary.get("split"),
            "protocol": sets[0].summary.get("protocol"),
            "seen_mask": seen is not None,
            "geometry": geometry,
        }
    summary["sources"] = summaries
    return PairSet(
        sets[0].inputs if len(sets) == 1 else torch.cat([p.inputs for p in sets]),
        sets[0].targets if len(sets) == 1 else torch.cat([p.targets for p in sets]),
        seen,
        summary,
        sizes,
        shares,
    )


def _provenance(directory: str | Path) -> dict[str, Any]:
    """What a model file keeps about a source: its generator version, input field of view and,
    for real drives, each bag by content hash with the split it went into."""
    manifest = read_manifest(directory)
    out: dict[str, Any] = {"version": manifest.get("version", manifest.get("generator_version"))}
    if source_kind(manifest) == "bags":
        out["input_fov"] = manifest.get("input_fov")
        out["bags"] = [
            {
                "path": b.get("path"),
                "sha256": b.get("sha256"),
                "assignment": b.get("assignment", "time"),
                "pairs": (b.get("pairs") or {}).get(manifest.get("split", ""), None),
            }
            for b in manifest.get("bags", [])
        ]
    else:
        params = manifest.get("params") or {}
        out["domain"] = manifest.get("domain")
        out["sensor"] = manifest.get("sensor")
        out["laser_randomize"] = params.get("laser_randomize")
        out["path_views"] = params.get("path_views")
    return out


def mix_order(sizes: Sequence[int], shares: Sequence[float], epoch: int, seed: int) -> np.ndarray:
    """The pair indices one epoch visits, in order. One source: a permutation of all pairs.
    Several: an epoch is ``sum(sizes)`` draws, ``shares[k]`` of them from source k (largest
    remainder), each source walking through its own reshuffled passes across epochs (a pair is
    drawn again only after every pair of its source was), the draws then shuffled together."""
    n = int(sum(sizes))
    if len(sizes) == 1:
        return np.random.default_rng([seed, epoch]).permutation(n)
    raw = np.asarray(shares, np.float64) * n
    draws = np.floor(raw).astype(np.int64)
    rest = n - int(draws.sum())
    draws[np.argsort(-(raw - draws), kind="stable")[:rest]] += 1
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    picked = []
    for k, (size, m) in enumerate(zip(sizes, draws)):
        if m == 0:
            continue
        start = (epoch - 1) * int(m)  # where this source's stream of passes stands
        pos = np.arange(start, start + int(m))
        out = np.empty(len(pos), np.int64)
        for cycle in np.unique(pos // size):
            sel = pos // size == cycle
            perm = np.random.default_rng([seed, k + 1, int(cycle)]).permutation(size)
            out[sel] = perm[pos[sel] % size]
        picked.append(out + offsets[k])
    return np.random.default_rng([seed, epoch]).permutation(np.concatenate(picked))


def load_pairs(
    directory: str | Path, limit: int | None = None
) -> tuple[torch.Tensor, torch.Tensor, dict[str, Any]]:
    """(inputs, targets) int8 tensors (N, H, W) and a summary of the dataset for the config."""
    pairs = load_pair_set(directory, limit)
    return pairs.inputs, pairs.targets, pairs.summary


def epoch_batches(
    n: int,
    batch: int,
    epoch: int,
    seed: int,
    rank: int,
    world: int,
    sizes: Sequence[int] | None = None,
    shares: Sequence[float] | None = None,
) -> list[np.ndarray]:
    """This rank's shuffled batches of one epoch; every rank gets the same number of batches.
    With ``sizes`` and ``shares`` (a mix of sources, ``mix_order``) the epoch draws by share."""
    if sizes is None or shares is None:
        sizes, shares = (n,), (1.0,)
    order = mix_order(sizes, shares, epoch, seed)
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
