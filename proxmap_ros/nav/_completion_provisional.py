"""PROVISIONAL stand-in for ``core.completion`` until the lead's module lands on main.

Same names and signatures as announced (``ConfidenceMapping``, ``complete_counts``); deleted
once ``git merge main`` brings the real one. Nothing outside ``nav.methods`` imports it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.grid import COUNT_MIN, FREE, OCCUPIED, UNKNOWN, WIRE_UNKNOWN, encode_counts


@dataclass(frozen=True)
class ConfidenceMapping:
    sensed_free_min: int = 73
    predicted_free_max: int = 73

    def __post_init__(self) -> None:
        if not 52 <= self.predicted_free_max <= self.sensed_free_min <= 100:
            raise ValueError("need 52 <= predicted_free_max <= sensed_free_min <= 100")


def complete_counts(observed_counts, classes, p_free, p_occupied, mapping: ConfidenceMapping):
    counts = np.asarray(observed_counts).astype(np.int16)
    sensed = counts != 0
    p_free = np.asarray(p_free, dtype=np.float32)
    p_occ = np.asarray(p_occupied, dtype=np.float32)
    mass = p_free + p_occ
    q = np.divide(p_occ, mass, out=np.full_like(p_occ, 0.5), where=mass > 0)
    wire = np.rint(100 * np.clip(q, 0, 1)).astype(np.int16)
    wire = np.where(classes == FREE, np.minimum(wire, 48), wire)
    wire = np.where(classes == OCCUPIED, np.maximum(wire, 52), wire)
    wire = np.where(classes == UNKNOWN, WIRE_UNKNOWN, wire)
    wire = np.where(sensed, encode_counts(counts), wire).astype(np.int8)
    conf = np.rint(100 * np.clip(p_free, 0, 1)).astype(np.int16)
    conf = np.where(classes == FREE, np.clip(conf, 52, mapping.predicted_free_max), conf)
    conf = np.where(classes == OCCUPIED, np.minimum(conf, 48), conf)
    conf = np.where(classes == UNKNOWN, WIRE_UNKNOWN, conf)
    n = np.clip(-counts, 1, -COUNT_MIN)
    sensed_free = np.rint(mapping.sensed_free_min + (100 - mapping.sensed_free_min) * (n - 1) / (-COUNT_MIN - 1))
    conf = np.where(sensed & (counts < 0), sensed_free, conf)
    conf = np.where(sensed & (counts > 0), 100 - encode_counts(counts).astype(np.int16), conf)
    return wire, conf.astype(np.int8)
