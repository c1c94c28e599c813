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
  --command "proxmap train --variant proxmap --data data/v2/living_depth_train --val data/v2/living_depth_val --out runs/proxmap --width 8 --pool 2 --patience 8 --threads 1 --epochs 5 --val-pairs 200 --class-weights 1.0 --name proxmap --export models/proxmap.pt" \
  --command "proxmap evaluate --data data/v2/living_depth_test --models models/proxmap.pt --out runs/eval_living --argmax" \
  --note "Input: observed grids from a depth camera 0.5 m up with floor fill (occupancy_mapper's default, depth.floor_fill true). For LaserScan input use models/proxmap_laser.pt." \
  --note "Trained on generator version 2 living rooms (cluttered; docs/results.md has the class mix), validated and calibrated on rooms 18-19, scored on test rooms 20-29 and the apartment flats; nothing was chosen on a test room." \
  --note "The decision rule in the file is what GridPredictor, the predictor node and proxmap evaluate apply; rows '(argmax)' show the same weights read by the argmax."
$PY -m proxmap_ros.learning.cards card models/proxmap_laser.pt --out models/proxmap_laser.md \
  --eval $E/real_edmonton_90/results.json $E/real_edmonton_0/results.json \
         $E/real_freiburg-101_90/results.json $E/real_freiburg-101_0/results.json \
         $E/real_intel_90/results.json $E/real_intel_0/results.json \
         $E/real_aces_fhw_90/results.json $E/real_aces_fhw_0/results.json \
  --figure "Training curves of the fine-tune on real drives: loss (class-weighted cross-entropy) and validation occupied / free F1 (argmax, evaluation cells) per epoch" proxmap_laser_curves.png \
  --figure "Reliability on the validation buildings (aces, fhw; input-unknown cells), per class; dotted: the stored thresholds" proxmap_laser_reliability.png \
  --command "bash scripts/mix_train.sh data      # bag datasets (buildings kept whole) and the simulator set" \
  --command "SIM_SHARES='0.5 0.2 0.0' SELECT_MIN=8 bash scripts/mix_train.sh select   # one short fine-tune per simulator share" \
  --command "CHOSEN=0.0 FINAL_MIN=30 SHIP=1 bash scripts/mix_train.sh train   # the share chosen on validation, resumed to 30 min" \
  --command "for fov in 90 0; do for b in edmonton freiburg-101 intel; do proxmap evaluate --data data/b\$fov/\$b/test --models models/proxmap_laser.pt --out runs/score/mix/\${b}_\$fov; done; done" \
  --note "Fine-tuned from models/proxmap_laser_sim.pt (the simulator-only laser model shipped before, sha256 877e03f8ed505c70...: scans drawn per pair at 90-360 degrees, generator version 2 living rooms; its card's simulator tables are in docs/results.md and were not re-scored for this file) on the motion-truth pairs of real drives, every scan at 90 degrees and with every beam. Buildings left out whole: validation aces and fhw (the decision rule, the mix and the field of view were chosen there), test edmonton and freiburg-101; the Intel drive's first 70% trains, its last 30% is a test part (same building). The sha256 of every drive is listed above." \
  --note "Mix: the simulator share was chosen on the validation buildings among 0.5, 0.2 and 0.0 (8-minute fine-tunes, the calibration objective, the worse protocol's mean F1: 70.08, 70.28, 70.52): 0.0 won by a margin that is within what another seed could give; the simulator set (data/pv/living_laser_train_q, path views) stays in the file's record with share 0." \
  --note "Input: laser 0.3 m above the floor, counts by core.laser's visibility-polygon mode (the node's default); run occupancy_mapper with input scan and laser.fov 0 for every beam, or the chain's 90 degree crop (proxmap_ros/inputs.py)."
$PY -m proxmap_ros.learning.cards results --out docs/results.md \
  --note "The decision rule is what lifts occupied F1: the same depth weights read by the argmax score far lower on occupied cells (the '(argmax)' rows), because class weights of 1 / 0.32 / 17.4 make the network over-predict obstacles (cells given P(occ) = 0.94 are occupied 31% of the time on validation, models/proxmap_reliability.png); the threshold chosen on validation undoes that bias." \
  --note "The paper's protocol is dominated by the observed cells: on living test the input alone (No prediction) scores 59.6% occupied F1 there, about what the most cautious model reaches (session 2's plain-loss ProxMaP-4ep, 59.8%, which leaves unsure cells unknown and also has the higher accuracy), while the class-weighted model's extra obstacles in cells the target does not know cost it precision there. The stored rule is chosen for the evaluation cells (what prediction adds); calibration's objective 'both' (python -m proxmap_ros.learning.calibration --objective both) trades some evaluation-cell occupied F1 for all-cells figures; neither reaches the paper's 76.1% occupied F1 / 92.4% accuracy here." \
  --note "Training was cut by the budget, not converged: 5 epochs (depth: 3 in its 45-minute budget, resumed for two more, 78.7 min wall) and 4 epochs (laser, 48 min) on one thread each, both runs sharing the 2 cores with each other and with other jobs (load 8-14), so 3.5-17 maps/s; the depth process used far less than 45 minutes of CPU. The 5-epoch depth file was chosen on validation over the 4- and 3-epoch ones (occupied F1 52.6% / 49.5% / 46.6%, free F1 94.1% / 92.7% / 90.6% with their rules). Validation loss was still falling (models/*_curves.png)." \
  --note "The variants are session 2's files (version 1 rooms, plain losses, 4 epochs); they were re-scored under both protocols on the version 2 test rooms but not retrained with class balance in this session." \
  --note "Latency (models/eval/latency.txt, this model, pre/post included): at a load of about 6 on the two cores, one thread gave p50 26.1 and 29.7 ms (target <= 30 ms met, 59-70x faster than the paper-size UNet in the same run) and two threads 166 ms (missed: two OpenMP threads wait for each other on a shared CPU; at a load of 8-11 they took 1.2 s). The architecture is session 2's (width 8, 2x2 pooled, 2.0 MB), whose quiet-moment figure was p50 8.8 ms with 2 threads; on a shared CPU run the predictor with threads 1."
