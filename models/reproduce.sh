#!/usr/bin/env bash
# Regenerate the datasets, retrain and re-evaluate every model file in models/, as docs/results.md
# reports them (short runs on a 2-core CPU; see the budget table there).
# Usage: bash models/reproduce.sh [data|train|evaluate|all]   (from the repository root)
# Runs go to runs/<name>/ and are resumable (the script adds --resume when runs/<name>/last.pt exists).
set -euo pipefail
cd "$(dirname "$0")/.."
PX=".venv/bin/python -m proxmap_ros.cli.main"
WHAT="${1:-all}"
# the 0.25-scale sets the models were trained and scored on (data/ may hold full-size sets too)
D=data/quarter

if [[ $WHAT == data || $WHAT == all ]]; then
  # exactly the sets used (reduced scale 0.25), from their manifests
  for m in models/datasets/*/; do
    n=$(basename "$m")
    [ -f "$D/$n/manifest.json" ] || $PX dataset generate --from-manifest "$m" --out "$D/$n"
  done
fi

train() {  # name variant data-prefix extra-args...
  local name=$1 variant=$2 prefix=$3 out=runs/$1; shift 3
  $PX train --variant "$variant" --data "$D/${prefix}_train" --val "$D/${prefix}_val" --out "$out" \
      --width 8 --pool 2 --patience 8 --name "$name" "$@" $( [ -f "$out/last.pt" ] && echo --resume )
}

if [[ $WHAT == train || $WHAT == all ]]; then
  # shipped models (the session's runs: depth stopped by hand after epoch 15, laser by its budget)
  train proxmap       proxmap living_depth --threads 2 --epochs 15 && cp runs/proxmap/best.pt models/proxmap.pt
  train proxmap_laser proxmap living_laser --threads 1 --time-budget 28 && cp runs/proxmap_laser/best.pt models/proxmap_laser.pt
  # Table I comparison: the same 4 epochs for every depth variant (Wei: stopped after 3)
  mkdir -p models/variants
  for v in proxmap reg-mse reg-bce class-gan reg-gan; do
    f=$v; [ $v = proxmap ] && f=proxmap-4ep
    train "e4_$v" "$v" living_depth --threads 1 --epochs 4 && cp "runs/e4_$v/best.pt" "models/variants/$f.pt"
  done
  train e4_wei wei living_wei --threads 1 --epochs 3 && cp runs/e4_wei/best.pt models/variants/wei.pt
fi

if [[ $WHAT == evaluate || $WHAT == all ]]; then
  depth=(models/proxmap.pt models/variants/{proxmap-4ep,reg-mse,reg-bce,reg-gan,class-gan}.pt)
  E=models/eval
  $PX evaluate --data $D/living_depth_test    --models "${depth[@]}" --out $E/table1_living_depth    --threads 2 --quiet --forced
  $PX evaluate --data $D/apartment_depth_test --models "${depth[@]}" --out $E/table2_apartment_depth --threads 2 --quiet --forced
  $PX evaluate --data $D/living_depth_test    --models models/variants/wei.pt --out $E/wei_living_depth --threads 2 --quiet --forced --no-baselines
  $PX evaluate --data $D/apartment_depth_test --models models/variants/wei.pt --out $E/wei_apartment_depth --threads 2 --quiet --forced --no-baselines
  $PX evaluate --data $D/living_laser_test    --models models/proxmap_laser.pt --out $E/table1_living_laser --threads 2 --quiet --forced
  $PX evaluate --data $D/apartment_laser_test --models models/proxmap_laser.pt --out $E/table2_apartment_laser --threads 2 --quiet --forced --stride 4
fi
