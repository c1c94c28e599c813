"""The whole chain in one process: occupancy_mapper -> predictor -> speed_governor.

rclpy's form of composition: several nodes in one process, each spun by its own single-threaded
executor on its own thread (``ros.executors.PerNodeExecutors``, which says why not one
``MultiThreadedExecutor``). It is how the
pip install runs the chain without a launch system, and how ``proxmap demo`` replays a bag
through it. ``CHAIN`` lists the stages in order, each naming its node class explicitly
(``"module:Class"``, as an entry point does); a stage whose module is not part of this build is
left out. Adding a node is one ``Stage`` line.

Every node class is built as ``cls(node_name, context=..., parameter_overrides={...})``, the
convention the package's nodes follow so they can be composed into any rclpy context.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import os
import sys
from dataclasses import dataclass
from typing import Any, Sequence

from rclpy.node import Node

from .. import shutdown
from ..ros.errors import StartupError
from ..ros.executors import PerNodeExecutors
from ..ros.parameters import parameter_defaults

__all__ = [
    "Stage",
    "CHAIN",
    "CompositionError",
    "node_class",
    "build_chain",
    "make_executor",
    "main",
]


@dataclass(frozen=True)
class Stage:
    name: str  # node name and console script
    # "module:Class" of the node, registered here rather than guessed from the name
    node_class: str
    outputs: tuple[str, ...]  # topics worth recording, in chain order
    grid_output: str | None = None  # the grid this stage answers each sensor frame with

    @property
    def module(self) -> str:
        return self.node_class.partition(":")[0]


CHAIN: tuple[Stage, ...] = (
    Stage(
        "occupancy_mapper",
        "proxmap_ros.nodes.occupancy_mapper:OccupancyMapperNode",
        ("/proxmap/observed",),
        "/proxmap/observed",
    ),
    Stage(
        "predictor",
        "proxmap_ros.nodes.predictor:PredictorNode",
        ("/proxmap/predicted", "/proxmap/free_confidence"),
        "/proxmap/predicted",
    ),
    Stage(
        "speed_governor",
        "proxmap_ros.nodes.speed_governor:SpeedGovernor",
        ("/proxmap/speed_scale", "/cmd_vel"),
    ),
)


class CompositionError(StartupError):
    """A stage cannot be built in-process (missing class, constructor without
    context/overrides)."""


def node_class(stage: Stage) -> type[Node] | None:
    """The stage's registered Node subclass, or None when its module is not part of this build."""
    module_name, _, class_name = stage.node_class.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name == module_name:
            return None
        raise
    cls = getattr(module, class_name, None)
    if not (inspect.isclass(cls) and issubclass(cls, Node)):
        raise CompositionError(
            f"stage '{stage.name}' names {stage.node_class}, which is not a Node class"
        )
    return cls


def instantiate(
    cls: type[Node],
    name: str,
    context=None,
    parameters: dict[str, Any] | None = None,
    defaults: dict[str, Any] | None = None,
) -> Node:
    """Build one node in ``context`` with parameter overrides, by the package's constructor
    convention.

    ``defaults`` replace the node's built-in defaults (what an input implies, ``inputs.PROFILES``)
    but, unlike ``parameters``, lose to the command line (``--ros-args -p``, ``--params-file``).
    """
    params = inspect.signature(cls.__init__).parameters
    takes_kwargs = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    kwargs: dict[str, Any] = {}
    if context is not None:
        if "context" not in params and not takes_kwargs:
            raise CompositionError(
                f"{cls.__name__}() takes no 'context'; it cannot join this composition"
            )
        kwargs["context"] = context
    if parameters:
        if "parameter_overrides" not in params and not takes_kwargs:
            raise CompositionError(
                f"{cls.__name__}() takes no 'parameter_overrides'; cannot set "
                f"{', '.join(sorted(parameters))}"
            )
        kwargs["parameter_overrides"] = dict(parameters)
    with parameter_defaults(defaults):
        if "node_name" in params or any(
            p.kind is inspect.Parameter.VAR_POSITIONAL for p in params.values()
        ):
            return cls(name, **kwargs)
        return cls(**kwargs)


