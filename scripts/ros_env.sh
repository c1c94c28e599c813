# Sourced by the scripts: keep ROS traffic on this machine and off other runs' domains.
# What a ROS 2 Jazzy setup.bash sets and tools check (`ros2 doctor`: "ROS_DISTRO is not set");
# a sourced ROS install's own values win.
export ROS_DISTRO=${ROS_DISTRO:-jazzy}
export ROS_VERSION=${ROS_VERSION:-2}
export ROS_PYTHON_VERSION=${ROS_PYTHON_VERSION:-3}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$(( ($$ % 90) + 5 ))}
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
# lets ament_index (get_package_share_directory) find the venv's packages, as on a ROS install
export AMENT_PREFIX_PATH="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/.venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
