"""``proxmap train``: train ProxMaP or one of the paper's variants on a dataset directory.

Runs on CPU (``--threads``), on CUDA when present, and under ``torchrun --nproc_per_node N
-m proxmap_ros.cli.main train ...`` as DistributedDataParallel (gloo on CPU, NCCL on GPUs).

Several ``--data`` directories train on a mix: the simulator's pairs and real drives' motion
truth, each drawn with its ``--mix`` share (``learning.pairs.load_mix``); the model file records
every source, its share and, for real drives, each bag by sha256 with the split it went into.
"""

from __future__ import annotations

import argparse
import os
import shutil
from pathlib import Path

from . import CliError

HELP = "train a model variant (ProxMaP, Reg-UNet MSE/BCE, Class-GAN, Reg-GAN, Wei et al.)"

VARIANT_NAMES = ("proxmap", "reg-mse", "reg-bce", "class-gan", "reg-gan", "wei")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--variant",
        choices=VARIANT_NAMES,
        default="proxmap",
        help="model variant (default: proxmap = 3-class UNet with cross-entropy)",
    )
    parser.add_argument(
        "--data",
        required=True,
        type=Path,
        nargs="+",
        help="training dataset directories (a proxmap bag-dataset folder: its train/); several "
        "are a mix, drawn by --mix",
    )
    parser.add_argument(
        "--mix",
        type=float,
        nargs="+",
        default=None,
        metavar="W",
        help="with several --data: each one's mix weight, the share of every epoch's draws it "
        "gives (normalised to sum 1; default: in proportion to their pairs)",
    )
    parser.add_argument(
        "--val",
        type=Path,
        nargs="+",
        help="validation dataset directories, pooled (default: the val/ of every "
        "proxmap bag-dataset folder in --data)",
    )
    parser.add_argument(
        "--init",
        type=Path,
        help="fine-tune: start from this model file's weights (its variant, "
        "width and pool are used)",
    )
    parser.add_argument(
        "--out",
        required=True,
        type=Path,
        help="run directory: last.pt (resume), best.pt (model file), log.csv, loss.png",
    )
    parser.add_argument(
        "--epochs", type=int, default=300, help="maximum epochs (default: 300, the paper's)"
    )
    parser.add_argument(
        "--batch",
        type=int,
        default=None,
        help="batch size (default: the paper's, 16; 4 for the GANs)",
    )
    parser.add_argument(
        "--width", type=int, default=8, help="UNet base width (default: 8; the paper: 64)"
    )
    parser.add_argument(
        "--pool",
        type=int,
        choices=(1, 2, 4),
        default=2,
        help="run the UNet on a pool x pool averaged grid (default: 2, i.e. 128 x 128)",
    )
    parser.add_argument(
        "--lr", type=float, default=None, help="Adam learning rate (default: 1e-3; 2e-4 GANs)"
    )
    parser.add_argument(
        "--patience",
        type=int,
        default=8,
        help="early stopping: epochs without a better validation loss (default: 8)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--threads", type=int, default=None, help="torch CPU threads (default: torch's)"
    )
    parser.add_argument(
        "--device", default=None, help="cpu, cuda, cuda:1 ... (default: cuda if present)"
    )
    parser.add_argument(
        "--max-pairs", type=int, default=None, help="use only the first N training pairs"
    )
    parser.add_argument(
        "--val-pairs", type=int, default=None, help="use only the first N validation pairs"
    )
    parser.add_argument(
        "--time-budget",
        type=float,
        default=None,
        metavar="MIN",
        help="stop after the epoch that passes MIN minutes of training (resumable)",
    )
    parser.add_argument(
        "--strict-budget",
        action="store_true",
        help="with --time-budget: also cut the epoch that runs out of time (what it trained so "
        "far is "
        "validated and kept); for fine-tunes on a big drive or a loaded CPU",
    )
    parser.add_argument(
        "--no-augment", action="store_true", help="no left/right mirror augmentation"
    )
    parser.add_argument(
        "--name", default=None, help="model name stored in the file (default: the variant)"
    )
    parser.add_argument(
        "--export",
        type=Path,
        default=None,
        help="copy the best model file here when training ends (e.g. into models/)",
    )
    parser.add_argument(
        "--class-weights",
        type=float,
        default=0.0,
        metavar="POWER",
        help="class-balanced loss: weights (1/frequency)^POWER from the training targets, "
        "free = 1 (0: plain loss, the default; 0.5: inverse square root; 1: inverse)",
    )
    parser.add_argument(
        "--focal",
        type=float,
        default=0.0,
        metavar="GAMMA",
        help="focal loss with this gamma instead of cross-entropy (default 0: cross-entropy)",
    )
    parser.add_argument(
        "--inpaint-weight",
        type=float,
        default=1.0,
        help="weight of input-unknown cells relative to observed ones (default 1)",
    )
    parser.add_argument(
        "--unknown-target-weight",
        type=float,
        default=None,
        metavar="W",
        help="weight of cells the target does not know (0: left out of the loss); on a "
        "proxmap bag-dataset, of those no view could see (those a view saw are left out). "
        "Default: the bag dataset's (proxmap_ros.bag.dataset.UNSEEN_UNKNOWN_WEIGHT; 0 on "
        "bag datasets without seen masks), else 1 (classification variants)",
    )
    parser.add_argument(
        "--no-calibrate",
        action="store_true",
        help="keep the argmax: do not choose decision thresholds on --val after training "
        "(proxmap_ros.learning.calibration; classification variants only)",
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue the run in --out from last.pt"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def default_unknown_target_weight(data: Path | list[Path], variant: str) -> float:
    """For a classification variant on ``proxmap bag-dataset`` pairs: ``UNSEEN_UNKNOWN_WEIGHT``
    on the cells no view could see where its pairs carry seen masks, else 0 (``LossSpec`` says
    why); 1 elsewhere. On a mix with the simulator's pairs, whose unknown cells are all unseen
    (``learning.pairs``), ``UNSEEN_UNKNOWN_WEIGHT``: a bag set without masks counts as seen
    everywhere there, so its unknown cells still leave the loss."""
    from ..bag.dataset import GENERATOR, UNSEEN_UNKNOWN_WEIGHT
    from ..data.shards import dataset_dirs, read_manifest
    from ..learning.variants import CLASSIFICATION, get_variant

    if get_variant(variant).task != CLASSIFICATION:
        return 1.0
    manifests = [read_manifest(d) for d in dataset_dirs(data)]
    bags = [m for m in manifests if m.get("generator") == GENERATOR]
    if not bags:
        return 1.0
    if len(bags) == len(manifests) and not any(m.get("seen_mask") for m in bags):
        return 0.0
    return UNSEEN_UNKNOWN_WEIGHT


def _expand(args: argparse.Namespace) -> None:
    """``--data`` bag-dataset folders -> their train/ (and their val/ as ``--val`` when none is
    given); checks the mix weights."""
    data, val = [], []
    for d in args.data:
        if (d / "train" / "manifest.json").is_file():
            data.append(d / "train")
            if (d / "val" / "manifest.json").is_file():
                val.append(d / "val")
        else:
            data.append(d)
    if args.val is None:
        if not val or len(val) != len(args.data):
            plain = [str(d) for d in args.data if not (d / "val" / "manifest.json").is_file()]
            raise CliError(
                f"--val is needed: {', '.join(plain)} is not a bag-dataset folder with train/ "
                "and val/"
            )
        args.val = val
    args.data = data
    if args.mix is not None:
        if len(args.mix) != len(args.data):
            raise CliError(
                f"--mix gives {len(args.mix)} weights for {len(args.data)} --data directories"
            )
        if any(not (w >= 0) for w in args.mix) or not sum(args.mix) > 0:
            raise CliError(f"--mix weights must be >= 0 with a positive sum, got {args.mix}")


def main(args: argparse.Namespace) -> int:
    from ..learning.training import TrainSettings, train

    _expand(args)
    if args.init is not None:
        from ..learning.checkpoint import read_checkpoint

        if not args.init.is_file():
            raise CliError(f"--init '{args.init}' does not exist")
        network = read_checkpoint(args.init)["config"].get("network", {})
        args.width, args.pool = (
            int(network.get("width", args.width)),
            int(network.get("pool", args.pool)),
        )

    for flag in ("epochs", "width"):
        if getattr(args, flag) < 1:
            raise CliError(f"--{flag} must be at least 1")
    if args.batch is not None and args.batch < 1:
        raise CliError("--batch must be at least 1")
    if args.class_weights < 0 or args.focal < 0 or args.inpaint_weight <= 0:
        raise CliError("--class-weights and --focal must be at least 0, --inpaint-weight positive")
    if args.unknown_target_weight is not None and not 0 <= args.unknown_target_weight <= 1e6:
        raise CliError(
            f"--unknown-target-weight must be at least 0, got {args.unknown_target_weight}"
        )
    for flag in ("data", "val"):
        for d in getattr(args, flag):
            if not (d / "manifest.json").is_file():
                raise CliError(f"--{flag} {d} is not a dataset directory (no manifest.json)")
    if args.unknown_target_weight is None:
        from ..data.shards import read_manifest

        args.unknown_target_weight = default_unknown_target_weight(args.data, args.variant)
        for d in args.data:
            if read_manifest(d).get("seen_mask"):
                print(
                    f"{d} is motion ground truth from bags: cells it does not know weigh "
                    f"{args.unknown_target_weight:g} where no view could see them, 0 where one "
                    "did (--unknown-target-weight)"
                )
            elif args.unknown_target_weight == 0:
                print(
                    f"{d} is motion ground truth from bags (without seen masks: written "
                    "before them): cells it does not know are left out of the loss "
                    f"(--unknown-target-weight {args.unknown_target_weight:g}; pass 1 to keep "
                    "them)"
                )
    if (args.out / "last.pt").exists() and not args.resume:
        raise CliError(
            f"{args.out} already holds a training run: pass --resume to continue it "
            f"or choose another --out"
        )
    settings = TrainSettings(
        variant=args.variant,
        epochs=args.epochs,
        batch=args.batch,
        width=args.width,
        pool=args.pool,
        lr=args.lr,
        seed=args.seed,
        patience=args.patience,
        augment=not args.no_augment,
        max_pairs=args.max_pairs,
        val_pairs=args.val_pairs,
        time_budget_s=None if args.time_budget is None else 60.0 * args.time_budget,
        strict_budget=args.strict_budget,
        threads=args.threads,
        device=args.device,
        name=args.name,
        progress=not args.quiet,
        init=str(args.init) if args.init else None,
        class_weight_power=args.class_weights,
        focal_gamma=args.focal,
        inpaint_weight=args.inpaint_weight,
        unknown_target_weight=args.unknown_target_weight,
        mix=None if args.mix is None else tuple(args.mix),
    )
    result = train(settings, args.data, args.val, args.out, resume=args.resume)
    if int(os.environ.get("RANK", "0")) != 0:
        return 0  # under torchrun only rank 0 reports and exports
    best = Path(result["best_path"])
    if best.exists() and not args.no_calibrate and args.variant in ("proxmap", "class-gan"):
        from ..learning.calibration import calibrate

        # a loss that ignores what the target does not know cannot learn "unknown": its rule is
        # chosen on the known cells alone (free and occupied F1), not on the unknown F1 as well.
        # Pairs that say what no view could see teach "unknown" where nothing can be known: the
        # rule is chosen on both protocols (the all-cells one sees a model that fills it), by the
        # worse of the two, so that neither is bought with the other
        objective = (
            "free_occupied"
            if args.unknown_target_weight == 0
            else "worse_protocol"
            if result["seen_masks"]
            else "macro"
        )
        decision = calibrate(
            best,
            args.val,
            png=args.out / "reliability.png",
            progress=not args.quiet,
            objective=objective,
        )
        v = decision["validation"]
        print(
            f"decision rule on {' + '.join(map(str, args.val))}: {decision['chosen']} "
            + (
                f"(occupied if P(occ) >= {decision['occupied_min_p']:.2f}, free if P(free) >= "
                f"{decision['free_min_p']:.2f}) "
                if decision["chosen"] == "thresholds"
                else ""
            )
            + f"validation free F1 {100 * v['free_f1']:.1f}%, occupied F1 "
            f"{100 * v['occupied_f1']:.1f}%, "
            f"left unknown {100 * v['left_unknown']:.1f}%"
        )
    print(
        f"stopped after epoch {len(result['history'])} ({result['stop_reason']}), "
        f"{result['seconds'] / 60:.1f} min; best epoch {result['best_epoch']} "
        f"(validation loss {result['best_val_loss']:.4f}) -> {best}"
    )
    if args.export is not None and best.exists():
        args.export.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(best, args.export)
        print(f"model file copied to {args.export}")
    return 0
