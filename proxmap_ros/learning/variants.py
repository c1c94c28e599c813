"""ProxMaP and the paper's variants, and the one pre/post-processing all of them share.

Two kinds of task (paper, Network Architecture):

- classification (ProxMaP, Class-GAN): the observed counts become 3 one-hot channels
  (free / unknown / occupied by the 0.495 / 0.505 thresholds); the network gives 3 class logits.
- regression (Reg-UNet MSE/BCE, Reg-GAN, Wei et al.): the counts become one channel of
  P(occupied) = sigmoid(0.1 * count); the network gives one logit whose sigmoid is that
  probability.

The conversions go through lookup tables built from ``core.grid``, so the thresholds and the
log-odds scale live in one place and training and inference (``encode_inputs``,
``decode_outputs``) cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..core import grid as g
from ..core.completion import DecisionRule

CLASSIFICATION = "classification"
REGRESSION = "regression"


@dataclass(frozen=True)
class Variant:
    name: str
    title: str  # the paper's row label
    task: str  # CLASSIFICATION or REGRESSION
    loss: str  # 'ce', 'mse', 'bce' (discriminative) or 'l1' (pix2pix, plus the GAN loss)
    gan: bool
    batch: int  # the paper's batch sizes: 16 discriminative, 4 GAN

    @property
    def channels(self) -> int:
        return g.NUM_CLASSES if self.task == CLASSIFICATION else 1


VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("proxmap", "ProxMaP", CLASSIFICATION, "ce", False, 16),
        Variant("reg-mse", "Reg-UNet (MSE)", REGRESSION, "mse", False, 16),
        Variant("reg-bce", "Reg-UNet (BCE)", REGRESSION, "bce", False, 16),
        Variant("class-gan", "Class-GAN", CLASSIFICATION, "l1", True, 4),
        Variant("reg-gan", "Reg-GAN", REGRESSION, "l1", True, 4),
        # Wei et al.: the regression UNet with MSE, trained on lower/higher-camera pairs
        Variant("wei", "Wei et al. (MSE)", REGRESSION, "mse", False, 16),
    )
}

GAN_L1_WEIGHT = 100.0  # pix2pix's lambda


def get_variant(name: str) -> Variant:
    try:
        return VARIANTS[name]
    except KeyError:
        raise ValueError(f"unknown variant {name!r}; choose from {', '.join(VARIANTS)}") from None


# count -> class / probability, indexed by count - COUNT_MIN; built from core.grid itself
_COUNTS = np.arange(g.COUNT_MIN, g.COUNT_MAX + 1)
CLASS_OF_COUNT = torch.from_numpy(g.counts_to_class(_COUNTS).astype(np.int64))
PROB_OF_COUNT = torch.from_numpy(g.counts_to_prob(_COUNTS).astype(np.float32))


def _index(counts: torch.Tensor) -> torch.Tensor:
    return counts.to(torch.int64).clamp_(g.COUNT_MIN, g.COUNT_MAX) - g.COUNT_MIN


def count_classes(counts: torch.Tensor) -> torch.Tensor:
    """(..., H, W) counts -> int64 FREE/UNKNOWN/OCCUPIED by the grid thresholds."""
    return CLASS_OF_COUNT.to(counts.device)[_index(counts)]


def count_probs(counts: torch.Tensor) -> torch.Tensor:
    """(..., H, W) counts -> float32 P(occupied)."""
    return PROB_OF_COUNT.to(counts.device)[_index(counts)]


def encode_inputs(counts: torch.Tensor, task: str) -> torch.Tensor:
    """(N, H, W) int8 counts -> (N, C, H, W) float32 network input."""
    if task == CLASSIFICATION:
        classes = count_classes(counts)
        return (
            torch.nn.functional.one_hot(classes, g.NUM_CLASSES)
            .permute(0, 3, 1, 2)
            .to(torch.float32)
        )
    if task == REGRESSION:
        return count_probs(counts).unsqueeze(1)
    raise ValueError(f"unknown task {task!r}")


def encode_targets(counts: torch.Tensor, task: str) -> torch.Tensor:
    """(N, H, W) int8 target counts -> class indices (N, H, W) or probabilities (N, 1, H, W)."""
    if task == CLASSIFICATION:
        return count_classes(counts)
    if task == REGRESSION:
        return count_probs(counts).unsqueeze(1)
    raise ValueError(f"unknown task {task!r}")


def output_probs(outputs: torch.Tensor, task: str) -> torch.Tensor:
    """Raw network outputs -> probabilities (softmax over classes / sigmoid), same shape."""
    if task == CLASSIFICATION:
        return torch.softmax(outputs, dim=1)
    return torch.sigmoid(outputs)


def decode_outputs(
    outputs: torch.Tensor, task: str, rule: DecisionRule | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Raw outputs (N, C, H, W) -> (classes int64, p_free, p_occupied), each (N, H, W).

    The class comes from ``rule`` (``core.completion.DecisionRule``, the one home of the decision
    rule); without one, the task's default: the argmax for classification (paper: "the most
    likely label"), the 0.495 / 0.505 thresholds of ``core.grid`` on the sigmoid for regression.
    """
    if task == CLASSIFICATION:
        probs = torch.softmax(outputs, dim=1)
        p_free, p_occ = probs[:, g.FREE], probs[:, g.OCCUPIED]
    else:
        p_occ = torch.sigmoid(outputs[:, 0])
        p_free = 1.0 - p_occ
    if rule is None:
        rule = DecisionRule.from_config({"task": task})
    classes = rule.classify(p_free.detach().cpu().numpy(), p_occ.detach().cpu().numpy())
    return torch.from_numpy(classes).to(outputs.device), p_free, p_occ


def mirror_left_right(counts: torch.Tensor) -> torch.Tensor:
    """The paper's vertical-flip augmentation: the scene mirrored left/right.

    Rows run along +y (left), so the mirror flips the row axis; forward (columns) is untouched,
    so the robot still looks into the grid from the same edge.
    """
    return torch.flip(counts, dims=(-2,))


def geometry_config(geometry: g.GridGeometry) -> dict[str, float | int]:
    return {
        "size": geometry.size,
        "resolution": geometry.resolution,
        "origin_x": geometry.origin_x,
        "origin_y": geometry.origin_y,
    }


def build_model(
    variant: str,
    width: int = 8,
    pool: int = 2,
    geometry: g.GridGeometry = g.PROXIMAL_GRID,
    name: str | None = None,
    training: dict | None = None,
):
    """A fresh (untrained) generator of ``variant`` and the config its checkpoint will carry.

    ``save_checkpoint(path, *build_model(...))`` gives a valid model file, which is how tests of
    the predictor node get one without training.
    """
    from .unet import UNet

    spec = get_variant(variant)
    model = UNet(spec.channels, spec.channels, width=width, pool=pool)
    if geometry.size < model.min_size:
        raise ValueError(
            f"a grid of {geometry.size} cells is smaller than this UNet's minimum "
            f"{model.min_size} (pool {pool} x 2^{model.blocks})"
        )
    config = {
        "name": name or variant,
        "variant": spec.name,
        "title": spec.title,
        "task": spec.task,
        "network": model.describe(),
        "geometry": geometry_config(geometry),
        "thresholds": {
            "free_max_p": g.FREE_MAX_P,
            "occupied_min_p": g.OCCUPIED_MIN_P,
            "log_odds_scale": g.LOG_ODDS_SCALE,
            "count_min": g.COUNT_MIN,
            "count_max": g.COUNT_MAX,
        },
        "classes": list(g.CLASS_NAMES),
        "training": training or {},
    }
    return model, config
