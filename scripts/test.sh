#!/usr/bin/env bash
# The test suite on a fresh machine: set up .venv, then run pytest (extra arguments go to pytest).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
source scripts/ros_env.sh
exec .venv/bin/python -m pytest "$@"
