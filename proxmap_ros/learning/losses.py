"""The training losses: the discriminative and pix2pix terms, class-balanced where asked.

``reconstruction_loss`` is the one entry point for the generator's (or a discriminative
network's) loss; ``LossSpec`` says how a classification loss weighs its cells and travels in the
checkpoint config, so evaluation and model cards can say what a model was trained with.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np
import torch
from numpy.typing import ArrayLike
from torch import nn
from torch.nn import functional as F

from ..core import grid as g
from .variants import CLASSIFICATION, output_probs


@dataclass(frozen=True)
class LossSpec:
    """How a classification loss weighs its cells, recorded in the checkpoint config.

    Occupied cells are rare in the targets, so a plain cross-entropy learns that "occupied"
    almost never pays and its argmax says "unknown" on most obstacles. Four levers, each 1 / 0 by
    default:

    - ``class_weights`` (free, unknown, occupied): ``(1 / f_c) ** power`` from the training
      targets' class frequencies ``f_c`` over all cells, normalised so that free = 1. ``power``
      0.5 is inverse square-root frequency, 1 plain inverse frequency.
    - ``focal_gamma``: focal loss ``-(1 - p_t)^gamma log p_t`` (Lin et al. 2017), which spends the
      gradient on the cells the model still gets wrong.
    - ``inpaint_weight``: cells unknown in the input count this much more than observed cells (the
      official code's ``ce_inpaint``): observed cells are copied through and teach little.
    - ``unknown_target_weight``: cells the target does not know count this much (0 = left out of
      the loss). The simulator's three views leave unknown what nobody could see, a thing worth
      learning; a real robot's motion ground truth (``bag.motion_truth``) leaves unknown whatever
      the drive happened not to pass, much of each grid, and a model fine-tuned on it learns to
      leave that unknown too. Leaving those cells out teaches only what the truth knows.
    - ``seen_unknown_weight``: where the pairs say which cells some view could have seen
      (``bag.visibility``), the target-unknown cells a view saw weigh this much, and
      ``unknown_target_weight`` holds only for those nobody could see. The two are different
      things: behind a wall or the robot, "unknown" is the right answer and a model fine-tuned
      without it forgets the class (the paper's all-cells protocol punishes that); where a view
      saw the cell and the evidence cancelled, the truth does not say, and teaching "unknown"
      there teaches the model to leave unknown what it should fill. ``None``: no distinction.

    The loss is the weighted mean ``sum(w l) / sum(w)``, as ``F.cross_entropy(weight=...)``.
    """

    class_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
    focal_gamma: float = 0.0
    inpaint_weight: float = 1.0
    power: float = 0.0
    class_frequencies: tuple[float, float, float] | None = None
    unknown_target_weight: float = 1.0
    seen_unknown_weight: float | None = None

    @property
    def plain(self) -> bool:
        return (
            self.class_weights == (1.0, 1.0, 1.0)
            and self.focal_gamma == 0.0
            and self.inpaint_weight == 1.0
            and self.unknown_target_weight == 1.0
            and self.seen_unknown_weight in (None, 1.0)
        )

    def to_config(self) -> dict[str, Any]:
        return {
            "class_weights": list(self.class_weights),
            "focal_gamma": self.focal_gamma,
            "inpaint_weight": self.inpaint_weight,
            "class_weight_power": self.power,
            "class_frequencies": None
            if self.class_frequencies is None
            else list(self.class_frequencies),
            "unknown_target_weight": self.unknown_target_weight,
            "seen_unknown_weight": self.seen_unknown_weight,
        }

    @classmethod
    def from_config(cls, d: dict[str, Any] | None) -> "LossSpec":
        if not d:
            return cls()
        freq = d.get("class_frequencies")
        seen = d.get("seen_unknown_weight")
        return cls(
            triple(d["class_weights"]),
            float(d.get("focal_gamma", 0.0)),
            float(d.get("inpaint_weight", 1.0)),
            float(d.get("class_weight_power", 0.0)),
            None if freq is None else triple(freq),
            float(d.get("unknown_target_weight", 1.0)),
            None if seen is None else float(seen),
        )


def triple(values: Iterable[float]) -> tuple[float, float, float]:
    """Three floats, one per class (free, unknown, occupied), typed as such."""
    a, b, c = (float(v) for v in values)
    return a, b, c


def class_frequencies(targets: ArrayLike | torch.Tensor) -> tuple[float, float, float]:
    """Share of free, unknown and occupied cells over all cells of int8 target counts
    (class by the sign of the count, which is ``core.grid``'s 0.495 / 0.505 rule on integers)."""
    t = torch.as_tensor(targets)
    total = t.numel()
    if total == 0:
        raise ValueError("no target cells to count classes on")
    free = 0
    occupied = 0
    for k in range(0, len(t), 256):  # chunks: a 6000-pair set is 400 M cells
        chunk = t[k : k + 256]
        free += int((chunk < 0).sum())
        occupied += int((chunk > 0).sum())
    out = [0.0] * g.NUM_CLASSES
    out[g.FREE], out[g.OCCUPIED] = free / total, occupied / total
    out[g.UNKNOWN] = (total - free - occupied) / total
    return triple(out)


def mixed_class_frequencies(
    targets: torch.Tensor, sizes: Sequence[int], shares: Sequence[float]
) -> tuple[float, float, float]:
    """The class mix a model trained on a mix of sources sees: each source's frequencies
    (``targets`` holds the sources' pairs one block after the other) weighted by its sampling
    share, not by its size, so the class weights balance what the batches really hold."""
    mixed = np.zeros(g.NUM_CLASSES)
    start = 0
    for size, share in zip(sizes, shares):
        mixed += share * np.asarray(class_frequencies(targets[start : start + size]))
        start += size
    return triple(mixed / max(float(sum(shares)), 1e-12))


def class_weights(frequencies: ArrayLike, power: float) -> tuple[float, float, float]:
    """``(1 / f_c) ** power`` normalised to free = 1 (see ``LossSpec``); a class that never
    occurs gets the largest weight of the others rather than infinity."""
    f = np.asarray(frequencies, dtype=np.float64)
    if power == 0.0:
        return (1.0, 1.0, 1.0)
    present = f > 0
    w = np.zeros_like(f)
    w[present] = (1.0 / f[present]) ** power
    w[~present] = w[present].max() if present.any() else 1.0
    w = w / w[g.FREE]
    return triple(round(float(x), 6) for x in w)


def balanced_loss_spec(
    targets: torch.Tensor,
    power: float,
    focal_gamma: float,
    inpaint_weight: float,
    unknown_target_weight: float,
    seen_unknown_weight: float | None = None,
    frequencies: tuple[float, float, float] | None = None,
) -> LossSpec:
    """The ``LossSpec`` of these settings, with class weights from the training ``targets``
    (or from ``frequencies``: a mix's, ``mixed_class_frequencies``)."""
    freq = class_frequencies(targets) if frequencies is None else frequencies
    return LossSpec(
        class_weights(freq, power),
        float(focal_gamma),
        float(inpaint_weight),
        float(power),
        triple(round(f, 6) for f in freq),
        float(unknown_target_weight),
        None if seen_unknown_weight is None else float(seen_unknown_weight),
    )


def weighted_classification_loss(
    outputs: torch.Tensor,
    targets: torch.Tensor,
    unknown_in: torch.Tensor | None,
    spec: LossSpec,
    loss: str = "ce",
    seen: torch.Tensor | None = None,
) -> torch.Tensor:
    """``loss`` ("ce" or "l1", the pix2pix term) of 3-class logits, cells weighted by ``spec``;
    ``seen`` (bool, like ``targets``): the cells some view could have seen."""
    w = torch.as_tensor(spec.class_weights, dtype=outputs.dtype, device=outputs.device)[targets]
    if spec.inpaint_weight != 1.0 and unknown_in is not None:
        w = w * (1.0 + (spec.inpaint_weight - 1.0) * unknown_in.to(outputs.dtype))
    if seen is not None and spec.seen_unknown_weight is not None:
        factor = torch.where(
            seen,
            torch.as_tensor(spec.seen_unknown_weight, dtype=w.dtype, device=w.device),
            torch.as_tensor(spec.unknown_target_weight, dtype=w.dtype, device=w.device),
        )
        w = torch.where(targets == g.UNKNOWN, w * factor, w)
    elif spec.unknown_target_weight != 1.0:
        w = torch.where(targets == g.UNKNOWN, w * spec.unknown_target_weight, w)
    if loss == "ce":
        logp = F.log_softmax(outputs, dim=1)
        logp_t = logp.gather(1, targets.unsqueeze(1)).squeeze(1)
        per_cell = -logp_t
        if spec.focal_gamma > 0:
            per_cell = per_cell * (1.0 - logp_t.exp()).clamp(min=0.0) ** spec.focal_gamma
    elif loss == "l1":
        probs = output_probs(outputs, CLASSIFICATION)
        onehot = F.one_hot(targets, g.NUM_CLASSES).permute(0, 3, 1, 2).to(probs.dtype)
        per_cell = (probs - onehot).abs().mean(dim=1)
    else:
        raise ValueError(f"loss {loss!r} cannot be class-weighted")
    return (w * per_cell).sum() / w.sum().clamp(min=1e-12)


class GANLoss(nn.Module):
    """BCE against real/fake labels kept as buffers, so they follow ``.to(device)`` (pix2pix)."""

    real_label: torch.Tensor  # buffers, so that they follow .to(device)
    fake_label: torch.Tensor

    def __init__(self) -> None:
        super().__init__()
        self.register_buffer("real_label", torch.tensor(1.0))
        self.register_buffer("fake_label", torch.tensor(0.0))

    def forward(self, logits: torch.Tensor, real: bool) -> torch.Tensor:
        target = (self.real_label if real else self.fake_label).expand_as(logits)
        return F.binary_cross_entropy_with_logits(logits, target)


def reconstruction_loss(
    outputs: torch.Tensor,
    targets: torch.Tensor,
    loss: str,
    task: str,
    weighting: LossSpec | None = None,
    unknown_in: torch.Tensor | None = None,
    seen: torch.Tensor | None = None,
) -> torch.Tensor:
    """The discriminative loss (or pix2pix's L1 term) of raw outputs against encoded targets;
    classification losses are weighted by ``weighting`` when it is not plain (``seen``: the
    cells some view could have seen, where the pairs say)."""
    if (
        weighting is not None
        and not weighting.plain
        and task == CLASSIFICATION
        and loss in ("ce", "l1")
    ):
        return weighted_classification_loss(outputs, targets, unknown_in, weighting, loss, seen)
    if loss == "ce":
        return F.cross_entropy(outputs, targets)
    if loss == "bce":
        return F.binary_cross_entropy_with_logits(outputs, targets)
    probs = output_probs(outputs, task)
    if task == CLASSIFICATION:
        targets = F.one_hot(targets, g.NUM_CLASSES).permute(0, 3, 1, 2).to(probs.dtype)
    if loss == "mse":
        return F.mse_loss(probs, targets)
    if loss == "l1":
        return F.l1_loss(probs, targets)
    raise ValueError(f"unknown loss {loss!r}")
