"""``proxmap demo``: the main job. A bundled bag through the whole chain, in one process.

replay -> occupancy_mapper -> predictor -> speed_governor (whichever of them this build has and
can start), all composed into one executor (``nodes.composition``). The outputs are recorded into
``OUT/grids`` (rosbag2 MCAP), a few frames are drawn into ``OUT/sheet.png`` in the paper's
colours, and ``OUT/summary.txt`` (+ ``summary.json``) says what went in, what came out, how fast,
and what was dropped or skipped (``demo_report`` writes those three).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..inputs import INPUTS, PROFILES
from . import CliError, ros_init
from . import demo_report as report

HELP = (
    "replay a bundled sample bag through the whole chain; write grids, a PNG sheet and a summary"
)

PATH_TYPE = "nav_msgs/msg/Path"
OUTPUT_FILES = ("grids", "sheet.png", "summary.txt", "summary.json")
# which bag, model, sensor topic and mapper settings go with --input: proxmap_ros/inputs.py, the
# table that the launch file and the composition read too
# the mapper's (and the sample bags') names
SENSOR_TOPIC = {name: p.sensor_topic for name, p in PROFILES.items()}
CAMERA_INFO_TOPIC = "/depth/camera_info"
SENSOR_TYPE = {"scan": "sensor_msgs/msg/LaserScan", "depth": "sensor_msgs/msg/Image"}
CAMERA_INFO_TYPE = "sensor_msgs/msg/CameraInfo"
SAMPLE_BAG = {name: p.sample_bag for name, p in PROFILES.items()}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--input",
        choices=INPUTS,
        default="depth",
        help="sensor of the bundled bag to use and occupancy_mapper input (default depth, as in "
        "the paper)",
    )
    parser.add_argument(
        "--bag", type=Path, help="another rosbag2 bag instead of the bundled sample"
    )
    parser.add_argument(
        "--out",
        type=Path,
        help="output folder (default out/<bag name>; a previous demo's files there are replaced)",
    )
    parser.add_argument(
        "--rate",
        type=float,
        default=0.0,
        help="bag time scale: 1.0 = real time, 2.0 = twice as fast; 0 (default) = lock-step, "
        "each frame waits for the chain's answer, so every frame is processed",
    )
    parser.add_argument(
        "--model",
        type=Path,
        help="predictor model (default: the packaged model of the input, "
        + ", ".join(f"models/{p.model_file} for {p.input}" for p in PROFILES.values())
        + ")",
    )
    parser.add_argument(
        "--skip",
        nargs="+",
        default=[],
        metavar="NODE",
        help="chain stages to leave out (predictor, speed_governor)",
    )
    parser.add_argument(
        "--frames", type=int, default=4, help="frames drawn in sheet.png (default 4)"
    )
    parser.add_argument(
        "--namespace",
        default="",
        help="run the chain and replay in this ROS namespace (keeps the demo apart from "
        "other nodes on the same ROS domain)",
    )
    parser.add_argument(
        "--param",
        nargs="+",
        default=[],
        metavar="NODE:NAME:=VALUE",
        help="parameter overrides, e.g. occupancy_mapper:laser.fov:=1.5708",
    )
    parser.add_argument(
        "--input-topic",
        metavar="TOPIC",
        help="the bag's sensor topic (default /scan or /depth/image_raw, else the bag's first "
        "LaserScan or Image topic)",
    )
    parser.add_argument(
        "--camera-info-topic",
        metavar="TOPIC",
        help="the bag's CameraInfo topic for --input depth (default: beside the image topic, "
        "else the bag's first CameraInfo topic)",
    )
    parser.add_argument(
        "--play-topics",
        nargs="+",
        metavar="TOPIC",
        help="bag topics to publish (default: all whose message types are installed)",
    )
    parser.add_argument(
        "--remap",
        nargs="+",
        default=[],
        metavar="OLD:=NEW",
        help="publish bag topic OLD as NEW (applied after the input topics are mapped onto "
        "the mapper's), e.g. /cmd_vel:=/cmd_vel_in",
    )


def parse_namespace(text: str) -> str:
    """'' or an absolute namespace without a trailing slash ('/demo')."""
    import re

    ns = text.strip().strip("/")
    if ns and not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*", ns):
        raise CliError(f"--namespace '{text}' is not a valid ROS namespace")
    return "/" + ns if ns else ""


def _parse_value(text: str):
    import yaml

    return yaml.safe_load(text)


def _parameters(args) -> dict[str, dict]:
    """Per node, the overrides of this run; what --input implies comes as defaults (``inputs``)."""
    params: dict[str, dict] = {
        "occupancy_mapper": {"input": args.input},
        "predictor": {"device": "cpu"},
    }
    if args.model is not None:
        if args.model.is_dir():
            raise CliError(f"--model '{args.model}' is a directory, not a model file")
        if not args.model.is_file():
            raise CliError(f"--model '{args.model}' does not exist")
        params["predictor"]["model"] = str(args.model.resolve())
    # the replay publishes the bag's time on /clock: the governor's timeouts and ramp then run on
    # bag time, so a lock-step replay (faster than the drive) governs as the robot would have
    params["speed_governor"] = {"use_sim_time": True}
    for item in args.param:
        node, sep, rest = item.partition(":")
        name, sep2, value = rest.partition(":=")
        if not (sep and sep2 and node and name):
            raise CliError(f"--param '{item}' is not of the form NODE:NAME:=VALUE")
        params.setdefault(node, {})[name] = _parse_value(value)
    return params


def input_topics(
    topics: dict, kind: str, sensor: str | None = None, info: str | None = None
) -> dict[str, str]:
    """Bag topic -> mapper topic for the sensor (and CameraInfo), picked by ``bag.io.pick_topic``
    (the named ones, else the usual names, else the bag's first topic of the right type), as the
    offline bag readers pick them. Raises CliError naming what the bag has."""
    from ..bag.io import BagError, pick_topic

    try:
        sensor_t = pick_topic(topics, SENSOR_TYPE[kind], "the bag", sensor, SENSOR_TOPIC[kind])
        out = {sensor_t: SENSOR_TOPIC[kind]}
        if kind == "depth":
            camera_info = pick_topic(
                topics, CAMERA_INFO_TYPE, "the bag", info, CAMERA_INFO_TOPIC, sensor_t
            )
            out[camera_info] = CAMERA_INFO_TOPIC
    except BagError as err:
        raise CliError(f"--input {kind}: {err}") from None
    return out


def tf2_msgs_installed() -> bool:
    """Whether /tf and /tf_static can go over the ROS graph (scripts/setup_env.sh builds them)."""
    import importlib.util

    return importlib.util.find_spec("tf2_msgs") is not None


def static_transforms_of(bag: Path):
    """The bag's /tf_static as StaticTransforms, read from the file (where the replay cannot
    publish them: no tf2_msgs installed)."""
    from ..bag.frames import static_tree

    return static_tree(bag).transforms()


def _prepare_out(out: Path) -> None:
    """Replace a previous demo's files; refuse a folder that holds anything else."""
    import shutil

    if out.exists():
        if not out.is_dir():
            raise CliError(f"--out '{out}' exists and is not a folder")
        foreign = [p.name for p in out.iterdir() if p.name not in OUTPUT_FILES]
        if foreign or (any(out.iterdir()) and not (out / "summary.json").exists()):
            raise CliError(
                f"'{out}' holds files that are not a previous demo's "
                f"({', '.join(sorted(foreign)[:3])}"
                f"{'...' if len(foreign) > 3 else ''}); choose another --out"
            )
        for name in OUTPUT_FILES:
            path = out / name
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()
    out.mkdir(parents=True, exist_ok=True)


