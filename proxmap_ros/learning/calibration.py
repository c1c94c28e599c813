"""Choosing a model's decision thresholds on the validation split, and its reliability diagram.

A classification model trained on ~1% occupied cells is calibrated (a cell it gives P(occ) = 0.3
is occupied about 30% of the time) but rarely makes "occupied" its most likely class, so the
argmax hides obstacles. ``core.completion.DecisionRule`` (the one home of the rule) can instead
say occupied if P(occ) >= t_occ, else free if P(free) >= t_free, else unknown. This module only
*chooses* (t_occ, t_free), on validation rooms, never on test rooms, and stores them in the
checkpoint config under ``"decision"``; everything that loads the model then applies them.

Objective (``choose_thresholds``, ``OBJECTIVES``): by default the mean of free and occupied F1 on
the validation **evaluation cells** (unknown in the input, known in the target; ``metrics``) and
unknown F1 on the **inpainting cells**, with free F1 at most ``free_f1_tolerance`` below the
argmax rule's (the governor trusts free cells). The unknown term keeps the rule from painting
free space where no view saw anything, which maximising free and occupied F1 alone would do
(``"free_occupied"``); ``"both"`` and ``"worse_protocol"`` also weigh the paper's all-cells F1.
Thresholds are searched exactly on joint histograms of (P(free), P(occ)) per target class (no
extra forward passes); the argmax stays a candidate, and a rule is stored only when it is better.

The reliability diagram (``reliability``, ``plot_reliability``) bins each class's predicted
probability on the inpainting cells (unknown in the input, whatever the target) and plots the
observed share of that class in each bin: on the diagonal means "P = 0.3 happens 30% of the time".

    python -m proxmap_ros.learning.calibration MODEL.pt --val DIR [--out MODEL.pt] [--png rel.png]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..core import grid as g
from ..core.completion import DecisionRule
from ..data.shards import dataset_dirs, load_dataset
from .checkpoint import load_checkpoint, read_checkpoint, save_checkpoint
from .inference import predict_batch
from .unet import fuse_batchnorm

#: histogram resolution of P(free) and P(occ); thresholds are searched on these bin edges
BINS = 100
#: the thresholds tried (bin edges 0.05 .. 0.95 in steps of 0.01)
THRESHOLD_GRID = np.round(np.arange(5, 96) / BINS, 2)
RELIABILITY_BINS = 10


def _bin(p: np.ndarray) -> np.ndarray:
    return np.clip((np.asarray(p, dtype=np.float64) * BINS).astype(np.int64), 0, BINS - 1)


class ValidationStats:
    """What the threshold search and the reliability diagram need from a validation set:

    - ``hist[c]``: (BINS, BINS) counts of inpainting cells of target class c by (P(free) bin,
      P(occ) bin); FREE and OCCUPIED are the evaluation cells;
    - ``rel_sum[c]``, ``rel_hit[c]``, ``rel_n[c]``: per class and reliability bin on the
      inpainting cells, the summed predicted probability, the cells of that class and all cells.
    """

    def __init__(self) -> None:
        self.hist = {c: np.zeros((BINS, BINS), np.int64) for c in (g.FREE, g.UNKNOWN, g.OCCUPIED)}
        self.rel_sum = np.zeros((g.NUM_CLASSES, RELIABILITY_BINS))
        self.rel_hit = np.zeros((g.NUM_CLASSES, RELIABILITY_BINS), np.int64)
        self.rel_n = np.zeros((g.NUM_CLASSES, RELIABILITY_BINS), np.int64)
        #: [target, input class] over the observed cells: what the completed grid shows there
        self.observed = np.zeros((g.NUM_CLASSES, g.NUM_CLASSES), np.int64)
        self.pairs = 0

    def add(self, input_classes, target_classes, p_free, p_occupied) -> None:
        in_cls, tg_cls = np.asarray(input_classes), np.asarray(target_classes)
        p_free, p_occ = np.asarray(p_free, np.float64), np.asarray(p_occupied, np.float64)
        inpaint = in_cls == g.UNKNOWN
        seen = ~inpaint
        flat = tg_cls[seen].astype(np.int64) * g.NUM_CLASSES + in_cls[seen].astype(np.int64)
        self.observed += np.bincount(flat, minlength=g.NUM_CLASSES**2).reshape(
            g.NUM_CLASSES, g.NUM_CLASSES
        )
        for c in self.hist:
            m = inpaint & (tg_cls == c)
            flat = _bin(p_free[m]) * BINS + _bin(p_occ[m])
            self.hist[c] += np.bincount(flat, minlength=BINS * BINS).reshape(BINS, BINS)
        probs = {
            g.FREE: p_free[inpaint],
            g.OCCUPIED: p_occ[inpaint],
            g.UNKNOWN: np.clip(1.0 - p_free[inpaint] - p_occ[inpaint], 0.0, 1.0),
        }
        tg = tg_cls[inpaint]
        for c, p in probs.items():
            b = np.clip((p * RELIABILITY_BINS).astype(np.int64), 0, RELIABILITY_BINS - 1)
            self.rel_sum[c] += np.bincount(b, weights=p, minlength=RELIABILITY_BINS)
            self.rel_hit[c] += np.bincount(
                b, weights=(tg == c), minlength=RELIABILITY_BINS
            ).astype(np.int64)
            self.rel_n[c] += np.bincount(b, minlength=RELIABILITY_BINS)
        self.pairs += len(in_cls) if in_cls.ndim == 3 else 1


def collect(
    model, inputs, targets, task: str, batch: int = 16, progress: bool = False
) -> ValidationStats:
    """Run ``model`` over (N, H, W) int8 input/target counts and gather ``ValidationStats``."""
    stats = ValidationStats()
    n = len(inputs)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, desc="calibrate", unit="map", dynamic_ncols=True)
    for k in range(0, n, batch):
        x = torch.as_tensor(np.asarray(inputs[k : k + batch]))
        _, p_free, p_occ = predict_batch(model, x, task)
        stats.add(
            g.counts_to_class(x.numpy()),
            g.counts_to_class(np.asarray(targets[k : k + batch])),
            p_free.numpy(),
            p_occ.numpy(),
        )
        if bar is not None:
            bar.update(len(x))
    if bar is not None:
        bar.close()
    return stats


def _f1(tp, fp, fn):
    den = 2 * tp + fp + fn
    return np.divide(
        2 * tp, den, out=np.full(np.shape(den), np.nan, dtype=np.float64), where=den > 0
    )


def rule_scores(stats: ValidationStats, t_occ: float, t_free: float) -> dict[str, float]:
    """Free / occupied F1 and left-unknown share on the evaluation cells for one threshold pair
    (bins: a cell is predicted occupied if its P(occ) bin >= t_occ * BINS, as ``classify``
    does up to the bin width)."""
    return _scores(stats, np.array([t_occ]), np.array([t_free]))[0]


def _scores(
    stats: ValidationStats, t_occ: np.ndarray, t_free: np.ndarray
) -> list[dict[str, float]]:
    out = []
    cum = {}
    for c, h in stats.hist.items():
        # S[a, b] = cells with P(free) bin >= a and P(occ) bin >= b
        cum[c] = np.flip(np.flip(h, 0).cumsum(0), 0)
        cum[c] = np.flip(np.flip(cum[c], 1).cumsum(1), 1)
    total = {c: int(h.sum()) for c, h in stats.hist.items()}
    for to, tf in zip(t_occ, t_free):
        bo, bf = int(round(to * BINS)), int(round(tf * BINS))
        occ = {c: int(cum[c][0, bo]) if bo < BINS else 0 for c in cum}  # P(occ) >= t_occ
        # free: P(free) >= t_free and P(occ) < t_occ
        free = {
            c: (int(cum[c][bf, 0]) if bf < BINS else 0)
            - (int(cum[c][bf, bo]) if bf < BINS and bo < BINS else 0)
            for c in cum
        }
        F_, U_, O_ = g.FREE, g.UNKNOWN, g.OCCUPIED
        tp_o, fp_o, fn_o = occ[O_], occ[F_], total[O_] - occ[O_]
        tp_f, fp_f, fn_f = free[F_], free[O_], total[F_] - free[F_]
        cells = total[F_] + total[O_]
        left = cells - occ[F_] - occ[O_] - free[F_] - free[O_]
        # unknown on the inpainting cells: kept unknown where the target is unknown (TP), left
        # unknown where it is known (FP), filled where it is unknown (FN)
        tp_u = total[U_] - occ[U_] - free[U_]
        # the paper's protocol: all cells of the completed grid (observed cells keep the input's
        # class); every map has the same cell count, so its per-map normalised mean is this
        # pooled matrix divided by the cell total
        allc = stats.observed.astype(np.float64).copy()
        for c in (F_, U_, O_):
            allc[c, F_] += free[c]
            allc[c, O_] += occ[c]
            allc[c, U_] += total[c] - free[c] - occ[c]
        paper = {
            f"paper_{name}_f1": float(
                _f1(allc[k, k], allc[:, k].sum() - allc[k, k], allc[k, :].sum() - allc[k, k])
            )
            for k, name in enumerate(g.CLASS_NAMES)
        }
        out.append(
            {
                "occupied_f1": float(_f1(tp_o, fp_o, fn_o)),
                "free_f1": float(_f1(tp_f, fp_f, fn_f)),
                "unknown_f1": float(_f1(tp_u, left, total[U_] - tp_u)),
                "left_unknown": left / cells if cells else float("nan"),
                **paper,
                "paper_accuracy": float(np.trace(allc) / allc.sum())
                if allc.sum()
                else float("nan"),
            }
        )
    return out


_EVALUATION_F1 = ("free_f1", "occupied_f1", "unknown_f1")
_PAPER_F1 = ("paper_free_f1", "paper_unknown_f1", "paper_occupied_f1")
OBJECTIVES = {
    "macro": (
        "mean(free F1, occupied F1 on validation evaluation cells, unknown F1 on inpainting "
        "cells)",
        _EVALUATION_F1,
    ),
    "free_occupied": (
        "mean(free F1, occupied F1) on validation evaluation cells",
        ("free_f1", "occupied_f1"),
    ),
    "both": (
        "mean of the six F1 of both protocols on validation: free, occupied (evaluation cells) "
        "and unknown (inpainting cells) F1, and free, unknown, occupied F1 over all cells of the "
        "completed grid",
        _EVALUATION_F1 + _PAPER_F1,
    ),
    "worse_protocol": (
        "the smaller of the two protocols' mean F1 on validation (the three of each, as 'both')",
        _EVALUATION_F1 + _PAPER_F1,
    ),
}


def _objective(scores: dict[str, float], objective: str) -> float:
    if objective == "worse_protocol":  # neither protocol is bought with the other
        return min(_mean(scores, _EVALUATION_F1), _mean(scores, _PAPER_F1))
    return _mean(scores, OBJECTIVES[objective][1])


def _mean(scores: dict[str, float], keys) -> float:
    vals = [scores.get(k, float("nan")) for k in keys]
    # a class absent from both target and prediction has no F1 (NaN): it is left out of the mean
    return float(np.nanmean(vals)) if not all(np.isnan(vals)) else float("-inf")


def choose_thresholds(
    stats: ValidationStats,
    argmax: dict[str, float],
    free_f1_tolerance: float = 0.0,
    objective: str = "macro",
) -> tuple[DecisionRule, dict[str, Any]]:
    """The (t_occ, t_free) maximising ``objective`` (``OBJECTIVES``, module doc) with free F1
    >= argmax free F1 - ``free_f1_tolerance``. ``argmax`` is the argmax rule's ``{"free_f1",
    "occupied_f1", "unknown_f1", "left_unknown"}`` on the same cells, measured exactly; it wins
    ties and whenever no threshold pair meets the constraint."""
    grid_occ, grid_free = np.meshgrid(THRESHOLD_GRID, THRESHOLD_GRID, indexing="ij")
    to, tf = grid_occ.ravel(), grid_free.ravel()
    # pairs with t_occ + t_free <= 1 let a cell pass both tests: occupied wins, as in classify
    scores = _scores(stats, to, tf)
    floor = argmax["free_f1"] - free_f1_tolerance
    best: tuple[float, float, Any] | None = None
    best_obj = float(_objective(argmax, objective))
    for a, b, s in zip(to, tf, scores):
        if not (s["free_f1"] >= floor):
            continue
        obj = _objective(s, objective)
        if obj > best_obj + 1e-9:
            best, best_obj = (float(a), float(b), s), float(obj)
    info = {
        "objective": f"max {OBJECTIVES[objective][0]}, free F1 >= argmax free F1 - "
        f"{free_f1_tolerance:g}",
        "argmax": argmax,
    }
    if best is None:
        info.update(chosen="argmax", validation=argmax)
        return DecisionRule(), info
    t_occ, t_free, s = best
    info.update(chosen="thresholds", validation=s)
    return DecisionRule(occupied_min_p=t_occ, free_min_p=t_free), info


def exact_scores(
    model, inputs, targets, task: str, rule: DecisionRule, batch: int = 16
) -> dict[str, float]:
    """Free / occupied F1 and left unknown of ``rule`` on the evaluation cells, from the classes
    the rule itself gives (no binning): what the stored rule really scores on validation."""
    from . import metrics as M

    cm = np.zeros((3, 3), np.int64)
    cm_i = np.zeros((3, 3), np.int64)
    cm_a = np.zeros((3, 3), np.float64)
    for k in range(0, len(inputs), batch):
        x = torch.as_tensor(np.asarray(inputs[k : k + batch]))
        pred = predict_batch(model, x, task, rule)[0].numpy()
        in_cls, tg_cls = (
            g.counts_to_class(x.numpy()),
            g.counts_to_class(np.asarray(targets[k : k + batch])),
        )
        masks = M.cell_masks(in_cls, tg_cls)
        cm += M.confusion(tg_cls, pred, masks["evaluation"])
        cm_i += M.confusion(tg_cls, pred, masks["inpainting"])
        completed = np.where(in_cls != g.UNKNOWN, in_cls, pred)  # as evaluation.sensed_over
        cm_a += M.confusion(tg_cls, completed) / completed[0].size
    row = M.table_row({"evaluation": cm, "inpainting": cm_i, "all": cm})
    paper = M.paper_protocol(cm_a, maps=len(inputs))
    return {
        "free_f1": row["free"]["f1"],
        "occupied_f1": row["occupied"]["f1"],
        "unknown_f1": row["unknown"]["f1"],
        "left_unknown": row["left_unknown"],
        "paper_free_f1": paper["free"]["f1"],
        "paper_unknown_f1": paper["unknown"]["f1"],
        "paper_occupied_f1": paper["occupied"]["f1"],
        "paper_accuracy": paper["accuracy"],
    }


def reliability(stats: ValidationStats) -> dict[str, Any]:
    """Per class: mean predicted probability, observed share and cells per bin (inpainting
    cells)."""
    out = {}
    for c, name in enumerate(g.CLASS_NAMES):
        n = stats.rel_n[c]
        out[name] = {
            "mean_p": np.divide(
                stats.rel_sum[c], n, out=np.full(RELIABILITY_BINS, np.nan), where=n > 0
            ).tolist(),
            "observed": np.divide(
                stats.rel_hit[c], n, out=np.full(RELIABILITY_BINS, np.nan), where=n > 0
            ).tolist(),
            "cells": n.tolist(),
        }
    return out


def plot_reliability(
    path, rel: dict[str, Any], title: str, rule: DecisionRule | None = None
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = {"free": "blue", "unknown": "green", "occupied": "red"}
    fig, ax = plt.subplots(figsize=(4.6, 4.2))
    ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls="--", label="calibrated")
    for name, r in rel.items():
        ax.plot(
            r["mean_p"],
            r["observed"],
            marker="o",
            ms=3,
            color=colours.get(name),
            label=f"P({name})",
        )
    if rule is not None and not rule.is_argmax:
        # not argmax: both set
        assert rule.occupied_min_p is not None and rule.free_min_p is not None
        ax.axvline(
            rule.occupied_min_p,
            color="red",
            lw=0.8,
            ls=":",
            label=f"t_occ {rule.occupied_min_p:.2f}",
        )
        ax.axvline(
            rule.free_min_p, color="blue", lw=0.8, ls=":", label=f"t_free {rule.free_min_p:.2f}"
        )
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_xlabel("predicted probability (bin mean)")
    ax.set_ylabel("observed share of the class in the target")
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def calibrate(
    model_path,
    val_dir,
    out_path=None,
    png=None,
    free_f1_tolerance: float = 0.0,
    limit: int | None = None,
    progress: bool = True,
    machine_note: str | None = None,
    objective: str = "macro",
) -> dict[str, Any]:
    """Choose the decision rule of a classification checkpoint on ``val_dir`` (one dataset
    directory, or several: pooled) and write the checkpoint (with ``config["decision"]``) to
    ``out_path`` (default: in place). Regression models keep the paper's thresholds; their
    reliability diagram is still drawn."""
    model_path = Path(model_path)
    payload = read_checkpoint(model_path)
    model, config = load_checkpoint(model_path)
    model = fuse_batchnorm(model.eval())
    val_dirs = dataset_dirs(val_dir)
    sets = [load_dataset(d) for d in val_dirs]
    inputs = np.concatenate([d["inputs"] for d in sets])
    targets = np.concatenate([d["targets"] for d in sets])
    val_label = " + ".join(str(Path(d).parent.name + "/" + Path(d).name) for d in val_dirs)
    val_dir = " + ".join(str(d) for d in val_dirs)
    if limit is not None:
        inputs, targets = inputs[:limit], targets[:limit]
    task = config["task"]
    stats = collect(model, inputs, targets, task, progress=progress)
    rel = reliability(stats)
    if task == "classification":
        argmax = exact_scores(model, inputs, targets, task, DecisionRule())
        rule, info = choose_thresholds(stats, argmax, free_f1_tolerance, objective)
        if not rule.is_argmax:
            info["validation"] = exact_scores(model, inputs, targets, task, rule)
    else:
        rule = DecisionRule.paper_thresholds()
        info = {
            "objective": "regression: the paper's 0.495 / 0.505 thresholds (not searched)",
            "chosen": "paper thresholds",
        }
    decision = {
        **rule.to_config(),
        **info,
        "chosen_on": str(val_dir),
        "val_pairs": int(len(inputs)),
        "reliability": rel,
    }
    if machine_note:
        decision["machine"] = machine_note
    config = dict(payload["config"])
    config["decision"] = decision
    module = load_checkpoint(model_path)[0]  # unfused: the file keeps its BatchNorm layers
    out_path = Path(out_path) if out_path else model_path
    save_checkpoint(out_path, module, config, extra=payload.get("extra"))
    if png:
        plot_reliability(
            png,
            rel,
            f"{config.get('name')}: reliability on {val_label} "
            f"({len(inputs)} pairs, input-unknown cells)",
            rule,
        )
    return decision


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m proxmap_ros.learning.calibration",
        description="choose a model's decision thresholds on a validation set",
    )
    parser.add_argument("model", type=Path)
    parser.add_argument(
        "--val", type=Path, required=True, help="validation dataset directory (never a test set)"
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="write the model here (default: in place)"
    )
    parser.add_argument("--png", type=Path, default=None, help="reliability diagram PNG")
    parser.add_argument("--limit", type=int, default=None, help="use the first N validation pairs")
    parser.add_argument(
        "--free-f1-tolerance",
        type=float,
        default=0.0,
        help="allowed drop of free F1 below the argmax rule's (fraction, default 0)",
    )
    parser.add_argument(
        "--objective",
        choices=sorted(OBJECTIVES),
        default="macro",
        help="what the thresholds maximise (module doc; default macro)",
    )
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args(argv)
    from ..data.shards import DatasetError
    from .checkpoint import CheckpointError

    if args.threads:
        torch.set_num_threads(args.threads)
    try:
        if "test" in {str(read_split(args.val))}:
            raise DatasetError(
                f"{args.val} is a test split: thresholds are chosen on validation data only"
            )
        d = calibrate(
            args.model,
            args.val,
            args.out,
            args.png,
            args.free_f1_tolerance,
            args.limit,
            objective=args.objective,
        )
    except (CheckpointError, DatasetError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in d.items() if k != "reliability"}, indent=1, default=float))
    return 0


def read_split(directory) -> str | None:
    from ..data.shards import read_manifest

    return read_manifest(directory).get("split")


if __name__ == "__main__":
    sys.exit(main())
