"""How much of the floor just ahead of the robot a dataset's grids know.

A depth camera 0.5 m up with a 90 degree field of view sees the floor only from 0.5 m ahead. After
a turn on the spot that strip has not been seen, the speed law finds unknown cells on the plan and
slows the robot, and a model can learn to fill the strip only if its targets know it. These
figures say whether they do: the share of known (free or occupied, not unknown) cells in two
regions ahead of the robot, each 0-0.5 m and 0-1 m deep from ``base_link``'s origin:

- ``corridor``: as wide as the robot (|y| <= its radius), the cells it drives over next;
- ``band``: the whole width of the grid (5 m), most of it outside any forward camera's view.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..core.grid import PROXIMAL_GRID, GridGeometry

#: depths of the regions ahead [m]: the blind strip, and the slow-down distance of the speed law
DEPTHS = (0.5, 1.0)
#: half the robot's width [m] (the simulator's robot, ``CollectionParams.robot_radius``)
ROBOT_HALF_WIDTH = 0.2
REGIONS = tuple(f"{kind}_{d:g}" for kind in ("corridor", "band") for d in DEPTHS)


def region_masks(
    geometry: GridGeometry = PROXIMAL_GRID, half_width: float = ROBOT_HALF_WIDTH
) -> dict[str, np.ndarray]:
    """Boolean (H, W) masks of the regions in ``REGIONS``, by cell centre."""
    x, y = geometry.cell_centers()
    out = {}
    for d in DEPTHS:
        ahead = (x >= 0.0) & (x < d)
        out[f"corridor_{d:g}"] = ahead & (np.abs(y) <= half_width)
        out[f"band_{d:g}"] = ahead
    return out


_MASKS = region_masks()


def known_fractions(counts: np.ndarray) -> dict[str, float]:
    """Share of known cells (count != 0) of one grid of counts in each region."""
    known = np.asarray(counts) != 0
    return {k: float(known[m].mean()) for k, m in _MASKS.items()}


class NearFieldTally:
    """Running sums of ``known_fractions`` over the inputs and the targets of many pairs."""

    def __init__(self) -> None:
        self.pairs = 0
        self.sums = {side: dict.fromkeys(REGIONS, 0.0) for side in ("input", "target")}

    def add(self, input_counts: np.ndarray, target_counts: np.ndarray) -> None:
        self.pairs += 1
        for side, counts in (("input", input_counts), ("target", target_counts)):
            for k, v in known_fractions(counts).items():
                self.sums[side][k] += v

    def merge(self, other: dict) -> None:
        """Add a tally that came back from a worker as ``to_sums()``."""
        self.pairs += int(other["pairs"])
        for side in self.sums:
            for k in REGIONS:
                self.sums[side][k] += float(other["sums"][side][k])

    def to_sums(self) -> dict:
        return {"pairs": self.pairs, "sums": self.sums}

    def summary(self) -> dict:
        """Mean known share per region (0..1) of the inputs and the targets, for a manifest."""
        n = max(self.pairs, 1)
        return {
            "pairs": self.pairs,
            "definition": "mean share of known (not unknown) cells, x in [0, depth) ahead of "
            f"base_link; corridor: |y| <= {ROBOT_HALF_WIDTH} m (the robot's width), band: the "
            "grid's whole width",
            **{side: {k: v / n for k, v in sums.items()} for side, sums in self.sums.items()},
        }


def tally_dataset(directory) -> dict:
    """``NearFieldTally.summary()`` of every pair of a dataset on disk (any made before the
    manifests carried it, or by the bag tools)."""
    from ..data.shards import iter_shards

    tally = NearFieldTally()
    for shard in iter_shards(Path(directory)):
        for inp, tgt in zip(shard["inputs"], shard["targets"]):
            tally.add(inp, tgt)
    return tally.summary()


def format_summary(summary: dict, regions: Iterable[str] = REGIONS) -> str:
    """One line per side: 'target known: corridor 0-0.5 m 12.3%, ...'."""
    lines = []
    for side in ("input", "target"):
        parts = []
        for k in regions:
            kind, depth = k.split("_")
            parts.append(f"{kind} 0-{depth} m {100 * summary[side][k]:.1f}%")
        lines.append(f"{side} known: " + ", ".join(parts))
    return "\n".join(lines)
