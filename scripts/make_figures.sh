#!/usr/bin/env bash
# Regenerate the pictures in README.md and docs/ from the bundled bags and models.
# (docs/preview_pairs.png needs the floor-fill training set: bash models/reproduce.sh data)
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup_env.sh
source scripts/ros_env.sh
machine="$(nproc)-core $(uname -m) CPU ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//'))"
echo "figures made on: $machine"
# at the bag's own timing, as on the robot: the trace then also shows that nothing was skipped
# (a lock-step demo governs on the bag's /clock and draws nearly the same trace)
.venv/bin/proxmap demo --input depth --out out/figures_depth --rate 1
cp out/figures_depth/sheet.png docs/demo_sheet_depth.png
.venv/bin/proxmap demo --input scan --out out/figures_scan --rate 1
cp out/figures_scan/sheet.png docs/demo_sheet_scan.png
.venv/bin/python scripts/plot_speed_law.py
.venv/bin/python scripts/plot_speed_trace.py out/figures_depth out/figures_scan --out docs/speed_trace.png
.venv/bin/proxmap dataset world --domain living --room 21 --out docs/preview_world.png
if [ -f data/fill/living_depth_train/manifest.json ]; then
  .venv/bin/proxmap dataset preview data/fill/living_depth_train --out docs/preview_pairs.png
fi
echo "$machine" > docs/figures_machine.txt
