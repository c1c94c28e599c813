"""The proximal grid: the one home of its geometry, evidence scale and class thresholds.

Every other module (sensor models, simulator, networks, nodes, bag tools) takes these numbers
from here, so a change of grid size or threshold is a change in one file. The conventions are
those of ``docs/interfaces.md``:

- The grid is a square patch of ``base_link`` in front of the robot, 5 m x 5 m, x in [0, 5),
  y in [-2.5, 2.5), 256 x 256 cells.
- Arrays are indexed ``[i, j]`` = ``[row, column]`` exactly as ``nav_msgs/OccupancyGrid.data``
  is laid out (``data[i * width + j]``): columns ``j`` run forward along +x, rows ``i`` run to
  the left along +y. Cell (i, j) has its centre at
  ``x = origin_x + (j + 0.5) * res``, ``y = origin_y + (i + 0.5) * res``.
- Evidence is an integer count per cell, clipped to [-10, 10]: +1 per obstacle hit, -1 per
  floor point / beam pass. Log-odds = 0.1 * count (the paper's factor m), p = sigmoid(log-odds).
- Classes: free if p <= 0.495, occupied if p >= 0.505, unknown otherwise (and where the count
  is 0, i.e. no net evidence).
- On the wire (OccupancyGrid.data): -1 where the count is 0, else round(100 * p). Because the
  counts are integers in [-10, 10] every count has a distinct wire value, so the encoding is
  lossless and ``decode_counts`` inverts it exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

# --- evidence scale (paper, Data Collection) -------------------------------------------------
COUNT_MIN = -10
COUNT_MAX = 10
LOG_ODDS_SCALE = 0.1  # the paper's m: log-odds per point

# --- class thresholds on probability (paper, Occupancy Map Prediction) -----------------------
FREE_MAX_P = 0.495
OCCUPIED_MIN_P = 0.505

# --- class indices, also the order of the one-hot network channels ---------------------------
FREE = 0
UNKNOWN = 1
OCCUPIED = 2
NUM_CLASSES = 3
CLASS_NAMES = ("free", "unknown", "occupied")

# --- OccupancyGrid wire values ---------------------------------------------------------------
WIRE_UNKNOWN = -1

# dtype of count arrays: int8 holds [-10, 10] and keeps datasets small
COUNT_DTYPE = np.int8


@dataclass(frozen=True)
class GridGeometry:
    """Size and placement of the square proximal grid in ``base_link``.

    Only the default (``PROXIMAL_GRID``) is what the shipped models were trained on; other
    geometries exist so nodes can be configured for other robots and tests can use tiny grids.
    """

    size: int = 256  # cells per side (rows == columns)
    resolution: float = 5.0 / 256.0  # metres per cell
    origin_x: float = 0.0  # base_link x of the grid's corner (cell (0, 0)'s outer corner)
    origin_y: float = -2.5  # base_link y of that corner

    def __post_init__(self) -> None:
        if self.size <= 0:
            raise ValueError(f"grid size must be positive, got {self.size}")
        if not (self.resolution > 0.0 and np.isfinite(self.resolution)):
            raise ValueError(
                f"grid resolution must be a positive finite number, got {self.resolution}"
            )

    @property
    def extent(self) -> float:
        """Side length in metres."""
        return self.size * self.resolution

    @property
    def shape(self) -> tuple[int, int]:
        return (self.size, self.size)

    @classmethod
    def from_extent(
        cls, size: int, extent: float, origin_x: float = 0.0, origin_y: float | None = None
    ) -> "GridGeometry":
        """A grid of ``size`` cells covering ``extent`` metres, centred on the x axis by
        default."""
        if origin_y is None:
            origin_y = -extent / 2.0
        return cls(size=size, resolution=extent / size, origin_x=origin_x, origin_y=origin_y)

    def world_to_cell(
        self, x: ArrayLike, y: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell indices (i, j) containing base_link points (x, y), and a mask of points inside.

        Indices of points outside the grid are returned but must be masked by the caller.
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        j = np.floor((x - self.origin_x) / self.resolution).astype(np.int64)
        i = np.floor((y - self.origin_y) / self.resolution).astype(np.int64)
        inside = (i >= 0) & (i < self.size) & (j >= 0) & (j < self.size)
        return i, j, inside

    def cell_center(self, i: ArrayLike, j: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """base_link (x, y) of the centre of cell (i, j)."""
        i = np.asarray(i, dtype=np.float64)
        j = np.asarray(j, dtype=np.float64)
        return (
            self.origin_x + (j + 0.5) * self.resolution,
            self.origin_y + (i + 0.5) * self.resolution,
        )

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) arrays of shape ``shape`` with every cell's centre."""
        ii, jj = np.indices(self.shape)
        return self.cell_center(ii, jj)

    def contains(self, x: ArrayLike, y: ArrayLike) -> np.ndarray:
        return self.world_to_cell(x, y)[2]

    def matches(self, other: "GridGeometry", tol: float = 1e-6) -> bool:
        """Same cells within ``tol`` metres (floats from messages are not bit-exact)."""
        return (
            self.size == other.size
            and abs(self.resolution - other.resolution) <= tol
            and abs(self.origin_x - other.origin_x) <= tol
            and abs(self.origin_y - other.origin_y) <= tol
        )


