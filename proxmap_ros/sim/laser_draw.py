"""A laser drawn per training pair, so that one model serves a 90 degree SICK and a 360 degree LDS.

The input of a randomized laser pair comes from a sensor drawn from the ranges in
``CollectionParams`` (field of view, angular step, range, noise, dropouts, spurious returns); its
target views stay clean, so the target is still ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .render import LaserSpec, SensorNoise

if TYPE_CHECKING:
    from .collect import CollectionParams


@dataclass(frozen=True)
class LaserDraw:
    spec: LaserSpec
    noise: SensorNoise
    spurious: float  # share of beams with a spurious return


def draw_laser(params: CollectionParams, rng: np.random.Generator) -> LaserDraw:
    """One pair's laser: field of view (a fifth each exactly at the range's ends, 90 and 360
    degrees by default, the rest uniform between), angular step, maximum range, range noise,
    dropouts and spurious returns, each uniform in its ``CollectionParams`` range."""
    lo, hi = params.laser_fov_range_deg
    u = rng.random()
    fov = lo if u < 0.2 else hi if u < 0.4 else float(rng.uniform(lo, hi))
    step = float(rng.uniform(*params.laser_step_range_deg))
    beams = max(2, int(math.floor(fov / step)) + 1)
    range_max = float(rng.uniform(*params.laser_range_max_range))
    spec = LaserSpec(fov, beams, params.laser_range_min, range_max, params.laser_height)
    noise = SensorNoise(
        laser_sigma=float(rng.uniform(0.0, params.laser_sigma_max)),
        laser_dropout=float(rng.uniform(0.0, params.laser_dropout_max)),
    )
    return LaserDraw(spec, noise, float(rng.uniform(0.0, params.laser_spurious_max)))


def spurious_returns(
    ranges: np.ndarray, spec: LaserSpec, share: float, rng: np.random.Generator
) -> np.ndarray:
    """Replace ``share`` of the beams by a return short of the true one (dust, glass, a cable):
    uniform between range_min and the true range (or range_max where there was none)."""
    out = np.array(ranges, dtype=np.float32, copy=True)
    pick = rng.random(out.shape) < share
    if pick.any():
        true = np.where(np.isfinite(out), out, spec.range_max)
        out[pick] = rng.uniform(
            spec.range_min, np.maximum(true[pick], spec.range_min + 1e-3)
        ).astype(np.float32)
    return out
