"""``proxmap <verb> ...``: dispatcher. Verb modules are imported lazily so ``proxmap --help``
and light verbs do not pay for torch."""

from __future__ import annotations

import argparse
import importlib
import sys

from .. import shutdown
from . import CliError

# verb -> module under proxmap_ros.cli
VERBS = {
    "demo": "demo",  # the main job: bundled bag through the whole chain
    "replay": "replay",  # replay a bag through running nodes, record outputs
    "bags": "bags",  # make the bundled simulator bags
    "dataset": "dataset",  # generate / preview simulator datasets
    "train": "train",  # train a model variant
    "evaluate": "evaluate",  # Table I/II metrics
    "export-onnx": "export_onnx",  # ONNX file for the predictor's onnxruntime backend
    "bag-dataset": "bag_dataset",  # training pairs from your own laser bags (motion ground truth)
    "bag-eval": "bag_eval",  # score the chain on your own bag against its motion ground truth
    "navigate": "navigate",  # closed-loop episodes, Table III
    # depth camera height, pitch, roll from the floor in a bag
    "calibrate-depth": "calibrate_depth",
}


def _load(verb: str):
    return importlib.import_module(f"proxmap_ros.cli.{VERBS[verb]}")


def _domain_errors() -> tuple[type[BaseException], ...]:
    """Library error types that mean 'bad input', reported in one line rather than a traceback.

    Evaluated only when an error reaches ``main`` (an ``except`` clause's expression), so the
    imports cost nothing on success; each layer's errors module imports without torch.
    """
    from ..bag.errors import BagError
    from ..core.errors import InputRejected
    from ..data.shards import DatasetError
    from ..learning.errors import CheckpointError

    return (
        CliError,
        InputRejected,
        DatasetError,
        BagError,
        CheckpointError,
        FileNotFoundError,
        PermissionError,
        IsADirectoryError,
        NotADirectoryError,
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="proxmap", description="ProxMaP tools for ROS 2 robots")
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    for verb in VERBS:
        try:
            module = _load(verb)
        except ModuleNotFoundError as err:
            if err.name != f"proxmap_ros.cli.{VERBS[verb]}":
                raise
            continue  # verb not part of this build
        p = sub.add_parser(verb, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_main=module.main, _verb=verb)
    return parser


def main(argv=None) -> int:
    """Parse, run the verb; bad input is one line and exit 2, SIGINT or SIGTERM exit 130.

    The first SIGINT or SIGTERM (to the process or its whole group, repeated or not) raises
    ``KeyboardInterrupt`` in the main thread, once: every verb unwinds through its ``finally``
    blocks, later signals cannot interrupt that, and verbs that use rclpy (``replay``, ``demo``)
    init it without its own handlers (``ros_init``), so no context dies under running code.
    """
    with shutdown.handling(shutdown.interrupt):
        return _dispatch(argv)


def _dispatch(argv) -> int:
    verb = "?"
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "verb", None):
            parser.print_help()
            return 2
        verb = args._verb
        return int(args._main(args) or 0)
    except _domain_errors() as err:
        print(f"proxmap {verb}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"proxmap {verb}: interrupted", file=sys.stderr)
        return shutdown.EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
