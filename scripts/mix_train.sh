#!/usr/bin/env bash
# The shipped laser model on the simulator's pairs plus real drives, buildings left out whole:
#   data   bag-dataset of the eight drives (train: Intel's first 70% by time, acapulco, belgioioso,
#          orebro; validation: aces, fhw, whole; test: edmonton, freiburg-101, whole, and Intel's
#          last 30%), at 90 degrees and every beam, plus the per-building test sets and a small
#          simulator laser set (path views, laser drawn per pair as the shipped model's)
#   select a short fine-tune per mix weight, the decision rule chosen on the validation buildings
#   train  the chosen one resumed to the full budget
#   score  proxmap evaluate on each held-out building at 90 and 180 degrees (every beam)
#
#   bash scripts/mix_train.sh data|select|train|score     (from the repository root)
#   SIM_SHARES="0.5 0.2 0.0" SELECT_MIN=8 bash scripts/mix_train.sh select
#   CHOSEN=0.0 FINAL_MIN=30 bash scripts/mix_train.sh train    # resumes the chosen selection run
#   NEW=runs/mix_sim0.0/best.pt bash scripts/mix_train.sh score
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/proxmap ] || bash scripts/setup_env.sh
source scripts/ros_env.sh
P="nice -n 10 .venv/bin/proxmap"
R=${RADISH:-../shared/data/radish}
I=${INTEL:-../shared/data/intel_lab/intel}
WHAT=${1:-all}
SIM=data/pv/living_laser_train_q
SIM_SHARES=${SIM_SHARES:-0.5 0.2 0.0}   # candidate simulator shares; the rest is split 90 / every beam
SELECT_MIN=${SELECT_MIN:-8}
FINAL_MIN=${FINAL_MIN:-30}
# the simulator-only laser model the fine-tune starts from (models/proxmap_laser.pt before it
# was replaced by this script's result; models/reproduce.sh trains it)
INIT=${INIT:-models/proxmap_laser_sim.pt}
[ -f "$INIT" ] || INIT=models/proxmap_laser.pt
TRAIN_BUILDINGS=acapulco,belgioioso,orebro
VAL_BUILDINGS=aces,fhw
TEST_BUILDINGS="edmonton freiburg-101"

if [[ $WHAT == data || $WHAT == all ]]; then
  [ -f $SIM/manifest.json ] || $P dataset generate --domain living --split train --sensor laser \
      --grid-step 0.3 --laser-randomize --scale 0.25 --out $SIM
  for fov in 90 0; do
    [ -f data/real$fov/train/manifest.json ] || $P bag-dataset $I $R/acapulco $R/belgioioso \
        $R/orebro $R/aces $R/fhw $R/edmonton $R/freiburg-101 --fov $fov --val-fraction 0 \
        --whole train=$TRAIN_BUILDINGS --whole val=$VAL_BUILDINGS \
        --whole test=${TEST_BUILDINGS// /,} --out data/real$fov
    # validation buildings, one frame every 3 m (the rule and the choices are made on these)
    [ -f data/val$fov/val/manifest.json ] || $P bag-dataset $R/aces $R/fhw --fov $fov --whole val \
        --spacing 3 --turn 90 --out data/val$fov
    for b in $TEST_BUILDINGS; do
      [ -f data/b$fov/$b/test/manifest.json ] || $P bag-dataset $R/$b --fov $fov --whole test \
          --out data/b$fov/$b
    done
    [ -f data/b$fov/intel/test/manifest.json ] || $P bag-dataset $I --fov $fov --out data/b$fov/intel
  done
fi

run() {  # name sim-share minutes
  local name=$1 sim=$2 minutes=$3 real
  real=$(python3 -c "print(round((1 - $sim) / 2, 4))")
  $P train --init "$INIT" --data $SIM data/real90 data/real0 --mix "$sim" "$real" "$real" \
      --val data/val90/val data/val0/val --out runs/$name --lr 1e-3 \
      --class-weights 0.5 --threads 1 --time-budget "$minutes" --strict-budget --quiet \
      --name proxmap_laser $( [ -f runs/$name/last.pt ] && echo --resume )
}

if [[ $WHAT == select || $WHAT == all ]]; then
  for s in $SIM_SHARES; do run "mix_sim$s" "$s" "$SELECT_MIN"; done
fi

if [[ $WHAT == train || $WHAT == all ]]; then
  CHOSEN=${CHOSEN:?set CHOSEN to the simulator share chosen on validation}
  run "mix_sim$CHOSEN" "$CHOSEN" "$FINAL_MIN"
  # shipped only where it beats the simulator-only model on the validation buildings (the note)
  if [ -n "${SHIP:-}" ]; then
    [ -f models/proxmap_laser_sim.pt ] || cp models/proxmap_laser.pt models/proxmap_laser_sim.pt
    cp runs/mix_sim$CHOSEN/best.pt models/proxmap_laser.pt
    cp runs/mix_sim$CHOSEN/loss.png models/proxmap_laser_curves.png
    cp runs/mix_sim$CHOSEN/reliability.png models/proxmap_laser_reliability.png
  fi
fi

if [[ $WHAT == score || $WHAT == all ]]; then
  NEW=${NEW:?set NEW to the model file to score}
  for fov in 90 0; do
    for b in aces_fhw $TEST_BUILDINGS intel; do
      d=data/b$fov/$b/test; [ $b = aces_fhw ] && d=data/val$fov/val
      $P evaluate --data $d --models "$INIT" "$NEW" --out runs/score/${b}_$fov --threads 1 \
          --examples 0 --quiet
    done
  done
fi
