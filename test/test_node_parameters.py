"""Parameters say what they are: start-up-only ones are read-only, choices are checked at every
set.

Issue 10, item 14: ``ros2 param set /speed_governor no_plan_behavior bogus`` succeeded at run time
(the same value was refused at start-up), and start-up-only parameters (``depth.floor_tolerance``,
``qos.*``) were refused when set but not marked read-only, so ``ros2 param describe`` misled.
"""

from __future__ import annotations

import threading

import pytest
from conftest import spin_until
from rclpy.parameter import Parameter

from proxmap_ros.inputs import profile

# what may change while the governor runs (README: law, rate, timeout and behaviour parameters;
# other branches add more, which the test takes from the node's own list)
GOVERNOR_RUNTIME = {
    "lookahead_dist",
    "robot_width",
    "min_scale",
    "full_speed_confidence",
    "unknown_confidence",
    "confidence_aggregation",
    "confidence_percentile",
    "stop_dist",
    "slowdown_dist",
    "occupied_confidence",
    "obstacle_min_cells",
    "max_scale_increase_rate",
    "max_scale_decrease_rate",
    "scale_angular",
    "fallback_scale",
    "no_plan_behavior",
    "grid_timeout",
    "plan_timeout",
    "odom_timeout",
    "cmd_vel_timeout",
    "memory_time",
    "stamp_tolerance",
}


def _writable(node) -> set[str]:
    names = node.list_parameters([], 0).names
    return {n for n in names if not node.describe_parameter(n).read_only} - {"use_sim_time"}


@pytest.mark.parametrize("sensor", ["depth", "scan"])
def test_mapper_and_predictor_parameters_are_all_read_only(context, sensor):
    """Both nodes read every parameter once, at start-up: each says so, and each set is refused."""
    from proxmap_ros.nodes.occupancy_mapper import OccupancyMapperNode
    from proxmap_ros.nodes.predictor import PredictorNode

    mapper = OccupancyMapperNode(context=context, input=sensor)
    try:
        assert _writable(mapper) == set()
        name = "depth.floor_tolerance" if sensor == "depth" else "laser.fov"
        result = mapper.set_parameters([Parameter(name, value=0.2)])[0]
        assert not result.successful and "read-only" in result.reason
        assert not mapper.set_parameters([Parameter("qos.observed.depth", value=3)])[0].successful
    finally:
        mapper.destroy_node()
    if sensor == "depth":
        predictor = PredictorNode(
            context=context, model=str(profile("depth").model_path()), device="cpu"
        )
        try:
            assert _writable(predictor) == set()
        finally:
            predictor.destroy_node()


def test_governor_refuses_bad_choices_and_read_only_parameters_through_the_service(
    context, ros_node
):
    """The path ``ros2 param set`` takes: the SetParameters service of a spinning node."""
    from rclpy.parameter_client import AsyncParameterClient

    from proxmap_ros.nodes.speed_governor import SpeedGovernor
    from proxmap_ros.ros.executors import PerNodeExecutors

    governor = SpeedGovernor(context=context)
    executors = PerNodeExecutors([governor], context=context)
    spinner = threading.Thread(target=executors.spin, daemon=True)
    spinner.start()
    try:
        # writable: exactly what the node applies at run time (and at least the README's list)
        assert _writable(governor) == set(governor.values) >= GOVERNOR_RUNTIME
        assert governor.describe_parameter("qos.cmd_vel.depth").read_only
        client = AsyncParameterClient(ros_node, "speed_governor")
        assert client.wait_for_services(timeout_sec=10.0)

        def set_parameter(name, value):
            future = client.set_parameters([Parameter(name, value=value)])
            assert spin_until(ros_node, future.done, timeout=10.0)
            return future.result().results[0]

        bogus = set_parameter("no_plan_behavior", "bogus")
        assert not bogus.successful and "min_scale, stop, unscaled" in bogus.reason
        assert governor.get_parameter("no_plan_behavior").value == "min_scale"
        assert not set_parameter("confidence_aggregation", "median").successful
        assert set_parameter("no_plan_behavior", "stop").successful
        assert governor.governor.settings.no_plan_behavior == "stop"
        refused = set_parameter("qos.plan.reliability", "best_effort")
        assert not refused.successful and "read-only" in refused.reason
    finally:
        executors.shutdown()
        spinner.join(timeout=10.0)
        governor.destroy_node()
