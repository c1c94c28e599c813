#!/usr/bin/env bash
# The main job on a fresh machine: set up .venv, then replay the bundled bag through the chain.
# Extra arguments go to `proxmap demo` (try --help).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
source scripts/ros_env.sh
exec .venv/bin/proxmap demo "$@"
