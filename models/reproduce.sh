#!/usr/bin/env bash
# Regenerate the datasets, retrain and re-evaluate every model file in models/, and rewrite the
# model cards and docs/results.md from the outputs (short runs on a 2-core CPU; budgets there).
# Usage: bash models/reproduce.sh [data|train|evaluate|cards|all]   (from the repository root)
# Runs go to runs/<name>/ and are resumable (the script adds --resume when runs/<name>/last.pt exists).
set -euo pipefail
cd "$(dirname "$0")/.."
PX=".venv/bin/python -m proxmap_ros.cli.main"
PY=".venv/bin/python"
WHAT="${1:-all}"
# generator version 2 sets (models/datasets/v2/<name>): the shipped models' training, validation and test data
V=data/v2
# version 1 sets of session 2 (models/datasets/fill/<name>): what the Table I variants were trained on
F=data/fill

if [[ $WHAT == data || $WHAT == all ]]; then
  # exactly the sets used, from their manifests (bit for bit, whatever the worker count)
  for m in models/datasets/v2/*/; do
    n=$(basename "$m")
    [ -f "$V/$n/manifest.json" ] || $PX dataset generate --from-manifest "$m" --out "$V/$n"
  done
  for m in models/datasets/pv/*/; do  # path-view targets (issue 16): the shipped depth model's data
    n=$(basename "$m")
    [ -f "data/pv/$n/manifest.json" ] || $PX dataset generate --from-manifest "$m" --out "data/pv/$n"
  done
  for n in q_living_depth_train q_living_depth_val; do
    [ -f "$F/$n/manifest.json" ] || $PX dataset generate --from-manifest "models/datasets/fill/$n" --out "$F/$n"
  done
fi

train() {  # name variant train-dir val-dir extra-args...
  local name=$1 variant=$2 data=$3 val=$4 out=runs/$1; shift 4
  $PX train --variant "$variant" --data "$data" --val "$val" --out "$out" \
      --width 8 --pool 2 --patience 8 --name "$name" "$@" $( [ -f "$out/last.pt" ] && echo --resume )
}

if [[ $WHAT == train || $WHAT == all ]]; then
  # the loss sweep (validation only; runs/sweep/*, summarised by 'cards sweep'): four losses at once,
  # one thread each, on the first 1200 pairs, each calibrated on the first 200 validation pairs
  for cfg in "plain 0 0 1" "w05 0.5 0 1" "w10 1.0 0 1" "w05f2i2 0.5 2 2"; do
    set -- $cfg
    $PX train --variant proxmap --data $V/living_depth_train --val $V/living_depth_val --out runs/sweep/$1 \
      --threads 1 --max-pairs 1200 --val-pairs 200 --time-budget 6 --class-weights $2 --focal $3 \
      --inpaint-weight $4 --name sweep_$1 --quiet --no-calibrate $( [ -f runs/sweep/$1/last.pt ] && echo --resume ) &
  done
  wait
  for r in plain w05 w05f2i2 w10; do
    $PY -m proxmap_ros.learning.calibration runs/sweep/$r/best.pt --val $V/living_depth_val --limit 200 --threads 1
  done
  # shipped models: class-weighted cross-entropy ((1/frequency)^1, chosen on validation), 5 / 4 epochs
  # on one thread (the shipped runs: depth 3 epochs in a 45-minute budget, resumed for two more
  # (--time-budget 75 --resume); laser 4 epochs in 47.5 min); train calibrates the decision rule
  # on the full validation set at the end
  # the three-view depth model (5 epochs), then the shipped one: fine-tuned from it for 6 epochs on
  # the path-view targets (data/pv), which hold the blind strip a turn leaves (docs/navigation.md);
  # the shipped run did 3 epochs (35.5 min) and was resumed to 6 (epoch 6: validation loss 0.413
  # against 0.428 at 3; living-train closed loop 0.825 against 0.819, docs/nav/choice/lt200_6ep)
  train proxmap proxmap $V/living_depth_train $V/living_depth_val --threads 1 --epochs 5 --val-pairs 200 \
      --class-weights 1.0
  train pv_depth proxmap data/pv/living_depth_train data/pv/living_depth_val --threads 1 --epochs 6 \
      --val-pairs 200 --class-weights 1.0 --init runs/proxmap/best.pt && cp runs/pv_depth/best.pt models/proxmap.pt
  # the laser model on simulator pairs alone (models/proxmap_laser_sim.pt); bash scripts/mix_train.sh
  # fine-tunes it on real drives into the shipped models/proxmap_laser.pt (with its curves)
  train proxmap_laser proxmap $V/living_laser_train $V/living_laser_val --threads 1 --epochs 4 --val-pairs 200 \
      --class-weights 1.0 && cp runs/proxmap_laser/best.pt models/proxmap_laser_sim.pt
  cp runs/pv_depth/loss.png models/proxmap_curves.png && cp runs/pv_depth/reliability.png models/proxmap_reliability.png
  # Table I variants (session 2, version 1 data, plain losses, 4 epochs each; not retrained since)
  mkdir -p models/variants
  for v in proxmap reg-mse reg-bce class-gan reg-gan; do
    f=$v; [ $v = proxmap ] && f=proxmap-4ep
    train "f4_$v" "$v" $F/q_living_depth_train $F/q_living_depth_val --threads 2 --epochs 4 --no-calibrate \
      && cp "runs/f4_$v/best.pt" "models/variants/$f.pt"
  done
