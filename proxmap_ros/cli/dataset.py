"""``proxmap dataset``: generate simulator datasets, look at them, look at their worlds.

proxmap dataset generate --domain living --split train --sensor depth --out data/living_depth_train
proxmap dataset generate --from-manifest data/living_depth_train --out /tmp/again
proxmap dataset preview data/living_depth_train --out preview.png
proxmap dataset stats data/living_depth_train
proxmap dataset world --domain living --room 3 --out world.png
"""

from __future__ import annotations

import argparse

from . import CliError

HELP = "generate / preview simulator datasets (ProxMaP three-view pairs)"

#: the path views new datasets get (CollectionParams.path_views / path_turns_deg): from 1 and
#: 0.5 m behind with the pose's heading and with the heading of a robot that turned on the spot
#: by 45 or 90 degrees to it (these see the camera's blind floor ahead, x < 0.5 m), and from 1
#: and 2 m ahead (what the next seconds of driving show)
DEFAULT_PATH_VIEWS = (-1.0, -0.5, 1.0, 2.0)
DEFAULT_PATH_TURNS = (45.0, -45.0, 90.0, -90.0)


def _floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError as err:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from err


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)

    gen = sub.add_parser("generate", help="render a dataset of input/target count pairs")
    gen.add_argument("--domain", choices=("living", "apartment"), default="living")
    gen.add_argument(
        "--split",
        choices=("train", "val", "test"),
        default="train",
        help="living: train = rooms 0-17, val = rooms 18-19, test = rooms 20-29; "
        "apartment: test only",
    )
    gen.add_argument(
        "--sensor",
        choices=("depth", "laser", "wei"),
        default="depth",
        help="depth: three 0.5 m cameras; laser: three 90 degree lasers; "
        "wei: Wei et al.'s lower/higher tilted cameras",
    )
    gen.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="size relative to the default set, (0, 1] (the default sets keep every living "
        "train/val and apartment pose and 70%% of the living test poses: "
        "close to the paper's sizes)",
    )
    gen.add_argument("--out", required=True, help="dataset directory to write")
    gen.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    gen.add_argument("--seed", type=int, default=0, help="world family / pose randomness")
    gen.add_argument(
        "--rooms", type=str, default=None, help="comma-separated room ids instead of the split's"
    )
    gen.add_argument(
        "--side-yaw", type=float, default=30.0, help="Cam_Left/Right yaw, degrees (default 30)"
    )
    gen.add_argument(
        "--side-inward", action="store_true", help="turn the side cameras inward, not outward"
    )
    gen.add_argument(
        "--max-occupied",
        type=float,
        default=0.2,
        help="drop pairs whose target is more than this fraction occupied (default 0.2)",
    )
    gen.add_argument(
        "--occupied-basis",
        choices=("known", "all"),
        default="known",
        help="--max-occupied is a fraction of the target's known cells (default) or of all cells",
    )
    gen.add_argument(
        "--noise",
        choices=("auto", "on", "off"),
        default="auto",
        help="sensor noise: auto = apartment only",
    )
    gen.add_argument(
        "--no-floor-fill",
        action="store_true",
        help="depth/wei: count floor points only, as the paper does (striped floor at range); "
        "default: also free the floor between neighbouring floor pixels, as the node does",
    )
    gen.add_argument(
        "--grid-step",
        type=float,
        default=0.5,
        help="pose grid spacing in metres (default 0.5, the paper's; cluttered rooms keep "
        "fewer poses, a finer grid gives back the pairs)",
    )
    gen.add_argument(
        "--world-version",
        type=int,
        default=None,
        help="simulator generator version to build the worlds with (default: the newest)",
    )
    gen.add_argument(
        "--laser-fov",
        type=float,
        default=90.0,
        help="laser field of view, degrees (default 90, the paper's robot)",
    )
    gen.add_argument(
        "--laser-step", type=float, default=0.25, help="laser angular step, degrees (default 0.25)"
    )
    gen.add_argument(
        "--laser-range-max", type=float, default=10.0, help="laser maximum range, m (default 10)"
    )
    gen.add_argument(
        "--laser-randomize",
        action="store_true",
        help="draw the laser per pair: FoV 90-360 deg, step 0.25-1 deg, range 3.5-12 m, noise, "
        "dropouts and spurious returns (the input only; the target views stay clean)",
    )
    gen.add_argument(
        "--path-views",
        type=_floats,
        default=None,
        metavar="METRES",
        help="views from the robot's own way fused into the target, metres along the heading "
        "(negative = behind), comma-separated (default for depth and laser: "
        f"{','.join(f'{v:g}' for v in DEFAULT_PATH_VIEWS)}; wei: none)",
    )
    gen.add_argument(
        "--path-turns",
        type=_floats,
        default=None,
        metavar="DEGREES",
        help="each view from behind also with the heading turned by these angles (a robot that "
        "turned on the spot at the pose; default "
        f"{','.join(f'{v:g}' for v in DEFAULT_PATH_TURNS)})",
    )
    gen.add_argument(
        "--no-path-views",
        action="store_true",
        help="the paper's three views only (Cam_Center, Cam_Left, Cam_Right): targets that never "
        "know the camera's blind floor just ahead",
    )
    gen.add_argument("--keep-views", action="store_true", help="also store the side views' counts")
    gen.add_argument(
        "--from-manifest",
        default=None,
        metavar="DIR",
        help="regenerate exactly the dataset described by DIR/manifest.json",
    )
    gen.add_argument(
        "--overwrite", action="store_true", help="replace an existing dataset at --out"
    )
    gen.add_argument("--no-progress", action="store_true")

    pre = sub.add_parser("preview", help="PNG sheet of input/target pairs in the paper's colours")
    pre.add_argument("directory")
    pre.add_argument("--out", required=True)
    pre.add_argument("--pairs", type=int, default=6)
    pre.add_argument("--seed", type=int, default=0, help="which pairs to pick")

    sta = sub.add_parser(
        "stats", help="how much of the floor just ahead of the robot the inputs and targets know"
    )
    sta.add_argument("directory")
    sta.add_argument(
        "--recount",
        action="store_true",
        help="count from the shards even where the manifest has the figures",
    )

    wor = sub.add_parser("world", help="top-down picture of a world with its sampled poses")
    wor.add_argument("--domain", choices=("living", "apartment"), default="living")
    wor.add_argument("--room", type=int, default=0)
    wor.add_argument("--seed", type=int, default=0)
    wor.add_argument("--out", required=True)


