"""``proxmap bag-eval BAG [--model M...]``: score the chain on your own laser bag against the
ground truth of the robot's own motion.

1. The bag goes through the real nodes, lock-step, exactly as ``proxmap demo`` runs them (mapper
   with the mount from the bag's ``/tf_static``, predictor with the first model, the speed governor
   when the bag has a plan and a velocity command); their outputs are recorded into ``OUT/demo``.
2. The motion ground truth is built from the bag (``bag.selfsup``, ``bag.motion_truth``).
3. Every recorded ``proxmap/observed`` grid with usable ground truth is scored: no prediction,
   unknown -> free, nearest known cell, and each model (the first as the predictor node published
   it; others run offline on the same observed grids, with the node's rule that sensed cells keep
   their value), under both protocols of ``proxmap evaluate``
   (``learning.metrics.ProtocolAccumulator``: the paper's per-map normalised all-cells confusion,
   the evaluation cells with "left unknown", occupied F1 by distance).

Writes ``OUT/report.md``, ``OUT/report.json`` and ``OUT/sheet.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
import time
from pathlib import Path

from ..inputs import LASER_TRAINING_FOV_DEG, PROFILES, profile
from . import CliError

HELP = "replay your laser bag through the nodes and score them against the motion ground truth"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "bag", type=Path, help="rosbag2 directory with a LaserScan topic and odometry or /tf"
    )
    parser.add_argument(
        "--model",
        nargs="+",
        type=Path,
        default=[],
        help=f"model files (default: the packaged models/{profile('scan').model_file}); the first "
        "runs in the "
        "predictor node, all are scored",
    )
    parser.add_argument("--out", type=Path, help="output folder (default out/<bag>_eval)")
    parser.add_argument(
        "--input-topic", metavar="TOPIC", help="the bag's LaserScan topic (default /scan)"
    )
    parser.add_argument(
        "--fov",
        type=float,
        default=LASER_TRAINING_FOV_DEG,
        help="mapper field of view in degrees (laser.fov; default "
        f"{LASER_TRAINING_FOV_DEG:g}, the shipped model's: proxmap_ros/inputs.py)",
    )
    parser.add_argument(
        "--start-fraction",
        type=float,
        default=0.0,
        metavar="F",
        help="score only the frames after this fraction of the drive (0.7 = the last 30%%, "
        "the test part of proxmap bag-dataset's split)",
    )
    parser.add_argument(
        "--ahead",
        type=float,
        default=2.0,
        metavar="M",
        help="ground truth: frames up to M m ahead",
    )
    parser.add_argument(
        "--frames", type=int, default=4, help="frames drawn in sheet.png (default 4)"
    )
    parser.add_argument(
        "--namespace", default="", help="ROS namespace for the replay and the chain"
    )


def _demo_args(args, out: Path) -> argparse.Namespace:
    from .demo import add_arguments as demo_arguments

    parser = argparse.ArgumentParser()
    demo_arguments(parser)
    argv = [
        "--input",
        "scan",
        "--bag",
        str(args.bag),
        "--out",
        str(out),
        "--rate",
        "0",
        "--param",
        f"occupancy_mapper:laser.fov:={math.radians(args.fov) if args.fov > 0 else 0.0}",
    ]
    if args.model:
        argv += ["--model", str(args.model[0])]
    if args.input_topic:
        argv += ["--input-topic", args.input_topic]
    if args.namespace:
        argv += ["--namespace", args.namespace]
    return parser.parse_args(argv)


def main(args: argparse.Namespace) -> int:
    import numpy as np

    from ..bag.io import BagReader
    from ..bag.motion_truth import MotionTruthSettings
    from ..bag.selfsup import bag_pairs, preflight
    from ..core import grid as g
    from ..core.completion import completed_classes
    from ..learning import metrics as M
    from ..learning.evaluation import BASELINES, write_sheet
    from ..learning.inference import GridPredictor, predict_batch
    from ..learning.near_field import markdown_near_field
    from ..ros.grid_msgs import grid_from_msg
    from . import demo
    from .demo_report import read_outputs

    if not 0.0 <= args.start_fraction < 1.0:
        raise CliError(f"--start-fraction must be in [0, 1), got {args.start_fraction}")
    if not args.bag.exists():
        raise CliError(f"bag '{args.bag}' does not exist")
    for m in args.model:
        if not m.is_file():
            raise CliError(f"--model '{m}' does not exist")
    models = list(args.model) or [PROFILES["scan"].model_path()]
    out = args.out or Path("out") / f"{args.bag.name}_eval"
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    with BagReader(args.bag) as reader:
        topics = reader.topics
    sensor = demo.input_topics(topics, "scan", args.input_topic)
    topic = next(iter(sensor))
    # no odometry, or odometry beside the scans: say so before the replay
    preflight(args.bag, topic)

    # 1. the real nodes, lock-step, as the demo runs them
    rc = demo.main(_demo_args(args, out / "demo"))
    if rc != 0:
        raise CliError(f"the chain did not answer (see {out / 'demo' / 'summary.txt'})")
    chain = json.loads((out / "demo" / "summary.json").read_text())
    grids, _ = read_outputs(out / "demo" / "grids", demo.parse_namespace(args.namespace))
    t_chain = time.monotonic() - t0

    # 2. the ground truth of the robot's motion
    from tqdm import tqdm

    n_scans = topics[topic].count
    with tqdm(total=2 * n_scans, desc="motion truth", unit="frame") as bar:
        pairs = bag_pairs(
            args.bag,
            topic=topic,
            fov=math.radians(args.fov) if args.fov > 0 else None,
            settings=MotionTruthSettings(ahead_m=args.ahead),
            progress=bar.update,
            truth_frames=lambda p, known: np.arange(
                int(round(args.start_fraction * len(p))), len(p)
            ),
        )
    t_truth = time.monotonic() - t0 - t_chain
    first = int(round(args.start_fraction * len(pairs.stamps_ns)))
    frames = [k for k in range(first, len(pairs.stamps_ns)) if pairs.usable[k]]

    # 3. scores, in batches. One torch thread: on small ops (256 x 256 grids) a second thread
    # mostly waits for the first, and on a loaded machine it slows every call
    import torch

    torch.set_num_threads(1)
    observed = grids.get("/proxmap/observed", {})
    predicted = grids.get("/proxmap/predicted", {})
    offline = [GridPredictor(p) for p in models[1:]]
    node_name = f"{Path(models[0]).stem} (predictor node)"
    names = list(BASELINES) + [node_name] + [f"{p.name} (offline)" for p in offline]
    scored = [
        k
        for k in frames
        if int(pairs.stamps_ns[k]) in observed and int(pairs.stamps_ns[k]) in predicted
    ]
    missing = len(frames) - len(scored)
    acc = {n: M.ProtocolAccumulator() for n in names}
    seconds = {n: 0.0 for n in names}
    mismatched = 0
    sheet_keys = (
        set(
            np.linspace(0, len(scored) - 1, min(args.frames, len(scored)))
            .round()
            .astype(int)
            .tolist()
        )
        if scored
        else set()
    )
    sheet = {}
    batch = 16
    with tqdm(total=len(scored), desc="score", unit="frame") as bar:
        for b0 in range(0, len(scored), batch):
            ks = scored[b0 : b0 + batch]
            counts = np.stack(
                [g.decode_counts(grid_from_msg(observed[int(pairs.stamps_ns[k])])[0]) for k in ks]
            )
            mismatched += int(
                sum(not np.array_equal(c, pairs.inputs[k]) for c, k in zip(counts, ks))
            )
            in_cls = g.counts_to_class(counts)
            tg_cls = g.counts_to_class(pairs.truth.targets[ks])
            preds = {}
            for name in names:
                t1 = time.perf_counter()
                if name in BASELINES:
                    preds[name] = BASELINES[name](in_cls)
                elif name == node_name:  # what the node published (sensed cells already kept)
                    preds[name] = np.stack(
                        [
                            g.prob_to_class(
                                g.decode_prob(grid_from_msg(predicted[int(pairs.stamps_ns[k])])[0])
                            )
                            for k in ks
                        ]
                    )
                else:  # the node's rule: the model's classes, sensed cells keep theirs
                    p = offline[names.index(name) - len(BASELINES) - 1]
                    classes = predict_batch(p.model, torch.from_numpy(counts), p.task, p.rule)[
                        0
                    ].numpy()
                    preds[name] = completed_classes(counts, classes)
                seconds[name] += time.perf_counter() - t1
                acc[name].add(in_cls, tg_cls, preds[name])
            for j, k in enumerate(ks):
                if b0 + j in sheet_keys:
                    sheet[k] = {
                        "input": in_cls[j],
                        "target": tg_cls[j],
                        **{n: v[j] for n, v in preds.items()},
                    }
            bar.update(len(ks))
    results = {n: acc[n].result() for n in names} if scored else {}
    report = {
        "bag": str(args.bag),
        "models": [str(m) for m in models],
        "frames_scored": len(scored),
        "frames_in_bag": int(len(pairs.stamps_ns)),
        "usable_truth": int(pairs.usable.sum()),
        "frames_with_truth_fused": int(len(pairs.stamps_ns) - first),
        "start_fraction": args.start_fraction,
        "frames_without_output": missing,
        "input_mismatches": mismatched,
        "truth": pairs.truth.summary(pairs.inputs),
        "mount": pairs.mount,
        "poses": pairs.trajectory_source,
        "protocols": {
            "paper": "all cells, per-map confusion normalised by its cell count, averaged over "
            "maps "
            "(learning.metrics.paper_protocol, as proxmap evaluate)",
            "evaluation_cells": "unknown in the input, known in the motion truth; unknown class "
            "on the "
            "input-unknown cells (learning.metrics.evaluation_cell_protocol)",
            "distance": "occupied F1 on evaluation cells by distance from the robot",
        },
        "scores": {
            n: {
                "paper": r["paper"],
                "evaluation_cells": r["row"],
                "occupied_by_distance": r["occupied_by_distance"],
                "near_field": r["near_field"],
                "confusion": r["confusion"],
                "ms_per_grid": round(1e3 * seconds[n] / max(len(scored), 1), 2),
            }
            for n, r in results.items()
        },
        "chain": {
            k: chain.get(k)
            for k in (
                "latency_from_sensor",
                "mapper_processing_ms",
                "predictor_inference_ms",
                "skipped_by_predictor",
                "unanswered_frames",
                "dropped_by_mapper",
                "speed_scale",
                "not_published",
                "wall_s",
            )
        },
        "seconds": {
            "chain": round(t_chain, 1),
            "truth": round(t_truth, 1),
            "total": round(time.monotonic() - t0, 1),
        },
        "machine": _machine(),
        "command": " ".join(shlex.quote(a) for a in ["proxmap", *sys.argv[1:]]),
    }
    (out / "report.json").write_text(json.dumps(report, indent=1, default=float) + "\n")
    (out / "report.md").write_text(_markdown(report) + "\n")
    if sheet:
        write_sheet(out / "sheet.png", sheet, names)
    report["seconds"]["total"] = round(time.monotonic() - t0, 1)  # with the sheet
    (out / "report.json").write_text(json.dumps(report, indent=1, default=float) + "\n")
    print(_summary_lines(report))
    print(markdown_near_field({n: s["near_field"] for n, s in report["scores"].items()}))
    print(f"report:  {out / 'report.md'}")
    return 0


def _machine() -> str:
    from ..learning.training import machine

    return machine() + " (bag-eval runs on the CPU)"


def _pct(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def _summary_lines(report) -> str:
    lines = [
        f"bag-eval: {report['bag']}: {report['frames_scored']} frames scored "
        f"({report['usable_truth']} of the {report['frames_with_truth_fused']} fused with usable "
        "motion ground "
        "truth)"
    ]
    for name, s in report["scores"].items():
        e, a = s["evaluation_cells"], s["paper"]
        lines.append(
            f"  {name:38s} evaluation cells: F1 free {_pct(e['free']['f1'])}, occupied "
            f"{_pct(e['occupied']['f1'])}, left unknown {_pct(e['left_unknown'])} | paper (all "
            "cells): "
            f"F1 free {_pct(a['free']['f1'])}, occupied {_pct(a['occupied']['f1'])}"
        )
    c = report["chain"]
    lat = (c.get("latency_from_sensor") or {}).get("/proxmap/predicted") or {}
    if lat:
        lines.append(
            f"  latency sensor -> predicted: p50 {lat['p50_ms']} ms, p95 {lat['p95_ms']} ms; "
            f"skipped by predictor {c.get('skipped_by_predictor')}"
        )
    if c.get("speed_scale"):
        sc = c["speed_scale"]
        lines.append(
            f"  speed scale: min {sc['min']:.2f}, mean {sc['mean']:.2f}, max {sc['max']:.2f} "
            f"({sc['n']})"
        )
    sec = report["seconds"]
    lines.append(
        f"  took {sec['total']:.0f} s (chain {sec['chain']:.0f} s, motion truth "
        f"{sec['truth']:.0f} s)"
    )
    return "\n".join(lines)


def _markdown(report) -> str:
    from ..learning import metrics as M
    from ..learning.near_field import markdown_near_field

    t = report["truth"]
    scores = report["scores"]
    parts = [
        f"# bag-eval: `{report['bag']}`",
        "",
        "```",
        report["command"],
        "```",
        "",
        f"Mount: {report['mount']}; poses: {report['poses']}. {report['usable_truth']} of the "
        f"{report['frames_with_truth_fused']} frames fused (of {report['frames_in_bag']}) have "
        "usable motion "
        "ground truth (it knows "
        f"{_pct(t['truth_known_fraction'].get('mean'))} of the grid on average, the input "
        f"{_pct(t.get('input_known_fraction', {}).get('mean'))}); scored: "
        f"{report['frames_scored']} frames"
        + (
            f" after {100 * report['start_fraction']:.0f}% of the drive"
            if report["start_fraction"]
            else ""
        )
        + (
            f"; {report['input_mismatches']} recorded grids differ from the offline mapper"
            if report["input_mismatches"]
            else ""
        )
        + f". Machine: {report['machine']}; "
        f"took {report['seconds']['total']:.0f} s.",
        "",
        "Models are scored as the predictor publishes them: sensed cells keep their class.",
        "",
        "## (a) The paper's protocol: all cells, per-map normalised confusion averaged over maps",
        "",
        M.markdown_paper_table({n: s["paper"] for n, s in scores.items()}),
        "",
        "## (b) Evaluation cells (unknown in the input, known in the motion truth)",
        "",
        M.markdown_table({n: s["evaluation_cells"] for n, s in scores.items()}),
        "",
        "## Occupied F1 by distance from the robot (evaluation cells)",
        "",
        M.markdown_distance_table({n: s["occupied_by_distance"] for n, s in scores.items()}),
        "",
        "## Near field ahead of the robot (learning.near_field)",
        "",
        markdown_near_field({n: s["near_field"] for n, s in scores.items()}),
    ]
    c = report["chain"]
    parts += ["", "## The chain", "", "```", json.dumps(c, indent=1, default=float), "```"]
    return "\n".join(parts)
