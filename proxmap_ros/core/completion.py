"""The decision rule: from a model's per-cell probabilities to what the robot acts on.

One home for every step between a network's output and the two grids the predictor publishes,
so that the predictor node, ``GridPredictor``, ``proxmap evaluate``, the bag tools and the
navigation simulation all classify, complete and trust cells identically:

1. ``DecisionRule`` turns P(free) and P(occupied) into a class. Classification models may carry
   thresholds chosen on validation rooms in their checkpoint (``config["decision"]``); a model
   without them uses the argmax (the paper's "most likely label"), a regression model the paper's
   0.495 / 0.505 thresholds of ``core.grid``.
2. ``model_wire`` encodes the model's own cells for ``proxmap/predicted`` and
   ``proxmap/free_confidence``; ``complete`` lays the sensed cells over them: sensed cells win.
3. ``ConfidenceMapping`` says how sure each cell is to be free, and guarantees what the contract
   promises: a sensed free cell is never less trusted than a predicted one.
4. With ``fill_abstentions`` (the hybrid), a cell the model leaves unknown takes the class of the
   nearest known cell (``core.fill``), at the fixed, lower ``fill_free_confidence``: the fill has
   no probability, so it never carries the speed a confident model cell does.

Pure numpy: no torch, no rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import grid as g
from .fill import nearest_known_fill
from .params import ParamTable, from_field

__all__ = [
    "DecisionRule",
    "ConfidenceMapping",
    "CONFIDENCE_PARAMETERS",
    "model_wire",
    "fill_abstentions",
    "complete",
    "complete_counts",
    "GridResampler",
]

ARGMAX = "argmax"
THRESHOLDS = "thresholds"

#: What a predicted free cell's confidence is read from: the model's P(free), or its belief
#: between the two known classes, P(free) / (P(free) + P(occupied)). The targets leave unknown
#: what no view saw, so P(unknown) is the chance the truth is silent there, not the chance of an
#: obstacle; the second basis asks only "free or obstacle?", which is what the speed needs.
FREE_BASES = ("p_free", "known_classes")


@dataclass(frozen=True)
class DecisionRule:
    """Occupied if P(occ) >= ``occupied_min_p``, else free if P(free) >= ``free_min_p``, else
    unknown.

    With both thresholds None the rule is the argmax over (free, unknown, occupied), unknown's
    probability being what the other two leave (ties go to the earlier class, as torch's argmax).
    Occupied is tested first: a calibrated model rarely gives an obstacle the largest probability
    (obstacles are few and thin), and a missed obstacle costs more than a missed free cell.
    """

    occupied_min_p: float | None = None
    free_min_p: float | None = None

    def __post_init__(self) -> None:
        if (self.occupied_min_p is None) != (self.free_min_p is None):
            raise ValueError("a decision rule needs both thresholds or neither (argmax)")
        for name in ("occupied_min_p", "free_min_p"):
            value = getattr(self, name)
            if value is not None and not (0.0 < float(value) <= 1.0):
                raise ValueError(f"decision rule {name} must be in (0, 1], got {value}")

    @property
    def is_argmax(self) -> bool:
        return self.occupied_min_p is None

    @classmethod
    def paper_thresholds(cls) -> "DecisionRule":
        """The paper's class thresholds on P(occupied): free <= 0.495, occupied >= 0.505."""
        return cls(occupied_min_p=g.OCCUPIED_MIN_P, free_min_p=1.0 - g.FREE_MAX_P)

    @classmethod
    def from_config(cls, config: dict[str, Any] | None) -> "DecisionRule":
        """The rule a checkpoint config carries; its task's default when it carries none.

        Raises ValueError for a malformed ``decision`` entry (the checkpoint loader reports it).
        """
        config = config or {}
        decision = config.get("decision")
        if not decision:
            return (
                cls()
                if config.get("task", "classification") == "classification"
                else cls.paper_thresholds()
            )
        if not isinstance(decision, dict):
            raise ValueError(f"config 'decision' must be a mapping, got {type(decision).__name__}")
        rule = decision.get("rule", THRESHOLDS)
        if rule == ARGMAX:
            return cls()
        if rule != THRESHOLDS:
            raise ValueError(
                f"config 'decision' rule is {rule!r}; expected {ARGMAX!r} or {THRESHOLDS!r}"
            )
        try:
            return cls(
                occupied_min_p=float(decision["occupied_min_p"]),
                free_min_p=float(decision["free_min_p"]),
            )
        except (KeyError, TypeError) as err:
            raise ValueError(
                f"config 'decision' needs numeric occupied_min_p and free_min_p ({err})"
            ) from err

    def to_config(self) -> dict[str, Any]:
        if self.is_argmax:
            return {"rule": ARGMAX}
        # not argmax: both set
        assert self.occupied_min_p is not None and self.free_min_p is not None
        return {
            "rule": THRESHOLDS,
            "occupied_min_p": float(self.occupied_min_p),
            "free_min_p": float(self.free_min_p),
        }

    def classify(self, p_free: ArrayLike, p_occupied: ArrayLike) -> np.ndarray:
        """FREE / UNKNOWN / OCCUPIED (int64) per cell."""
        p_free = np.asarray(p_free, dtype=np.float32)
        p_occupied = np.asarray(p_occupied, dtype=np.float32)
        if self.is_argmax:
            p_unknown = 1.0 - p_free - p_occupied
            stack = np.stack([p_free, p_unknown, p_occupied])  # FREE, UNKNOWN, OCCUPIED order
            return np.asarray(np.argmax(stack, axis=0), dtype=np.int64)
        classes = np.full(p_free.shape, g.UNKNOWN, dtype=np.int64)
        classes[p_free >= self.free_min_p] = g.FREE
        classes[p_occupied >= self.occupied_min_p] = g.OCCUPIED
        return classes


@dataclass(frozen=True)
class ConfidenceMapping:
    """How sure a cell is to be free, 0..100 on ``proxmap/free_confidence`` (-1 = no information).

    - sensed free (count c < 0): ``sensed_free_min`` for one free point, rising linearly to 100 at
      ``COUNT_MIN`` points: evidence the robot saw itself;
    - predicted free: the model's P(free) in percent (``free_basis``: or its share of the two
      known classes), held in [52, ``predicted_free_max``]: the
      free band below, and never above the least sensed free cell (the contract: a sensed free
      cell is never less trusted than a predicted one);
    - sensed occupied: ``100 - value`` (<= 48), so the governor's obstacle test stops for it;
    - predicted occupied: -1 by default (``predicted_obstacles_stop`` False), so the governor slows
      for it as for an unknown cell (min_scale) but does not stop: a guessed obstacle is trusted
      less than a sensed one in the speed too, because the class-balanced depth model calls
      obstacles generously (its threshold favours recall) and a robot that stops for each of them
      drives slower than one without prediction (docs/navigation.md). With True, P(free) held
      <= 48: the obstacle test fires on predicted obstacles as well (the cost map,
      ``proxmap/predicted``, shows them either way);
    - predicted unknown: -1, so the governor slows for it (unknown) rather than stopping for it;
      with ``fill_abstentions``, the nearest known cell's class instead (sensed or predicted), a
      free one at ``fill_free_confidence`` (held <= ``predicted_free_max``).

    The bound on unsensed cells (issue 16): the speed law scales by ``c / full_speed_confidence``
    per corridor cell within ``slowdown_distance``, so an unsensed cell inside the stop distance
    allows at most ``predicted_free_max / 100 / full_speed_confidence`` of full speed where the
    model is sure (P(free) >= 0.89: 0.99), ``P(free) / 0.9`` where it is less sure, and
    ``filled_free_confidence / 90`` where only the fill speaks. The governor can bound them
    further: within ``sensed_only_distance`` such a cell allows at most ``sensed_only_scale``
    (``core.speed_law``).
    """

    sensed_free_min: int = g.SENSED_FREE_CONFIDENCE_MIN
    predicted_free_max: int = g.PREDICTED_FREE_CONFIDENCE_MAX
    predicted_obstacles_stop: bool = False
    fill_abstentions: bool = False
    fill_free_confidence: int = 80
    free_basis: str = "p_free"

    def __post_init__(self) -> None:
        low = 100 - g.FREE_WIRE_MAX
        if not low <= self.sensed_free_min <= 100:
            raise ValueError(f"sensed_free_min {self.sensed_free_min} must be in [{low}, 100]")
        if not low <= self.predicted_free_max <= self.sensed_free_min:
            raise ValueError(
                f"predicted_free_max {self.predicted_free_max} must be in [{low}, "
                f"sensed_free_min={self.sensed_free_min}]: a predicted free cell may not be "
                "trusted more than a sensed one"
            )
        if self.free_basis not in FREE_BASES:
            raise ValueError(
                f"free_basis {self.free_basis!r} is not one of {', '.join(FREE_BASES)}"
            )
        if not low <= self.fill_free_confidence <= 100:
            raise ValueError(
                f"fill_free_confidence {self.fill_free_confidence} must be in [{low}, 100]"
            )

    @property
    def filled_free_confidence(self) -> int:
        """What a filled free cell carries: never more than a predicted free cell."""
        return min(self.fill_free_confidence, self.predicted_free_max)

    def sensed(self, observed_wire: ArrayLike) -> np.ndarray:
        """Free confidence of sensed cells (int16; -1 where the wire says unknown)."""
        wire = np.asarray(observed_wire).astype(np.int16)
        counts = g.decode_counts(wire).astype(np.int16)
        steps = max(1, -g.COUNT_MIN - 1)
        free = self.sensed_free_min + np.rint((100 - self.sensed_free_min) * (-counts - 1) / steps)
        out = np.where(counts < 0, free, 100 - wire).astype(np.int16)
        return np.where(wire == g.WIRE_UNKNOWN, g.WIRE_UNKNOWN, out).astype(np.int16)


#: The predictor's ``confidence.*`` parameters that fill ``ConfidenceMapping``; fixed at start-up
#: (the governor downstream is tuned against them).
CONFIDENCE_PARAMETERS = ParamTable(
    (
        from_field(
            ConfidenceMapping,
            "sensed_free_min",
            "confidence.sensed_free_min",
            "free confidence of a cell sensed free by one point (COUNT_MIN points: 100); sensed "
            "cells are trusted at least as much as predicted ones",
            min_value=52,
            max_value=100,
            read_only=True,
        ),
        from_field(
            ConfidenceMapping,
            "predicted_free_max",
            "confidence.predicted_free_max",
            "highest free confidence of a predicted free cell (the model's P(free) in percent, "
            "capped here; <= confidence.sensed_free_min)",
            min_value=52,
            max_value=100,
            read_only=True,
        ),
        from_field(
            ConfidenceMapping,
            "predicted_obstacles_stop",
            "confidence.predicted_obstacles_stop",
            "publish predicted obstacles as obstacles on free_confidence (the governor stops for "
            "them); false: as unknown (it slows, min_scale), so only sensed obstacles stop the "
            "robot",
            read_only=True,
        ),
        from_field(
            ConfidenceMapping,
            "free_basis",
            "confidence.free_basis",
            "what a predicted free cell's confidence is read from: p_free (the model's P(free)) "
            "or known_classes (P(free) / (P(free) + P(occupied)): free against obstacle only)",
            choices=FREE_BASES,
            read_only=True,
        ),
        from_field(
            ConfidenceMapping,
            "fill_abstentions",
            "confidence.fill_abstentions",
            "where the model leaves a cell unknown, give it the class of the nearest known cell "
            "(sensed or predicted): the hybrid completion, chosen in closed loop "
            "(docs/navigation.md)",
            read_only=True,
        ),
        from_field(
            ConfidenceMapping,
            "fill_free_confidence",
            "confidence.fill_free_confidence",
            "free confidence of a cell the fill calls free (held <= "
            "confidence.predicted_free_max): the fill has no probability, so it never gives the "
            "speed of a sure model cell",
            min_value=52,
            max_value=100,
            read_only=True,
        ),
    ),
    ConfidenceMapping,
)


def fill_abstentions(
    observed_counts: ArrayLike,
    classes: ArrayLike,
    p_free: ArrayLike,
    p_occupied: ArrayLike,
    mapping: ConfidenceMapping,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(classes, P(free), P(occupied)) with the cells the model abstains on filled.

    An unsensed cell the model calls unknown takes the class of the nearest cell that is sensed
    or predicted; a filled free cell gets P(free) = ``filled_free_confidence`` / 100 (and the rest
    as P(occupied), so its cost-map value says the same doubt), a filled
    occupied one P(occupied) = 1 (an obstacle on the cost map; the governor slows for it as for any
    predicted obstacle). The other cells are returned as they came.
    """
    classes = np.asarray(classes)
    p_free = np.asarray(p_free, dtype=np.float32)
    p_occupied = np.asarray(p_occupied, dtype=np.float32)
    observed_counts = np.asarray(observed_counts)
    abstained = (observed_counts == 0) & (classes == g.UNKNOWN)
    if not abstained.any():
        return classes, p_free, p_occupied
    filled = nearest_known_fill(completed_classes(observed_counts, classes))
    new_classes = np.where(abstained, filled, classes)
    free = abstained & (filled == g.FREE)
    occupied = abstained & (filled == g.OCCUPIED)
    sure = mapping.filled_free_confidence / 100.0  # its wire on proxmap/predicted: 100 - that
    p_free = np.where(free, sure, np.where(occupied, 0.0, p_free)).astype(np.float32)
    p_occupied = np.where(occupied, 1.0, np.where(free, 1.0 - sure, p_occupied))
    return new_classes, p_free, p_occupied.astype(np.float32)


def model_wire(
    classes: ArrayLike,
    p_free: ArrayLike,
    p_occupied: ArrayLike,
    mapping: ConfidenceMapping = ConfidenceMapping(),
    observed_counts: ArrayLike | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The model's own grid values: (predicted wire values, free confidence 0..100), both int8.

    Predicted wire: -1 where the model says unknown, else ``round(100 q)`` with
    ``q = P(occ) / (P(occ) + P(free))`` (its belief over the two known classes), clamped into its
    class's band so every decoding agrees with the class (free <= 48, occupied >= 52).
    ``observed_counts`` (same grid) is needed by the hybrid (``mapping.fill_abstentions``).
    """
    if mapping.fill_abstentions:
        if observed_counts is None:
            raise ValueError("fill_abstentions needs the observed counts of the same grid")
        classes, p_free, p_occupied = fill_abstentions(
            observed_counts, classes, p_free, p_occupied, mapping
        )
    classes = np.asarray(classes)
    p_free = np.asarray(p_free, dtype=np.float32)
    p_occupied = np.asarray(p_occupied, dtype=np.float32)
    known_mass = p_free + p_occupied
    q = np.divide(p_occupied, known_mass, out=np.full_like(p_occupied, 0.5), where=known_mass > 0)
    wire = np.rint(100.0 * np.clip(q, 0.0, 1.0)).astype(np.int16)
    wire = np.where(classes == g.FREE, np.minimum(wire, g.FREE_WIRE_MAX), wire)
    wire = np.where(classes == g.OCCUPIED, np.maximum(wire, g.OCCUPIED_WIRE_MIN), wire)
    wire = np.where(classes == g.UNKNOWN, g.WIRE_UNKNOWN, wire).astype(np.int8)
    belief = p_free if mapping.free_basis == "p_free" else 1.0 - q
    confidence = np.rint(100.0 * np.clip(belief, 0.0, 1.0)).astype(np.int16)
    confidence = np.where(
        classes == g.FREE,
        np.clip(confidence, 100 - g.FREE_WIRE_MAX, mapping.predicted_free_max),
        confidence,
    )
    confidence = np.where(
        classes == g.OCCUPIED,
        np.minimum(confidence, 100 - g.OCCUPIED_WIRE_MIN)
        if mapping.predicted_obstacles_stop
        else g.WIRE_UNKNOWN,
        confidence,
    )
    confidence = np.where(classes == g.UNKNOWN, g.WIRE_UNKNOWN, confidence).astype(np.int8)
    return wire, confidence


def complete(
    observed_wire: ArrayLike,
    predicted_wire: ArrayLike,
    confidence: ArrayLike,
    mapping: ConfidenceMapping = ConfidenceMapping(),
) -> tuple[np.ndarray, np.ndarray]:
    """Overlay the sensed cells of ``observed_wire`` on the model's grids (all int8 wire values).

    ``predicted_wire``/``confidence`` may hold -1 where the model has nothing (outside its grid);
    sensed cells win regardless, with the sensed confidence of ``mapping``.
    """
    observed = np.asarray(observed_wire, dtype=np.int8)
    sensed = observed != g.WIRE_UNKNOWN
    out = np.where(sensed, observed, predicted_wire).astype(np.int8)
    free = np.where(sensed, mapping.sensed(observed), confidence).astype(np.int8)
    return out, free


def complete_counts(
    observed_counts: ArrayLike,
    classes: ArrayLike,
    p_free: ArrayLike,
    p_occupied: ArrayLike,
    mapping: ConfidenceMapping = ConfidenceMapping(),
) -> tuple[np.ndarray, np.ndarray]:
    """(predicted wire, free confidence wire) for observed counts and a model's output on the
    same grid: exactly what the predictor node publishes."""
    wire, confidence = model_wire(classes, p_free, p_occupied, mapping, observed_counts)
    return complete(g.encode_counts(observed_counts), wire, confidence, mapping)


def completed_classes(observed_counts: ArrayLike, classes: ArrayLike) -> np.ndarray:
    """Class per cell after completion: sensed cells keep their class, the rest the model's."""
    observed_counts = np.asarray(observed_counts)
    return np.where(observed_counts != 0, g.counts_to_class(observed_counts), np.asarray(classes))


class GridResampler:
    """Counts from a grid of one geometry onto the model's grid, and model values back.

    Both directions work on cell centres in base_link, so size, resolution and origin may all
    differ. Onto the model grid: a model cell that contains source cell centres gets their fused
    evidence (max |count| with the sign of the sum, the paper's Eq. 1 rule for combining evidence
    of one place); a model cell that contains none (source coarser) takes the source cell under its
    centre. Back: each source cell takes the model cell under its centre, -1 outside the model
    grid.
    """

    def __init__(self, source: g.GridGeometry, target: g.GridGeometry):
        self.source = source
        self.target = target
        sx, sy = source.cell_centers()
        ti, tj, inside = target.world_to_cell(sx, sy)
        self._src_inside = np.flatnonzero(inside.ravel())
        self._tgt_of_src = (ti * target.size + tj).ravel()[self._src_inside]
        n_target = target.size * target.size
        self._covered = np.bincount(self._tgt_of_src, minlength=n_target) > 0
        tx, ty = target.cell_centers()
        si, sj, tin = source.world_to_cell(tx, ty)
        self._tgt_nearest = np.flatnonzero(tin.ravel() & ~self._covered)
        self._src_of_tgt = (si * source.size + sj).ravel()[self._tgt_nearest]

    @property
    def nbytes(self) -> int:
        """Memory held by the index tables (callers bound their caches by it)."""
        return sum(
            a.nbytes
            for a in (
                self._src_inside,
                self._tgt_of_src,
                self._covered,
                self._tgt_nearest,
                self._src_of_tgt,
            )
        )

    def to_model(self, counts: np.ndarray) -> np.ndarray:
        flat = np.asarray(counts).ravel().astype(np.int32)
        n_target = self.target.size * self.target.size
        values = flat[self._src_inside]
        total = np.bincount(self._tgt_of_src, weights=values, minlength=n_target)
        strongest = np.zeros(n_target, dtype=np.int32)
        np.maximum.at(strongest, self._tgt_of_src, np.abs(values))
        out = (strongest * np.sign(total)).astype(np.int32)
        out[self._tgt_nearest] = flat[self._src_of_tgt]
        return g.clip_counts(out.reshape(self.target.shape))

    def to_source(self, model_values: np.ndarray) -> np.ndarray:
        out = np.full(self.source.size * self.source.size, g.WIRE_UNKNOWN, dtype=np.int8)
        out[self._src_inside] = np.asarray(model_values, dtype=np.int8).ravel()[self._tgt_of_src]
        return out.reshape(self.source.shape)
