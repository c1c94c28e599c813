#!/usr/bin/env bash
# Table III (docs/navigation.md) for every setting, each method on the same episodes, with the
# shipped models and defaults; each results.md names its commit, model sha256 and non-default
# settings. Resumable (a finished table is kept): delete runs/nav/<table> to redo one.
#   bash scripts/nav_tables.sh [OUT] [core|laser|slow|guard|all]      (default runs/nav core)
# core: every setting with the depth methods that decide the product (about 6-10 min a setting
# on 2 cores); laser: the laser pair beside the depth Baseline, every setting; slow: the paper's
# other learned variants and Wei et al. (Reg-UNet stalls, so its episodes run to S_max; Wei
# renders tilted cameras by general ray casting), living only; guard: the strict strip bound
# (law.sensed_only_distance, off by default) on the episodes of (a), (e), (f) and the training
# rooms, paired against those tables in docs/navigation.md ("The strict bound").
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/nav}
WHAT=${2:-core}
PROXMAP=${PROXMAP:-.venv/bin/proxmap}
CORE="baseline proxmap nearest three-cameras oracle"
LASER="baseline baseline-laser proxmap-laser"
LOW="baseline proxmap nearest oracle"
SLOW="baseline wei reg-mse class-gan"
nav() { nice -n 10 "$PROXMAP" navigate --models models --workers 2 --quiet "$@"; }
table() {  # name setting seed methods...   (EPISODES=N table ... for another count than 100)
  local name=$1 setting=$2 seed=$3; shift 3
  [ -f "$OUT/$name/results.json" ] || nav --setting "$setting" --seed "$seed" \
      --episodes "${EPISODES:-100}" \
      --methods "$@" --out "$OUT/$name"
}
if [[ $WHAT == core || $WHAT == all ]]; then
  # the living families at 200 episodes: the margin between ProxMaP and the nearest fill is about
  # a percent, which 100 episodes do not resolve (their first 100 are the 100-episode tables')
  EPISODES=200 table living living 0 $CORE
  EPISODES=200 table living_seed1 living 1 $CORE
  table cluttered cluttered 0 $CORE
  table apartment apartment 0 $CORE
  table living_low living-low 0 $LOW
  table living_low_blind living-low-blind 0 $LOW
  EPISODES=200 table living_seed2 living 2 $LOW  # a third living family
fi
if [[ $WHAT == laser || $WHAT == all ]]; then
  table living_laser living 0 $LASER
  table living_seed1_laser living 1 $LASER
  table cluttered_laser cluttered 0 $LASER
  table apartment_laser apartment 0 $LASER
fi
if [[ $WHAT == guard || $WHAT == all ]]; then
  guard() {  # name setting seed episodes distance scale methods...
    local name=$1 setting=$2 seed=$3 episodes=$4 distance=$5 scale=$6; shift 6
    local cap=(); [ "$scale" = 0 ] || cap=(--set law.sensed_only_scale="$scale")
    [ -f "$OUT/guard/$name/results.json" ] || nav --setting "$setting" --seed "$seed" \
        --episodes "$episodes" --set law.sensed_only_distance="$distance" "${cap[@]}" \
        --figures 0 --methods "$@" --out "$OUT/guard/$name"
  }
  guard blind_05 living-low-blind 0 100 0.5 0 proxmap nearest oracle
  guard blind_03 living-low-blind 0 100 0.3 0 proxmap nearest
  guard low_05 living-low 0 100 0.5 0 proxmap nearest
  guard living_05 living 0 100 0.5 0 proxmap nearest
  guard lt200_05 living-train 1 200 0.5 0 proxmap nearest
  # the partial cap: a predicted strip cell allows at most half speed
  guard blind_05_half living-low-blind 0 100 0.5 0.5 proxmap nearest
  guard living_05_half living 0 100 0.5 0.5 proxmap nearest
  guard lt200_05_half living-train 1 200 0.5 0.5 proxmap
fi
if [[ $WHAT == slow || $WHAT == all ]]; then
  table living_slow living 0 $SLOW
fi
