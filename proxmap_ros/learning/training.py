"""Training as one function for every variant, on CPU, CUDA or under ``torchrun`` (DDP).

``train(settings, train_dir, val_dir, out_dir)`` returns the history and the best epoch. In
``out_dir`` it keeps:

- ``last.pt``   everything needed to resume (weights, optimisers, scheduler, early-stopping state,
                history); rewritten atomically after every epoch, so ``resume=True`` continues
                exactly where a killed run stopped
- ``best.pt``   the model file (generator weights + config), from the epoch with the lowest
                validation loss; this is what ships as ``models/<name>.pt``
- ``log.csv``   one row per epoch; ``loss.png`` the curves

The pieces live beside it: ``pairs`` loads the data and cuts the batches, ``losses`` holds the
loss terms and their class balance, ``distributed`` the collective calls. The paper's protocol:
Adam, early stopping on the validation loss, vertical-flip (left/right mirror) augmentation, a
fixed seed; pix2pix with lambda = 100 and Adam(2e-4, beta1 = 0.5) for the GANs.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from ..data.shards import DatasetError, dataset_dirs
from .checkpoint import CheckpointError, read_checkpoint, save_checkpoint
from .distributed import all_sum, average_gradients, rank, setup_distributed, world_size
from .losses import (
    GANLoss,
    LossSpec,
    balanced_loss_spec,
    mixed_class_frequencies,
    reconstruction_loss,
)
from .pairs import PairSet, epoch_batches, load_mix, make_batch
from .train_log import write_log
from .validation import device_for, machine, validate  # noqa: F401  (homed in learning.validation)
from .unet import PatchDiscriminator
from .variants import (
    CLASSIFICATION,
    GAN_L1_WEIGHT,
    Variant,
    build_model,
    get_variant,
    output_probs,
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
    seen_unknown_weight: float = 0.0  # of those a view saw, where the pairs say (LossSpec)

    init: str | None = None  # start from this model file's weights (fine-tuning); same network
    # several training sets: their mix weights (sampling shares once normalised; pairs.load_mix),
    # None: every pair as often as any other
    mix: tuple[float, ...] | None = None


def _weighting(settings: TrainSettings, spec: Variant, pairs: PairSet) -> LossSpec:
    """The class balance ``settings`` ask for (classification only), told on the console. With
    seen masks the target-unknown cells a view saw weigh apart (``LossSpec``); on a mix, the
    class frequencies are those of the mix as sampled."""
    has_seen = pairs.seen is not None
    if spec.task != CLASSIFICATION or not (
        settings.class_weight_power
        or settings.focal_gamma
        or settings.inpaint_weight != 1.0
        or settings.unknown_target_weight != 1.0
        or has_seen
    ):
        return LossSpec()
    weighting = balanced_loss_spec(
        pairs.targets,
        settings.class_weight_power,
        settings.focal_gamma,
        settings.inpaint_weight,
        settings.unknown_target_weight,
        settings.seen_unknown_weight if has_seen else None,
        None
        if len(pairs.sizes) == 1
        else mixed_class_frequencies(pairs.targets, pairs.sizes, pairs.shares),
    )
    seen = weighting.seen_unknown_weight
    if rank() == 0:
        freq = weighting.class_frequencies or (0.0, 0.0, 0.0)
        print(
            "class frequencies free/unknown/occupied "
            f"{', '.join(f'{100 * f:.2f}%' for f in freq)}; "
            f"weights {', '.join(f'{w:.3g}' for w in weighting.class_weights)}; focal gamma "
            f"{weighting.focal_gamma:g}; inpaint weight {weighting.inpaint_weight:g}; "
            f"target-unknown weight {weighting.unknown_target_weight:g}"
            + ("" if seen is None else f" where no view saw, {seen:g} where one did"),
            flush=True,
        )
    return weighting


class _Nets:
    """The networks and optimisers of one run: the generator (or discriminative network), and
    for a GAN variant its PatchGAN discriminator with its own optimiser."""

    def __init__(
        self,
        model: nn.Module,
        spec: Variant,
        settings: TrainSettings,
        lr: float,
        device: torch.device,
    ) -> None:
        self.model = model
        self.disc: PatchDiscriminator | None = None
        self.gan_loss: GANLoss | None = None
        self.opt_d: torch.optim.Adam | None = None
        if spec.gan:
            # as wide as the generator: at width 8 the 70x70 PatchGAN already costs more than the
            # pooled generator per map on a CPU
            self.disc = PatchDiscriminator(2 * spec.channels, width=max(8, settings.width))
            self.disc.to(device)
            self.gan_loss = GANLoss().to(device)
            self.opt_d = torch.optim.Adam(self.disc.parameters(), lr=lr, betas=(0.5, 0.999))
        self.opt = torch.optim.Adam(
            model.parameters(), lr=lr, betas=(0.5, 0.999) if spec.gan else (0.9, 0.999)
        )
        self.sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
            self.opt, factor=settings.lr_factor, patience=settings.lr_patience
        )

    def resume_state(self) -> dict[str, Any]:
        """What ``last.pt`` keeps besides the weights, so that a resumed run goes on exactly."""
        extra: dict[str, Any] = {
            "optimizer": self.opt.state_dict(),
            "scheduler": self.sched.state_dict(),
        }
        if self.disc is not None and self.opt_d is not None:
            extra["discriminator"] = self.disc.state_dict()
            extra["optimizer_d"] = self.opt_d.state_dict()
        return extra

    def load_resume_state(self, extra: dict[str, Any]) -> None:
        self.opt.load_state_dict(extra["optimizer"])
        self.sched.load_state_dict(extra["scheduler"])
        if self.disc is not None and self.opt_d is not None:
            self.disc.load_state_dict(extra["discriminator"])
            self.opt_d.load_state_dict(extra["optimizer_d"])

    def step(
        self,
        net: nn.Module,
        spec: Variant,
        x: torch.Tensor,
        y: torch.Tensor,
        weighting: LossSpec,
        unknown_in: torch.Tensor,
        seen: torch.Tensor | None = None,
    ) -> float:
        """One optimiser step on a batch; the loss reported for it (pix2pix: the L1 term)."""
        out = net(x)
        if self.disc is None or self.gan_loss is None or self.opt_d is None:
            loss = reconstruction_loss(out, y, spec.loss, spec.task, weighting, unknown_in, seen)
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            return float(loss.detach())
        disc, gan_loss = self.disc, self.gan_loss
        probs = output_probs(out, spec.task)
        real = y if spec.task != CLASSIFICATION else F.one_hot(y, 3).permute(0, 3, 1, 2).float()
        self.opt_d.zero_grad(set_to_none=True)
        d_loss = 0.5 * (
            gan_loss(disc(torch.cat([x, real], 1)), True)
            + gan_loss(disc(torch.cat([x, probs.detach()], 1)), False)
        )
        d_loss.backward()
        average_gradients(disc)  # the discriminator is not DDP-wrapped: it runs 3x a step
        self.opt_d.step()
        self.opt.zero_grad(set_to_none=True)
        l1 = reconstruction_loss(out, y, "l1", spec.task, weighting, unknown_in, seen)
        loss = gan_loss(disc(torch.cat([x, probs], 1)), True) + GAN_L1_WEIGHT * l1
        loss.backward()
        self.opt.step()
        return float(l1.detach())


def _start_from(
    settings: TrainSettings,
    spec: Variant,
    config: dict[str, Any],
    nets: _Nets,
    last_path: Path,
    resume: bool,
) -> dict[str, Any] | None:
    """Load ``last.pt`` (resume: the saved loop state is returned) or the ``--init`` model's
    weights (fine-tuning: fresh optimisers and schedule, ``None``)."""
    if resume and last_path.exists():
        payload = read_checkpoint(last_path)
        saved = payload["config"]
        if saved["network"] != config["network"] or saved["variant"] != spec.name:
            raise CheckpointError(
                f"{last_path} was trained as {saved['variant']} {saved['network']}, "
                f"not {spec.name} {config['network']}: use another --out"
            )
        mixes = [c.get("training", {}).get("mix", {}).get("shares") for c in (saved, config)]
        if mixes[0] != mixes[1]:
            raise CheckpointError(
                f"{last_path} was trained on the mix {mixes[0]}, not {mixes[1]}: resume with "
                "the same datasets and weights, or use another --out"
            )
        nets.model.load_state_dict(payload["state_dict"])
        nets.load_resume_state(payload["extra"])
        state: dict[str, Any] = json.loads(payload["extra"]["state_json"])
        return state
    if settings.init:
        payload = read_checkpoint(settings.init)
        saved = payload["config"]
        if saved.get("network") != config["network"] or saved.get("variant") != spec.name:
            raise CheckpointError(
                f"--init {settings.init} is a {saved.get('variant')} {saved.get('network')}, "
                f"not the {spec.name} {config['network']} being trained"
            )
        nets.model.load_state_dict(payload["state_dict"])
        config["training"]["init"] = {
            "path": str(settings.init),
            "name": saved.get("name"),
            "data": saved.get("training", {}).get("data"),
        }
    return None


def _progress(settings: TrainSettings, total: int, desc: str) -> Any:
    """A tqdm bar on the main rank when asked for, else None."""
    if not settings.progress or rank() != 0:
        return None
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc=desc,
        unit="map",
        dynamic_ncols=True,
        leave=False,
        mininterval=0.5 if sys.stderr.isatty() else 30.0,  # a log file gets few lines
    )


def train(
    settings: TrainSettings,
    train_dir: str | Path | Sequence[str | Path],
    val_dir: str | Path | Sequence[str | Path],
    out_dir: str | Path,
    resume: bool = False,
    on_epoch: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Train ``settings.variant``; see the module doc for what lands in ``out_dir``. Several
    training directories are a mix (``settings.mix``, ``pairs.load_mix``); several validation
    directories are pooled."""
    spec = get_variant(settings.variant)
    batch = settings.batch or spec.batch
    lr = settings.lr or (2e-4 if spec.gan else 1e-3)
    device = device_for(settings.device)
    if settings.threads:
        torch.set_num_threads(settings.threads)
    distributed = setup_distributed(device.type)
    my_rank, world = rank(), world_size()
    if device.type == "cuda" and distributed:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
        torch.cuda.set_device(device)
    main_rank = my_rank == 0
    out_dir = Path(out_dir)
    if main_rank:
        out_dir.mkdir(parents=True, exist_ok=True)

    train_dirs, val_dirs = dataset_dirs(train_dir), dataset_dirs(val_dir)
    try:  # load_mix refuses mix weights that do not fit the datasets (pairs.mix_shares)
        tr = load_mix(train_dirs, settings.mix, settings.max_pairs)
        va = load_mix(val_dirs, None, settings.val_pairs)
    except ValueError as err:
        raise DatasetError(str(err)) from err
    tr_in, tr_tg, tr_summary = tr.inputs, tr.targets, tr.summary
    va_in, va_tg, va_summary = va.inputs, va.targets, va.summary
    geometry = tr_summary.pop("geometry")
    if not va_summary.pop("geometry").matches(geometry):
        raise DatasetError(f"{val_dir} has another grid geometry than {train_dir}")
    if len(val_dirs) == 1:
        va_summary.pop("sources", None)  # one validation set: its summary says it all
    if len(train_dirs) == 1:
        tr_summary.pop("sources", None)
    weighting = _weighting(settings, spec, tr)
    mix_info = None
    if len(train_dirs) > 1:
        mix_info = {
            "weights": None if settings.mix is None else [float(w) for w in settings.mix],
            "shares": list(tr.shares),
            "how": "each epoch draws sum(pairs) pairs, shares[k] of them from source k (each "
            "source reshuffled pass after pass), shuffled together (learning.pairs.mix_order); "
            "target-unknown cells: a simulator pair's count as unseen, a bag pair's as its seen "
            "mask says",
        }
        if rank() == 0:
            print(
                "training mix: "
                + ", ".join(
                    f"{s['path']} ({s['kind']}, {s['pairs']} pairs) {100 * s['share']:.0f}%"
                    for s in tr_summary["sources"]
                ),
                flush=True,
            )

    torch.manual_seed(settings.seed)
    training_info = {
        "loss": weighting.to_config(),
        "variant": spec.name,
        "data": tr_summary,
        **({} if mix_info is None else {"mix": mix_info}),
        "val": va_summary,
        "batch": batch,
        "lr": lr,
        "seed": settings.seed,
        "augment": settings.augment,
        "device": device.type,
        "world_size": world,
        "threads": settings.threads or torch.get_num_threads(),
        "machine": machine(),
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
    nets = _Nets(model, spec, settings, lr, device)
    if nets.disc is not None:
        config["training"]["discriminator"] = nets.disc.describe()

    last_path, best_path = out_dir / "last.pt", out_dir / "best.pt"
    state = _start_from(settings, spec, config, nets, last_path, resume) or {
        "epoch": 0,
        "best_val": math.inf,
        "best_epoch": 0,
        "bad_epochs": 0,
        "history": [],
        "seconds": 0.0,
    }
    net: nn.Module = model
    if distributed:
        net = nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None
        )

    started = time.monotonic() - state["seconds"]
    stop_reason = "epochs"
    for epoch in range(state["epoch"] + 1, settings.epochs + 1):
        net.train()
        batches = epoch_batches(
            len(tr_in), batch, epoch, settings.seed, my_rank, world, tr.sizes, tr.shares
        )
        rng = np.random.default_rng([settings.seed, epoch, my_rank, 1])
        t0 = time.monotonic()
        loss_sum, seen = 0.0, 0
        bar = _progress(
            settings, len(batches) * len(batches[0]) * world, f"{spec.name} epoch {epoch}"
        )
        for idx in batches:
            x, y, raw, seen_b = make_batch(
                tr_in, tr_tg, idx, spec.task, settings.augment, rng, device, tr.seen
            )
            loss_sum += nets.step(net, spec, x, y, weighting, raw == 0, seen_b) * len(idx)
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
            all_sum([loss_sum, seen], device)[0] / max(all_sum([seen], device)[0], 1)
        )
        val = validate(model, va_in, va_tg, spec, max(batch, 8), device, weighting, va.seen)
        nets.sched.step(val["val_loss"])
        dt = time.monotonic() - t0
        state["seconds"] = time.monotonic() - started
        row = {
            "epoch": epoch,
            "train_loss": train_loss,
            **val,
            "lr": nets.opt.param_groups[0]["lr"],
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
            extra = {**nets.resume_state(), "state_json": json.dumps(state)}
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
        # the pairs said what no view could see (bag seen masks, or a mix of bags and the
        # simulator): the calibration objective then weighs both protocols
        "seen_masks": tr.seen is not None,
    }