def main(args: argparse.Namespace) -> int:
    from ..resources import bag_path

    if args.rate < 0:
        raise CliError(f"--rate must be >= 0, got {args.rate}")
    if args.frames < 1:
        raise CliError(f"--frames must be at least 1, got {args.frames}")
    ns = parse_namespace(args.namespace)
    optional = ("predictor", "speed_governor")
    unknown = set(args.skip) - set(optional)
    if unknown:
        raise CliError(
            f"--skip: unknown stage {', '.join(sorted(unknown))} (choose from "
            f"{', '.join(optional)})"
        )
    chosen = PROFILES[args.input]
    bag = args.bag or bag_path(chosen.sample_bag)
    if not bag.exists():
        raise CliError(
            f"bag '{bag}' does not exist"
            + ("" if args.bag else "; make it with 'proxmap bags make'")
        )
    out = args.out or Path("out") / bag.name
    parameters = _parameters(args)
    _prepare_out(out)

    import rclpy
    from rclpy.node import Node
    from tqdm import tqdm

    from ..bag.io import BagReader
    from ..bag.replay import BagReplayer, ReplayOptions, parse_remaps, spinning
    from ..nodes.composition import CHAIN, Stage, build_chain, make_executor
    from ..ros.errors import StartupError

    stages = [s for s in CHAIN if s.name not in args.skip]
    ros_init(["--ros-args", "-r", f"__ns:={ns}"] if ns else [])
    built: list[tuple[Stage, Node]] = []
    own: list[Node] = []  # the replay's node
    try:
        try:
            built, skipped = build_chain(stages, parameters, defaults=chosen.chain_defaults())
        except StartupError as err:
            raise CliError(str(err)) from err
        names = [stage.name for stage, _ in built]
        print(f"chain: replay -> {' -> '.join(names)}")
        for stage, reason in skipped:
            print(f"  {stage.name} left out: {reason}")
        grid_outputs = [s.grid_output for s, _ in built if s.grid_output]
        record = [ns + t for s, _ in built for t in s.outputs]

        with BagReader(bag) as reader:
            topics = reader.topics
        inputs = input_topics(topics, args.input, args.input_topic, args.camera_info_topic)
        sensor_topic = next(iter(inputs))
        remap = {t: ns + t for t in topics}
        remap.update({t: ns + live for t, live in inputs.items()})
        if "speed_governor" in names:
            # the planner's command is what the governor scales
            remap["/cmd_vel_nav"] = ns + "/cmd_vel_in"
        remap.update({k: ns + v for k, v in parse_remaps(args.remap).items()})
        play = list(args.play_topics) if args.play_topics else None
        if play is not None:
            play += [t for t in inputs if t not in play]  # the chain cannot run without its input
        from ..nodes.occupancy_mapper import OccupancyMapperNode

        mapper = next(n for s, n in built if s.name == "occupancy_mapper")
        assert isinstance(mapper, OccupancyMapperNode)  # CHAIN's occupancy_mapper stage
        if not tf2_msgs_installed():  # else the replay publishes /tf_static to the live mapper
            mapper.add_static_transforms(static_transforms_of(bag))
        options = ReplayOptions(
            rate=args.rate,
            remap=remap,
            record=record,
            pace_input=sensor_topic,
            play_topics=play,
            pace_output=ns + grid_outputs[-1],
            pace_timeout_s=5.0,
            settle_s=2.0,
            clock=True,
        )
        replay_node = Node("proxmap_demo_replay")
        own.append(replay_node)
        replayer = BagReplayer(replay_node, bag, out / "grids", options)
        if replayer.left_out_line():
            print(replayer.left_out_line())
        executor = make_executor([n for _, n in built] + own)
        with spinning(executor), tqdm(total=replayer.total, desc="replay", unit="msg") as bar:
            result = replayer.run(bar.update)
        figures = {stage.name: report.node_figures(node) for stage, node in built}
        stage_outputs = {stage.name: stage.outputs for stage, _ in built}
        mount = mapper.mount_source
    finally:
        for node in [n for _, n in built] + own:
            node.destroy_node()
        rclpy.try_shutdown()

    grids, scales = report.read_outputs(out / "grids", ns)
    if not any(info.msgtype == PATH_TYPE for info in topics.values()):
        # with no plan the governor holds zero (it fails towards zero), a figure of the bag's
        # contents, not of the chain: reported as no scale, as before it published on a timer
        scales = []
    frames_in = result.published.get(ns + SENSOR_TOPIC[args.input], 0)
    print(f"mount:   {mount}")
    summary = report.summarise(
        bag=bag,
        input_kind=args.input,
        rate=args.rate,
        out=out,
        ns=ns,
        chain=names,
        skipped=skipped,
        frames_in=frames_in,
        sensor_topic=sensor_topic,
        mount=mount,
        result=result,
        figures=figures,
        stage_outputs=stage_outputs,
        scales=scales,
    )
    text = report.format_summary(summary)
    sheet = report.sheet(
        grids,
        args.frames,
        out / "sheet.png",
        footer=f"{bag.name}: {frames_in} frames in, "
        + ", ".join(
            f"{t.rsplit('/', 1)[-1]} {n}" for t, n in summary["outputs"].items() if t in grids
        ),
    )
    summary["sheet"] = str(sheet) if sheet else None
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    (out / "summary.txt").write_text(text + "\n")
    print(text)
    if sheet:
        print(f"sheet:   {sheet}")
    if not grids.get(grid_outputs[-1]):
        print(f"proxmap demo: error: no {grid_outputs[-1]} came out of the chain")
        return 1
    return 0
