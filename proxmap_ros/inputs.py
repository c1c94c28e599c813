"""Which model and which mapper settings go with each sensor input: the one table.

The two kinds of map look different (depth: free space from floor points and the floor fill
between them; laser: free space by ray traversal within the field of view the laser data was
collected with), so each input has its own model, and the mapper's laser field of view is the one
chosen for that model (``LASER_FOV_DEG``: every beam). ``proxmap demo``, ``ros2 launch proxmap_ros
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
    "LASER_FOV_DEG",
    "PAPER_LASER_FOV_DEG",
    "PROFILES",
    "laser_fov_model",
    "laser_fov_parameter",
    "profile",
]


@dataclass(frozen=True)
class InputProfile:
    """One sensor input of the chain and what goes with it."""

    input: str  # occupancy_mapper's ``input`` parameter
    model_file: str  # under the package's models/
    sensor_topic: str  # the topic a frame arrives on (paces the demo's lock-step replay)
    sample_bag: str  # the bundled simulator bag for ``proxmap demo``
    # the chain's occupancy_mapper parameters for this input and its model (beyond ``input``)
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


#: The laser field of view of the chain, in degrees; 0 = every beam. ``proxmap demo --input
#: scan``, the launch file's ``input:=scan``, the composition's ``--input scan``, ``proxmap
#: bag-eval --fov`` and ``proxmap bag-dataset --fov`` (and ``bag.selfsup.DEFAULT_FOV``) all read
#: it, as the node parameter ``laser.fov`` [rad] (0.0) or ``core.laser.LaserModel.fov`` (None):
#: the same "every beam" in each.
#:
#: Every beam, because it scores better. The shipped laser model was trained on simulated scans of
#: 90-360 degrees and on real drives both at 90 degrees and with every beam. Measured on the
#: validation buildings only (aces + fhw, 180 degree lasers; the test buildings chose nothing),
#: every beam beats the paper's 90 degree crop on the paper's all-cells protocol (mean F1 73.6
#: against 68.0) and on occupied F1 of the evaluation cells (31.9 against 23.9), leaving 8.0% of
#: them unknown (4.3% at 90): docs/real_bags.md, "Real drives in the shipped laser model". Every
#: beam of a narrower laser is that laser's own field of view, so the paper's 90 degree laser
#: (the simulator's) maps the same either way.
#:
#: The paper's crop (``PAPER_LASER_FOV_DEG``) stays an option: ``-p laser.fov:=1.5708`` on the
#: node or ``fov: 1.5708`` under ``laser:`` in config/occupancy_mapper.yaml (which the launch
#: file reads), ``--param occupancy_mapper:laser.fov:=1.5708`` on ``proxmap demo``, ``--ros-args
#: -p occupancy_mapper:laser.fov:=1.5708`` on the composition, and ``--fov 90`` on ``proxmap
#: bag-eval`` and ``proxmap bag-dataset``.
LASER_FOV_DEG = 0.0
#: The paper's crop: its real robot's 90 degree laser, as the simulator's laser and the laser
#: dataset's (math.radians(90.0) == pi / 2); the chain's default until every beam scored better.
PAPER_LASER_FOV_DEG = 90.0


def laser_fov_parameter(degrees: float) -> float:
    """The node parameter ``laser.fov`` [rad] of a field of view in degrees: 0 = every beam."""
    return math.radians(degrees) if degrees > 0 else 0.0


def laser_fov_model(degrees: float) -> float | None:
    """``core.laser.LaserModel.fov`` [rad] of a field of view in degrees: None = every beam."""
    return math.radians(degrees) if degrees > 0 else None


# scan first: the order choices are listed in (``occupancy_mapper``'s ``input`` parameter)
PROFILES: dict[str, InputProfile] = {
    "scan": InputProfile(
        "scan",
        "proxmap_laser.pt",
        "/scan",
        "sim_living_scan",
        {"laser.fov": laser_fov_parameter(LASER_FOV_DEG)},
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
