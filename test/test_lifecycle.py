"""The nodes are lifecycle (managed) nodes: transitions through the real lifecycle services.

Issue 10, item 17: configure loads the parameters and the model, activate starts publishing,
deactivate makes the governor pass zero; ``autostart`` (default true) keeps what console scripts
and tests saw before. Each step here is a ``lifecycle_msgs`` ChangeState / GetState call over
DDS, as launch or nav2's lifecycle_manager makes it.
"""

from __future__ import annotations

import threading

import numpy as np
from conftest import spin_until, wait_for_subscribers
from geometry_msgs.msg import Twist
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from nav_msgs.msg import OccupancyGrid
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Header

from proxmap_ros.core.grid import PROXIMAL_GRID
from proxmap_ros.inputs import profile
from proxmap_ros.ros.grid_msgs import grid_msg

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


class Lifecycle:
    """The manager's side: GetState and ChangeState clients of one node."""

    def __init__(self, node, target: str):
        self.node = node
        self.get = node.create_client(GetState, f"/{target}/get_state")
        self.change = node.create_client(ChangeState, f"/{target}/change_state")
        # spun, not slept: a loaded CI machine can take a while to start a node process
        assert spin_until(
            node,
            lambda: self.get.service_is_ready() and self.change.service_is_ready(),
            timeout=60.0,
        ), f"no lifecycle services of /{target}"

    def _call(self, client, request):
        future = client.call_async(request)
        assert spin_until(self.node, future.done, timeout=60.0)
        return future.result()

    def state(self) -> int:
        return self._call(self.get, GetState.Request()).current_state.id

    def transition(self, transition_id: int) -> bool:
        return self._call(
            self.change, ChangeState.Request(transition=Transition(id=transition_id))
        ).success


def test_governor_process_transitions_and_passes_zero_unless_active(start_node, ros_node):
    # fallback_scale 1: with no grid yet the active governor passes commands on, so zero means
    # inactive
    start_node(
        "speed_governor",
        params={
            "autostart": False,
            "fallback_scale": 1.0,
            "max_scale_increase_rate": 1000.0,
            "max_scale_decrease_rate": 1000.0,
            "cmd_vel_timeout": 5.0,
        },
    )
    out: list[Twist] = []
    ros_node.create_subscription(Twist, "cmd_vel", out.append, RELIABLE)
    cmd = ros_node.create_publisher(Twist, "cmd_vel_in", RELIABLE)
    manager = Lifecycle(ros_node, "speed_governor")
    assert manager.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert ros_node.count_publishers("/cmd_vel") == 0  # nothing is set up before configure

    def answer(linear: float = 0.5) -> float:
        n = len(out)
        cmd.publish(Twist(linear=type(Twist().linear)(x=linear)))
        assert spin_until(ros_node, lambda: len(out) > n, timeout=10.0)
        return out[-1].linear.x

    assert manager.transition(Transition.TRANSITION_CONFIGURE)
    assert manager.state() == State.PRIMARY_STATE_INACTIVE
    assert wait_for_subscribers(ros_node, cmd)
    assert answer() == 0.0  # configured but inactive: zero
    assert manager.transition(Transition.TRANSITION_ACTIVATE)
    assert manager.state() == State.PRIMARY_STATE_ACTIVE
    assert spin_until(ros_node, lambda: answer() == 0.5, timeout=10.0)
    n = len(out)
    assert manager.transition(Transition.TRANSITION_DEACTIVATE)
    # at once
    assert spin_until(ros_node, lambda: len(out) > n, timeout=10.0) and out[-1].linear.x == 0.0
    assert answer() == 0.0
    assert manager.transition(Transition.TRANSITION_CLEANUP)
    assert manager.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert spin_until(ros_node, lambda: ros_node.count_publishers("/cmd_vel") == 0, timeout=10.0)
    assert manager.transition(Transition.TRANSITION_CONFIGURE)  # configured again after cleanup
    # a transition the state lacks is refused, and answered (rclpy alone never answered it)
    assert manager.transition(Transition.TRANSITION_UNCONFIGURED_SHUTDOWN) is False
    assert manager.state() == State.PRIMARY_STATE_INACTIVE
    assert manager.transition(Transition.TRANSITION_INACTIVE_SHUTDOWN)
    assert manager.state() == State.PRIMARY_STATE_FINALIZED


