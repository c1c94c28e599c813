"""``proxmap navigate``: closed-loop point-goal episodes in the simulator, the paper's Table
III."""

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

    parser.add_argument(
        "--methods",
        nargs="+",
        default=["baseline", "proxmap"],
        metavar="METHOD",
        help=f"methods to compare on the same episodes: {', '.join(METHODS)} (default: baseline "
        "proxmap)",
    )
    parser.add_argument(
        "--setting",
        default="living",
        help=f"{' | '.join(SETTINGS)} (default: living, the test rooms)",
    )
    parser.add_argument(
        "--episodes", type=int, default=100, help="number of episodes (default: 100)"
    )
    parser.add_argument("--seed", type=int, default=0, help="episode family (default: 0)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default: 2)")
    parser.add_argument(
        "--out", required=True, type=Path, help="output directory: results.md, results.json, PNGs"
    )
    parser.add_argument(
        "--figures", type=int, default=3, help="episodes drawn as PNGs (default: 3)"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a navigation parameter, e.g. memory_time=10, weights.unknown=2, "
        "mapping.predicted_free_max=80, law.full_speed_confidence=0.9 (repeatable)",
    )
    parser.add_argument(
        "--models",
        type=Path,
        default=None,
        help="folder holding the methods' model files (as under the package's models/); "
        "default: the package's models/",
    )
    parser.add_argument(
        "--ros",
        action="store_true",
        help="drive the episodes through the real nodes (occupancy_mapper, predictor, "
        "speed_governor and a robot in one process) and compare with the offline runner on the "
        "same episodes; methods proxmap and proxmap-laser",
    )
    parser.add_argument(
        "--ros-motion",
        choices=("paper", "continuous"),
        default="paper",
        help="with --ros: 'paper' drives the offline runner's robot (20 cm moves, turns on the "
        "spot; about 2-3 s an episode), so the SCT must match; 'continuous' a sim robot that "
        "senses at 10 Hz and steers while it drives (20-60 s an episode), another robot whose "
        "times differ (default: paper)",
    )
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
    if args.models is not None:
        if not args.models.is_dir():
            raise CliError(f"--models '{args.models}' is not a folder")
        from ..nav.episode import with_params

        params = with_params(params, models_dir=str(args.models.resolve()))
        missing = [
            model
            for m in args.methods
            if m in METHODS and (model := METHODS[m].model) and not (args.models / model).is_file()
        ]
        if missing:
            raise CliError(f"--models '{args.models}' lacks {', '.join(missing)}")
    methods = list(dict.fromkeys(args.methods))
    command = (
        "proxmap " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        if sys.argv[1:2] == ["navigate"]
        else None
    )
    if args.ros:
        return _ros(args, methods, params, command)
    run_experiment(
        methods,
        args.setting,
        args.episodes,
        args.out,
        args.seed,
        args.workers,
        params,
        progress=not args.quiet,
        figures=args.figures,
        command=command,
    )
    print((args.out / "results.md").read_text(), end="")
    print(f"written: {args.out / 'results.md'}, {args.out / 'results.json'}")
    return 0


def _ros(args, methods, params, command) -> int:
    import json
    import os

    from ..nav.episode import make_episodes, run_episode
    from ..nav.experiment import machine, provenance, provenance_markdown
    from ..nodes.ros_runner import ROS_METHODS, run_ros_episode

    bad = [m for m in methods if m not in ROS_METHODS]
    if bad:
        raise CliError(
            f"--ros drives {', '.join(ROS_METHODS)} through the chain; not {', '.join(bad)}"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    made_with = provenance(methods, params)  # before the run: what the code was when it started
    episodes = make_episodes(args.setting, args.episodes, args.seed, params)
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    rows = []
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(
            total=len(episodes) * len(methods), desc="ROS episodes", unit="run", dynamic_ncols=True
        )
    for ep in episodes:
        for m in methods:
            ros = run_ros_episode(m, ep, params, domain_id=domain, motion=args.ros_motion)
            off = run_episode(m, ep, params, keep_trajectory=False)
            rows.append(
                {
                    "method": m,
                    "episode": ep.index,
                    "room": ep.room,
                    "reference_time": ep.reference_time,
                    "ros": ros.__dict__,
                    "offline": {
                        k: getattr(off, k)
                        for k in ("success", "collision", "time", "sct", "length")
                    },
                }
            )
            if bar:
                bar.update()
    if bar:
        bar.close()
    lines = [
        f"### Closed loop through the real nodes vs the offline runner: setting {args.setting}, "
        f"{len(episodes)} episodes, {args.ros_motion} motion",
        "",
        "| method | episode | room | l_i (s) | ROS: time (s), SCT, state | offline: time (s), "
        "SCT | SCT difference |",
        "| --- | ---: | ---: | ---: | --- | --- | ---: |",
    ]
    for r in rows:
        ros, off = r["ros"], r["offline"]
        lines.append(
            f"| {r['method']} | {r['episode']} | {r['room']} | {r['reference_time']:.1f} | "
            f"{ros['time']:.1f}, {ros['sct']:.3f}, {ros['state']} | {off['time']:.1f}, "
            f"{off['sct']:.3f} | "
            f"{ros['sct'] - off['sct']:+.3f} |"
        )
    for m in methods:
        sel = [r for r in rows if r["method"] == m]
        ros_sct = sum(r["ros"]["sct"] for r in sel) / len(sel)
        off_sct = sum(r["offline"]["sct"] for r in sel) / len(sel)
        diffs = [abs(r["ros"]["sct"] - r["offline"]["sct"]) for r in sel]
        hits = [sum(bool(r[k]["collision"]) for r in sel) for k in ("ros", "offline")]
        lines.append(
            f"\n{m}: SCT through the nodes {ros_sct:.3f}, offline {off_sct:.3f}; per episode mean "
            f"absolute difference {sum(diffs) / len(diffs):.4f}, largest {max(diffs):.4f}; "
            f"collisions {hits[0]} through the nodes, {hits[1]} offline "
            f"(wall {sum(r['ros']['wall_s'] for r in sel):.0f} s on {machine()})"
        )
    if command:
        lines.append(f"\nCommand: `{command}`")
    lines.append(provenance_markdown(made_with).rstrip("\n"))
    text = "\n".join(lines) + "\n"
    (args.out / "ros.md").write_text(text)
    (args.out / "ros.json").write_text(
        json.dumps(
            {"command": command, "machine": machine(), "made_with": made_with, "rows": rows},
            indent=1,
            default=float,
        )
    )
    print(text, end="")
    return 0
