"""Validation during training: the loss and the table figures on this rank's share of the pairs.

Split from ``learning.training`` (which re-exports both names) to keep modules short.
"""

from __future__ import annotations

import os
import platform

import numpy as np
import torch
from torch import nn

from ..core import grid as g
from . import metrics as M
from .distributed import all_sum, rank, world_size
from .losses import LossSpec, reconstruction_loss
from .pairs import make_batch
from .variants import Variant, decode_outputs


@torch.inference_mode()
def validate(
    model: nn.Module,
    inputs: torch.Tensor,
    targets: torch.Tensor,
    spec: Variant,
    batch: int,
    device: torch.device,
    weighting: LossSpec | None = None,
    seen: torch.Tensor | None = None,
) -> dict[str, float]:
    """Validation loss (the discriminative / L1 term) and the table figures on this rank's
    share (``seen``: the pairs' packed seen masks, ``pairs.PairSet``)."""
    model.eval()
    n = len(inputs)
    idx_all = np.arange(rank(), n, world_size())
    loss_sum, cells = 0.0, 0.0
    cm_e = np.zeros((3, 3), np.int64)
    for k in range(0, len(idx_all), batch):
        idx = idx_all[k : k + batch]
        x, y, raw, seen_b = make_batch(inputs, targets, idx, spec.task, False, None, device, seen)
        out = model(x)
        loss_sum += float(
            reconstruction_loss(
                out, y, spec.loss if not spec.gan else "l1", spec.task, weighting, raw == 0, seen_b
            )
        ) * len(idx)
        cells += len(idx)
        pred, _, _ = decode_outputs(out, spec.task)
        in_cls = torch.as_tensor(M.count_classes_np(raw.cpu().numpy()))
        tg_cls = torch.as_tensor(M.count_classes_np(targets[idx].numpy()))
        mask = M.cell_masks(in_cls, tg_cls)["evaluation"]
        cm_e += M.confusion(tg_cls, pred.cpu(), mask)
    tot = all_sum([loss_sum, cells, *cm_e.ravel().tolist()], device)
    cm = tot[2:].reshape(3, 3)
    occupied, free = M.class_scores(cm, g.OCCUPIED), M.class_scores(cm, g.FREE)
    model.train()
    return {
        "val_loss": float(tot[0] / max(tot[1], 1)),
        "val_occupied_f1": occupied["f1"],
        "val_occupied_precision": occupied["precision"],
        "val_free_f1": free["f1"],
        "val_accuracy": float(np.trace(cm) / cm.sum()) if cm.sum() else float("nan"),
    }


def machine() -> str:
    """The machine a run trained on, for the model's config (timings mean little without it)."""
    return f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} cpus".strip()


def device_for(name: str | None) -> torch.device:
    """The device a run asked for, else CUDA where present, else the CPU."""
    return (
        torch.device(name)
        if name
        else torch.device("cuda" if torch.cuda.is_available() else "cpu")
    )
