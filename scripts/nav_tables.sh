#!/usr/bin/env bash
# Table III (docs/navigation.md): the three navigation settings, 100 episodes each, methods on the
# same episodes: every method in the living test rooms, Baseline, ProxMaP and 3-Cameras elsewhere. On the shared
# 2-core development CPU this took about 60 + 25 + 25 minutes with 2 workers; rerun after new
# models land (--models models reads this checkout's models/).
#   bash scripts/nav_tables.sh [OUT]   (default runs/nav)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/nav}
PROXMAP=${PROXMAP:-.venv/bin/proxmap}
ALL="baseline wei reg-mse class-gan nearest proxmap three-cameras oracle baseline-laser proxmap-laser"
FEW="baseline proxmap three-cameras"
nav() { nice -n 10 "$PROXMAP" navigate --models models --workers 2 --episodes 100 "$@"; }
[ -f "$OUT/living/results.json" ] || nav --setting living --methods $ALL --out "$OUT/living"
[ -f "$OUT/cluttered/results.json" ] || nav --setting cluttered --methods $FEW --out "$OUT/cluttered"
[ -f "$OUT/apartment/results.json" ] || nav --setting apartment --methods $FEW --out "$OUT/apartment"
[ -f "$OUT/ros/ros.json" ] || nice -n 10 "$PROXMAP" navigate --ros --setting living --episodes 3 --methods proxmap proxmap-laser --models models --out "$OUT/ros"
