"""What ``launch/proxmap.launch.py`` starts, as plain data: testable without the launch package.

Launch and launch_ros are not pip wheels, so the launch file stays a thin translation of
``chain_nodes()`` into ``launch_ros`` actions and all of its decisions live here, where the tests
run them. Parameters of each node come in rising precedence, the order launch_ros applies them:

1. what the input implies (``inputs.PROFILES``: the model file, the laser field of view the
   model was trained on), so ``input:=scan`` loads ``models/proxmap_laser.pt``;
2. ``config/<node>.yaml`` from the share directory, where it exists (the user's robot);
3. what the launch arguments name explicitly (``input``, ``model``, ``use_sim_time``).

This module imports neither rclpy nor launch.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Union

from .inputs import DEFAULT_INPUT, INPUTS, profile

__all__ = ["NodeSpec", "chain_nodes", "flag", "ARGUMENTS"]

PACKAGE = "proxmap_ros"
ParameterSource = Union[str, dict]  # a parameter file path or a dict, as launch_ros takes them

# launch argument -> (default, description); the launch file declares exactly these
ARGUMENTS: dict[str, tuple[str, str]] = {
    "input": (
        DEFAULT_INPUT,
        "occupancy_mapper input: depth (Image + CameraInfo) or scan (LaserScan); it also picks "
        "the model and the laser field of view the model was trained on",
    ),
    "model": (
        "",
        "predictor model file (empty: config/predictor.yaml, else the packaged model for the "
        "input)",
    ),
    "predictor": ("true", "start the predictor"),
    "speed_governor": ("true", "start the speed governor"),
    "use_sim_time": (
        "false",
        "run the nodes on /clock (e.g. `ros2 bag play --clock`); the grids carry their "
        "sensor's header stamps either way",
    ),
    "managed": (
        "true",
        "start lifecycle nodes unconfigured and bring them to active from launch (configure, "
        "then activate); false: the nodes configure and activate themselves (autostart)",
    ),
}


@dataclass(frozen=True)
class NodeSpec:
    """One node of the chain: its console script, node name and parameter sources in order.

    ``managed``: launch starts it as a lifecycle node with ``autostart:=false`` and drives it
    through configure and activate itself (launch_ros ``LifecycleNode`` and state events).
    """

    executable: str
    name: str
    parameters: list[ParameterSource] = field(default_factory=list)
    managed: bool = False


def flag(text: str) -> bool:
    """A launch argument's boolean ('true'/'1'/'yes'/'on'); ValueError for anything unclear."""
    value = text.strip().lower()
    if value in ("true", "1", "yes", "on"):
        return True
    if value in ("false", "0", "no", "off"):
        return False
    raise ValueError(f"'{text}' is not a boolean (true or false)")


def _params_file(config_dir: str | None, name: str) -> list[ParameterSource]:
    if not config_dir:
        return []
    path = os.path.join(config_dir, f"{name}.yaml")
    return [path] if os.path.isfile(path) else []


def chain_nodes(arguments: dict[str, str], config_dir: str | None = None) -> list[NodeSpec]:
    """The nodes to start for the launch arguments (missing ones take ``ARGUMENTS``' defaults)."""
    args = {name: default for name, (default, _) in ARGUMENTS.items()}
    args.update({k: v for k, v in arguments.items() if v is not None})
    unknown = set(args) - set(ARGUMENTS)
    if unknown:
        raise ValueError(f"unknown launch arguments: {', '.join(sorted(unknown))}")
    if args["input"] not in INPUTS:
        raise ValueError(f"input '{args['input']}' is not one of {', '.join(INPUTS)}")
    chosen = profile(args["input"])
    defaults = chosen.chain_defaults()
    is_managed = flag(args["managed"])
    # autostart is the nodes' own start-up (read-only); launch owns it, so it comes last
    common: dict[str, Any] = {
        "use_sim_time": flag(args["use_sim_time"]),
        "autostart": not is_managed,
    }

    def spec(name: str, explicit: dict[str, Any]) -> NodeSpec:
        implied = defaults.get(name, {})
        return NodeSpec(
            name,
            name,
            ([dict(implied)] if implied else [])
            + _params_file(config_dir, name)
            + [dict(common, **explicit)],
            managed=is_managed,
        )

    nodes = [spec("occupancy_mapper", {"input": chosen.input})]
    if flag(args["predictor"]):
        nodes.append(spec("predictor", {"model": args["model"]} if args["model"] else {}))
    if flag(args["speed_governor"]):
        nodes.append(spec("speed_governor", {}))
    return nodes
