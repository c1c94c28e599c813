"""``proxmap navigate``: closed-loop point-goal episodes in the simulator, the paper's Table III."""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
from pathlib import Path

from . import CliError

HELP = "drive point-goal episodes with each method in the loop; SCT table (the paper's Table III)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..nav.episode import SETTINGS
    from ..nav.methods import METHODS
    parser.add_argument("--methods", nargs="+", default=["baseline", "proxmap"], metavar="METHOD",
                        help=f"methods to compare on the same episodes: {', '.join(METHODS)} (default: baseline proxmap)")
    parser.add_argument("--setting", default="living", help=f"{' | '.join(SETTINGS)} (default: living, the test rooms)")
    parser.add_argument("--episodes", type=int, default=100, help="number of episodes (default: 100)")
    parser.add_argument("--seed", type=int, default=0, help="episode family (default: 0)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default: 2)")
    parser.add_argument("--out", required=True, type=Path, help="output directory: results.md, results.json, PNGs")
    parser.add_argument("--figures", type=int, default=3, help="episodes drawn as PNGs (default: 3)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="override a navigation parameter, e.g. memory_time=10, weights.unknown=2, "
                             "mapping.predicted_free_max=80, law.full_speed_confidence=0.9 (repeatable)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def parse_overrides(items: list[str]):
    """``NAME=VALUE`` strings -> NavParams (typed by the field they replace)."""
    from ..nav.episode import NavParams, with_params
    params = NavParams()
    changes = {}
    for item in items:
        if "=" not in item:
            raise CliError(f"--set {item!r}: expected NAME=VALUE")
        name, text = item.split("=", 1)
        group, _, field = name.rpartition(".")
        holder = getattr(params, group, None) if group else params
        if holder is None or not dataclasses.is_dataclass(holder):
            raise CliError(f"--set {name}: no such parameter group {group!r}")
        fields = {f.name: f for f in dataclasses.fields(holder)}
        if field not in fields:
            raise CliError(f"--set {name}: no such parameter (choose from {', '.join(fields)})")
        current = getattr(holder, field)
        try:
            value = type(current)(float(text) if isinstance(current, float) else text)
        except ValueError as err:
            raise CliError(f"--set {name}: bad value {text!r}") from err
        changes[name] = value
    try:
        return with_params(params, **changes)
    except (TypeError, ValueError) as err:
        raise CliError(f"--set: {err}") from err


def main(args: argparse.Namespace) -> int:
    from ..nav.episode import SETTINGS
    from ..nav.experiment import run_experiment
    from ..nav.methods import METHODS

    bad = [m for m in args.methods if m not in METHODS]
    if bad:
        raise CliError(f"unknown method(s) {', '.join(bad)} (choose from {', '.join(METHODS)})")
    if args.setting not in SETTINGS:
        raise CliError(f"unknown setting {args.setting!r} (choose from {', '.join(SETTINGS)})")
    if args.episodes < 1 or args.workers < 1 or args.figures < 0:
        raise CliError("--episodes and --workers must be at least 1, --figures at least 0")
    params = parse_overrides(args.set)
    methods = list(dict.fromkeys(args.methods))
    command = "proxmap " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["navigate"] else None
    doc = run_experiment(methods, args.setting, args.episodes, args.out, args.seed, args.workers, params,
                         progress=not args.quiet, figures=args.figures, command=command)
    print((args.out / "results.md").read_text(), end="")
    print(f"written: {args.out / 'results.md'}, {args.out / 'results.json'}")
    return 0