def test_predictor_loads_its_model_on_configure_and_publishes_only_when_active(context, ros_node):
    """In-process (its own executor thread), still driven through the services; and a mapper whose
    parameters are refused fails configure and stays unconfigured, ready for another try."""
    from proxmap_ros.nodes.occupancy_mapper import OccupancyMapperNode
    from proxmap_ros.nodes.predictor import PredictorNode
    from proxmap_ros.ros.executors import PerNodeExecutors

    predictor = PredictorNode(
        context=context, autostart=False, device="cpu", model=str(profile("depth").model_path())
    )
    mapper = OccupancyMapperNode(
        context=context,
        autostart=False,
        parameter_overrides={"depth.min_range": 5.0, "depth.max_range": 1.0},
    )
    executors = PerNodeExecutors([predictor, mapper], context=context)
    spinner = threading.Thread(target=executors.spin, daemon=True)
    spinner.start()
    try:
        assert (
            not predictor.has_parameter("model") or getattr(predictor, "predictor", None) is None
        )
        got: list[OccupancyGrid] = []
        ros_node.create_subscription(OccupancyGrid, "proxmap/predicted", got.append, RELIABLE)
        grids = ros_node.create_publisher(OccupancyGrid, "proxmap/observed", RELIABLE)
        manager = Lifecycle(ros_node, "predictor")
        assert manager.transition(Transition.TRANSITION_CONFIGURE)
        assert predictor.predictor.path == profile("depth").model_path()  # loaded by configure
        assert wait_for_subscribers(ros_node, grids)
        grid = grid_msg(
            np.full(PROXIMAL_GRID.shape, -1, np.int8), PROXIMAL_GRID, Header(frame_id="base_link")
        )
        grids.publish(grid)
        assert not spin_until(ros_node, lambda: bool(got), timeout=1.5)  # inactive: nothing out
        assert spin_until(ros_node, lambda: predictor.inactive_messages >= 1, timeout=5.0)
        assert manager.transition(Transition.TRANSITION_ACTIVATE)
        assert spin_until(ros_node, lambda: (grids.publish(grid), bool(got))[1], timeout=20.0)
        assert manager.transition(Transition.TRANSITION_DEACTIVATE)
        assert manager.transition(Transition.TRANSITION_CLEANUP)
        assert not predictor.inference_thread.is_alive()  # its thread went with cleanup

        mapper_manager = Lifecycle(ros_node, "occupancy_mapper")
        assert not mapper_manager.transition(Transition.TRANSITION_CONFIGURE)
        assert mapper_manager.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert "min_range" in str(mapper.configure_error)
    finally:
        executors.shutdown()
        spinner.join(timeout=10.0)
        predictor.destroy_node()
        mapper.destroy_node()


def test_an_inactive_governor_keeps_its_state_inputs_and_drops_only_commands(context, ros_node):
    """A plan sent once (some planners do) while the governor waits inactive must be there on
    activation; cmd_vel_in meanwhile is answered with zero, not processed."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path

    from proxmap_ros.nodes.speed_governor import SpeedGovernor
    from proxmap_ros.ros.executors import PerNodeExecutors

    governor = SpeedGovernor(context=context, autostart=False)
    executors = PerNodeExecutors([governor], context=context)
    spinner = threading.Thread(target=executors.spin, daemon=True)
    spinner.start()
    try:
        assert (
            governor.trigger_configure().name == "SUCCESS"
            and governor.lifecycle_state == "inactive"
        )
        plan = ros_node.create_publisher(Path, "plan", RELIABLE)
        cmd = ros_node.create_publisher(Twist, "cmd_vel_in", RELIABLE)
        assert wait_for_subscribers(ros_node, plan) and wait_for_subscribers(ros_node, cmd)
        path = Path(header=Header(frame_id="base_link"))
        path.poses = [PoseStamped(header=path.header) for _ in range(3)]
        for k, pose in enumerate(path.poses):
            pose.pose.position.x = 0.5 * k
        plan.publish(path)
        policy = governor.governor
        assert spin_until(
            ros_node, lambda: policy.plan_xy is not None and len(policy.plan_xy) == 3
        )
        cmd.publish(Twist())
        assert spin_until(ros_node, lambda: governor.inactive_messages >= 1, timeout=10.0)
        # the plan was taken in, only the command was held back
        assert governor.inactive_messages == 1
    finally:
        executors.shutdown()
        spinner.join(timeout=10.0)
        governor.destroy_node()


def test_the_two_private_rclpy_members_the_lifecycle_base_relies_on_still_exist(context):
    """ros.lifecycle reaches into rclpy in two functions; this fails first if rclpy moves them."""
    from rclpy.lifecycle import LifecycleNode

    from proxmap_ros.ros.lifecycle import answer_invalid_transitions, current_state_label

    node = LifecycleNode("private_api_probe", context=context)
    try:
        assert callable(node._service_change_state.callback)
        assert current_state_label(node) == "unconfigured"
        before = node._service_change_state.callback
        answer_invalid_transitions(node)
        assert node._service_change_state.callback is not before
    finally:
        node.destroy_node()
