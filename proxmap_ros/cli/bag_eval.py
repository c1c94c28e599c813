"""``proxmap bag-eval BAG [--model M...]``: score the chain on your own laser or depth bag against
the ground truth of the robot's own motion (which sensor, from the bag's topics:
``bag.sensor_frames``; ``--input`` insists on one).

1. The scored part of the bag (``--start-fraction`` on, ``bag.io.write_tail``) goes through the
   real nodes, lock-step, exactly as ``proxmap demo`` runs them (mapper with the mount from the
   bag's ``/tf_static``, predictor with the first model, the speed governor when the bag has a
   plan and a velocity command), in a process of its own; their outputs are recorded into
   ``OUT/demo``. The mapper (laser or depth) and the predictor make each grid from one message
   alone, so the part answers as the whole drive would, and replaying only it costs what scoring
   it needs. A depth camera's mount may come from ``proxmap calibrate-depth --json``
   (``--camera-mount``): the chain's mapper then gets it as ``camera.*`` parameters with
   ``use_tf_static`` off, and the offline mapper the same.
2. Meanwhile the motion ground truth is built from the whole bag (``bag.selfsup``,
   ``bag.depth_frames``, ``bag.motion_truth``), and the baselines (no prediction, unknown ->
   free, nearest known cell) and the other models (offline, with the node's rule that sensed
   cells keep their value) are scored on the offline mapper's grids, the mapper's own code; the
   recorded grids are compared with them (``input_mismatches``).
3. The first model is scored as the predictor node published it. Every method is scored on the
   same frames (usable ground truth, answered by the chain), under both protocols of ``proxmap
   evaluate`` (``learning.metrics.ProtocolAccumulator``: the paper's per-map normalised
   all-cells confusion, the evaluation cells with "left unknown", occupied F1 by distance).

Models are named by their file names (by their paths where two share one).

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

from ..inputs import (
    LASER_FOV_DEG,
    PAPER_LASER_FOV_DEG,
    PROFILES,
    laser_fov_model,
    laser_fov_parameter,
    profile,
)
from . import CliError

HELP = (
    "replay your laser or depth bag through the nodes and score them against the motion ground "
    "truth"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "bag",
        type=Path,
        help="rosbag2 directory with odometry or /tf and a LaserScan topic, or a depth Image "
        "(16UC1 or 32FC1) with its CameraInfo",
    )
    parser.add_argument(
        "--input",
        choices=tuple(PROFILES),
        help="the bag's sensor (default: scan where the bag has a LaserScan topic, else depth)",
    )
    parser.add_argument(
        "--camera-mount",
        type=Path,
        metavar="FILE",
        help="depth bags: the camera height, pitch and roll of 'proxmap calibrate-depth BAG "
        "--json FILE', used instead of the bag's /tf_static",
    )
    parser.add_argument(
        "--model",
        nargs="+",
        type=Path,
        default=[],
        help=f"model files (default: the packaged models/{profile('scan').model_file}, for a "
        f"depth bag models/{profile('depth').model_file}); the first runs in the predictor node, "
        "all are scored",
    )
    parser.add_argument("--out", type=Path, help="output folder (default out/<bag>_eval)")
    parser.add_argument(
        "--input-topic",
        metavar="TOPIC",
        help="the bag's LaserScan topic (default /scan) or depth Image topic (default "
        "/depth/image_raw)",
    )
    parser.add_argument(
        "--fov",
        type=float,
        default=LASER_FOV_DEG,
        help="laser mapper field of view in degrees, as the mapper's laser.fov (default: the "
        f"chain's, {LASER_FOV_DEG:g} = every beam, proxmap_ros/inputs.py; "
        f"{PAPER_LASER_FOV_DEG:g} = the paper's crop)",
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
        help="ground truth: frames up to M m ahead (depth bags also take the frames up to 1 m "
        "behind)",
    )
    parser.add_argument(
        "--frames", type=int, default=4, help="frames drawn in sheet.png (default 4)"
    )
    parser.add_argument(
        "--namespace", default="", help="ROS namespace for the replay and the chain"
    )


def _demo_argv(args, bag: Path, out: Path, sensor: str = "scan", mount=None) -> list[str]:
    """``proxmap demo`` arguments that run the chain on ``bag`` as bag-eval scores it."""
    if sensor == "scan":
        params = [f"occupancy_mapper:laser.fov:={laser_fov_parameter(args.fov)}"]
    else:  # a calibrate-depth mount replaces /tf_static, offline and in the chain alike
        params = [f"occupancy_mapper:camera.{k}:={v!r}" for k, v in (mount or {}).items()]
        params += ["occupancy_mapper:use_tf_static:=false"] if mount else []
    argv = ["demo", "--input", sensor, "--bag", str(bag), "--out", str(out), "--rate", "0"]
    argv += ["--param", *params] if params else []
    if args.model:
        argv += ["--model", str(args.model[0])]
    if args.input_topic:
        argv += ["--input-topic", args.input_topic]
    if args.namespace:
        argv += ["--namespace", args.namespace]
    return argv


def main(args: argparse.Namespace) -> int:
    import numpy as np

    from ..bag.io import BagReader, write_tail
    from ..bag.selfsup import fuse_truth
    from ..bag.sensor_frames import bag_frames, preflight_frames, truth_settings
    from ..core import grid as g
    from ..core.completion import completed_classes
    from ..learning.evaluation import BASELINES, write_sheet
    from ..learning.inference import GridPredictor, predict_batch
    from ..learning.near_field import markdown_near_field
    from ..ros.grid_msgs import grid_from_msg
    from . import demo
    from .bag_scoring import Chain, model_names, recorded_grids, score
    from .calibrate_depth import read_camera_mount

    if not 0.0 <= args.start_fraction < 1.0:
        raise CliError(f"--start-fraction must be in [0, 1), got {args.start_fraction}")
    if not args.bag.exists():
        raise CliError(f"bag '{args.bag}' does not exist")
    for m in args.model:
        if not m.is_file():
            raise CliError(f"--model '{m}' does not exist")
    mount = read_camera_mount(args.camera_mount) if args.camera_mount else None
    t0 = time.monotonic()
    # no sensor input, no odometry, or odometry beside the frames: say so before the replay
    sensor, topic, _ = preflight_frames(args.bag, args.input, args.input_topic)
    if mount and sensor != "depth":
        raise CliError("--camera-mount applies to depth bags only")
    models = list(args.model) or [PROFILES[sensor].model_path()]
    labels = model_names(models)
    out = args.out or Path("out") / f"{args.bag.name}_eval"
    out.mkdir(parents=True, exist_ok=True)
    with BagReader(args.bag) as reader:
        topics = reader.topics
    # the chain's topics, by the demo's rule (it replays the bag)
    demo.input_topics(topics, sensor, args.input_topic)

    from tqdm import tqdm

    fov = laser_fov_model(args.fov)
    with tqdm(total=topics[topic].count, desc=f"{sensor} frames", unit="frame") as bar:
        _, scans = bag_frames(args.bag, sensor, topic, fov=fov, mount=mount, progress=bar.update)
    first = int(round(args.start_fraction * len(scans.stamps_ns)))
    # 1. the real nodes, lock-step, as the demo runs them, on the part that is scored only
    chain_bag = args.bag
    if first > 0:
        import shutil

        chain_bag = out / "scored_part"
        shutil.rmtree(chain_bag, ignore_errors=True)
        write_tail(args.bag, chain_bag, topic, int(scans.stamps_ns[first]))
    chain = Chain(_demo_argv(args, chain_bag, out / "demo", sensor, mount), out / "chain.log")
    print(f"chain: proxmap demo on {chain_bag} in the background (log {chain.log})")
    try:
        # 2. the ground truth of the robot's motion, meanwhile
        t1 = time.monotonic()
        with tqdm(total=len(scans.stamps_ns), desc="motion truth", unit="frame") as bar:
            pairs = fuse_truth(
                scans,
                truth_settings(sensor, ahead_m=args.ahead),
                np.arange(first, len(scans.stamps_ns)),
                progress=bar.update,
            )
        t_truth = time.monotonic() - t1
        frames = [k for k in range(first, len(pairs.stamps_ns)) if pairs.usable[k]]

        # 3. scores, in batches. One torch thread: on small ops (256 x 256 grids) a second
        # thread mostly waits for the first, and on a loaded machine it slows every call
        import torch

        torch.set_num_threads(1)
        offline = {n: GridPredictor(p) for n, p in zip(labels[1:], models[1:])}

        def run_offline(p):  # the node's rule: the model's classes, sensed cells keep theirs
            def method(in_cls, counts, ks):
                classes = predict_batch(p.model, torch.from_numpy(counts), p.task, p.rule)[0]
                return completed_classes(counts, classes.numpy())

            return method

        methods = {n: (lambda f: lambda c, counts, ks: f(c))(f) for n, f in BASELINES.items()}
        methods.update({n: run_offline(p) for n, p in offline.items()})
        acc, seconds, sheet = score(pairs, frames, methods, args.frames, "score")
        rc = chain.wait()
    finally:
        chain.stop()
    if rc != 0:
        tail = chain.log.read_text().strip().splitlines()[-5:]
        raise CliError(
            f"the chain did not answer (see {chain.log}): " + " / ".join(t.strip() for t in tail)
        )
    print((out / "demo" / "summary.txt").read_text().rstrip())
    chain_summary = json.loads((out / "demo" / "summary.json").read_text())
    grids = recorded_grids(
        out / "demo" / "grids",
        ["/proxmap/observed", "/proxmap/predicted"],
        demo.parse_namespace(args.namespace),
    )
    observed, predicted = grids["/proxmap/observed"], grids["/proxmap/predicted"]
    scored = [
        k
        for k in frames
        if int(pairs.stamps_ns[k]) in observed and int(pairs.stamps_ns[k]) in predicted
    ]
    if scored != frames:  # frames the chain did not answer are left out of every row
        acc, seconds, sheet = score(pairs, scored, methods, args.frames, "score again")
    mismatched = sum(
        not np.array_equal(
            g.decode_counts(grid_from_msg(observed[int(pairs.stamps_ns[k])])[0]), pairs.inputs[k]
        )
        for k in scored
    )

    def node(in_cls, counts, ks):  # what the node published (sensed cells already kept)
        return np.stack(
            [
                g.prob_to_class(
                    g.decode_prob(grid_from_msg(predicted[int(pairs.stamps_ns[k])])[0])
                )
                for k in ks
            ]
        )

    node_acc, node_seconds, node_sheet = score(
        pairs, scored, {labels[0]: node}, args.frames, "score the node"
    )
    names = list(BASELINES) + labels
    acc.update(node_acc)
    seconds.update(node_seconds)
    for k, v in node_sheet.items():
        sheet.setdefault(k, {}).update(v)
    roles = {labels[0]: "predictor node", **{n: "offline" for n in labels[1:]}}
    results = {n: acc[n].result() for n in names} if scored else {}
    report = {
        "bag": str(args.bag),
        "input": sensor,
        # the laser input's field of view in degrees, as --fov (0 = every beam); None for depth
        "laser_fov_deg": args.fov if sensor == "scan" else None,
        "camera_mount": mount,
        "models": [{"name": n, "path": str(m), "role": roles[n]} for n, m in zip(labels, models)],
        "frames_scored": len(scored),
        "frames_in_bag": int(len(pairs.stamps_ns)),
        "usable_truth": int(pairs.usable.sum()),
        "frames_with_truth_fused": int(len(pairs.stamps_ns) - first),
        "start_fraction": args.start_fraction,
        "frames_without_output": len(frames) - len(scored),
        "input_mismatches": int(mismatched),
        "truth": pairs.truth.summary(pairs.inputs),
        "mount": pairs.mount,
        "poses": pairs.trajectory_source,
        "protocols": {
            "paper": "all cells, per-map confusion normalised by its cell count, averaged over "
            "maps (learning.metrics.paper_protocol, as proxmap evaluate)",
            "evaluation_cells": "unknown in the input, known in the motion truth; unknown class "
            "on the input-unknown cells (learning.metrics.evaluation_cell_protocol)",
            "distance": "occupied F1 on evaluation cells by distance from the robot",
        },
        "scores": {
            n: {
                "role": roles.get(n, "baseline"),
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
            k: chain_summary.get(k)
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
            "chain": round(chain.seconds, 1),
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
    print(
        markdown_near_field(
            {_label(report, n): s["near_field"] for n, s in report["scores"].items()}
        )
    )
    print(f"report:  {out / 'report.md'}")
    return 0


def _label(report, name: str) -> str:
    """A method's row name: a model's file name with its role."""
    role = report["scores"].get(name, {}).get("role", "baseline")
    return name if role == "baseline" else f"{name} ({role})"


def _machine() -> str:
    from ..learning.training import machine

    return machine() + " (bag-eval runs on the CPU)"


def _fov_text(degrees) -> str:
    """'Laser input: ...' for report.md (nothing for a depth bag)."""
    if degrees is None:
        return ""
    width = "every beam" if degrees <= 0 else f"{degrees:g} degrees"
    return f"Laser input: {width} (--fov {degrees:g}). "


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
            f"  {_label(report, name):38s} evaluation cells: F1 free {_pct(e['free']['f1'])}, "
            f"occupied {_pct(e['occupied']['f1'])}, left unknown {_pct(e['left_unknown'])} | "
            f"paper (all cells): F1 free {_pct(a['free']['f1'])}, "
            f"occupied {_pct(a['occupied']['f1'])}"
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
        _fov_text(report.get("laser_fov_deg"))
        + f"Mount: {report['mount']}; poses: {report['poses']}. {report['usable_truth']} of the "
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
        "Models (by file name) are scored as the predictor publishes them: sensed cells keep "
        "their class. The chain ran on the scored part of the drive only, beside the motion "
        "truth and the offline scoring"
        + (
            f" ({report['frames_without_output']} frames it did not answer are left out of "
            "every row)"
            if report["frames_without_output"]
            else ""
        )
        + ".",
        "",
        "## (a) The paper's protocol: all cells, per-map normalised confusion averaged over maps",
        "",
        M.markdown_paper_table({_label(report, n): s["paper"] for n, s in scores.items()}),
        "",
        "## (b) Evaluation cells (unknown in the input, known in the motion truth)",
        "",
        M.markdown_table({_label(report, n): s["evaluation_cells"] for n, s in scores.items()}),
        "",
        "## Occupied F1 by distance from the robot (evaluation cells)",
        "",
        M.markdown_distance_table(
            {_label(report, n): s["occupied_by_distance"] for n, s in scores.items()}
        ),
        "",
        "## Near field ahead of the robot (learning.near_field)",
        "",
        markdown_near_field({_label(report, n): s["near_field"] for n, s in scores.items()}),
    ]
    c = report["chain"]
    parts += ["", "## The chain", "", "```", json.dumps(c, indent=1, default=float), "```"]
    return "\n".join(parts)
