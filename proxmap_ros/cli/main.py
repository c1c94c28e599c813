"""``proxmap <verb> ...``: dispatcher. Verb modules are imported lazily so ``proxmap --help``
and light verbs do not pay for torch."""

from __future__ import annotations

import argparse
import importlib
import sys

from . import CliError

# verb -> module under proxmap_ros.cli
VERBS = {
    "demo": "demo",          # the main job: bundled bag through the whole chain
    "replay": "replay",      # replay a bag through running nodes, record outputs
    "bags": "bags",          # make the bundled simulator bags
    "dataset": "dataset",    # generate / preview simulator datasets
    "train": "train",        # train a model variant
    "evaluate": "evaluate",  # Table I/II metrics
    "export-onnx": "export_onnx",  # ONNX file for the predictor's onnxruntime backend
    "navigate": "navigate",  # closed-loop episodes, Table III
}


def _load(verb: str):
    return importlib.import_module(f"proxmap_ros.cli.{VERBS[verb]}")


def _domain_errors() -> tuple[type[BaseException], ...]:
    """Library error types that mean 'bad input', reported in one line rather than a traceback."""
    from ..core.errors import InputRejected
    from ..data.shards import DatasetError
    errors: list[type[BaseException]] = [CliError, InputRejected, DatasetError, FileNotFoundError,
                                         PermissionError, IsADirectoryError, NotADirectoryError]
    for mod, name in (("proxmap_ros.bag.io", "BagError"), ("proxmap_ros.learning.checkpoint", "CheckpointError")):
        try:
            errors.append(getattr(importlib.import_module(mod), name))
        except (ImportError, AttributeError):
            pass
    return tuple(errors)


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
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "verb", None):
        parser.print_help()
        return 2
    try:
        return int(args._main(args) or 0)
    except _domain_errors() as err:
        print(f"proxmap {args._verb}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"proxmap {args._verb}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
