"""The near field: is the grid right where the robot is about to drive?

Tables I and II score all cells, or the cells the input does not know, over the whole 5 m grid.
The speed law (``core.speed_law``) reads only a corridor of ``robot_width`` straight ahead up to
``lookahead`` and stops for anything within ``stop_distance``, so a method can win the tables and
still slow the robot down (it leaves the strip ahead unknown), or endanger it (it calls an
obstacle near the robot free). This report scores that part of the grid.

Cells are scored as the robot acts on them: the completed grid (sensed cells keep their class,
``core.completion.completed_classes``), every cell of a region, sensed ones included. Distances
are base_link x of the cell centre (the robot at the grid's near edge), ``y`` across:

- **band 0-X m**: ``0 <= x < X``, the grid's whole width;
- **corridor 0-X m**: the same with ``|y| <= robot_width / 2`` (the robot's width straight
  ahead), for the bands, the lookahead and the stop distance.

Per region, from the confusion ``C[target, predicted]`` summed over maps:

- **free precision** ``C[F, F] / (C[F, F] + C[O, F])``: of the cells called free whose truth is
  known, the share truly free (a free call where the truth is unknown cannot be checked and is
  counted apart: ``unknown_truth_called_free``);
- **free recall** ``C[F, F] / C[F, :]``: of the truly free cells, the share called free (left
  unknown or called occupied is a miss: the robot slows for both);
- **false free** ``C[O, F] / C[O, :]``: of the truly occupied cells, the share called free. Within
  the stop distance this is the safety figure;
- **unknown truth called free** ``C[U, F] / C[U, :]``: of the cells the truth does not know, the
  share called free; **not free called free** ``(C[O, F] + C[U, F]) / (C[O, :] + C[U, :])`` is
  the pessimistic bound that counts every unverified free call as wrong;
- **truth known**, **left unknown**, **called occupied**: the shares of the region the target
  knows, the method does not fill, and the method calls occupied (the robot slows for the last
  two).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core import grid as g
from ..core.speed_law import SpeedLawParams
from .metrics import _ratio, class_scores, pct

_LAW = SpeedLawParams()


@dataclass(frozen=True)
class NearField:
    """The regions ahead of the robot that the report scores (metres; speed-law defaults)."""

    bands: tuple[float, ...] = (0.5, 1.0)
    robot_width: float = _LAW.robot_width
    lookahead: float = _LAW.lookahead
    stop_distance: float = _LAW.stop_distance

    def __post_init__(self) -> None:
        lengths = (*self.bands, self.lookahead, self.stop_distance, self.robot_width)
        if not all(v > 0 and np.isfinite(v) for v in lengths):
            raise ValueError(f"near-field lengths must be positive, got {lengths}")

    @property
    def stop_region(self) -> str:
        return corridor_name(self.stop_distance)

    def regions(self) -> dict[str, tuple[float, bool]]:
        """``{name: (x_max, corridor)}``: each band across and in the corridor, then the
        corridor to the lookahead and to the stop distance."""
        out: dict[str, tuple[float, bool]] = {}
        for x in self.bands:
            out[corridor_name(x)] = (x, True)
            out[band_name(x)] = (x, False)
        for x in (self.lookahead, self.stop_distance):
            out.setdefault(corridor_name(x), (x, True))
        return out

    def masks(self, geometry: g.GridGeometry = g.PROXIMAL_GRID) -> dict[str, np.ndarray]:
        """Boolean (H, W) mask per region, by cell centre."""
        x, y = geometry.cell_centers()
        ahead = x >= 0.0
        corridor = np.abs(y) <= self.robot_width / 2.0
        out = {}
        for name, (x_max, in_corridor) in self.regions().items():
            mask = ahead & (x < x_max)
            out[name] = mask & corridor if in_corridor else mask
        return out

    def to_config(self) -> dict[str, Any]:
        return {
            "bands_m": list(self.bands),
            "robot_width_m": self.robot_width,
            "lookahead_m": self.lookahead,
            "stop_distance_m": self.stop_distance,
            "stop_region": self.stop_region,
        }


def corridor_name(x: float) -> str:
    return f"corridor 0-{x:g} m"


def band_name(x: float) -> str:
    return f"band 0-{x:g} m"


def region_scores(cm) -> dict[str, Any]:
    """The figures of one region from its confusion ``[target, predicted]`` (module doc)."""
    cm = np.asarray(cm, dtype=np.int64)
    F, U, O = g.FREE, g.UNKNOWN, g.OCCUPIED  # noqa: E741 - free / unknown / occupied
    known = cm.copy()
    known[U] = 0  # free precision over the cells whose truth is known
    free = class_scores(known, F)
    return {
        "free": {k: free[k] for k in ("precision", "recall", "f1", "support")},
        "false_free": _ratio(cm[O, F], cm[O].sum()),
        "occupied_cells": int(cm[O].sum()),
        "occupied_called_free": int(cm[O, F]),
        "unknown_truth_called_free": _ratio(cm[U, F], cm[U].sum()),
        "unknown_truth_cells": int(cm[U].sum()),
        "unknown_truth_called_free_cells": int(cm[U, F]),
        "not_free_called_free": _ratio(cm[O, F] + cm[U, F], cm[O].sum() + cm[U].sum()),
        "truth_known": _ratio(cm[F].sum() + cm[O].sum(), cm.sum()),
        "left_unknown": _ratio(cm[:, U].sum(), cm.sum()),
        "called_occupied": _ratio(cm[:, O].sum(), cm.sum()),
        "cells": int(cm.sum()),
        "confusion": cm.tolist(),
    }


class NearFieldAccumulator:
    """Per-region confusion counts of one method, summed batch by batch."""

    def __init__(self, geometry: g.GridGeometry = g.PROXIMAL_GRID, field: NearField = NearField()):
        self.field = field
        self._masks = field.masks(geometry)
        self.cms = {n: np.zeros((g.NUM_CLASSES, g.NUM_CLASSES), np.int64) for n in self._masks}
        self.maps = 0

    def add(self, target_classes, predicted_classes) -> None:
        """(N, H, W) or (H, W) target and completed class grids."""
        t = np.asarray(target_classes, dtype=np.int64)
        p = np.asarray(predicted_classes, dtype=np.int64)
        if t.ndim == 2:
            t, p = t[None], p[None]
        code = t * g.NUM_CLASSES + p
        for name, mask in self._masks.items():
            self.cms[name] += np.bincount(
                code[:, mask].ravel(), minlength=g.NUM_CLASSES**2
            ).reshape(g.NUM_CLASSES, g.NUM_CLASSES)
        self.maps += len(t)

    def result(self) -> dict[str, Any]:
        return {
            "regions": {name: region_scores(cm) for name, cm in self.cms.items()},
            "field": self.field.to_config(),
            "maps": self.maps,
        }


def _share(num: int, den: int, rate: float) -> str:
    return f"{pct(rate)} ({num} / {den})"


def markdown_near_field(rows: dict[str, dict[str, Any]]) -> str:
    """Two tables from ``NearFieldAccumulator.result()`` per method: free precision / recall per
    region, and the safety figures within the stop distance."""
    if not rows:
        return ""
    first = next(iter(rows.values()))
    regions, field = list(first["regions"]), first["field"]
    stop = field["stop_region"]
    lines = [
        "Free precision / recall (completed grid, sensed cells included; "
        f"corridor = {field['robot_width_m']:g} m wide straight ahead)",
        "",
        "| Method | " + " | ".join(f"{r} P / R" for r in regions) + " |",
        "| --- |" + " ---: |" * len(regions),
    ]
    for name, nf in rows.items():
        cells = [
            f"{pct(s['free']['precision'])} / {pct(s['free']['recall'])}"
            for s in (nf["regions"][r] for r in regions)
        ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    known = ", ".join(
        f"{r} {pct(first['regions'][r]['truth_known'])} of {first['regions'][r]['cells']}"
        for r in regions
    )
    lines += [
        "",
        f"The truth knows: {known} cells ({first['maps']} maps).",
        "",
        f"Within the stop distance ({stop}): occupied or unknown in the truth, called free",
        "",
        "| Method | False free (occupied) | Truth unknown, called free | Not free, called free "
        "| Free P / R | Left unknown | Called occupied |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, nf in rows.items():
        s = nf["regions"][stop]
        lines.append(
            f"| {name} | "
            + " | ".join(
                [
                    _share(s["occupied_called_free"], s["occupied_cells"], s["false_free"]),
                    _share(
                        s["unknown_truth_called_free_cells"],
                        s["unknown_truth_cells"],
                        s["unknown_truth_called_free"],
                    ),
                    pct(s["not_free_called_free"]),
                    f"{pct(s['free']['precision'])} / {pct(s['free']['recall'])}",
                    pct(s["left_unknown"]),
                    pct(s["called_occupied"]),
                ]
            )
            + " |"
        )
    return "\n".join(lines)
