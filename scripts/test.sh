#!/usr/bin/env bash
# The test suite on a fresh machine: set up .venv, then run pytest (extra arguments go to pytest).
# Without arguments (what CI runs) the linters go first: flake8 (setup.cfg) over the repository
# and mypy over the whole package, strict on core/ (setup.cfg), since the package ships py.typed.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
source scripts/ros_env.sh
if [ $# -eq 0 ]; then
  echo "flake8: $(.venv/bin/flake8 --version | head -1)"
  .venv/bin/flake8
  .venv/bin/ruff format --check --quiet .
  .venv/bin/mypy proxmap_ros
fi
exec .venv/bin/python -m pytest "$@"
