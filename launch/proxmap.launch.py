"""The proxmap chain on a full ROS 2 install: occupancy_mapper -> predictor -> speed_governor.

    ros2 launch proxmap_ros proxmap.launch.py input:=scan

``input`` picks the occupancy_mapper's sensor and, from the same table (proxmap_ros/inputs.py,
which ``proxmap demo`` and ``python -m proxmap_ros.nodes.composition`` read too), the model
trained on that kind of map and the chain's laser field of view (every beam). Each node then reads
config/<node>.yaml from the package's share directory when that file exists, and the launch
arguments override what they name (``model:=/path/to/model.pt``). The nodes are lifecycle
nodes: by default (``managed:=true``) they start unconfigured and this file configures them, then
activates each once it is inactive; ``managed:=false`` lets them configure and activate
themselves, as the console scripts do. Which node gets what, in which
order, is decided by ``proxmap_ros.launch_plan`` (tested without launch); this file only turns it
into launch actions. Topic names are the nodes' defaults (README, "Topics"); remap them in a
launch file of your own that includes this one. On a pip install (no launch) the same chain runs
in one process: ``python -m proxmap_ros.nodes.composition`` (live) or ``proxmap demo`` (on a bag).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition

from proxmap_ros.inputs import INPUTS
from proxmap_ros.launch_plan import ARGUMENTS, PACKAGE, chain_nodes


def _transition(node, transition_id):
    return EmitEvent(
        event=ChangeState(lifecycle_node_matcher=matches_action(node), transition_id=transition_id)
    )


def _managed(spec):
    """A lifecycle node that launch configures at once and activates once configured (only then:
    a later deactivate by a manager or a user must stick)."""
    node = LifecycleNode(
        package=PACKAGE,
        executable=spec.executable,
        name=spec.name,
        namespace="",
        output="screen",
        parameters=spec.parameters,
    )
    activate = RegisterEventHandler(
        OnStateTransition(
            target_lifecycle_node=node,
            start_state="configuring",
            goal_state="inactive",
            entities=[_transition(node, Transition.TRANSITION_ACTIVATE)],
        )
    )
    return [activate, node, _transition(node, Transition.TRANSITION_CONFIGURE)]


def _nodes(context):
    arguments = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    config_dir = os.path.join(get_package_share_directory(PACKAGE), "config")
    actions = []
    for spec in chain_nodes(arguments, config_dir):
        if spec.managed:
            actions += _managed(spec)
        else:
            actions.append(
                Node(
                    package=PACKAGE,
                    executable=spec.executable,
                    name=spec.name,
                    output="screen",
                    parameters=spec.parameters,
                )
            )
    return actions


def generate_launch_description():
    declared = []
    for name, (default, description) in ARGUMENTS.items():
        choices = list(INPUTS) if name == "input" else None
        declared.append(
            DeclareLaunchArgument(
                name,
                default_value=default,
                description=description,
                **({"choices": choices} if choices else {}),
            )
        )
    return LaunchDescription(declared + [OpaqueFunction(function=_nodes)])
