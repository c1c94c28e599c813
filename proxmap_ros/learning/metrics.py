"""The paper's evaluation, made exact: which cells count, confusion matrices, P / R / F1.

The paper evaluates "cells whose ground truth occupancy is known" among those the network has to
inpaint, yet also reports scores for the unknown class. To leave no doubt, three cell sets are
defined here and every table says which one a number comes from (classes by ``core.grid``):

- **evaluation cells** ``E``: unknown in the input (no evidence) and free or occupied in the
  target. Free and occupied precision / recall / F1 and accuracy are computed on ``E``. A cell of
  ``E`` that a method leaves unknown counts as a miss (it lowers recall and accuracy, never
  precision).
- **inpainting cells** ``I``: unknown in the input, whatever the target. The unknown class's
  precision / recall / F1 are computed on ``I``: does a method leave unknown what the three views
  did not see either?
- **all cells**: the full 3 x 3 confusion matrix, so nothing is hidden (observed cells included;
  a method that keeps the input where it has evidence scores perfectly there by construction).

Confusion matrices are indexed ``[target class, predicted class]``. A ratio with a zero
denominator (e.g. the precision of a class never predicted) is NaN, shown as "-".
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ..core import grid as g
from ..core.fill import nearest_known_fill  # noqa: F401  (its home is core.fill)

CELL_SETS = ("evaluation", "inpainting", "all")


def count_classes_np(counts) -> np.ndarray:
    return g.counts_to_class(counts)


def cell_masks(input_classes, target_classes) -> dict[str, Any]:
    """Boolean masks of the three cell sets (numpy or torch, any leading shape)."""
    unknown_in = input_classes == g.UNKNOWN
    known_target = target_classes != g.UNKNOWN
    return {
        "evaluation": unknown_in & known_target,
        "inpainting": unknown_in,
        "all": torch.ones_like(unknown_in)
        if isinstance(unknown_in, torch.Tensor)
        else np.ones_like(unknown_in),
    }


def confusion(target_classes, predicted_classes, mask=None) -> np.ndarray:
    """3 x 3 int64 counts ``[target, predicted]`` over the cells in ``mask`` (all if None)."""
    t = torch.as_tensor(target_classes).reshape(-1).to(torch.int64)
    p = torch.as_tensor(predicted_classes).reshape(-1).to(torch.int64)
    if mask is not None:
        m = torch.as_tensor(mask).reshape(-1).to(torch.bool)
        t, p = t[m], p[m]
    flat = torch.bincount(t * g.NUM_CLASSES + p, minlength=g.NUM_CLASSES**2)
    return flat.reshape(g.NUM_CLASSES, g.NUM_CLASSES).cpu().numpy().astype(np.int64)


def confusions(input_classes, target_classes, predicted_classes) -> dict[str, np.ndarray]:
    """One confusion matrix per cell set."""
    masks = cell_masks(torch.as_tensor(input_classes), torch.as_tensor(target_classes))
    return {name: confusion(target_classes, predicted_classes, masks[name]) for name in CELL_SETS}


def _ratio(num: float, den: float) -> float:
    return float(num) / float(den) if den else float("nan")


def class_scores(cm: np.ndarray, cls: int) -> dict[str, float]:
    tp = cm[cls, cls]
    precision = _ratio(tp, cm[:, cls].sum())
    recall = _ratio(tp, cm[cls, :].sum())
    # 2TP / (2TP + FP + FN): the harmonic mean of P and R, and 0 (not NaN) when a class that
    # exists is never predicted
    f1 = _ratio(2 * tp, cm[:, cls].sum() + cm[cls, :].sum())
    return {"precision": precision, "recall": recall, "f1": f1, "support": int(cm[cls, :].sum())}


def table_row(cms: dict[str, np.ndarray]) -> dict[str, Any]:
    """The figures of one table row from the per-set confusion matrices (see module doc)."""
    e, i = cms["evaluation"], cms["inpainting"]
    row: dict[str, Any] = {}
    for name, cls in (("free", g.FREE), ("occupied", g.OCCUPIED)):
        row[name] = class_scores(e, cls)
    row["unknown"] = class_scores(i, g.UNKNOWN)
    row["accuracy"] = _ratio(np.trace(e), e.sum())
    row["left_unknown"] = _ratio(e[:, g.UNKNOWN].sum(), e.sum())  # share of E not filled
    row["all_cells_accuracy"] = _ratio(np.trace(cms["all"]), cms["all"].sum())
    row["cells"] = {k: int(v.sum()) for k, v in cms.items()}
    return row


# --- non-learned fills (the rows a learned model has to beat) --------------------------------


def fill_unknown_free(input_classes: np.ndarray) -> np.ndarray:
    """The optimistic planner: every unobserved cell is free."""
    out = np.array(input_classes, copy=True)
    out[out == g.UNKNOWN] = g.FREE
    return out


# --- formatting --------------------------------------------------------------------------------


def pct(x: float | None) -> str:
    return "-" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{100 * x:.2f}%"


TABLE_COLUMNS = (
    "F1 free",
    "F1 unknown",
    "F1 occupied",
    "P free",
    "P unknown",
    "P occupied",
    "R free",
    "R unknown",
    "R occupied",
    "Accuracy",
    "Left unknown",
)


def markdown_table(rows: dict[str, dict[str, Any]]) -> str:
    """The paper's column layout (F1, precision, recall per class, accuracy) plus the share of
    evaluation cells a method leaves unknown."""
    lines = [
        "| Method | " + " | ".join(TABLE_COLUMNS) + " |",
        "| --- |" + " ---: |" * len(TABLE_COLUMNS),
    ]
    for name, row in rows.items():
        vals = []
        for metric in ("f1", "precision", "recall"):
            vals += [pct(row[c][metric]) for c in ("free", "unknown", "occupied")]
        vals += [pct(row["accuracy"]), pct(row["left_unknown"])]
        lines.append(f"| {name} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


def markdown_confusion(cm: np.ndarray) -> str:
    names = g.CLASS_NAMES
    lines = [
        "| target \\ predicted | " + " | ".join(names) + " |",
        "| --- |" + " ---: |" * len(names),
    ]
    for t, name in enumerate(names):
        lines.append(f"| {name} | " + " | ".join(str(int(v)) for v in cm[t]) + " |")
    return "\n".join(lines)


# --- the two protocols as reusable functions ---------------------------------------------------
#
# (a) the paper's protocol, as the official ProxMaP code scores (test_classification.py): per map,
#     sklearn's confusion_matrix over all H x W cells with normalize='all' (so every map weighs
#     the same, whatever its number of known cells), averaged over the maps; P / R / F1 and
#     accuracy from the averaged matrix. Observed cells are included, so "no prediction" already
#     scores high here: this protocol compares with the paper, not what prediction adds.
# (b) the evaluation-cell protocol: confusion counts summed over the cells unknown in the input and
#     known in the target (``cell_masks``), with "left unknown"; the unknown class on the
#     inpainting cells (``table_row``).

#: occupied F1 by distance from the robot (base_link origin), metres: [lo, hi)
DISTANCE_BANDS = ((0.0, 1.0), (1.0, 2.0), (2.0, 3.5), (3.5, 5.0))


def band_name(lo: float, hi: float) -> str:
    return f"{lo:g}-{hi:g} m"


def per_map_confusion(target_classes, predicted_classes) -> np.ndarray:
    """(N, 3, 3) float64: each map's confusion ``[target, predicted]`` over all its cells,
    divided by its cell count (sklearn's ``normalize='all'``). One (H, W) map gives (1, 3, 3)."""
    t = np.asarray(target_classes, dtype=np.int64)
    p = np.asarray(predicted_classes, dtype=np.int64)
    if t.shape != p.shape:
        raise ValueError(f"target {t.shape} and prediction {p.shape} differ in shape")
    if t.ndim == 2:
        t, p = t[None], p[None]
    n = t.shape[0]
    flat = (t * g.NUM_CLASSES + p).reshape(n, -1) + (np.arange(n) * g.NUM_CLASSES**2)[:, None]
    counts = np.bincount(flat.ravel(), minlength=n * g.NUM_CLASSES**2).reshape(
        n, g.NUM_CLASSES, g.NUM_CLASSES
    )
    cells = t[0].size
    return counts.astype(np.float64) / float(cells)


def paper_protocol(per_map_confusions, maps: int | None = None) -> dict[str, Any]:
    """Protocol (a) from per-map normalised confusions: either the (N, 3, 3) stack of
    ``per_map_confusion`` or its sum over N maps together with ``maps`` = N. Returns
    ``{"free"|"unknown"|"occupied": {precision, recall, f1}, "accuracy", "confusion", "maps"}``
    with ``confusion`` the averaged matrix (it sums to 1)."""
    cms = np.asarray(per_map_confusions, dtype=np.float64)
    if cms.ndim == 3:
        maps = cms.shape[0] if maps is None else maps
        cms = cms.sum(axis=0)
    if not maps:
        raise ValueError("paper_protocol needs at least one map")
    mean = cms / maps
    row: dict[str, Any] = {}
    for c, name in enumerate(g.CLASS_NAMES):
        s = class_scores(mean, c)
        s.pop("support")
        row[name] = s
    row["accuracy"] = float(np.trace(mean))
    row["confusion"] = mean.tolist()
    row["maps"] = int(maps)
    return row


def evaluation_cell_protocol(cms: dict[str, np.ndarray]) -> dict[str, Any]:
    """Protocol (b) from summed confusion counts per cell set (``confusions``): free / occupied
    on the evaluation cells, unknown on the inpainting cells, accuracy and "left unknown"."""
    return table_row(cms)


def distance_masks(
    geometry: g.GridGeometry = g.PROXIMAL_GRID, bands=DISTANCE_BANDS
) -> dict[str, np.ndarray]:
    """Boolean (H, W) masks of the cells whose centre lies in each distance band from the robot."""
    x, y = geometry.cell_centers()
    d = np.hypot(x, y)
    return {band_name(lo, hi): (d >= lo) & (d < hi) for lo, hi in bands}


def band_confusions(
    input_classes, target_classes, predicted_classes, masks: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """Evaluation-cell confusion counts within each distance band (``distance_masks``)."""
    ev = cell_masks(np.asarray(input_classes), np.asarray(target_classes))["evaluation"]
    return {
        name: confusion(target_classes, predicted_classes, ev & np.broadcast_to(m, ev.shape))
        for name, m in masks.items()
    }


def occupied_f1_by_distance(band_cms: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Occupied P / R / F1 and support per distance band (evaluation cells)."""
    return {name: class_scores(cm, g.OCCUPIED) for name, cm in band_cms.items()}


PAPER_COLUMNS = (
    "F1 free",
    "F1 unknown",
    "F1 occupied",
    "P free",
    "P unknown",
    "P occupied",
    "R free",
    "R unknown",
    "R occupied",
    "Accuracy",
)


def markdown_paper_table(
    rows: dict[str, dict[str, Any]], paper: dict[str, tuple[float, ...]] | None = None
) -> str:
    """Protocol (a) rows in the paper's column order; ``paper`` rows (percent tuples in the
    same order) are put beside them, marked as the paper's."""
    lines = [
        "| Method | " + " | ".join(PAPER_COLUMNS) + " |",
        "| --- |" + " ---: |" * len(PAPER_COLUMNS),
    ]
    for name, row in rows.items():
        vals = []
        for metric in ("f1", "precision", "recall"):
            vals += [pct(row[c][metric]) for c in g.CLASS_NAMES]
        vals.append(pct(row["accuracy"]))
        lines.append(f"| {name} | " + " | ".join(vals) + " |")
    for name, paper_vals in (paper or {}).items():
        lines.append(
            f"| *paper: {name}* | " + " | ".join(f"*{v:.2f}%*" for v in paper_vals) + " |"
        )
    return "\n".join(lines)


def markdown_distance_table(rows: dict[str, dict[str, dict[str, float]]]) -> str:
    """Occupied F1 per distance band (evaluation cells), one row per method."""
    bands = list(next(iter(rows.values())).keys()) if rows else []
    lines = [
        "| Method | " + " | ".join(f"occ. F1 {b}" for b in bands) + " |",
        "| --- |" + " ---: |" * len(bands),
    ]
    for name, per in rows.items():
        lines.append(f"| {name} | " + " | ".join(pct(per[b]["f1"]) for b in bands) + " |")
    return "\n".join(lines)


# --- both protocols in one place ----------------------------------------------------------------


class ProtocolAccumulator:
    """Everything both protocols need for one method, summed batch by batch.

    ``add(input_classes, target_classes, predicted_classes)`` takes (N, H, W) or (H, W) class
    grids; ``result()`` gives ``"row"`` (protocol (b), ``evaluation_cell_protocol``), ``"paper"``
    (protocol (a), ``paper_protocol`` of the ``per_map_confusion`` sums) and
    ``"occupied_by_distance"`` (``occupied_f1_by_distance``), ``"near_field"`` (the regions ahead
    of the robot, ``near_field.NearFieldAccumulator``), plus the summed confusion counts per cell
    set. One accumulator, so that ``proxmap evaluate`` and ``proxmap bag-eval`` score a method
    identically; a handful of ``bincount`` calls per batch give the same counts as ``confusions``
    and ``band_confusions`` (the tests compare them), so that scoring a few methods on a thousand
    grids stays a matter of seconds on a loaded CPU.
    """

    def __init__(
        self, geometry: g.GridGeometry = g.PROXIMAL_GRID, bands=DISTANCE_BANDS, field=None
    ):
        from .near_field import NearField, NearFieldAccumulator  # it builds on this module

        self.near_field = NearFieldAccumulator(geometry, field or NearField())
        masks = distance_masks(geometry, bands)
        self.band_names = list(masks)
        self._band = np.full(geometry.shape, -1, dtype=np.int64)
        for k, m in enumerate(masks.values()):  # the bands are disjoint [lo, hi) intervals
            self._band[m] = k
        self.cms = {s: np.zeros((g.NUM_CLASSES, g.NUM_CLASSES), np.int64) for s in CELL_SETS}
        self.bands = np.zeros((len(self.band_names), g.NUM_CLASSES**2), np.int64)
        self.paper_sum = np.zeros((g.NUM_CLASSES, g.NUM_CLASSES), np.float64)
        self.maps = 0

    def add(self, input_classes, target_classes, predicted_classes) -> None:
        inp, t, p = (
            np.asarray(a, dtype=np.int64)
            for a in (input_classes, target_classes, predicted_classes)
        )
        if t.ndim == 2:
            inp, t, p = inp[None], t[None], p[None]
        if not inp.shape == t.shape == p.shape or t.shape[1:] != self._band.shape:
            raise ValueError(
                f"input {inp.shape}, target {t.shape} and prediction {p.shape} must be matching "
                f"(N, {self._band.shape[0]}, {self._band.shape[1]}) class grids"
            )
        k2 = g.NUM_CLASSES**2
        code = t * g.NUM_CLASSES + p
        masks = cell_masks(inp, t)
        for s in CELL_SETS:
            sel = code if s == "all" else code[masks[s]]
            self.cms[s] += np.bincount(sel.ravel(), minlength=k2).reshape(
                g.NUM_CLASSES, g.NUM_CLASSES
            )
        ev = masks["evaluation"]
        band = np.broadcast_to(self._band, ev.shape)
        in_band = ev & (band >= 0)
        self.bands += np.bincount(
            (band[in_band] * k2 + code[in_band]).ravel(), minlength=len(self.band_names) * k2
        ).reshape(len(self.band_names), k2)
        self.paper_sum += per_map_confusion(t, p).sum(axis=0)  # the paper's per-map normalisation
        self.near_field.add(t, p)
        self.maps += len(t)

    def result(self) -> dict[str, Any]:
        bands = {
            name: self.bands[k].reshape(g.NUM_CLASSES, g.NUM_CLASSES)
            for k, name in enumerate(self.band_names)
        }
        return {
            "row": evaluation_cell_protocol(self.cms),
            "paper": paper_protocol(self.paper_sum, self.maps),
            "occupied_by_distance": occupied_f1_by_distance(bands),
            "near_field": self.near_field.result(),
            "confusion": {s: self.cms[s].tolist() for s in CELL_SETS},
        }
