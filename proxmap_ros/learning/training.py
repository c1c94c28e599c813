"""Training as one function for every variant, on CPU, CUDA or under ``torchrun`` (DDP).

``train(settings, train_dir, val_dir, out_dir)`` returns the history and the best epoch. In
``out_dir`` it keeps:

- ``last.pt``   everything needed to resume (weights, optimisers, scheduler, early-stopping state,
                history); rewritten atomically after every epoch, so ``resume=True`` continues
                exactly where a killed run stopped
- ``best.pt``   the model file (generator weights + config), from the epoch with the lowest
                validation loss; this is what ships as ``models/<name>.pt``
- ``log.csv``   one row per epoch; ``loss.png`` the curves

Data stay int8 counts in memory (a 6000-pair set is 400 MB); batches are encoded on the fly by
the same ``encode_inputs`` the predictor uses. The paper's protocol: Adam, early stopping on the
validation loss, vertical-flip (left/right mirror) augmentation, a fixed seed; pix2pix with
lambda = 100 and Adam(2e-4, beta1 = 0.5) for the GANs.
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from ..core import grid as g
from ..data.shards import DatasetError, load_dataset, read_manifest
from . import metrics as M
from .checkpoint import CheckpointError, read_checkpoint, save_checkpoint
from .unet import PatchDiscriminator
from .variants import (
    CLASSIFICATION,
    GAN_L1_WEIGHT,
    build_model,
    decode_outputs,
    encode_inputs,
    encode_targets,
    get_variant,
    mirror_left_right,
    output_probs,
)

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


@dataclass
class TrainSettings:
    variant: str = "proxmap"
    epochs: int = 300  # the paper's maximum; early stopping ends most runs sooner
    batch: int | None = None  # None: the paper's (16 discriminative, 4 GAN)
    width: int = 8
    pool: int = 2
    lr: float | None = None  # None: 1e-3 discriminative, 2e-4 GAN
    seed: int = 0
    patience: int = 8  # early stopping: epochs without a better validation loss
    lr_patience: int = 2  # ReduceLROnPlateau
    lr_factor: float = 0.5
    augment: bool = True
    max_pairs: int | None = None  # use the first N training pairs (CPU budgets)
    val_pairs: int | None = None
    time_budget_s: float | None = None  # stop after the epoch that passes this wall time
    # also end the epoch itself when the budget runs out (its batches so far count, then it is
    # validated and saved as usual): a fine-tune on a big drive or a loaded CPU, where one epoch
    # can take longer than the budget; single process only
    strict_budget: bool = False
    threads: int | None = None
    device: str | None = None  # None: cuda if available, else cpu
    name: str | None = None
    progress: bool = True
    extra_config: dict[str, Any] = field(default_factory=dict)
    # class balance (classification variants only; module doc of ``LossSpec``)
    # 0: plain loss; 0.5: inverse square-root frequency; 1: inverse
    class_weight_power: float = 0.0
    focal_gamma: float = 0.0  # 0: cross-entropy; > 0: focal loss (1 - p_t)^gamma
    inpaint_weight: float = 1.0  # weight of input-unknown cells relative to observed ones
    unknown_target_weight: float = 1.0  # weight of cells the target does not know (0: ignored)

    init: str | None = None  # start from this model file's weights (fine-tuning); same network


@dataclass(frozen=True)
class LossSpec:
    """How a classification loss weighs its cells, recorded in the checkpoint config.

    The targets are ~1% occupied over all cells (3% of the known ones), so a plain
    cross-entropy learns that "occupied" almost never pays and its argmax says "unknown" on most
    obstacles. Three levers, each 1 / 0 by default:

    - ``class_weights`` (free, unknown, occupied): ``(1 / f_c) ** power`` from the training
      targets' class frequencies ``f_c`` over all cells, normalised so that free = 1. ``power``
      0.5 (inverse square-root frequency) gave free 1, unknown 0.72, occupied 5.77 on session 2's
      data; 1 is plain inverse frequency.
    - ``focal_gamma``: focal loss ``-(1 - p_t)^gamma log p_t`` (Lin et al. 2017), which spends the
      gradient on the cells the model still gets wrong.
    - ``inpaint_weight``: cells unknown in the input count this much more than observed cells (the
      official code's ``ce_inpaint``): observed cells are copied through and teach little.
    - ``unknown_target_weight``: cells the target does not know count this much (0 = left out of
      the loss). The simulator's three views leave unknown what nobody could see, a thing worth
      learning; a real robot's motion ground truth (``bag.motion_truth``) leaves unknown whatever
      the drive happened not to pass, ~54% of each Intel Lab grid, and a model fine-tuned on it
      learns to leave that unknown (27.5% of the evaluation cells on the Intel test part, against
      a 15% target). Leaving those cells out teaches only what the truth knows.

    The loss is the weighted mean ``sum(w l) / sum(w)``, as ``F.cross_entropy(weight=...)``.
    """

    class_weights: tuple[float, float, float] = (1.0, 1.0, 1.0)
    focal_gamma: float = 0.0
    inpaint_weight: float = 1.0
    power: float = 0.0
    class_frequencies: tuple[float, float, float] | None = None
    unknown_target_weight: float = 1.0

    @property
    def plain(self) -> bool:
        return (
            self.class_weights == (1.0, 1.0, 1.0)
            and self.focal_gamma == 0.0
            and self.inpaint_weight == 1.0
            and self.unknown_target_weight == 1.0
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
        }

    @classmethod
    def from_config(cls, d: dict[str, Any] | None) -> "LossSpec":
        if not d:
            return cls()
        freq = d.get("class_frequencies")
        return cls(
            _triple(d["class_weights"]),
            float(d.get("focal_gamma", 0.0)),
            float(d.get("inpaint_weight", 1.0)),
            float(d.get("class_weight_power", 0.0)),
            None if freq is None else _triple(freq),
            float(d.get("unknown_target_weight", 1.0)),
        )


def _triple(values) -> tuple[float, float, float]:
    """Three floats, one per class (free, unknown, occupied), typed as such."""
    a, b, c = (float(v) for v in values)
    return a, b, c


def class_frequencies(targets) -> tuple[float, float, float]:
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
    return _triple(out)


def class_weights(frequencies, power: float) -> tuple[float, float, float]:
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
    return _triple(round(float(x), 6) for x in w)


def weighted_classification_loss(
    outputs: torch.Tensor,
    targets: torch.Tensor,
    unknown_in: torch.Tensor | None,
    spec: LossSpec,
    loss: str = "ce",
) -> torch.Tensor:
    """``loss`` ("ce" or "l1", the pix2pix term) of 3-class logits, cells weighted by ``spec``."""
    w = torch.as_tensor(spec.class_weights, dtype=outputs.dtype, device=outputs.device)[targets]
    if spec.inpaint_weight != 1.0 and unknown_in is not None:
        w = w * (1.0 + (spec.inpaint_weight - 1.0) * unknown_in.to(outputs.dtype))
    if spec.unknown_target_weight != 1.0:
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

    def __init__(self):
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
) -> torch.Tensor:
    """The discriminative loss (or pix2pix's L1 term) of raw outputs against encoded targets;
    classification losses are weighted by ``weighting`` when it is not plain."""
    if (
        weighting is not None
        and not weighting.plain
        and task == CLASSIFICATION
        and loss in ("ce", "l1")
    ):
        return weighted_classification_loss(outputs, targets, unknown_in, weighting, loss)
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


# --- distributed helpers (all no-ops in a single process) ---------------------------------


def _dist():
    return (
        torch.distributed
        if torch.distributed.is_available() and torch.distributed.is_initialized()
        else None
    )


def _rank() -> int:
    d = _dist()
    return d.get_rank() if d else 0


def _world() -> int:
    d = _dist()
    return d.get_world_size() if d else 1


def _all_sum(values: list[float] | np.ndarray, device) -> np.ndarray:
    t = torch.as_tensor(np.asarray(values, dtype=np.float64), device=device)
    d = _dist()
    if d:
        d.all_reduce(t)
    return t.cpu().numpy()


def average_gradients(module: nn.Module) -> None:
    d = _dist()
    if not d:
        return
    world = d.get_world_size()
    for p in module.parameters():
        if p.grad is not None:
            d.all_reduce(p.grad)
            p.grad /= world


def setup_distributed(device_kind: str) -> bool:
    """Join the ``torchrun`` process group when launched by it (WORLD_SIZE > 1)."""
    if int(os.environ.get("WORLD_SIZE", "1")) <= 1 or _dist():
        return False
    backend = "nccl" if device_kind == "cuda" else "gloo"
    torch.distributed.init_process_group(backend=backend)
    return True


# --- data ------------------------------------------------------------------------------------


def dataset_geometry(manifest: dict[str, Any], size: int) -> g.GridGeometry:
    geo = manifest.get("geometry")
    if isinstance(geo, dict) and {"size", "resolution"} <= set(geo):
        return g.GridGeometry(
            size=int(geo["size"]),
            resolution=float(geo["resolution"]),
            origin_x=float(geo.get("origin_x", 0.0)),
            origin_y=float(geo.get("origin_y", -geo["size"] * geo["resolution"] / 2)),
        )
    if size == g.PROXIMAL_GRID.size:
        return g.PROXIMAL_GRID
    return g.GridGeometry.from_extent(size, g.PROXIMAL_GRID.extent)


def load_pairs(
    directory, limit: int | None = None
) -> tuple[torch.Tensor, torch.Tensor, dict[str, Any]]:
    """(inputs, targets) int8 tensors (N, H, W) and a summary of the dataset for the config."""
    data = load_dataset(directory)
    manifest = read_manifest(directory)
    inputs, targets = data["inputs"], data["targets"]
    if inputs.shape != targets.shape or inputs.ndim != 3 or inputs.shape[1] != inputs.shape[2]:
        raise DatasetError(
            f"{directory}: inputs {inputs.shape} and targets {targets.shape} are not "
            f"matching stacks of square grids"
        )
    if limit is not None:
        inputs, targets = inputs[:limit], targets[:limit]
    summary = {
        "path": str(directory),
        "pairs": int(len(inputs)),
        "generator": manifest.get("generator"),
        "split": manifest.get("split"),
        "protocol": manifest.get("protocol") or manifest.get("sensor"),
    }
    summary["geometry"] = dataset_geometry(manifest, inputs.shape[1])
    return torch.from_numpy(inputs), torch.from_numpy(targets), summary


def epoch_batches(
    n: int, batch: int, epoch: int, seed: int, rank: int, world: int
) -> list[np.ndarray]:
    """This rank's shuffled batches of one epoch; every rank gets the same number of batches."""
    order = np.random.default_rng([seed, epoch]).permutation(n)
    per_rank = n // world
    mine = order[rank * per_rank : (rank + 1) * per_rank]
    return [mine[k : k + batch] for k in range(0, len(mine) - batch + 1, batch)] or [mine]


def make_batch(inputs, targets, idx, task, augment, rng, device):
    x, y = inputs[idx], targets[idx]
    if augment:
        flip = torch.from_numpy(rng.random(len(idx)) < 0.5)
        if flip.any():
            x, y = x.clone(), y.clone()
            x[flip] = mirror_left_right(x[flip])
            y[flip] = mirror_left_right(y[flip])
    x, y = x.to(device), y.to(device)
    return encode_inputs(x, task), encode_targets(y, task), x


# --- the loop --------------------------------------------------------------------------------


def _device(settings: TrainSettings) -> torch.device:
    if settings.device:
        return torch.device(settings.device)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


@torch.inference_mode()
def validate(
    model, inputs, targets, spec, batch, device, weighting: LossSpec | None = None
) -> dict[str, float]:
    """Validation loss (the discriminative / L1 term) and the table figures on this rank's
    share."""
    model.eval()
    n = len(inputs)
    rank, world = _rank(), _world()
    idx_all = np.arange(rank, n, world)
    loss_sum, cells = 0.0, 0.0
    cm_e = np.zeros((3, 3), np.int64)
    for k in range(0, len(idx_all), batch):
        idx = idx_all[k : k + batch]
        x, y, raw = make_batch(inputs, targets, idx, spec.task, False, None, device)
        out = model(x)
        loss_sum += float(
            reconstruction_loss(
                out, y, spec.loss if not spec.gan else "l1", spec.task, weighting, raw == 0
            )
        ) * len(idx)
        cells += len(idx)
        pred, _, _ = decode_outputs(out, spec.task)
        in_cls = torch.as_tensor(M.count_classes_np(raw.cpu().numpy()))
        tg_cls = torch.as_tensor(M.count_classes_np(targets[idx].numpy()))
        mask = M.cell_masks(in_cls, tg_cls)["evaluation"]
        cm_e += M.confusion(tg_cls, pred.cpu(), mask)
    tot = _all_sum([loss_sum, cells, *cm_e.ravel().tolist()], device)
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


def _machine() -> str:
    return f"{platform.machine()} {platform.processor() or ''} {os.cpu_count()} cpus".strip()


def train(
    settings: TrainSettings,
    train_dir,
    val_dir,
    out_dir,
    resume: bool = False,
    on_epoch: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Train ``settings.variant``; see the module doc for what lands in ``out_dir``."""
    spec = get_variant(settings.variant)
    batch = settings.batch or spec.batch
    lr = settings.lr or (2e-4 if spec.gan else 1e-3)
    device = _device(settings)
    if settings.threads:
        torch.set_num_threads(settings.threads)
    distributed = setup_distributed(device.type)
    rank, world = _rank(), _world()
    if device.type == "cuda" and distributed:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
        torch.cuda.set_device(device)
    main_rank = rank == 0
    out_dir = Path(out_dir)
    if main_rank:
        out_dir.mkdir(parents=True, exist_ok=True)

    tr_in, tr_tg, tr_summary = load_pairs(train_dir, settings.max_pairs)
    va_in, va_tg, va_summary = load_pairs(val_dir, settings.val_pairs)
    geometry = tr_summary.pop("geometry")
    if not va_summary.pop("geometry").matches(geometry):
        raise DatasetError(f"{val_dir} has another grid geometry than {train_dir}")

    weighting = LossSpec()
    if spec.task == CLASSIFICATION and (
        settings.class_weight_power
        or settings.focal_gamma
        or settings.inpaint_weight != 1.0
        or settings.unknown_target_weight != 1.0
    ):
        freq = class_frequencies(tr_tg)
        weighting = LossSpec(
            class_weights(freq, settings.class_weight_power),
            float(settings.focal_gamma),
            float(settings.inpaint_weight),
            float(settings.class_weight_power),
            _triple(round(f, 6) for f in freq),
            float(settings.unknown_target_weight),
        )
        if main_rank:
            print(
                "class frequencies free/unknown/occupied "
                f"{', '.join(f'{100 * f:.2f}%' for f in freq)}; "
                f"weights {', '.join(f'{w:.3g}' for w in weighting.class_weights)}; focal gamma "
                f"{weighting.focal_gamma:g}; inpaint weight {weighting.inpaint_weight:g}; "
                "target-unknown "
                f"weight {weighting.unknown_target_weight:g}",
                flush=True,
            )

    torch.manual_seed(settings.seed)
    training_info = {
        "loss": weighting.to_config(),
        "variant": spec.name,
        "data": tr_summary,
        "val": va_summary,
        "batch": batch,
        "lr": lr,
        "seed": settings.seed,
        "augment": settings.augment,
        "device": device.type,
        "world_size": world,
        "threads": settings.threads or torch.get_num_threads(),
        "machine": _machine(),
        **settings.extra_config,
    }
    model, config = build_model(
        spec.name,
        width=settings.width,
        pool=settings.pool,
        geometry=geometry,
        name=settings.name or spec.name,
        training=training_info,
    )
    model.to(device)
    disc: PatchDiscriminator | None = None
    gan_loss: GANLoss | None = None
    opt_d: torch.optim.Adam | None = None
    if spec.gan:
        # as wide as the generator: at width 8 the 70x70 PatchGAN already costs more than the
        # pooled generator per map on a CPU
        disc = PatchDiscriminator(2 * spec.channels, width=max(8, settings.width)).to(device)
        config["training"]["discriminator"] = disc.describe()
        gan_loss = GANLoss().to(device)
        opt_d = torch.optim.Adam(disc.parameters(), lr=lr, betas=(0.5, 0.999))
    opt = torch.optim.Adam(
        model.parameters(), lr=lr, betas=(0.5, 0.999) if spec.gan else (0.9, 0.999)
    )
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, factor=settings.lr_factor, patience=settings.lr_patience
    )

    state: dict[str, Any] = {
        "epoch": 0,
        "best_val": math.inf,
        "best_epoch": 0,
        "bad_epochs": 0,
        "history": [],
        "seconds": 0.0,
    }
    last_path, best_path = out_dir / "last.pt", out_dir / "best.pt"
    if resume and last_path.exists():
        payload = read_checkpoint(last_path)
        saved = payload["config"]
        if saved["network"] != config["network"] or saved["variant"] != spec.name:
            raise CheckpointError(
                f"{last_path} was trained as {saved['variant']} {saved['network']}, "
                f"not {spec.name} {config['network']}: use another --out"
            )
        model.load_state_dict(payload["state_dict"])
        extra = payload["extra"]
        opt.load_state_dict(extra["optimizer"])
        sched.load_state_dict(extra["scheduler"])
        if disc is not None and opt_d is not None:
            disc.load_state_dict(extra["discriminator"])
            opt_d.load_state_dict(extra["optimizer_d"])
        state = json.loads(extra["state_json"])
    elif settings.init:
        # fine-tuning: the weights of a trained model, fresh optimiser and schedule
        payload = read_checkpoint(settings.init)
        saved = payload["config"]
        if saved.get("network") != config["network"] or saved.get("variant") != spec.name:
            raise CheckpointError(
                f"--init {settings.init} is a {saved.get('variant')} {saved.get('network')}, "
                f"not the {spec.name} {config['network']} being trained"
            )
        model.load_state_dict(payload["state_dict"])
        config["training"]["init"] = {
            "path": str(settings.init),
            "name": saved.get("name"),
            "data": saved.get("training", {}).get("data"),
        }

    net = model
    if distributed:
        net = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )

    started = time.monotonic() - state["seconds"]
    stop_reason = "epochs"
    for epoch in range(state["epoch"] + 1, settings.epochs + 1):
        net.train()
        batches = epoch_batches(len(tr_in), batch, epoch, settings.seed, rank, world)
        rng = np.random.default_rng([settings.seed, epoch, rank, 1])
        t0 = time.monotonic()
        loss_sum, seen = 0.0, 0
        bar = None
        if settings.progress and main_rank:
            from tqdm import tqdm

            bar = tqdm(
                total=len(batches) * len(batches[0]) * world,
                desc=f"{spec.name} epoch {epoch}",
                unit="map",
                dynamic_ncols=True,
                leave=False,
                # a log file gets few lines
                mininterval=0.5 if sys.stderr.isatty() else 30.0,
            )
        for idx in batches:
            x, y, raw = make_batch(tr_in, tr_tg, idx, spec.task, settings.augment, rng, device)
            unknown_in = raw == 0
            out = net(x)
            if spec.gan:
                # made with spec.gan
                assert disc is not None and gan_loss is not None and opt_d is not None
                probs = output_probs(out, spec.task)
                real = (
                    y
                    if spec.task != CLASSIFICATION
                    else F.one_hot(y, 3).permute(0, 3, 1, 2).float()
                )
                opt_d.zero_grad(set_to_none=True)
                d_loss = 0.5 * (
                    gan_loss(disc(torch.cat([x, real], 1)), True)
                    + gan_loss(disc(torch.cat([x, probs.detach()], 1)), False)
                )
                d_loss.backward()
                average_gradients(disc)  # the discriminator is not DDP-wrapped: it runs 3x a step
                opt_d.step()
                opt.zero_grad(set_to_none=True)
                l1 = reconstruction_loss(out, y, "l1", spec.task, weighting, unknown_in)
                loss = gan_loss(disc(torch.cat([x, probs], 1)), True) + GAN_L1_WEIGHT * l1
                loss.backward()
                opt.step()
                reported = float(l1.detach())
            else:
                loss = reconstruction_loss(out, y, spec.loss, spec.task, weighting, unknown_in)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                reported = float(loss.detach())
            loss_sum += reported * len(idx)
            seen += len(idx)
            if bar is not None:
                bar.update(len(idx) * world)
                bar.set_postfix(
                    loss=f"{loss_sum / seen:.4f}",
                    maps_s=f"{seen * world / max(time.monotonic() - t0, 1e-9):.1f}",
                )
            if (
                settings.strict_budget
                and world == 1
                and settings.time_budget_s is not None
                and time.monotonic() - started >= settings.time_budget_s
            ):
                break
        if bar is not None:
            bar.close()
        train_loss = float(
            _all_sum([loss_sum, seen], device)[0] / max(_all_sum([seen], device)[0], 1)
        )
        val = validate(model, va_in, va_tg, spec, max(batch, 8), device, weighting)
        sched.step(val["val_loss"])
        dt = time.monotonic() - t0
        state["seconds"] = time.monotonic() - started
        row = {
            "epoch": epoch,
            "train_loss": train_loss,
            **val,
            "lr": opt.param_groups[0]["lr"],
            "seconds": round(state["seconds"], 1),
            "pairs_per_s": round(seen * world / dt, 2),
        }
        state["history"].append(row)
        state["epoch"] = epoch
        improved = val["val_loss"] < state["best_val"] * (1 - 1e-4)
        if improved:
            state.update(best_val=val["val_loss"], best_epoch=epoch, bad_epochs=0)
        else:
            state["bad_epochs"] += 1
        if main_rank:
            config["training"].update(
                epochs_trained=epoch,
                best_epoch=state["best_epoch"],
                best_val_loss=state["best_val"],
                seconds=round(state["seconds"], 1),
                best_val_figures={
                    k: v
                    for k, v in state["history"][state["best_epoch"] - 1].items()
                    if k.startswith("val_")
                },
            )
            if improved:
                save_checkpoint(best_path, model, config, extra={"epoch": epoch})
            extra = {
                "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(),
                "state_json": json.dumps(state),
            }
            if disc is not None and opt_d is not None:
                extra["discriminator"] = disc.state_dict()
                extra["optimizer_d"] = opt_d.state_dict()
            save_checkpoint(last_path, model, config, extra=extra)
            write_log(out_dir, state["history"])
            print(
                f"{spec.name} epoch {epoch}: train {train_loss:.4f} val {val['val_loss']:.4f} "
                f"occ F1 {100 * val['val_occupied_f1']:.1f}% lr {row['lr']:.2g} "
                f"{row['pairs_per_s']:.1f} maps/s",
                flush=True,
            )
            if on_epoch:
                on_epoch(row)
        if state["bad_epochs"] >= settings.patience:
            stop_reason = "early stopping"
            break
        if settings.time_budget_s is not None and state["seconds"] >= settings.time_budget_s:
            stop_reason = "time budget"
            break
    if distributed:
        torch.distributed.barrier()
    return {
        "history": state["history"],
        "best_epoch": state["best_epoch"],
        "best_val_loss": state["best_val"],
        "stop_reason": stop_reason,
        "best_path": str(best_path),
        "last_path": str(last_path),
        "seconds": state["seconds"],
    }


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


def settings_dict(settings: TrainSettings) -> dict[str, Any]:
    return asdict(settings)
