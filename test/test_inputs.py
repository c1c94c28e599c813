"""The input selects its model and laser field of view the same way in the demo, launch and
composition.

Issue 10, item 13: ``ros2 launch ... input:=scan`` and ``composition --input scan`` kept the depth
model and every laser beam while ``proxmap demo --input scan`` used the laser model cropped to the
90 degrees. All three now read ``proxmap_ros.inputs.PROFILES`` (whose laser field of view is
every beam since issue 17, item 4; the paper's 90 degrees is an option).
"""

from __future__ import annotations

import ast
import math
import py_compile

import pytest
import yaml
from conftest import REPO

from proxmap_ros.core.laser import LASER_PARAMETERS
from proxmap_ros.inputs import (
    LASER_FOV_DEG,
    PAPER_LASER_FOV_DEG,
    PROFILES,
    laser_fov_model,
    laser_fov_parameter,
    profile,
)
from proxmap_ros.launch_plan import ARGUMENTS, chain_nodes, flag


def test_the_table_pairs_each_input_with_its_own_packaged_model():
    assert profile("scan").model_path().name == "proxmap_laser.pt"
    assert profile("depth").model_path().name == "proxmap.pt"
    for p in PROFILES.values():
        assert p.model_path().is_file(), p.model_path()
    # every beam, said to the mapper as its own "every beam"
    assert LASER_FOV_DEG == 0.0
    assert profile("scan").mapper_parameters["laser.fov"] == 0.0
    with pytest.raises(ValueError, match="one of depth, scan"):
        profile("sonar")


@pytest.mark.parametrize(
    "degrees, parameter, model",
    [
        (LASER_FOV_DEG, 0.0, None),
        (PAPER_LASER_FOV_DEG, math.pi / 2, math.pi / 2),
        (360.0, 2 * math.pi, 2 * math.pi),
    ],
)
def test_a_field_of_view_in_degrees_means_one_thing_to_the_node_and_to_the_model(
    degrees, parameter, model
):
    """The CLIs' degrees (0 = every beam), the node's laser.fov (0.0) and LaserModel.fov (None)."""
    assert laser_fov_parameter(degrees) == pytest.approx(parameter)
    assert LASER_PARAMETERS.settings({"laser.fov": laser_fov_parameter(degrees)}).fov == (
        None if model is None else pytest.approx(model)
    )
    assert laser_fov_model(degrees) == (None if model is None else pytest.approx(model))


def test_launch_plan_for_scan_loads_the_laser_model_and_its_field_of_view():
    nodes = {n.name: n for n in chain_nodes({"input": "scan"}, str(REPO / "config"))}
    assert list(nodes) == ["occupancy_mapper", "predictor", "speed_governor"]
    mapper = nodes["occupancy_mapper"].parameters
    # implied by the input first, then the package's config file, then the launch arguments
    assert mapper[0]["laser.fov"] == 0.0
    assert mapper[1].endswith("config/occupancy_mapper.yaml")
    assert mapper[-1]["input"] == "scan"
    predictor = nodes["predictor"].parameters
    assert predictor[0]["model"].endswith("models/proxmap_laser.pt")
    assert "model" not in predictor[-1]
    # the shipped config must not pin what the input decides, or it would win over the table
    shipped = yaml.safe_load((REPO / "config" / "occupancy_mapper.yaml").read_text())
    assert "fov" not in shipped["occupancy_mapper"]["ros__parameters"]["laser"]
    assert (
        "model"
        not in yaml.safe_load((REPO / "config" / "predictor.yaml").read_text())["predictor"][
            "ros__parameters"
        ]
    )


def test_launch_plan_explicit_arguments_win_and_bad_ones_are_refused():
    nodes = {
        n.name: n
        for n in chain_nodes(
            {"input": "depth", "model": "/m.pt", "speed_governor": "false", "use_sim_time": "true"}
        )
    }
    assert list(nodes) == ["occupancy_mapper", "predictor"]
    assert nodes["predictor"].parameters[0]["model"].endswith("models/proxmap.pt")
    assert nodes["predictor"].parameters[-1] == {
        "model": "/m.pt",
        "use_sim_time": True,
        "autostart": False,
    }
    assert "laser.fov" not in nodes["occupancy_mapper"].parameters[0]
    with pytest.raises(ValueError, match="not a boolean"):
        chain_nodes({"predictor": "maybe"})
    with pytest.raises(ValueError, match="unknown launch arguments: inptu"):
        chain_nodes({"inptu": "scan"})
    assert flag(" On ") and not flag("0")


def test_launch_plan_manages_the_nodes_unless_told_not_to():
    """managed (default): lifecycle nodes that wait for launch's transitions; else they start
    themselves."""
    managed = chain_nodes({})
    assert all(n.managed and n.parameters[-1]["autostart"] is False for n in managed)
    plain = chain_nodes({"managed": "false"})
    assert not any(n.managed for n in plain) and all(n.parameters[-1]["autostart"] for n in plain)
    source = (REPO / "launch" / "proxmap.launch.py").read_text()
    assert (
        "LifecycleNode(" in source
        and "TRANSITION_CONFIGURE" in source
        and "TRANSITION_ACTIVATE" in source
    )


def test_launch_file_compiles_and_declares_the_plans_arguments(tmp_path):
    """launch is not a wheel here: the file must at least compile and delegate to launch_plan."""
    path = REPO / "launch" / "proxmap.launch.py"
    py_compile.compile(str(path), cfile=str(tmp_path / "launch.pyc"), doraise=True)
    tree = ast.parse(path.read_text())
    called = {
        n.func.id
        for n in ast.walk(tree)
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)
    }
    assert {"chain_nodes", "DeclareLaunchArgument"} <= called
    assert set(ARGUMENTS) >= {"input", "model", "use_sim_time"}


def test_composition_scan_defaults_yield_to_the_command_line(tmp_path):
    """In-process, as ``python -m proxmap_ros.nodes.composition --input scan`` builds the chain."""
    import rclpy

    from proxmap_ros.nodes.composition import CHAIN, build_chain

    stages = [s for s in CHAIN if s.name in ("occupancy_mapper", "predictor")]
    defaults = profile("scan").chain_defaults()
    for cli, fov in (
        ([], None),  # every beam: laser.fov 0.0
        (["--ros-args", "-p", "occupancy_mapper:laser.fov:=1.5707963267948966"], math.pi / 2),
        (["--ros-args", "-p", "occupancy_mapper:laser.fov:=3.0"], 3.0),
    ):
        ctx = rclpy.Context()
        rclpy.init(args=cli, context=ctx)
        try:
            built, skipped = build_chain(
                stages,
                {"occupancy_mapper": {"input": "scan"}, "predictor": {"device": "cpu"}},
                context=ctx,
                defaults=defaults,
            )
            assert not skipped, skipped
            nodes = {stage.name: node for stage, node in built}
            try:
                assert nodes["occupancy_mapper"].get_parameter("laser.fov").value == pytest.approx(
                    fov or 0.0
                )
                laser_fov = nodes["occupancy_mapper"].laser.fov
                assert laser_fov is None if fov is None else laser_fov == pytest.approx(fov)
                assert nodes["predictor"].get_parameter("model").value.endswith("proxmap_laser.pt")
            finally:
                for node in nodes.values():
                    node.destroy_node()
        finally:
            rclpy.try_shutdown(context=ctx)
