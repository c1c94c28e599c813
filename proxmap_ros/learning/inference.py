"""Run a trained model on one observed grid: counts in, classes and probabilities out. No ROS.

The predictor node, the benchmarks and ``proxmap evaluate`` all go through ``GridPredictor``
(or ``predict_batch``), which uses the same ``encode_inputs`` / ``decode_outputs`` as training.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ..core import grid as g
from ..core.completion import DecisionRule
from ..core.errors import InputRejected
from .checkpoint import CheckpointError, load_checkpoint
from .unet import fuse_batchnorm
from .variants import decode_outputs, encode_inputs


@dataclass(frozen=True)
class Prediction:
    classes: np.ndarray  # (H, W) int64 FREE / UNKNOWN / OCCUPIED
    p_free: np.ndarray  # (H, W) float32
    p_occupied: np.ndarray  # (H, W) float32


def geometry_from_config(config: dict[str, Any]) -> g.GridGeometry:
    geo = config.get("geometry") or {}
    try:
        return g.GridGeometry(**geo) if geo else g.PROXIMAL_GRID
    except (TypeError, ValueError) as err:
        raise CheckpointError(f"model config has a bad grid geometry {geo}: {err}") from err


@torch.inference_mode()
def predict_batch(
    model: nn.Module, counts: torch.Tensor, task: str, rule: DecisionRule | None = None
):
    """(N, H, W) int8 counts -> (classes, p_free, p_occupied) tensors, each (N, H, W)."""
    return decode_outputs(model(encode_inputs(counts, task)), task, rule)


class GridPredictor:
    """A loaded model ready for single-grid inference.

    BatchNorm is folded into the convolutions at load time (eval only, same outputs) and the
    torch thread count is set once, because the node runs it at sensor rate on a small CPU.
    """

    def __init__(self, path, device: str = "cpu", threads: int | None = None, fuse: bool = True):
        self.path = Path(path)
        model, config = load_checkpoint(self.path)
        self.config = config
        self.name = str(config.get("name") or self.path.stem)
        task = config.get("task")
        if task not in ("classification", "regression"):
            raise CheckpointError(f"{self.path}: config has no valid task ({task!r})")
        self.task: str = task
        self.geometry = geometry_from_config(config)
        try:
            self.rule = DecisionRule.from_config(config)
        except ValueError as err:
            raise CheckpointError(f"{self.path}: {err}") from err
        if threads is not None:
            torch.set_num_threads(max(1, int(threads)))
        try:
            self.device = torch.device(device)
        except RuntimeError as err:
            raise CheckpointError(f"bad device {device!r} for {self.path}: {err}") from err
        if fuse:
            model = fuse_batchnorm(model)
        self.model = model.to(self.device).eval()

    def predict(self, counts: np.ndarray) -> Prediction:
        """The model's class and probabilities for every cell of an observed (H, W) count grid.

        Sensed cells are not overlaid here: ``core.completion`` does that, for every caller alike.
        Raises ``InputRejected('grid_shape', ...)`` for a grid of the wrong size.
        """
        counts = np.asarray(counts)
        if counts.shape != self.geometry.shape:
            raise InputRejected(
                "grid_shape",
                f"model {self.name} expects a {self.geometry.shape} grid, got {counts.shape}",
            )
        tensor = torch.from_numpy(np.ascontiguousarray(counts, dtype=g.COUNT_DTYPE))[None].to(
            self.device
        )
        classes, p_free, p_occ = predict_batch(self.model, tensor, self.task, self.rule)
        return Prediction(
            classes=classes[0].cpu().numpy(),
            p_free=p_free[0].cpu().numpy().astype(np.float32, copy=False),
            p_occupied=p_occ[0].cpu().numpy().astype(np.float32, copy=False),
        )