def main(args) -> int:
    if args.action == "generate":
        return _generate(args)
    if args.action == "preview":
        from ..sim.pictures import preview_pairs

        path = preview_pairs(args.directory, args.out, pairs=args.pairs, seed=args.seed)
        print(f"wrote {path}")
        return 0
    if args.action == "stats":
        return _stats(args)
    if args.action == "world":
        from ..sim.pictures import world_picture
        from ..sim.world import WorldError

        try:
            path = world_picture(args.domain, args.room, args.out, seed=args.seed)
        except WorldError as err:
            raise CliError(str(err)) from err
        print(f"wrote {path}")
        return 0
    raise CliError(f"unknown action {args.action!r}")


def _generate(args) -> int:
    from ..sim.collect import CollectionParams, default_scale
    from ..sim.dataset import generate, regenerate
    from ..sim.world import SUPPORTED_VERSIONS, WorldError, split_rooms

    if args.workers < 1:
        raise CliError("--workers must be at least 1")
    if args.from_manifest:
        manifest = regenerate(
            args.from_manifest,
            args.out,
            workers=args.workers,
            progress=not args.no_progress,
            overwrite=args.overwrite,
        )
    else:
        try:
            split_rooms(args.domain, args.split)
            if not 0.0 < args.scale <= 1.0:
                raise CliError(f"--scale must be in (0, 1], got {args.scale}")
            scale = default_scale(args.domain, args.split) * args.scale
            if args.world_version is not None and args.world_version not in SUPPORTED_VERSIONS:
                raise CliError(
                    f"--world-version must be one of {', '.join(map(str, SUPPORTED_VERSIONS))}"
                )
            if not (
                0.0 < args.laser_fov <= 360.0
                and args.laser_step > 0
                and args.laser_range_max > 0.05
            ):
                raise CliError(
                    "--laser-fov must be in (0, 360], --laser-step and --laser-range-max positive"
                )
            laser_beams = int(round(args.laser_fov / args.laser_step)) + 1
            path_views, path_turns = _path_views(args)
            version = {} if args.world_version is None else {"world_version": args.world_version}
            params = CollectionParams(
                sensor=args.sensor,
                seed=args.seed,
                scale=scale,
                occupied_basis=args.occupied_basis,
                side_yaw_deg=args.side_yaw,
                side_outward=not args.side_inward,
                max_occupied_fraction=args.max_occupied,
                noise=args.noise,
                keep_views=args.keep_views,
                depth_floor_fill=not args.no_floor_fill,
                grid_step=args.grid_step,
                laser_fov_deg=args.laser_fov,
                laser_beams=laser_beams,
                laser_range_max=args.laser_range_max,
                laser_randomize=args.laser_randomize,
                path_views=path_views,
                path_turns_deg=path_turns,
                **version,
            )
        except (WorldError, ValueError) as err:
            raise CliError(str(err)) from err
        rooms = None
        if args.rooms:
            try:
                rooms = [int(r) for r in args.rooms.split(",")]
            except ValueError as err:
                raise CliError(
                    f"--rooms must be comma-separated integers, got {args.rooms!r}"
                ) from err
        try:
            manifest = generate(
                args.out,
                args.domain,
                args.split,
                params,
                workers=args.workers,
                progress=not args.no_progress,
                overwrite=args.overwrite,
                rooms=rooms,
            )
        except WorldError as err:
            raise CliError(str(err)) from err
    s = manifest["stats"]
    print(
        f"{args.out}: {manifest['num_pairs']} pairs from {len(manifest['rooms'])} rooms in "
        f"{s['seconds']} s "
        f"({s['poses']} poses: {s['sides_blocked']} with a blocked side view, {s['too_occupied']} "
        "over the "
        f"occupied limit, {s['rejected']} rejected)"
    )
    if "near_field" in s:
        from ..sim.nearfield import format_summary

        print(format_summary(s["near_field"]))
    return 0