fi

if [[ $WHAT == evaluate || $WHAT == all ]]; then
  # the fills and the fixed session-2 variants are scored once (runs/eval/*_fixed), each shipped
  # model on its own, and the two merged into one table (python -m proxmap_ros.learning.evaluation merge)
  E=models/eval; R=runs/eval
  variants=(models/variants/{proxmap-4ep,reg-mse,reg-bce,reg-gan,class-gan}.pt)
  ev() { $PX evaluate --threads 1 --quiet "$@"; }
  merge() { $PY -m proxmap_ros.learning.evaluation merge "$@"; }
  ev --data $V/living_depth_test --models "${variants[@]}" --out $R/t1_fixed --examples 0
  ev --data $V/living_depth_test --models models/proxmap.pt --no-baselines --argmax --out $R/t1_proxmap
  merge $R/t1_fixed $R/t1_proxmap --out $E/table1_living_depth
  ev --data $V/apartment_depth_test --stride 4 --models "${variants[@]}" --out $R/t2_fixed --examples 0
  ev --data $V/apartment_depth_test --stride 4 --models models/proxmap.pt --no-baselines --argmax --out $R/t2_proxmap
  merge $R/t2_fixed $R/t2_proxmap --out $E/table2_apartment_depth
  # the same test poses with path-view targets (data/pv/*_test), beside the three-view model the
  # shipped one was fine-tuned from
  mkdir -p runs && git show f8dee19:models/proxmap.pt > runs/proxmap_3view.pt
  ev --data data/pv/living_depth_test --models models/proxmap.pt runs/proxmap_3view.pt --no-baselines --argmax \
      --out $R/t1pv_proxmap
  ev --data data/pv/living_depth_test --models "${variants[@]}" --out $R/t1pv_fixed --examples 0
  merge $R/t1pv_fixed $R/t1pv_proxmap --out $E/table1_living_depth_pv
  ev --data data/pv/apartment_depth_test --stride 4 --models models/proxmap.pt runs/proxmap_3view.pt --no-baselines \
      --argmax --out $R/t2pv_proxmap
  ev --data data/pv/apartment_depth_test --stride 4 --models "${variants[@]}" --out $R/t2pv_fixed --examples 0
  merge $R/t2pv_fixed $R/t2pv_proxmap --out $E/table2_apartment_depth_pv
  for fov in 90 180 360; do
    ev --data $V/living_laser_test_$fov --out $R/l${fov}_fills --examples 0
    ev --data $V/living_laser_test_$fov --models models/proxmap_laser.pt --no-baselines --argmax --out $R/l${fov}_model
    merge $R/l${fov}_fills $R/l${fov}_model --out $E/laser_living_$fov
  done
  for fov in 90 360; do
    ev --data $V/apartment_laser_test_$fov --stride 4 --out $R/a${fov}_fills --examples 0
    ev --data $V/apartment_laser_test_$fov --stride 4 --models models/proxmap_laser.pt --no-baselines --argmax --out $R/a${fov}_model
    merge $R/a${fov}_fills $R/a${fov}_model --out $E/laser_apartment_$fov
  done
  $PY -m proxmap_ros.learning.cards sweep runs/sweep/{plain,w05,w05f2i2,w10}/best.pt --out $E/loss_sweep.json || true
  $PY -m proxmap_ros.learning.cards classmix $V/living_depth_train $V/living_depth_test $V/v1_living_depth_test \
      $V/apartment_depth_test $V/living_laser_train --out $E/class_mix.json
  $PY benchmarks/bench_inference.py --threads 2 > $E/latency.txt
fi

if [[ $WHAT == cards || $WHAT == all ]]; then
  bash models/cards.sh
fi
