#!/usr/bin/env bash
# Table III (docs/navigation.md): the three navigation settings, methods on the same episodes.
# On the shared 2-core development CPU (load 8-12) with 2 workers this took about 35 min for the
# living test rooms, 12 min each for the other two, and 25 min for the two slow methods on the
# first 50 living episodes (Wei et al. renders a tilted camera by general ray casting, the
# nearest-known fill costs 0.1 s a grid). Resumable; rerun after new models land.
#   bash scripts/nav_tables.sh [OUT]   (default runs/nav)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/nav}
PROXMAP=${PROXMAP:-.venv/bin/proxmap}
MAIN="baseline reg-mse class-gan proxmap three-cameras oracle baseline-laser proxmap-laser"
FEW="baseline proxmap three-cameras"
nav() { nice -n 10 "$PROXMAP" navigate --models models --workers 2 "$@"; }
[ -f "$OUT/living/results.json" ] || nav --setting living --episodes 100 --methods $MAIN --out "$OUT/living"
[ -f "$OUT/cluttered/results.json" ] || nav --setting cluttered --episodes 100 --methods $FEW --out "$OUT/cluttered"
[ -f "$OUT/apartment/results.json" ] || nav --setting apartment --episodes 100 --methods $FEW --out "$OUT/apartment"
[ -f "$OUT/living_slow/results.json" ] || nav --setting living --episodes 50 --methods baseline wei nearest --out "$OUT/living_slow"
[ -f "$OUT/ros/ros.json" ] || nice -n 10 "$PROXMAP" navigate --ros --setting living --episodes 3 --methods proxmap proxmap-laser --models models --out "$OUT/ros"
