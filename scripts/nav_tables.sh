#!/usr/bin/env bash
# Table III (docs/navigation.md): the three navigation settings, 100 episodes each, every method
# on the same episodes. About 25 + 15 + 15 minutes on a 2-core CPU with 2 workers; rerun after new
# models land (the tables read models/*.pt through the package's share directory).
#   bash scripts/nav_tables.sh [OUT]   (default runs/nav)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/nav}
PROXMAP=${PROXMAP:-.venv/bin/proxmap}
ALL="baseline wei reg-mse class-gan nearest proxmap three-cameras oracle baseline-laser proxmap-laser"
FEW="baseline proxmap three-cameras nearest oracle baseline-laser proxmap-laser"
nice -n 10 "$PROXMAP" navigate --models models --setting living --episodes 100 --workers 2 --methods $ALL --out "$OUT/living"
nice -n 10 "$PROXMAP" navigate --models models --setting cluttered --episodes 100 --workers 2 --methods $FEW --out "$OUT/cluttered"
nice -n 10 "$PROXMAP" navigate --models models --setting apartment --episodes 100 --workers 2 --methods $FEW --out "$OUT/apartment"
nice -n 10 "$PROXMAP" navigate --models models --ros --setting living --episodes 3 --methods proxmap --out "$OUT/ros"
