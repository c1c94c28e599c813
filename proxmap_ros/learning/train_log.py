"""What a training run writes about itself: ``log.csv``, one row per epoch, and ``loss.png``."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

LOG_FIELDS = (
    "epoch",
    "train_loss",
    "val_loss",
    "val_occupied_f1",
    "val_occupied_precision",
    "val_free_f1",
    "val_accuracy",
    "lr",
    "seconds",
    "pairs_per_s",
)


def write_log(out_dir: Path, history: list[dict[str, Any]]) -> None:
    with open(out_dir / "log.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=LOG_FIELDS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(history)
    plot_curves(out_dir / "loss.png", history)


def plot_curves(path: Path, history: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [r["epoch"] for r in history]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.2))
    a.plot(ep, [r["train_loss"] for r in history], label="train")
    a.plot(ep, [r["val_loss"] for r in history], label="validation")
    a.set_xlabel("epoch")
    a.set_ylabel("loss")
    a.legend()
    b.plot(ep, [100 * r["val_occupied_f1"] for r in history], color="red", label="occupied F1")
    b.plot(ep, [100 * r["val_free_f1"] for r in history], color="blue", label="free F1")
    b.set_xlabel("epoch")
    b.set_ylabel("% on validation evaluation cells")
    b.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
