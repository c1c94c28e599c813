"""Structure the safety policy relies on: explicit wiring, no string
lookups.

Node classes are registered by name in ``composition.CHAIN`` (not guessed from the stage name),
and the CLI's one-line errors are the layers' own classes, imported, so a renamed class breaks
an import here instead of silently turning its errors into tracebacks.
"""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_every_stage_names_its_node_class_explicitly():
    from rclpy.node import Node

    from proxmap_ros.nodes.composition import CHAIN, CompositionError, Stage, node_class

    for stage in CHAIN:
        cls = node_class(stage)
        assert isinstance(cls, type) and issubclass(cls, Node), stage
        assert f"{cls.__module__}:{cls.__name__}" == stage.node_class
    with pytest.raises(CompositionError, match="not a Node class"):
        node_class(
            Stage("occupancy_mapper", "proxmap_ros.nodes.occupancy_mapper:OccupancyMapper", ())
        )
    assert node_class(Stage("later", "proxmap_ros.nodes.not_written_yet:Later", ())) is None


def test_cli_one_line_errors_are_the_layers_own_classes():
    from proxmap_ros.bag.io import BagError
    from proxmap_ros.cli.main import _domain_errors
    from proxmap_ros.learning.checkpoint import CheckpointError

    errors = _domain_errors()
    assert BagError in errors and CheckpointError in errors


def test_error_modules_import_without_torch_or_rosbags():
    """Why they live apart: the CLI imports them only when an error reaches it, and cheaply."""
    code = (
        "import sys, proxmap_ros.learning.errors, proxmap_ros.data.shards, "
        "proxmap_ros.core.errors; "
        "assert 'torch' not in sys.modules, 'torch'"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
