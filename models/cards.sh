#!/usr/bin/env bash
# Write the shipped models' cards and docs/results.md from the evaluation outputs in models/eval/
# and the model files (run after `bash models/reproduce.sh evaluate`).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=".venv/bin/python"
E=models/eval
$PY -m proxmap_ros.learning.cards card models/proxmap.pt --out models/proxmap.md \
  --eval $E/table1_living_depth/results.json $E/table2_apartment_depth/results.json \
  --figure "Training curves: loss (class-weighted cross-entropy) and validation occupied / free F1 (argmax, evaluation cells) per epoch" proxmap_curves.png \
  --figure "Reliability on the validation rooms (input-unknown cells): predicted probability vs observed share, per class; dotted: the stored thresholds" proxmap_reliability.png \
  --command "bash models/reproduce.sh data   # data/v2/* from models/datasets/v2/*/manifest.json" \
  --command "proxmap train --variant proxmap --data data/v2/living_depth_train --val data/v2/living_depth_val --out runs/proxmap --width 8 --pool 2 --patience 8 --threads 1 --epochs 4 --val-pairs 200 --class-weights 1.0 --name proxmap --export models/proxmap.pt" \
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
  --command "proxmap train --variant proxmap --data data/v2/living_laser_train --val data/v2/living_laser_val --out runs/proxmap_laser --width 8 --pool 2 --patience 8 --threads 1 --epochs 4 --val-pairs 200 --class-weights 1.0 --name proxmap_laser --export models/proxmap_laser.pt" \
  --command "for f in 90 180 360; do proxmap evaluate --data data/v2/living_laser_test_\$f --models models/proxmap_laser.pt --out runs/eval_laser_\$f --argmax; done" \
  --note "Trained on scans drawn per pair (sim.collect.draw_laser): field of view 90-360 degrees (a fifth each at exactly 90 and 360), angular step 0.25-1 degree, maximum range 3.5-12 m, range noise sigma 0-3 cm, 0-5% dropouts, 0-1% spurious short returns; the target's three views use the same drawn laser without noise. So one file serves a 90 degree SICK or Hokuyo and a 360 degree LDS: run occupancy_mapper with input scan and laser.fov 0 (every beam, the default)." \
  --note "Laser 0.3 m above the floor, counts by core.laser's visibility-polygon mode (the node's default). Generator version 2 living rooms; scored at fixed 90, 180 and 360 degree test scans."
$PY -m proxmap_ros.learning.cards results --out docs/results.md \
  --note "The decision rule is what lifts occupied F1: the same depth weights read by the argmax score far lower on occupied cells (the '(argmax)' rows), because class weights of 1 / 0.32 / 17.4 make the network over-predict obstacles (cells given P(occ) = 0.94 are occupied 29% of the time on validation, models/proxmap_reliability.png); the threshold chosen on validation undoes that bias." \
  --note "The paper's protocol is dominated by the observed cells: on living test the input alone (No prediction) scores 59.6% occupied F1 there, about what the most cautious model reaches (session 2's plain-loss ProxMaP-4ep, 59.8%, which leaves unsure cells unknown and also has the higher accuracy), while the class-weighted model's extra obstacles in cells the target does not know cost it precision there. The stored rule is chosen for the evaluation cells (what prediction adds); calibration's objective 'both' (python -m proxmap_ros.learning.calibration --objective both) trades some evaluation-cell occupied F1 for all-cells figures; neither reaches the paper's 76.1% occupied F1 / 92.4% accuracy here." \
  --note "Training was cut by the budget, not converged: 4 epochs each on one thread (depth: 3 epochs in its 45-minute budget, resumed for a 4th, 67 min wall; laser: 48 min), both runs sharing the 2 cores with each other and with other jobs (load 8-14), so 3.5-17 maps/s; the depth process used far less than 45 minutes of CPU. The 4-epoch depth file was chosen over the 3-epoch one on validation (occupied F1 49.5% vs 46.6%, free F1 92.7% vs 90.6% with their rules). Validation loss was still falling (models/*_curves.png)." \
  --note "The variants are session 2's files (version 1 rooms, plain losses, 4 epochs); they were re-scored under both protocols on the version 2 test rooms but not retrained with class balance in this session." \
  --note "Latency (models/eval/latency.txt, this model, pre/post included): at a load of about 6 on the two cores, one thread gave p50 26.1 and 29.7 ms (target <= 30 ms met, 59-70x faster than the paper-size UNet in the same run) and two threads 166 ms (missed: two OpenMP threads wait for each other on a shared CPU; at a load of 8-11 they took 1.2 s). The architecture is session 2's (width 8, 2x2 pooled, 2.0 MB), whose quiet-moment figure was p50 8.8 ms with 2 threads; on a shared CPU run the predictor with threads 1."
