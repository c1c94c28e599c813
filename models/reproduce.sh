#!/usr/bin/env bash
# Regenerate the datasets, retrain and re-evaluate every model file in models/, as docs/results.md
# reports them (short runs on a 2-core CPU; see the budget table there).
# Usage: bash models/reproduce.sh [data|train|evaluate|all]   (from the repository root)
# Runs go to runs/<name>/ and are resumable (the script adds --resume when runs/<name>/last.pt exists).
set -euo pipefail
cd "$(dirname "$0")/.."
PX=".venv/bin/python -m proxmap_ros.cli.main"
WHAT="${1:-all}"
# laser sets (0.25 scale, models/datasets/<name>): the laser model's training and test data
D=data/quarter
# depth and Wei sets made with depth floor fill (models/datasets/fill/<name>): full-size living
# train/val for the shipped depth model, 0.25-scale q_* sets for the Table I variants, 0.25-scale tests
F=data/fill

if [[ $WHAT == data || $WHAT == all ]]; then
  # exactly the sets used, from their manifests
  for m in models/datasets/*/; do
    n=$(basename "$m"); [ "$n" = fill ] && continue
    [ -f "$D/$n/manifest.json" ] || $PX dataset generate --from-manifest "$m" --out "$D/$n"
  done
  for m in models/datasets/fill/*/; do
    n=$(basename "$m")
    [ -f "$F/$n/manifest.json" ] || $PX dataset generate --from-manifest "$m" --out "$F/$n"
  done
fi

train() {  # name variant train-dir val-dir extra-args...
  local name=$1 variant=$2 data=$3 val=$4 out=runs/$1; shift 4
  $PX train --variant "$variant" --data "$data" --val "$val" --out "$out" \
      --width 8 --pool 2 --patience 8 --name "$name" "$@" $( [ -f "$out/last.pt" ] && echo --resume )
}

if [[ $WHAT == train || $WHAT == all ]]; then
  # shipped models: depth on the full-size floor-fill set for 40 minutes, laser (session 1) by its budget
  train proxmap proxmap $F/living_depth_train $F/living_depth_val --threads 2 --time-budget 40 --val-pairs 400 \
    && cp runs/proxmap/best.pt models/proxmap.pt
  train proxmap_laser proxmap $D/living_laser_train $D/living_laser_val --threads 1 --time-budget 28 \
    && cp runs/proxmap_laser/best.pt models/proxmap_laser.pt
  # Table I comparison: the same 4 epochs on the 0.25-scale floor-fill set for every depth variant
  mkdir -p models/variants
  for v in proxmap reg-mse reg-bce class-gan reg-gan; do
    f=$v; [ $v = proxmap ] && f=proxmap-4ep
    train "f4_$v" "$v" $F/q_living_depth_train $F/q_living_depth_val --threads 2 --epochs 4 \
      && cp "runs/f4_$v/best.pt" "models/variants/$f.pt"
  done
  train f3_wei wei $F/q_living_wei_train $F/q_living_wei_val --threads 2 --epochs 3 && cp runs/f3_wei/best.pt models/variants/wei.pt
fi

if [[ $WHAT == evaluate || $WHAT == all ]]; then
  depth=(models/proxmap.pt models/variants/{proxmap-4ep,reg-mse,reg-bce,reg-gan,class-gan}.pt)
  E=models/eval
  $PX evaluate --data $F/living_depth_test    --models "${depth[@]}" --out $E/table1_living_depth    --threads 2 --quiet --forced
  $PX evaluate --data $F/apartment_depth_test --models "${depth[@]}" --out $E/table2_apartment_depth --threads 2 --quiet --forced
  $PX evaluate --data $F/living_depth_test    --models models/variants/wei.pt --out $E/wei_living_depth --threads 2 --quiet --forced --no-baselines
  $PX evaluate --data $F/apartment_depth_test --models models/variants/wei.pt --out $E/wei_apartment_depth --threads 2 --quiet --forced --no-baselines
  $PX evaluate --data $D/living_laser_test    --models models/proxmap_laser.pt --out $E/table1_living_laser --threads 2 --quiet --forced
  $PX evaluate --data $D/apartment_laser_test --models models/proxmap_laser.pt --out $E/table2_apartment_laser --threads 2 --quiet --forced --stride 4
fi
