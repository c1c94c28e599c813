"""``proxmap bag-eval BAG [--model M...]``: score the chain on your own laser bag against the
ground truth of the robot's own motion.

1. The bag goes through the real nodes, lock-step, exactly as ``proxmap demo`` runs them (mapper
   with the mount from the bag's ``/tf_static``, predictor with the first model, the speed governor
   when the bag has a plan and a velocity command); their outputs are recorded into ``OUT/demo``.
2. The motion ground truth is built from the bag (``bag.selfsup``, ``bag.motion_truth``).
3. Every recorded ``proxmap/observed`` grid with usable ground truth is scored: no prediction,
   unknown -> free, nearest known cell, and each model (the first as the predictor node published
   it; others run offline on the same observed grids, with the node's rule that sensed cells keep
   their value), under both protocols (``learning.metrics.protocol_scores``).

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

from ..inputs import LASER_TRAINING_FOV_DEG, PROFILES
from . import CliError

HELP = "replay your laser bag through the nodes and score them against the motion ground truth"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", type=Path, help="rosbag2 directory with a LaserScan topic and odometry or /tf")
    parser.add_argument("--model", nargs="+", type=Path, default=[],
                        help="model files (default: the packaged models/proxmap_laser.pt); the first runs in the "
                             "predictor node, all are scored")
    parser.add_argument("--out", type=Path, help="output folder (default out/<bag>_eval)")
    parser.add_argument("--input-topic", metavar="TOPIC", help="the bag's LaserScan topic (default /scan)")
    parser.add_argument("--fov", type=float, default=LASER_TRAINING_FOV_DEG,
                        help="mapper field of view in degrees (laser.fov; default "
                             f"{LASER_TRAINING_FOV_DEG:g}, the shipped model's: proxmap_ros/inputs.py)")
    parser.add_argument("--start-fraction", type=float, default=0.0, metavar="F",
                        help="score only the frames after this fraction of the drive (0.7 = the last 30%%, "
                             "the test part of proxmap bag-dataset's split)")
    parser.add_argument("--ahead", type=float, default=2.0, metavar="M", help="ground truth: frames up to M m ahead")
    parser.add_argument("--frames", type=int, default=4, help="frames drawn in sheet.png (default 4)")
    parser.add_argument("--namespace", default="", help="ROS namespace for the replay and the chain")


def _demo_args(args, out: Path) -> argparse.Namespace:
    from .demo import add_arguments as demo_arguments
    parser = argparse.ArgumentParser()
    demo_arguments(parser)
    argv = ["--input", "scan", "--bag", str(args.bag), "--out", str(out), "--rate", "0",
            "--param", f"occupancy_mapper:laser.fov:={math.radians(args.fov) if args.fov > 0 else 0.0}"]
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
    from ..bag.selfsup import bag_pairs
    from ..core import grid as g
    from ..core.completion import completed_classes
    from ..learning import metrics as M
    from ..learning.evaluation import BASELINES, write_sheet
    from ..learning.inference import GridPredictor
    from ..nodes.common import grid_from_msg
    from . import demo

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

    # 1. the real nodes, lock-step, as the demo runs them
    rc = demo.main(_demo_args(args, out / "demo"))
    if rc != 0:
        raise CliError(f"the chain did not answer (see {out / 'demo' / 'summary.txt'})")
    chain = json.loads((out / "demo" / "summary.json").read_text())
    grids, _ = demo._read_outputs(out / "demo" / "grids", demo._namespace(args.namespace))
    t_chain = time.monotonic() - t0

    # 2. the ground truth of the robot's motion
    from tqdm import tqdm
    n_scans = topics[topic].count
    with tqdm(total=2 * n_scans, desc="motion truth", unit="frame") as bar:
        pairs = bag_pairs(args.bag, topic=topic, fov=math.radians(args.fov) if args.fov > 0 else None,
                          settings=MotionTruthSettings(ahead_m=args.ahead), progress=bar.update)
    first = int(round(args.start_fraction * len(pairs.stamps_ns)))
    frames = [k for k in range(first, len(pairs.stamps_ns)) if pairs.usable[k]]

    # 3. scores. One torch thread: these are many small ops on 256 x 256 grids, where a second
    # thread on a loaded 2-core machine made each call 5x slower (0.08 -> 0.48 s per fill)
    import torch
    torch.set_num_threads(1)
    observed = grids.get("/proxmap/observed", {})
    predicted = grids.get("/proxmap/predicted", {})
    offline = [GridPredictor(p) for p in models[1:]]
    names = list(BASELINES) + [f"{Path(models[0]).stem} (predictor node)"] + [f"{p.name} (offline)" for p in offline]
    cms = {n: {s: np.zeros((3, 3), np.int64) for s in M.CELL_SETS} for n in names}
    mismatched = missing = 0
    sheet_keys = set(np.linspace(0, len(frames) - 1, min(args.frames, len(frames))).round().astype(int).tolist()) \
        if frames else set()
    sheet = {}
    for n_frame, k in enumerate(tqdm(frames, desc="score", unit="frame")):
        stamp = int(pairs.stamps_ns[k])
        if stamp not in observed or stamp not in predicted:
            missing += 1
            continue
        counts = g.decode_counts(grid_from_msg(observed[stamp])[0])
        if not np.array_equal(counts, pairs.inputs[k]):
            mismatched += 1  # the node and the offline path disagree: counted, reported
        in_cls = g.counts_to_class(counts)
        tg_cls = g.counts_to_class(pairs.truth.targets[k])
        preds = {n: f(in_cls) for n, f in BASELINES.items()}
        preds[names[len(BASELINES)]] = g.prob_to_class(g.decode_prob(grid_from_msg(predicted[stamp])[0]))
        for p, name in zip(offline, names[len(BASELINES) + 1:]):
            preds[name] = completed_classes(counts, p.predict(counts).classes)
        for name, pred in preds.items():
            for cell_set, cm in M.confusions(in_cls, tg_cls, pred).items():
                cms[name][cell_set] += cm
        if n_frame in sheet_keys:
            sheet[k] = {"input": in_cls, "target": tg_cls, **preds}
    scores = {n: M.protocol_scores(cms[n]) for n in names}
    rows = {n: M.table_row(cms[n]) for n in names}
    report = {
        "bag": str(args.bag), "models": [str(m) for m in models], "frames_scored": len(frames) - missing,
        "frames_in_bag": int(len(pairs.stamps_ns)), "usable_truth": int(pairs.usable.sum()),
        "start_fraction": args.start_fraction, "frames_without_output": missing,
        "input_mismatches": mismatched, "truth": pairs.truth.summary(pairs.inputs), "mount": pairs.mount,
        "poses": pairs.trajectory_source, "scores": scores,
        "confusion": {n: {s: cms[n][s].tolist() for s in M.CELL_SETS} for n in names},
        "chain": {k: chain.get(k) for k in ("latency_from_sensor", "mapper_processing_ms", "predictor_inference_ms",
                                            "skipped_by_predictor", "unanswered_frames", "dropped_by_mapper",
                                            "speed_scale", "not_published", "wall_s")},
        "seconds": {"chain": round(t_chain, 1), "total": round(time.monotonic() - t0, 1)},
        "command": " ".join(shlex.quote(a) for a in ["proxmap", *sys.argv[1:]]),
    }
    (out / "report.json").write_text(json.dumps(report, indent=1, default=float) + "\n")
    (out / "report.md").write_text(_markdown(report, rows, scores) + "\n")
    if sheet:
        write_sheet(out / "sheet.png", sheet, names)
    print(_summary_lines(report, scores))
    print(f"report:  {out / 'report.md'}")
    return 0


def _pct(x) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def _summary_lines(report, scores) -> str:
    lines = [f"bag-eval: {report['bag']}: {report['frames_scored']} frames scored "
             f"({report['usable_truth']} of {report['frames_in_bag']} with usable motion ground truth)"]
    for name, s in scores.items():
        e, a = s["evaluation"], s["all"]
        lines.append(f"  {name:38s} evaluation cells: F1 free {_pct(e['free_f1'])}, occupied {_pct(e['occupied_f1'])}, "
                     f"left unknown {_pct(e['left_unknown'])} | all cells: F1 free {_pct(a['free_f1'])}, "
                     f"occupied {_pct(a['occupied_f1'])}")
    c = report["chain"]
    lat = (c.get("latency_from_sensor") or {}).get("/proxmap/predicted") or {}
    if lat:
        lines.append(f"  latency sensor -> predicted: p50 {lat['p50_ms']} ms, p95 {lat['p95_ms']} ms; "
                     f"skipped by predictor {c.get('skipped_by_predictor')}")
    lines.append(f"  took {report['seconds']['total']:.0f} s (chain {report['seconds']['chain']:.0f} s)")
    return "\n".join(lines)


def _markdown(report, rows, scores) -> str:
    from ..learning import metrics as M
    t = report["truth"]
    parts = [f"# bag-eval: `{report['bag']}`", "", "```", report["command"], "```", "",
             f"Mount: {report['mount']}; poses: {report['poses']}. {report['usable_truth']} of "
             f"{report['frames_in_bag']} frames have usable motion ground truth (it knows "
             f"{_pct(t['truth_known_fraction'].get('mean'))} of the grid on average, the input "
             f"{_pct(t.get('input_known_fraction', {}).get('mean'))}); scored: {report['frames_scored']} frames"
             + (f" after {100 * report['start_fraction']:.0f}% of the drive" if report["start_fraction"] else "")
             + (f"; {report['input_mismatches']} recorded grids differ from the offline mapper" if
                report["input_mismatches"] else "") + ".", "",
             "## Evaluation cells (unknown in the input, known in the motion truth)", "", M.markdown_table(rows), "",
             "## All cells (the paper's protocol: per-class F1 over every cell)", "",
             "| Method | F1 free | F1 unknown | F1 occupied | Accuracy |", "| --- | ---: | ---: | ---: | ---: |"]
    for name, s in scores.items():
        a = s["all"]
        parts.append(f"| {name} | {_pct(a['free_f1'])} | {_pct(a['unknown_f1'])} | {_pct(a['occupied_f1'])} | "
                     f"{_pct(a['accuracy'])} |")
    c = report["chain"]
    parts += ["", "## The chain", "", "```", json.dumps(c, indent=1, default=float), "```"]
    return "\n".join(parts)
