"""The proxmap chain on a full ROS 2 install: occupancy_mapper -> predictor -> speed_governor.

    ros2 launch proxmap_ros proxmap.launch.py input:=scan

``input`` picks the occupancy_mapper's sensor and, from the same table (proxmap_ros/inputs.py,
which ``proxmap demo`` and ``python -m proxmap_ros.nodes.composition`` read too), the model
trained on that kind of map and the laser field of view it was trained with. Each node then reads
config/<node>.yaml from the package's share directory when that file exists, and the launch
arguments override what they name (``model:=/path/to/model.pt``). Which node gets what, in which
order, is decided by ``proxmap_ros.launch_plan`` (tested without launch); this file only turns it
into launch actions. Topic names are the nodes' defaults (README, "Topics"); remap them in a
launch file of your own that includes this one. On a pip install (no launch) the same chain runs
in one process: ``python -m proxmap_ros.nodes.composition`` (live) or ``proxmap demo`` (on a bag).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from proxmap_ros.inputs import INPUTS
from proxmap_ros.launch_plan import ARGUMENTS, PACKAGE, chain_nodes


def _nodes(context):
    arguments = {name: LaunchConfiguration(name).perform(context) for name in ARGUMENTS}
    config_dir = os.path.join(get_package_share_directory(PACKAGE), "config")
    return [Node(package=PACKAGE, executable=spec.executable, name=spec.name, output="screen",
                 parameters=spec.parameters)
            for spec in chain_nodes(arguments, config_dir)]


def generate_launch_description():
    declared = []
    for name, (default, description) in ARGUMENTS.items():
        choices = list(INPUTS) if name == "input" else None
        declared.append(DeclareLaunchArgument(name, default_value=default, description=description,
                                              **({"choices": choices} if choices else {})))
    return LaunchDescription(declared + [OpaqueFunction(function=_nodes)])