#: The paper's grid. Everything defaults to it.
PROXIMAL_GRID = GridGeometry()

#: the largest grid a node accepts on the wire (width x height; 1024 x 1024, four times the paper's
#: grid per side): the predictor's resampler tables take about 25 B per cell and the governor keeps
#: up to 31 grids of memory, so a publisher of huge grids must be refused before any work
MAX_GRID_CELLS = 1024 * 1024


def empty_counts(geometry: GridGeometry = PROXIMAL_GRID) -> np.ndarray:
    return np.zeros(geometry.shape, dtype=COUNT_DTYPE)


def clip_counts(counts: ArrayLike) -> np.ndarray:
    """Clip any integer evidence array into the count range and the count dtype."""
    clipped: np.ndarray = np.clip(np.asarray(counts), COUNT_MIN, COUNT_MAX).astype(COUNT_DTYPE)
    return clipped


def accumulate(
    i: ArrayLike,
    j: ArrayLike,
    delta: ArrayLike,
    geometry: GridGeometry = PROXIMAL_GRID,
    counts: ArrayLike | None = None,
) -> np.ndarray:
    """Add ``delta`` (+1 hit / -1 free, scalar or per point) at cells (i, j), then clip.

    Cells outside the grid are ignored. Summation is done in int32 before clipping so that,
    as in the paper, the clip applies to the total point count of the bin, not per point.
    """
    i = np.asarray(i, dtype=np.int64).ravel()
    j = np.asarray(j, dtype=np.int64).ravel()
    delta = np.broadcast_to(np.asarray(delta, dtype=np.int32), i.shape)
    inside = (i >= 0) & (i < geometry.size) & (j >= 0) & (j < geometry.size)
    flat = i[inside] * geometry.size + j[inside]
    total = np.bincount(flat, weights=delta[inside], minlength=geometry.size * geometry.size)
    total = total.reshape(geometry.shape).astype(np.int32)
    if counts is not None:
        total += np.asarray(counts, dtype=np.int32)
    return clip_counts(total)


def counts_to_log_odds(counts: ArrayLike) -> np.ndarray:
    return LOG_ODDS_SCALE * np.asarray(counts, dtype=np.float32)


def counts_to_prob(counts: ArrayLike) -> np.ndarray:
    """P(occupied) per cell; 0.5 where there is no evidence."""
    prob: np.ndarray = (1.0 / (1.0 + np.exp(-counts_to_log_odds(counts)))).astype(np.float32)
    return prob


def prob_to_class(prob: ArrayLike) -> np.ndarray:
    """FREE / UNKNOWN / OCCUPIED per cell from P(occupied), by the paper's thresholds.

    NaN (no evidence) is unknown.
    """
    prob = np.asarray(prob, dtype=np.float32)
    cls = np.full(prob.shape, UNKNOWN, dtype=np.int64)
    cls[prob <= FREE_MAX_P] = FREE
    cls[prob >= OCCUPIED_MIN_P] = OCCUPIED
    return cls


def counts_to_class(counts: ArrayLike) -> np.ndarray:
    """FREE / UNKNOWN / OCCUPIED per cell of evidence counts (int64).

    int8 counts (the dtype everything stores) go through a 256-entry table made from this same
    rule at import, so classifying a stack of a thousand grids costs one gather, not a sigmoid per
    cell (the bag tools and the metrics classify every grid several times)."""
    counts = np.asarray(counts)
    if counts.dtype == np.int8:
        return _CLASS_OF_INT8[counts.view(np.uint8)]
    return prob_to_class(counts_to_prob(counts))


#: counts_to_class of every int8 value, indexed by its byte (uint8 view), by the slow path itself
_CLASS_OF_INT8 = prob_to_class(counts_to_prob(np.arange(256, dtype=np.uint8).view(np.int8)))


def one_hot(classes: ArrayLike) -> np.ndarray:
    """(..., H, W) class indices -> (..., 3, H, W) float32 one-hot in FREE/UNKNOWN/OCCUPIED
    order."""
    classes = np.asarray(classes)
    out = np.zeros(classes.shape[:-2] + (NUM_CLASSES,) + classes.shape[-2:], dtype=np.float32)
    for c in range(NUM_CLASSES):
        out[..., c, :, :] = classes == c
    return out


def encode_counts(counts: ArrayLike) -> np.ndarray:
    """Counts -> OccupancyGrid.data values (int8): -1 for no evidence, else round(100 p)."""
    counts = np.asarray(counts)
    wire = np.rint(100.0 * counts_to_prob(counts)).astype(np.int8)
    wire[counts == 0] = WIRE_UNKNOWN
    return wire


