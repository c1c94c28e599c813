#!/usr/bin/env bash
# The whole real-bag flow on the Intel Research Lab drive, and the page that reports it:
# bag-dataset (first 70% train/val, last 30% test) -> fine-tune the shipped laser model
# (cells no view could see stay unknown, those a view saw and the truth left undecided leave the
# loss; decision rule chosen on the validation split) -> proxmap evaluate on the test part (both
# protocols) -> proxmap bag-eval (the chain) -> docs/real_bags.md. Cheap to rerun after the
# shipped model changes.
#
#   bash scripts/intel_finetune.sh                     # defaults below
#   MINUTES=10 OUT=runs/intel bash scripts/intel_finetune.sh
#   TIMING_SCANS=6000 bash scripts/intel_finetune.sh   # also time bag-dataset + train on a 6000-scan
#                                                      # stand-in (scripts/dense_timing_bag.py)
#   COMPARE=1 bash scripts/intel_finetune.sh           # also fine-tune with every truth-unknown cell
#                                                      # left out (--unknown-target-weight 0), scored
#                                                      # beside it as proxmap_laser_intel_w0.pt
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/proxmap ] || bash scripts/setup_env.sh
source scripts/ros_env.sh
BAG=${BAG:-../shared/data/intel_lab/intel}
OUT=${OUT:-runs/intel}
MODEL=${MODEL:-models/proxmap_laser.pt}
MINUTES=${MINUTES:-6}          # fine-tune time budget (stops after the epoch that passes it)
THREADS=${THREADS:-2}
CLASS_WEIGHTS=${CLASS_WEIGHTS:-0.5}
PAGE=${PAGE:-docs/real_bags.md}
P=.venv/bin/proxmap
machine="$(nproc)-core $(uname -m) CPU ($(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')), no GPU, load average $(cut -d' ' -f1 /proc/loadavg) at the start"
mkdir -p "$OUT"
rm -rf "$OUT/run" "$OUT/eval" "$OUT/bag_eval"
now() { date +%s.%N; }
cmd_dataset="proxmap bag-dataset $BAG --out $OUT/ds --force"
cmd_train="proxmap train --init $MODEL --data $OUT/ds --out $OUT/run --lr 1e-3 --class-weights $CLASS_WEIGHTS --time-budget $MINUTES --strict-budget --threads $THREADS --name proxmap_laser_intel --export $OUT/proxmap_laser_intel.pt"
compare=""
cmd_compare=""
if [ -n "${COMPARE:-}" ]; then
  compare="$OUT/proxmap_laser_intel_w0.pt"
  cmd_compare="proxmap train --init $MODEL --data $OUT/ds --out $OUT/run_w0 --lr 1e-3 --class-weights $CLASS_WEIGHTS --time-budget $MINUTES --strict-budget --threads $THREADS --unknown-target-weight 0 --name proxmap_laser_intel_w0 --export $compare"
fi
cmd_eval="proxmap evaluate --data $OUT/ds/test --models $MODEL $OUT/proxmap_laser_intel.pt $compare --out $OUT/eval --threads 1"
cmd_bag_eval="proxmap bag-eval $BAG --model $MODEL $OUT/proxmap_laser_intel.pt $compare --start-fraction 0.7 --out $OUT/bag_eval"
t0=$(now); $P ${cmd_dataset#proxmap }
t1=$(now); $P ${cmd_train#proxmap }
t2=$(now)
if [ -n "$cmd_compare" ]; then rm -rf "$OUT/run_w0"; $P ${cmd_compare#proxmap }; fi
t2b=$(now); $P ${cmd_eval#proxmap } --quiet
t3=$(now); load_bag_eval=$(cut -d' ' -f1-3 /proc/loadavg); $P ${cmd_bag_eval#proxmap }
t4=$(now)
timing_json="None"
if [ -n "${TIMING_SCANS:-}" ]; then
  .venv/bin/python scripts/dense_timing_bag.py "$BAG" --out "$OUT/dense_bag" --scans "$TIMING_SCANS" >/dev/null
  d0=$(now); $P bag-dataset "$OUT/dense_bag" --out "$OUT/dense_ds" --force
  d1=$(now); rm -rf "$OUT/dense_run"
  $P train --init "$MODEL" --data "$OUT/dense_ds" --out "$OUT/dense_run" --lr 1e-3 --class-weights "$CLASS_WEIGHTS" \
      --time-budget "$MINUTES" --strict-budget --threads "$THREADS" --quiet
  d2=$(now)
  timing_json=$(python3 -c "import json;print(json.dumps({'scans':$TIMING_SCANS,'bag_dataset_s':$d1-$d0,'train_s':$d2-$d1,'measured':'$(date -u +%FT%TZ)'}))")
elif [ -f "$OUT/times.json" ]; then  # keep the last 6000-scan timing (it hardly depends on the model)
  timing_json=$(python3 -c "import json;print(json.dumps(json.load(open('$OUT/times.json')).get('dense')))" | sed 's/^null$/None/')
fi
python3 - "$OUT/times.json" <<EOF
import json, sys, hashlib
sha = hashlib.sha256(open("$MODEL", "rb").read()).hexdigest()
json.dump({"machine": "$machine", "shipped_model": "$MODEL", "shipped_sha256": sha,
           "time_budget_min": float("$MINUTES"), "bag_dataset_s": $t1 - $t0, "train_s": $t2 - $t1,
           "evaluate_s": $t3 - $t2b, "bag_eval_s": $t4 - $t3, "dense": $timing_json,
           "load_before_bag_eval": "$load_bag_eval",
           "commands": [c for c in ["$cmd_dataset", "$cmd_train", "$cmd_compare", "$cmd_eval", "$cmd_bag_eval"] if c]},
          open(sys.argv[1], "w"), indent=1)
EOF
.venv/bin/python scripts/real_bags_page.py "$OUT" --out "$PAGE"