def build_chain(
    stages: Sequence[Stage] = CHAIN,
    parameters: dict[str, dict[str, Any]] | None = None,
    context=None,
    required: Sequence[str] = ("occupancy_mapper",),
    defaults: dict[str, dict[str, Any]] | None = None,
) -> tuple[list[tuple[Stage, Node]], list[tuple[Stage, str]]]:
    """Build every stage that exists and starts; (built, skipped-with-reason).

    ``parameters`` and ``defaults`` are per stage name, as ``instantiate`` takes them.

    A stage named in ``required`` that is missing or fails to start raises ``StartupError``; any
    other such stage is skipped with its reason (a predictor without a trained model, say), so the
    chain runs as far as this build allows.
    """
    parameters = parameters or {}
    defaults = defaults or {}
    built: list[tuple[Stage, Node]] = []
    skipped: list[tuple[Stage, str]] = []
    try:
        for stage in stages:
            cls = node_class(stage)
            if cls is None:
                reason = f"module {stage.module} is not part of this build"
                if stage.name in required:
                    raise StartupError(f"{stage.name}: {reason}")
                skipped.append((stage, reason))
                continue
            try:
                node = instantiate(
                    cls, stage.name, context, parameters.get(stage.name), defaults.get(stage.name)
                )
                built.append((stage, node))
            except StartupError as err:
                if stage.name in required:
                    raise StartupError(f"{stage.name}: {err}") from err
                skipped.append((stage, str(err)))
    except BaseException:
        for _, node in built:
            node.destroy_node()
        raise
    return built, skipped


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(our own arguments, ``--ros-args ...``): rclpy gets only the ROS part, argparse the rest.

    Handing rclpy the whole command line lets it misread our options (``A:=B`` alone is taken for
    a deprecated remap rule, with a warning); handing argparse the ROS part makes it refuse them.
    """
    own: list[str] = []
    ros: list[str] = []
    in_ros = False
    for arg in argv:
        if arg == "--ros-args":
            in_ros = True
            ros.append(arg)
        elif in_ros and arg == "--":  # rcl's end of the ROS arguments
            in_ros = False
        elif in_ros:
            ros.append(arg)
        else:
            own.append(arg)
    return own, ros


def make_executor(nodes: Sequence[Node], context=None) -> PerNodeExecutors:
    """A thread per node: slow inference in one node must not stall the others."""
    return PerNodeExecutors(nodes, context=context, survive_errors=True)


def main(argv=None) -> int:
    """``python -m proxmap_ros.nodes.composition --input depth``: the live chain in one process."""
    from ..inputs import DEFAULT_INPUT, INPUTS

    parser = argparse.ArgumentParser(
        description="run the proxmap chain in one process; --ros-args after "
        "the options apply to every node"
    )
    parser.add_argument(
        "--input",
        choices=INPUTS,
        default=DEFAULT_INPUT,
        help="occupancy_mapper input; it also picks the model and the laser field of view "
        "the model was trained on (proxmap_ros/inputs.py)",
    )
    parser.add_argument(
        "--model", help="predictor model (default: the packaged model for --input)"
    )
    parser.add_argument(
        "--only",
        nargs="+",
        metavar="NODE",
        choices=[s.name for s in CHAIN],
        help="stages to run (default: all available)",
    )
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else list(argv))
    args = parser.parse_args(own)
    parameters: dict[str, dict[str, Any]] = {"occupancy_mapper": {"input": args.input}}
    if args.model is not None:
        if not os.path.isfile(args.model):
            print(f"[composition] error: --model '{args.model}' is not a file", file=sys.stderr)
            return 2
        parameters["predictor"] = {"model": os.path.abspath(args.model)}
    stages = [s for s in CHAIN if args.only is None or s.name in args.only]
    # as ros.run.run_node: SIGINT/SIGTERM end it with 0, no traceback, after each node's last
    # words (the governor's zero) while the context still lives
    import rclpy

    from ..ros.run import say_goodbye

    alive: list[Node] = []

    def stop() -> None:
        say_goodbye(alive)
        rclpy.try_shutdown()

    with shutdown.handling(stop):
        return _run_chain(stages, parameters, args.input, ros_args, alive)


def _run_chain(stages, parameters, input_name: str, ros_args, alive: list[Node]) -> int:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    from ..inputs import profile
    from ..ros.run import say_goodbye

    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    built: list[tuple[Stage, Node]] = []
    try:
        if shutdown.requested():
            return 0
        built, skipped = build_chain(
            stages, parameters, defaults=profile(input_name).chain_defaults()
        )
        alive.extend(node for _, node in built)
        for stage, reason in skipped:
            print(f"[composition] {stage.name} not started: {reason}", file=sys.stderr)
        if not shutdown.requested():
            make_executor([n for _, n in built]).spin()
    except StartupError as err:
        if shutdown.requested():  # a stage failed because the context went away under it
            return 0
        print(f"[composition] error: {err}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if not shutdown.requested():
            raise
    finally:
        say_goodbye(alive)
        for _, node in built:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
