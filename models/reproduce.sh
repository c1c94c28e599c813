#!/usr/bin/env bash
# Retrain and re-evaluate every shipped model, as docs/results.md reports them (2-core CPU budgets).
# Usage: bash models/reproduce.sh [train|evaluate|all]   (from the repository root)
# Datasets first: see README (proxmap dataset ...) -> data/living_depth_{train,val,test},
# data/apartment_depth_test, data/living_laser_{train,val,test}, data/apartment_laser_test,
# data/living_wei_{train,val}. Runs go to runs/<name>/ (resumable: add --resume to a command).
set -euo pipefail
cd "$(dirname "$0")/.."
PX=".venv/bin/python -m proxmap_ros.cli.main"
WHAT="${1:-all}"
D=data
common=(--width 8 --pool 2 --threads 2 --patience 8)

train() {  # name variant data-prefix budget-minutes
  local name=$1 variant=$2 prefix=$3 minutes=$4 out=runs/$1
  $PX train --variant "$variant" --data "$D/${prefix}_train" --val "$D/${prefix}_val" --out "$out" \
      "${common[@]}" --time-budget "$minutes" --name "$name" $( [ -f "$out/last.pt" ] && echo --resume )
}

if [[ $WHAT == train || $WHAT == all ]]; then
  train proxmap        proxmap   living_depth 30 && cp runs/proxmap/best.pt models/proxmap.pt
  train proxmap_laser  proxmap   living_laser 15 && cp runs/proxmap_laser/best.pt models/proxmap_laser.pt
  mkdir -p models/variants
  for v in reg-mse reg-bce class-gan reg-gan; do
    train "$v" "$v" living_depth 8 && cp "runs/$v/best.pt" "models/variants/$v.pt"
  done
  train wei wei living_wei 8 && cp runs/wei/best.pt models/variants/wei.pt
fi

if [[ $WHAT == evaluate || $WHAT == all ]]; then
  depth_models=(models/proxmap.pt models/variants/{reg-mse,reg-bce,reg-gan,class-gan,wei}.pt)
  $PX evaluate --data $D/living_depth_test    --models "${depth_models[@]}" --out models/eval/table1_living_depth --threads 2 --quiet
  $PX evaluate --data $D/apartment_depth_test --models "${depth_models[@]}" --out models/eval/table2_apartment_depth --threads 2 --quiet
  $PX evaluate --data $D/living_laser_test    --models models/proxmap_laser.pt --out models/eval/table1_living_laser --threads 2 --quiet
  $PX evaluate --data $D/apartment_laser_test --models models/proxmap_laser.pt --out models/eval/table2_apartment_laser --threads 2 --quiet
fi