def encode_prob(prob: ArrayLike, known: ArrayLike | None = None) -> np.ndarray:
    """Probabilities in [0, 1] -> OccupancyGrid.data values; NaN or ``~known`` -> -1."""
    prob = np.asarray(prob, dtype=np.float32)
    wire: np.ndarray = np.rint(100.0 * np.clip(np.nan_to_num(prob, nan=0.5), 0.0, 1.0)).astype(
        np.int8
    )
    unknown = np.isnan(prob)
    if known is not None:
        unknown |= ~np.asarray(known, dtype=bool)
    wire[unknown] = WIRE_UNKNOWN
    return wire


# wire value (0..100) -> count, for every count in range; built once from encode_counts itself
_COUNT_RANGE = np.arange(COUNT_MIN, COUNT_MAX + 1)
_WIRE_OF_COUNT = encode_counts(_COUNT_RANGE)
_COUNT_OF_WIRE = np.zeros(256, dtype=np.int16)  # indexed by wire value + 128
_WIRE_IS_COUNT = np.zeros(256, dtype=bool)
for _c, _w in zip(_COUNT_RANGE, _WIRE_OF_COUNT):
    _COUNT_OF_WIRE[int(_w) + 128] = _c
    _WIRE_IS_COUNT[int(_w) + 128] = True


#: The wire values nearest to 50 that still classify free / occupied under both decodings
#: (``decode_prob`` + the thresholds above, and ``decode_counts``, whose nearest-count rounding
#: sends 49..51 to count 0): a predicted cell is published inside its class's band.
FREE_WIRE_MAX = int(_WIRE_OF_COUNT[-1 - COUNT_MIN])  # encode_counts(-1) = 48
OCCUPIED_WIRE_MIN = int(_WIRE_OF_COUNT[1 - COUNT_MIN])  # encode_counts(+1) = 52

# --- free confidence (proxmap/free_confidence, 0..100 = how sure a cell is free) ---------------
#: A sensed free cell is trusted at least as much as any predicted one (the paper prefers sensed
#: cells in the cost map and in the speed): one free point gives this confidence, and each further
#: point adds a share of the way to 100 (COUNT_MIN points = 100).
SENSED_FREE_CONFIDENCE_MIN = 90
#: A predicted free cell's confidence is the model's P(free), but never above this (< the sensed
#: minimum), and never below 100 - FREE_WIRE_MAX (52), the band of the free class.
PREDICTED_FREE_CONFIDENCE_MAX = 89


def decode_counts(wire: ArrayLike, strict: bool = False) -> np.ndarray:
    """OccupancyGrid.data values -> counts; the exact inverse of ``encode_counts``.

    A value that no count encodes to (e.g. a predicted probability) maps to the nearest count
    by log-odds, unless ``strict``, in which case it raises ``ValueError``.
    """
    wire = np.asarray(wire).astype(np.int16)
    idx = wire + 128
    exact = _WIRE_IS_COUNT[idx]
    if exact.all():
        counts_exact: np.ndarray = _COUNT_OF_WIRE[idx].astype(COUNT_DTYPE)
        return counts_exact
    if strict:
        bad = np.unique(wire[~exact])[:5]
        raise ValueError(f"grid values {bad.tolist()} are not count encodings")
    counts = _COUNT_OF_WIRE[idx].astype(np.float32)
    p = np.clip(wire[~exact].astype(np.float32) / 100.0, 1e-3, 1 - 1e-3)
    counts[~exact] = np.log(p / (1 - p)) / LOG_ODDS_SCALE
    return clip_counts(np.rint(counts))


def decode_prob(wire: ArrayLike) -> np.ndarray:
    """OccupancyGrid.data values -> P(occupied) (or whatever 0..100 means) with NaN for -1."""
    wire = np.asarray(wire).astype(np.float32)
    prob = wire / 100.0
    prob[wire < 0] = np.nan
    return prob


def fuse_views(*views: ArrayLike) -> np.ndarray:
    """The paper's Eq. 1 ground truth from several views' counts of the same grid.

    O* = max(|O_1|, ..., |O_n|) * sign(O_1 + ... + O_n): the strongest evidence any view has,
    with the sign the views agree on in total (a tie of opposite evidence gives unknown).
    """
    # running sum and strongest |count|, view by view: the same numbers as stacking them all,
    # without a (views, H, W) int32 copy (the motion ground truth fuses ~12 views per frame of a
    # drive)
    total = np.array(views[0], dtype=np.int32)
    strongest = np.abs(total)
    for v in views[1:]:
        v = np.asarray(v, dtype=np.int32)
        total += v
        np.maximum(strongest, np.abs(v), out=strongest)
    return clip_counts(strongest * np.sign(total))