def _path_views(args) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The path views of a new dataset: the defaults for depth and laser, none for wei (its
    pairs are the authors' two cameras at one pose) or with --no-path-views."""
    if args.no_path_views:
        if args.path_views or args.path_turns:
            raise CliError("--no-path-views cannot be combined with --path-views/--path-turns")
        return (), ()
    if args.sensor == "wei" and args.path_views is None:
        return (), ()
    views = DEFAULT_PATH_VIEWS if args.path_views is None else args.path_views
    turns = DEFAULT_PATH_TURNS if args.path_turns is None else args.path_turns
    if not any(v < 0 for v in views):
        turns = ()
    return tuple(views), tuple(turns)


def _stats(args) -> int:
    from ..data.shards import DatasetError, read_manifest
    from ..sim.nearfield import format_summary, tally_dataset

    try:
        manifest = read_manifest(args.directory)
        summary = manifest.get("stats", {}).get("near_field")
        if summary is None or args.recount:
            summary = tally_dataset(args.directory)
    except DatasetError as err:
        raise CliError(str(err)) from err
    params = manifest.get("params", {})
    views = params.get("path_views") or []
    turns = params.get("path_turns_deg") or []
    print(
        f"{args.directory}: {manifest.get('num_pairs', summary['pairs'])} pairs, "
        f"{manifest.get('domain', '?')}/{manifest.get('split', '?')}/"
        f"{manifest.get('sensor', '?')}; path views {list(views) or 'none'}"
        + (f", turned by {list(turns)} degrees" if turns else "")
    )
    print(format_summary(summary))
    print(summary["definition"])
    return 0
