#!/usr/bin/env bash
# Create (or refresh) the project's virtual environment in .venv with the pinned dependencies
# and the package installed editable. Idempotent: a second run only checks the pins.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.requirements.sha
want=$(cat requirements.txt setup.py | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  .venv/bin/python -m pip install -q --disable-pip-version-check -r requirements.txt 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
  .venv/bin/python -m pip install -q --disable-pip-version-check --no-deps -e . 2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
  echo "$want" > "$stamp"
fi
# An editable install gets no data_files: register the checkout itself as the package's share
# directory (it has package.xml, models/, bags/, config/, launch/), as colcon would install it.
mkdir -p .venv/share/ament_index/resource_index/packages
touch .venv/share/ament_index/resource_index/packages/proxmap_ros
[ -e .venv/share/proxmap_ros ] || ln -s "$PWD" .venv/share/proxmap_ros
# ...and put the executables where `ros2 run proxmap_ros <node>` looks, <prefix>/lib/proxmap_ros/
# (colcon does it from setup.cfg; the editable install ignores that)
.venv/bin/python scripts/link_executables.py .venv
# tf2_msgs and nav2_msgs have no wheel: build the minimal ones in interfaces/ into .venv with the
# rosidl and ament_cmake wheels (about 30 s once; a no-op after that, or where a ROS install
# provides them)
.venv/bin/python scripts/build_interfaces.py .venv
