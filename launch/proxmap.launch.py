"""The proxmap chain on a full ROS 2 install: occupancy_mapper -> predictor -> speed_governor.

    ros2 launch proxmap_ros proxmap.launch.py input:=scan model:=/path/to/model.pt

Each node reads config/<node>.yaml from the package's share directory when that file exists;
the launch arguments below override what they name. Topic names are the nodes' defaults
(README, "Topics"); remap them in a launch file of your own that includes this one. On a pip
install (no launch) the same chain runs in one process: ``python -m proxmap_ros.nodes.composition``
(live) or ``proxmap demo`` (on a bag).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = "proxmap_ros"


def _params_file(name):
    path = os.path.join(get_package_share_directory(PACKAGE), "config", f"{name}.yaml")
    return [path] if os.path.isfile(path) else []


def _flag(context, name):
    return LaunchConfiguration(name).perform(context).strip().lower() in ("true", "1", "yes", "on")


def _nodes(context):
    common = {"use_sim_time": _flag(context, "use_sim_time")}
    mapper_overrides = dict(common, input=LaunchConfiguration("input").perform(context))
    nodes = [Node(package=PACKAGE, executable="occupancy_mapper", name="occupancy_mapper", output="screen",
                  parameters=_params_file("occupancy_mapper") + [mapper_overrides])]
    if _flag(context, "predictor"):
        predictor_overrides = dict(common)
        model = LaunchConfiguration("model").perform(context)
        if model:
            predictor_overrides["model"] = model
        nodes.append(Node(package=PACKAGE, executable="predictor", name="predictor", output="screen",
                          parameters=_params_file("predictor") + [predictor_overrides]))
    if _flag(context, "speed_governor"):
        nodes.append(Node(package=PACKAGE, executable="speed_governor", name="speed_governor", output="screen",
                          parameters=_params_file("speed_governor") + [common]))
    return nodes


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("input", default_value="depth", choices=["depth", "scan"],
                              description="occupancy_mapper input: depth (Image + CameraInfo) or scan (LaserScan)"),
        DeclareLaunchArgument("model", default_value="",
                              description="predictor model file (empty: config/predictor.yaml or the packaged model)"),
        DeclareLaunchArgument("predictor", default_value="true", description="start the predictor"),
        DeclareLaunchArgument("speed_governor", default_value="true", description="start the speed governor"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="run the nodes on /clock (e.g. `ros2 bag play --clock`); the grids "
                                          "carry their sensor's header stamps either way"),
        OpaqueFunction(function=_nodes),
    ])
