"""The speed law: how fast the robot may follow its plan, given how sure it is the way is free.

The paper keeps "the speed of the robot proportional to its confidence about the free cells on the
predicted path", slow enough to stop where an obstacle may be. Here that becomes a scale in [0, 1]
for the commanded velocity, computed from the predictor's free-confidence grid (0..100 = P(free),
-1 unknown) and the planned path, both in ``base_link``:

1. Corridor. The path is pruned to start at the point nearest the robot and cut after
   ``lookahead`` metres of arc length. Every cell within ``robot_width / 2`` of it is sampled,
   each with ``s``, the arc length at which the robot reaches it. Cells outside the grid are
   unknown, except those under the robot itself (``s < robot_width / 2`` behind the grid's edge).
   Unknown cells under the robot's own footprint (a disc of diameter ``robot_width`` at the
   origin) are not doubtful either: the robot stands there, and a forward sensor cannot see them.
   Other unknown cells may be recalled from the grids of the last moments (``GridMemory``): the
   blind zone just ahead of a forward camera was in view while the robot approached it. Within
   ``sensed_only_distance`` (off by default) a cell only predicted free gives at most
   ``sensed_only_scale`` (0: nothing, so ``min_scale``): there only what the sensor saw, now or
   in the memory, carries full speed.
2. Confidence. Per cell ``q = clip(c / full_speed_confidence, 0, 1)``, with unknown cells taking
   ``unknown_confidence``. Beyond ``slowdown_distance`` a cell's shortfall fades out linearly,
   reaching nothing at ``lookahead``: ``q' = q + (1 - q) * fade(s)``, so a doubtful cell slows the
   robot more the closer it is and the scale does not jump when it enters the window.
   ``Q = aggregate(q')`` (the minimum, or a low percentile to ignore single noisy cells), and
   ``scale_confidence = max(min_scale, Q)``: proportional to confidence, never below min_scale.
3. Obstacle. Cells with ``c <= occupied_confidence`` (by default ``1 - OCCUPIED_MIN_P`` from
   core.grid, i.e. the paper's occupied class) are obstacles. With ``d`` the arc length of the
   ``obstacle_min_cells``-th nearest one, ``scale_obstacle = 0`` within ``stop_distance`` and
   ``clip((d - stop) / (slowdown - stop), 0, 1)`` beyond: the robot can still stop before it.
4. ``target = min(scale_confidence, scale_obstacle)``; ``ScaleLimiter`` bounds how fast the
   applied scale follows it (an acceleration limit), except that stops are never delayed.

Pure numpy; the node only turns messages into these calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from .grid import OCCUPIED_MIN_P, SENSED_FREE_CONFIDENCE_MIN, GridGeometry
from .grid_memory import MEMORY_TIME_S as MEMORY_TIME_S
from .grid_memory import GridMemory as GridMemory
from .plan_index import PlanIndex as PlanIndex
from .plan_index import segment_feet

# GridMemory lives in core.grid_memory and PlanIndex in core.plan_index; the law's callers find
# them here too
__all__ = [
    "AGGREGATIONS",
    "CONFIDENCE",
    "MEMORY_TIME_S",
    "NO_PATH",
    "NO_TRANSFORM",
    "OBSTACLE",
    "OCCUPIED_CONFIDENCE",
    "OK",
    "SENSED_FREE_CONFIDENCE",
    "STALE",
    "Corridor",
    "GridMemory",
    "PlanIndex",
    "Recall",
    "RateLimits",
    "ScaleLimiter",
    "SpeedDecision",
    "SpeedLawParams",
    "corridor_cells",
    "corridor_confidence",
    "evaluate",
    "fade",
    "obstacle_scale",
    "prune_path",
]

# Reasons, as they appear on /diagnostics. The node adds the ones about its inputs.
OK = "ok"
CONFIDENCE = "confidence"
OBSTACLE = "obstacle"
NO_PATH = "no_path"
STALE = "stale"
NO_TRANSFORM = "no_transform"

#: P(free) at or below which a cell is occupied: the paper's occupied class (P(occ) >= 0.505).
OCCUPIED_CONFIDENCE = 1.0 - OCCUPIED_MIN_P

#: Free confidence of the least sensed free cell (one free point, ``core.completion``): full speed
#: starts here by default, so what the sensor saw free is driven at full speed and a predicted
#: free cell (capped below it) slows the robot in proportion to the model's P(free).
SENSED_FREE_CONFIDENCE = SENSED_FREE_CONFIDENCE_MIN / 100.0

AGGREGATIONS = ("min", "percentile")


@dataclass(frozen=True)
class SpeedLawParams:
    """Parameters of the law (metres, and P(free) in [0, 1]); see the module docstring."""

    lookahead: float = 2.0
    robot_width: float = 0.6
    min_scale: float = 0.2
    full_speed_confidence: float = SENSED_FREE_CONFIDENCE
    unknown_confidence: float = 0.0
    aggregation: str = "min"
    percentile: float = 5.0
    stop_distance: float = 0.3
    slowdown_distance: float = 1.0
    occupied_confidence: float = OCCUPIED_CONFIDENCE
    obstacle_min_cells: int = 1
    sample_step: float = 0.0  # metres between samples; 0 = half the grid resolution
    # A cell the current grid only predicts free (occupied_confidence < c < this) takes what the
    # memory remembers for it if that is at least this: a cell sensed free moments ago is not
    # demoted by a guess (a 90 degree laser never sees beside the robot, the model fills those
    # cells with P(free) ~ 0.6, and without this the laser chain drove slower with prediction
    # than without, docs/navigation.md). 0 = off; SENSED_FREE_CONFIDENCE = the sensed-free band.
    sensed_memory_confidence: float = SENSED_FREE_CONFIDENCE
    # Arc length [m] within which a cell carries speed only if it was sensed free (now, or in the
    # memory: c >= SENSED_FREE_CONFIDENCE, the mapping's default sensed band); a predicted or
    # filled free cell there gives at most sensed_only_scale. 0 = off (the default: predictions
    # inside the stop distance are bounded by c / full_speed_confidence instead). The strict bound
    # for a floor that may hold things no forward camera sees after a turn (a cable in the blind
    # strip: docs/navigation.md, "Low obstacles"); at scale 0 it gives back most of the
    # Baseline's slowness there, and its impact speed.
    sensed_only_distance: float = 0.0
    sensed_only_scale: float = 0.0

    def __post_init__(self) -> None:
        if self.aggregation not in AGGREGATIONS:
            raise ValueError(
                f"aggregation is {self.aggregation!r}; it must be one of {', '.join(AGGREGATIONS)}"
            )
        if not 0.0 <= self.percentile <= 100.0:
            raise ValueError(f"percentile {self.percentile} is outside [0, 100]")
        if not 0.0 <= self.min_scale <= 1.0:
            raise ValueError(f"min_scale {self.min_scale} is outside [0, 1]")
        if not 0.0 < self.full_speed_confidence <= 1.0:
            raise ValueError(
                f"full_speed_confidence {self.full_speed_confidence} is outside (0, 1]"
            )
        if not 0.0 <= self.unknown_confidence <= 1.0:
            raise ValueError(f"unknown_confidence {self.unknown_confidence} is outside [0, 1]")
        if not 0.0 <= self.occupied_confidence < self.full_speed_confidence:
            raise ValueError(
                f"occupied_confidence {self.occupied_confidence} must be in "
                f"[0, full_speed_confidence={self.full_speed_confidence})"
            )
        if self.robot_width <= 0.0 or self.lookahead <= 0.0:
            raise ValueError("robot_width and lookahead must be positive")
        if not 0.0 <= self.stop_distance < self.slowdown_distance <= self.lookahead:
            raise ValueError(
                f"distances must satisfy 0 <= stop_distance ({self.stop_distance}) < "
                f"slowdown_distance ({self.slowdown_distance}) <= lookahead ({self.lookahead})"
            )
        if self.obstacle_min_cells < 1:
            raise ValueError("obstacle_min_cells must be at least 1")
        if not (
            self.sensed_memory_confidence == 0.0
            or self.occupied_confidence < self.sensed_memory_confidence <= 1.0
        ):
            raise ValueError(
                f"sensed_memory_confidence {self.sensed_memory_confidence} must be 0 (off) or in "
                f"(occupied_confidence={self.occupied_confidence}, 1]"
            )
        if self.sample_step < 0.0:
            raise ValueError("sample_step must be >= 0")
        if not 0.0 <= self.sensed_only_distance <= self.lookahead:
            raise ValueError(
                f"sensed_only_distance {self.sensed_only_distance} must be in [0, lookahead="
                f"{self.lookahead}]"
            )
        if not 0.0 <= self.sensed_only_scale <= 1.0:
            raise ValueError(f"sensed_only_scale {self.sensed_only_scale} is outside [0, 1]")


@dataclass(frozen=True)
class RateLimits:
    """How fast the applied scale may change [1/s]; a command v then accelerates by at most v *
    rate."""

    increase_rate: float = 0.5
    decrease_rate: float = 2.0

    def __post_init__(self) -> None:
        if self.increase_rate <= 0.0 or self.decrease_rate <= 0.0:
            raise ValueError("scale rate limits must be positive")


class Recall(Protocol):
    """P(free) in [0, 1] of base_link points from recent grids, NaN where none knows them
    (``GridMemory.recall`` bound to the robot's pose and the grid's stamp)."""

    def __call__(
        self, x: np.ndarray, y: np.ndarray, at_least: float | None = None
    ) -> np.ndarray: ...


@dataclass(frozen=True)
class SpeedDecision:
    """What the law concluded, with the figures /diagnostics shows."""

    target: float  # scale the law asks for, before rate limiting
    reason: str  # OK, CONFIDENCE, OBSTACLE or NO_PATH
    confidence: float  # aggregated q' in [0, 1] (1 = full speed); NaN without a corridor
    obstacle_distance: float  # arc length to the obstacle that counts [m]; inf if none
    cells: int  # distinct corridor cells sampled
    path_length: float  # length of the pruned path [m]


@dataclass(frozen=True)
class Corridor:
    """Distinct cells swept by the robot along the pruned path (indices may lie outside the
    grid)."""

    i: np.ndarray
    j: np.ndarray
    inside: np.ndarray
    s: np.ndarray  # arc length at which the robot first reaches the cell [m]
    path_length: float


def prune_path(path_xy: ArrayLike, lookahead: float) -> np.ndarray:
    """The path from the robot (base_link origin) forward, cut after ``lookahead`` metres.

    It starts at the point of the path nearest the robot (a projection onto a segment, so a pose
    just behind the robot does not send the corridor backwards); when the robot is off the path the
    way to that point comes first. Returns (M, 2) vertices, M >= 1, or (0, 2) for an empty path.
    """
    p = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) == 0:
        return p
    if len(p) == 1:
        feet, k = p, 0
        start = p[0]
    else:
        feet = segment_feet(p[:-1], p[1:])
        k = int(np.argmin(np.einsum("ij,ij->i", feet, feet)))
        start = feet[k]
    rest = p[k + 1 :] if len(p) > 1 else p[:0]
    vertices = [np.zeros(2)] if np.hypot(*start) > 1e-9 else []
    poly = (
        np.vstack(vertices + [start[None, :], rest]) if len(rest) or vertices else start[None, :]
    )
    # drop zero-length steps, then cut at the lookahead
    if len(poly) > 1:
        keep = np.concatenate([[True], np.hypot(*np.diff(poly, axis=0).T) > 1e-9])
        poly = poly[keep]
    if len(poly) > 1:
        seg = np.hypot(*np.diff(poly, axis=0).T)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        if cum[-1] > lookahead:
            n = int(np.searchsorted(cum, lookahead, side="left"))  # cum[n-1] < lookahead <= cum[n]
            t = (lookahead - cum[n - 1]) / seg[n - 1]
            cut = poly[n - 1] + t * (poly[n] - poly[n - 1])
            poly = np.vstack([poly[:n], cut[None, :]])
    return poly


def corridor_cells(path_xy: ArrayLike, geometry: GridGeometry, params: SpeedLawParams) -> Corridor:
    """Cells within robot_width / 2 of the pruned path, each with the arc length it is reached
    at."""
    poly = prune_path(path_xy, params.lookahead)
    step = params.sample_step if params.sample_step > 0 else geometry.resolution / 2.0
    half = params.robot_width / 2.0
    if len(poly) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return Corridor(empty, empty, np.zeros(0, dtype=bool), np.zeros(0), 0.0)
    if len(poly) == 1:
        # at the goal: the line across the robot
        centres, s, heading = poly, np.zeros(1), np.zeros(1)
        length = 0.0
    else:
        d = np.diff(poly, axis=0)
        seg = np.hypot(d[:, 0], d[:, 1])
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        length = float(cum[-1])
        seg_heading = np.arctan2(d[:, 1], d[:, 0])
        s = np.concatenate([np.arange(0.0, length, step), [length]])
        k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
        t = (s - cum[k]) / seg[k]
        centres = poly[k] + t[:, None] * d[k]
        heading = seg_heading[k]
        # a fan of directions at each bend closes the wedge the two straight pieces leave outside
        # it
        turn = np.angle(np.exp(1j * (seg_heading[1:] - seg_heading[:-1])))
        n_fan = np.ceil(np.abs(turn) * half / step).astype(np.int64)
        if n_fan.sum() > 0:
            owner = np.repeat(np.arange(len(turn)), n_fan)
            frac = (
                np.arange(n_fan.sum()) - np.repeat(np.cumsum(n_fan) - n_fan, n_fan) + 1
            ) / np.repeat(n_fan + 1, n_fan)
            centres = np.vstack([centres, poly[owner + 1]])
            s = np.concatenate([s, cum[owner + 1]])
            heading = np.concatenate([heading, seg_heading[owner] + frac * turn[owner]])
    n_lat = max(2, int(math.ceil(2.0 * half / step)) + 1)
    offsets = np.linspace(-half, half, n_lat)
    normal = np.stack([-np.sin(heading), np.cos(heading)], axis=-1)
    points = centres[:, None, :] + offsets[None, :, None] * normal[:, None, :]
    s_points = np.repeat(s, n_lat)
    i, j, inside = geometry.world_to_cell(points[..., 0].ravel(), points[..., 1].ravel())
    # under the robot itself, behind the grid's edge: not something the robot drives into
    keep = inside | (s_points >= half)
    i, j, inside, s_points = i[keep], j[keep], inside[keep], s_points[keep]
    order = np.argsort(s_points, kind="stable")
    key = (i[order] + (1 << 20)) * (1 << 21) + (j[order] + (1 << 20))
    _, first = np.unique(key, return_index=True)
    pick = order[first]
    return Corridor(i[pick], j[pick], inside[pick], s_points[pick], length)


def corridor_confidence(wire: np.ndarray, corridor: Corridor) -> np.ndarray:
    """P(free) in [0, 1] of each corridor cell; NaN where unknown (-1 or outside the grid)."""
    c = np.full(corridor.i.shape, np.nan)
    w = np.asarray(wire)[corridor.i[corridor.inside], corridor.j[corridor.inside]].astype(
        np.float64
    )
    c[corridor.inside] = np.where(w >= 0, np.minimum(w, 100.0) / 100.0, np.nan)
    return c


def obstacle_scale(distance: float, params: SpeedLawParams) -> float:
    """0 within the stop distance, rising linearly to 1 at the slowdown distance."""
    if distance <= params.stop_distance:
        return 0.0
    return float(
        min(
            1.0,
            (distance - params.stop_distance) / (params.slowdown_distance - params.stop_distance),
        )
    )


def fade(s: ArrayLike, params: SpeedLawParams) -> np.ndarray:
    """How much of a doubtful cell's shortfall is forgiven at arc length ``s`` (0 near, 1 at
    lookahead)."""
    span = params.lookahead - params.slowdown_distance
    d = np.asarray(s, dtype=np.float64)
    if span <= 0:
        return np.zeros_like(d)
    return np.asarray(np.clip((d - params.slowdown_distance) / span, 0.0, 1.0))


def evaluate(
    wire: np.ndarray,
    geometry: GridGeometry,
    path_xy: ArrayLike,
    params: SpeedLawParams = SpeedLawParams(),
    recall: Recall | None = None,
) -> SpeedDecision:
    """The target scale for a free-confidence grid (wire values) and a base_link path (N, 2).

    ``recall(x, y, at_least=None)``, if given, supplies P(free) (NaN = unknown) for corridor cells
    the grid does not know, e.g. ``GridMemory.recall`` bound to the robot's pose; with
    ``sensed_memory_confidence`` also for the cells it only predicts free.
    """
    corridor = corridor_cells(path_xy, geometry, params)
    if corridor.i.size == 0:
        return SpeedDecision(params.min_scale, NO_PATH, float("nan"), float("inf"), 0, 0.0)
    c = corridor_confidence(wire, corridor)
    x, y = geometry.cell_center(corridor.i, corridor.j)
    unknown = np.isnan(c)
    if recall is not None and unknown.any():
        c[unknown] = recall(x[unknown], y[unknown])
    if recall is not None and params.sensed_memory_confidence > 0.0:
        guessed = (
            ~np.isnan(c)
            & (c > params.occupied_confidence + 1e-9)
            & (c < params.sensed_memory_confidence - 1e-9)
        )
        if guessed.any():
            seen = recall(x[guessed], y[guessed], at_least=params.sensed_memory_confidence)
            c[guessed] = np.where(np.isnan(seen), c[guessed], np.maximum(c[guessed], seen))
    # NaN compares False: unknown cells are not guesses here
    guessed_near = (
        (corridor.s < params.sensed_only_distance)
        & (c > params.occupied_confidence + 1e-9)
        & (c < SENSED_FREE_CONFIDENCE - 1e-9)
    )
    known = ~np.isnan(c)
    # the cells the robot stands on hold nothing but the robot: a forward sensor never sees them
    # (a 90 degree laser misses everything beside its own front), so unknown there is not doubt
    # (a cell counts when it touches the disc: the corridor's own edge cells at s = 0 do)
    footprint = np.hypot(x, y) <= params.robot_width / 2.0 + geometry.resolution / math.sqrt(2.0)
    q = np.where(
        known, c, np.where(footprint, params.full_speed_confidence, params.unknown_confidence)
    )
    q = q / params.full_speed_confidence
    q = np.clip(q, 0.0, 1.0)
    # under the robot a guess is no more doubt than an unknown cell is (above)
    q[guessed_near & footprint] = 1.0
    capped = guessed_near & ~footprint
    q[capped] = np.minimum(q[capped], params.sensed_only_scale)
    q_eff = q + (1.0 - q) * fade(corridor.s, params)
    if params.aggregation == "min":
        confidence = float(q_eff.min())
    else:
        confidence = float(np.percentile(q_eff, params.percentile))
    scale_conf = max(params.min_scale, confidence)

    occupied = known & (c <= params.occupied_confidence + 1e-9)
    obstacle_s = np.sort(corridor.s[occupied])
    if len(obstacle_s) >= params.obstacle_min_cells:
        distance = float(obstacle_s[params.obstacle_min_cells - 1])
        scale_obs = obstacle_scale(distance, params)
    else:
        distance, scale_obs = float("inf"), 1.0

    if scale_obs < 1.0 and scale_obs <= scale_conf:
        target, reason = scale_obs, OBSTACLE
    elif scale_conf < 1.0:
        target, reason = scale_conf, CONFIDENCE
    else:
        target, reason = 1.0, OK
    return SpeedDecision(
        float(target), reason, confidence, distance, int(corridor.i.size), corridor.path_length
    )


class ScaleLimiter:
    """The applied scale, following the target no faster than the rate limits.

    ``immediate`` (a stop for an obstacle within the stop distance, or for stale input) skips the
    limit: it shapes comfort, and must never delay a stop.
    """

    def __init__(self, limits: RateLimits = RateLimits(), scale: float = 0.0):
        self.limits = limits
        self.scale = float(scale)

    def step(self, target: float, dt: float, immediate: bool = False) -> float:
        target = float(np.clip(target, 0.0, 1.0))
        dt = max(0.0, float(dt))
        if immediate and target <= self.scale:
            self.scale = target
        elif target > self.scale:
            self.scale = min(target, self.scale + self.limits.increase_rate * dt)
        else:
            self.scale = max(target, self.scale - self.limits.decrease_rate * dt)
        return self.scale

    def reset(self, scale: float = 0.0) -> None:
        self.scale = float(scale)


def stops_at_once(decision: SpeedDecision) -> bool:
    """True when ``decision`` is a stop for an obstacle within the stop distance.

    Such a stop skips the rate limits (``ScaleLimiter.step``'s ``immediate``): the ramp shapes
    comfort and must never delay a stop. A slow-down for an obstacle farther away still ramps.
    """
    return decision.reason == OBSTACLE and decision.target == 0.0
