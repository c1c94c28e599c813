"""Why a model scores lower near the robot on one kind of target: the targets' class mix and each
model's calls, band by band ahead of the robot, on two datasets of the same poses.

The shipped depth model was fine-tuned on path-view targets and lost occupied F1 in the first
half metre on the paper's three-view targets (models/proxmap.md). This prints, for each band of x
ahead of base_link, what each target kind knows there (the share of its known cells that is
occupied), how many of the three-view targets' occupied evaluation cells the path-view targets
call something else (label change), and per model the occupied / free F1 on the evaluation cells
(unknown in the input, known in the target) of each target kind, and what it calls the
three-view targets' occupied cells; then, within the stop distance on the path-view truth,
how confident each model is in the free cells it calls there, right and wrong (the speed law
gives a predicted free cell a speed in proportion to P(free), docs/speed_governor.md).

    python scripts/near_band.py THREE_VIEW_SET PATH_VIEW_SET MODEL.pt [MODEL.pt ...]
        e.g. data/v2/living_depth_val data/pv/living_depth_val models/proxmap.pt runs/3view.pt
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from proxmap_ros.core.grid import FREE, OCCUPIED, UNKNOWN, counts_to_class  # noqa: E402
from proxmap_ros.data.shards import DatasetError, load_dataset  # noqa: E402
from proxmap_ros.learning.checkpoint import CheckpointError  # noqa: E402
from proxmap_ros.learning.inference import GridPredictor  # noqa: E402
from proxmap_ros.learning.metrics import class_scores, confusion  # noqa: E402
from proxmap_ros.learning.near_field import NearField  # noqa: E402

#: bands of x ahead of base_link (m)
BANDS = ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 5.0))


def f1(truth: np.ndarray, called: np.ndarray, cls: int, cells: np.ndarray) -> float:
    """The tables' F1 of one class (``learning.metrics``) on the cells of ``cells``."""
    return class_scores(confusion(truth, called, cells), cls)["f1"]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("three_view", help="dataset with the paper's three-view targets")
    parser.add_argument("path_view", help="dataset of the same poses with path-view targets")
    parser.add_argument("models", nargs="+", help="model files")
    args = parser.parse_args(argv)
    try:
        three, path = load_dataset(args.three_view), load_dataset(args.path_view)
        if three["pose"].shape != path["pose"].shape or not np.allclose(
            three["pose"], path["pose"]
        ):
            raise DatasetError("the two datasets do not hold the same poses")
        predictors = [GridPredictor(m, threads=1) for m in args.models]
    except (DatasetError, CheckpointError, OSError) as err:
        print(f"near_band: error: {err}", file=sys.stderr)
        return 2
    observed = counts_to_class(three["inputs"])
    targets = {
        "three-view": counts_to_class(three["targets"]),
        "path-view": counts_to_class(path["targets"]),
    }
    calls, p_free = {}, {}
    for predictor in predictors:  # named by file, not by the run name stored inside
        predictions = [predictor.predict(grid) for grid in three["inputs"]]
        calls[predictor.path.name] = np.stack([q.classes for q in predictions])
        p_free[predictor.path.name] = np.stack([q.p_free for q in predictions])
    resolution = predictors[0].geometry.resolution
    origin_x = predictors[0].geometry.origin_x
    print(f"{len(observed)} pairs; x ahead of base_link; evaluation cells: unknown in the input")
    for lo, hi in BANDS:
        band = np.zeros(observed.shape[1:], dtype=bool)
        band[:, max(0, int((lo - origin_x) / resolution)) : int((hi - origin_x) / resolution)] = (
            True
        )
        print(f"\n{lo:g}-{hi:g} m")
        for kind, truth in targets.items():
            known = band & (truth != UNKNOWN)
            print(f"  {kind} targets: occupied {np.mean(truth[known] == OCCUPIED):.1%} of known")
        t3, tp = targets["three-view"], targets["path-view"]
        occupied = band & (observed == UNKNOWN) & (t3 == OCCUPIED)
        print(
            f"  three-view occupied evaluation cells: {occupied.sum()}, path-view target "
            f"free {np.mean(tp[occupied] == FREE):.1%}, "
            f"unknown {np.mean(tp[occupied] == UNKNOWN):.1%}"
        )
        for name, called in calls.items():
            scores = []
            for kind, truth in targets.items():
                cells = band & (observed == UNKNOWN) & (truth != UNKNOWN)
                scores.append(
                    f"{kind} occupied F1 {f1(truth, called, OCCUPIED, cells):.1%} "
                    f"free F1 {f1(truth, called, FREE, cells):.1%}"
                )
            share = {c: np.mean(called[occupied] == c) for c in (OCCUPIED, FREE, UNKNOWN)}
            print(
                f"  {name}: {'; '.join(scores)}; calls three-view occupied cells occupied "
                f"{share[OCCUPIED]:.1%}, free {share[FREE]:.1%}, unknown {share[UNKNOWN]:.1%}"
            )
    stop_zone = NearField()
    stop = stop_zone.masks(predictors[0].geometry)[stop_zone.stop_region][None]
    truth = targets["path-view"]
    print(f"\nwithin the stop distance ({stop_zone.stop_region}), path-view truth:")
    for name, called in calls.items():
        false_free = stop & (truth == OCCUPIED) & (called == FREE)
        true_free = stop & (truth == FREE) & (called == FREE)
        if not false_free.any() or not true_free.any():
            print(f"  {name}: no free call on an occupied cell there")
            continue
        q_false = np.percentile(p_free[name][false_free], [50, 90])
        q_true = np.percentile(p_free[name][true_free], [10, 50])
        print(
            f"  {name}: {false_free.sum()} of {np.sum(stop & (truth == OCCUPIED))} occupied cells "
            f"called free, P(free) median {q_false[0]:.2f}, 90th percentile {q_false[1]:.2f}; "
            f"truly free cells called free: P(free) 10th percentile {q_true[0]:.2f}, "
            f"median {q_true[1]:.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
