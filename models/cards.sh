#!/usr/bin/env bash
# Write the shipped models' cards and docs/results.md from the evaluation outputs in models/eval/
# and the model files (run after `bash models/reproduce.sh evaluate`).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=".venv/bin/python"
E=models/eval
for n in proxmap proxmap_laser; do  # training curves and reliability diagrams of the runs that made the files
  [ -f runs/$n/loss.png ] && cp runs/$n/loss.png models/${n}_curves.png
  [ -f runs/$n/reliability.png ] && cp runs/$n/reliability.png models/${n}_reliability.png
done
$PY -m proxmap_ros.learning.cards card models/proxmap.pt --out models/proxmap.md \
  --eval $E/table1_living_depth/results.json $E/table2_apartment_depth/results.json \
  --figure "Training curves: loss (class-weighted cross-entropy) and validation occupied / free F1 (argmax, evaluation cells) per epoch" proxmap_curves.png \
  --figure "Reliability on the validation rooms (input-unknown cells): predicted probability vs observed share, per class; dotted: the stored thresholds" proxmap_reliability.png \
  --command "bash models/reproduce.sh data   # data/v2/* from models/datasets/v2/*/manifest.json" \
  --command "proxmap train --variant proxmap --data data/v2/living_depth_train --val data/v2/living_depth_val --out runs/proxmap --width 8 --pool 2 --patience 8 --threads 1 --time-budget 45 --val-pairs 200 --class-weights 1.0 --name proxmap --export models/proxmap.pt" \
  --command "proxmap evaluate --data data/v2/living_depth_test --models models/proxmap.pt --out runs/eval_living --argmax" \
  --note "Input: observed grids from a depth camera 0.5 m up with floor fill (occupancy_mapper's default, depth.floor_fill true). For LaserScan input use models/proxmap_laser.pt." \
  --note "Trained on generator version 2 living rooms (cluttered; docs/results.md has the class mix), validated and calibrated on rooms 18-19, scored on test rooms 20-29 and the apartment flats; nothing was chosen on a test room." \
  --note "The decision rule in the file is what GridPredictor, the predictor node and proxmap evaluate apply; rows '(argmax)' show the same weights read by the argmax."
$PY -m proxmap_ros.learning.cards card models/proxmap_laser.pt --out models/proxmap_laser.md \
  --eval $E/laser_living_90/results.json $E/laser_living_180/results.json $E/laser_living_360/results.json \
         $E/laser_apartment_90/results.json $E/laser_apartment_360/results.json \
  --figure "Training curves: loss (class-weighted cross-entropy) and validation occupied / free F1 (argmax, evaluation cells) per epoch" proxmap_laser_curves.png \
  --figure "Reliability on the validation rooms (input-unknown cells), per class; dotted: the stored thresholds" proxmap_laser_reliability.png \
  --command "bash models/reproduce.sh data   # data/v2/* from models/datasets/v2/*/manifest.json" \
  --command "proxmap train --variant proxmap --data data/v2/living_laser_train --val data/v2/living_laser_val --out runs/proxmap_laser --width 8 --pool 2 --patience 8 --threads 1 --time-budget 45 --val-pairs 200 --class-weights 1.0 --name proxmap_laser --export models/proxmap_laser.pt" \
  --command "for f in 90 180 360; do proxmap evaluate --data data/v2/living_laser_test_\$f --models models/proxmap_laser.pt --out runs/eval_laser_\$f --argmax; done" \
  --note "Trained on scans drawn per pair (sim.collect.draw_laser): field of view 90-360 degrees (a fifth each at exactly 90 and 360), angular step 0.25-1 degree, maximum range 3.5-12 m, range noise sigma 0-3 cm, 0-5% dropouts, 0-1% spurious short returns; the target's three views use the same drawn laser without noise. So one file serves a 90 degree SICK or Hokuyo and a 360 degree LDS: run occupancy_mapper with input scan and laser.fov 0 (every beam, the default)." \
  --note "Laser 0.3 m above the floor, counts by core.laser's visibility-polygon mode (the node's default). Generator version 2 living rooms; scored at fixed 90, 180 and 360 degree test scans."
$PY -m proxmap_ros.learning.cards results --out docs/results.md
