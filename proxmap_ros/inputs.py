"""Which model and which mapper settings go with each sensor input: the one table.

The two kinds of map look different (depth: free space from floor points and the floor fill
between them; laser: free space by ray traversal within the field of view the laser data was
collected with), so each input has its own model, and the mapper must crop the laser to the
field of view that model was trained on. ``proxmap demo``, ``ros2 launch proxmap_ros
proxmap.launch.py`` and ``python -m proxmap_ros.nodes.composition`` all read this table, so
``input:=scan`` means the same thing everywhere.

The values are chain *defaults*: they replace the nodes' built-in defaults, while a parameter
file, a ``-p`` on the command line or an explicit override still wins (see
``ros.parameters.parameter_defaults`` and ``launch_plan``).

This module imports neither rclpy nor torch: the launch file imports it too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "DEFAULT_INPUT",
    "InputProfile",
    "INPUTS",
    "LASER_TRAINING_FOV_DEG",
    "PROFILES",
    "profile",
]


@dataclass(frozen=True)
class InputProfile:
    """One sensor input of the chain and what goes with it."""

    input: str  # occupancy_mapper's ``input`` parameter
    model_file: str  # under the package's models/
    sensor_topic: str  # the topic a frame arrives on (paces the demo's lock-step replay)
    sample_bag: str  # the bundled simulator bag for ``proxmap demo``
    # occupancy_mapper parameters the model was trained with (beyond ``input``)
    mapper_parameters: dict[str, Any] = field(default_factory=dict)

    def model_path(self) -> Path:
        """The packaged model for this input (share directory of an install, else the checkout)."""
        from .resources import model_path

        return model_path(self.model_file)

    def chain_defaults(self, model: str | None = None) -> dict[str, dict[str, Any]]:
        """Per node, the parameter defaults this input implies (``model`` replaces the packaged
        one)."""
        return {
            "occupancy_mapper": {"input": self.input, **self.mapper_parameters},
            "predictor": {"model": str(model) if model else str(self.model_path())},
        }


# The field of view the chain crops scans to. The shipped laser model is trained on 90-360 degree
# scans, so 0.0 (= every beam) is within its training and scores better on wider lasers
# (models/proxmap_laser.md scores it at 90, 180 and 360 degrees); 90 (the paper's real robot,
# exactly as the simulator crops it: math.radians(90.0) == pi / 2) stays the default because the
# bag tools' results and figures were made with it. Changing it here changes demo, launch,
# composition, bag-eval and ``navigate --ros`` together.
LASER_TRAINING_FOV_DEG = 90.0

# scan first: the order choices are listed in (``occupancy_mapper``'s ``input`` parameter)
PROFILES: dict[str, InputProfile] = {
    "scan": InputProfile(
        "scan",
        "proxmap_laser.pt",
        "/scan",
        "sim_living_scan",
        {"laser.fov": math.radians(LASER_TRAINING_FOV_DEG)},
    ),
    "depth": InputProfile("depth", "proxmap.pt", "/depth/image_raw", "sim_living_depth"),
}
INPUTS: tuple[str, ...] = tuple(PROFILES)
#: the input a chain maps when nobody says otherwise
DEFAULT_INPUT = "depth"


def profile(input_name: str) -> InputProfile:
    """The profile of ``input_name``; ValueError naming the choices otherwise."""
    try:
        return PROFILES[input_name]
    except KeyError:
        raise ValueError(
            f"input '{input_name}' is not one of {', '.join(sorted(INPUTS))}"
        ) from None
