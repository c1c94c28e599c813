"""``proxmap evaluate``: the paper's Table I / II for some models and the non-learned fills."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from . import CliError

HELP = "score models and the non-learned fills on a test set (F1/precision/recall, accuracy)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, type=Path, help="test dataset directory")
    parser.add_argument(
        "--models",
        nargs="*",
        type=Path,
        default=[],
        metavar="MODEL.pt",
        help="model files to score (none: only the non-learned rows)",
    )
    parser.add_argument(
        "--out",
        required=True,
        type=Path,
        help="output directory: results.md, results.json, sheet.png",
    )
    parser.add_argument(
        "--examples", type=int, default=6, help="grids on the qualitative sheet (default: 6)"
    )
    parser.add_argument("--limit", type=int, default=None, help="score only the first N pairs")
    parser.add_argument(
        "--stride", type=int, default=1, help="score every K-th pair only (default: all)"
    )
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument(
        "--no-baselines", action="store_true", help="leave out the non-learned rows"
    )
    parser.add_argument(
        "--forced",
        action="store_true",
        help="also score each model forced to choose free or occupied everywhere (diagnostic)",
    )
    parser.add_argument(
        "--argmax",
        action="store_true",
        help="also score each model with stored thresholds by the argmax (diagnostic)",
    )
    parser.add_argument(
        "--raw",
        action="store_true",
        help="score the network's classes on observed cells too, instead of the completed grid "
        "(sensed cells win, as the predictor publishes)",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    from ..learning.evaluation import evaluate
    from ..learning.metrics import markdown_paper_table, markdown_table
    from ..learning.near_field import markdown_near_field

    if (
        args.stride < 1
        or args.batch < 1
        or (args.limit is not None and args.limit < 1)
        or args.examples < 0
    ):
        raise CliError("--stride, --batch and --limit must be at least 1, --examples at least 0")
    if not args.models and args.no_baselines:
        raise CliError("nothing to evaluate: no --models and --no-baselines")
    command = (
        "proxmap " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        if sys.argv[1:2] == ["evaluate"]
        else None
    )
    result = evaluate(
        args.data,
        args.models,
        args.out,
        examples=args.examples,
        batch=args.batch,
        limit=args.limit,
        threads=args.threads,
        baselines=not args.no_baselines,
        progress=not args.quiet,
        command=command,
        forced=args.forced,
        stride=args.stride,
        argmax=args.argmax,
        raw=args.raw,
    )
    print("(a) paper's protocol (all cells, per-map normalised confusion averaged over maps)")
    print(markdown_paper_table({m: v["paper"] for m, v in result["methods"].items()}))
    print("(b) evaluation cells")
    print(markdown_table({m: v["row"] for m, v in result["methods"].items()}))
    print("near field ahead of the robot")
    print(markdown_near_field({m: v["near_field"] for m, v in result["methods"].items()}))
    print(
        f"written: {args.out / 'results.md'}, {args.out / 'results.json'}"
        + (f", {args.out / 'sheet.png'}" if args.examples else "")
    )
    return 0
