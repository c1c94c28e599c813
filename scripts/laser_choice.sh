#!/usr/bin/env bash
# The laser model's decision rule, confidence mapping and training mix asked of the closed loop on
# the training rooms (living-train, seed 1, 200 episodes; issue 16 item 3), each run on the same
# episodes, compared paired against the shipped file (docs/navigation.md, "The laser model in
# closed loop"; the tables in docs/nav/choice/laser.md).
#   bash scripts/laser_choice.sh [OUT]          (default runs/lchoice; resumable)
# Model candidates other than the shipped files come from scripts/mix_train.sh's selection runs
# (runs/mix_sim<share>/best.pt: 8-minute fine-tunes); those not present are skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/lchoice}
PY=.venv/bin/python
nav() {  # name [navigate args...]
  local name=$1; shift
  [ -f "$OUT/lt200_$name/results.json" ] || nice -n 10 .venv/bin/proxmap navigate \
      --setting living-train --episodes 200 --seed 1 --workers 2 --figures 0 --quiet \
      --out "$OUT/lt200_$name" "$@"
}
nav shipped --methods baseline-laser proxmap-laser
# other decision rules: the shipped weights with P(occ) / P(free) thresholds set by hand
for o in 0.5 0.64 0.8; do
  for f in 0.1 0.21 0.4; do
    [ "$o/$f" = 0.64/0.21 ] && continue   # the shipped rule
    d=$OUT/rule_o${o}_f$f
    [ -f "$d/proxmap_laser.pt" ] || $PY scripts/rule_variant.py models/proxmap_laser.pt \
        --occupied "$o" --free "$f" --out "$d/proxmap_laser.pt"
    nav "rule_o${o}_f$f" --methods proxmap-laser --models "$d"
  done
done
# other files: simulator only, and the mix selection runs (simulator share 0.5 / 0.2 / 0.0)
for cand in sim:models/proxmap_laser_sim.pt sim05:runs/mix_sim0.5/best.pt \
    sim02:runs/mix_sim0.2/best.pt sim00_8min:runs/mix_sim0.0/best.pt; do
  name=${cand%%:*} file=${cand#*:}
  [ -f "$file" ] || { echo "laser_choice: $file not found, $name skipped" >&2; continue; }
  mkdir -p "$OUT/model_$name" && cp "$file" "$OUT/model_$name/proxmap_laser.pt"
  nav "model_$name" --methods proxmap-laser --models "$OUT/model_$name"
done
# the confidence mapping
nav map_known --methods proxmap-laser --set mapping.free_basis=known_classes
nav map_fill --methods proxmap-laser --set mapping.fill_abstentions=true
nav map_pfm75 --methods proxmap-laser --set mapping.predicted_free_max=75
cmp() { $PY scripts/nav_compare.py "$OUT/lt200_shipped:baseline-laser=Baseline, 90 deg laser" \
    "$OUT/lt200_shipped:proxmap-laser=ProxMaP-laser, shipped (rule 0.64 / 0.21)" "$@" --markdown; }
rows=()
for r in "$OUT"/lt200_rule_* "$OUT"/lt200_model_* "$OUT"/lt200_map_*; do
  [ -f "$r/results.json" ] && rows+=("$r:proxmap-laser=${r##*/lt200_}")
done
cmp "${rows[@]}"
