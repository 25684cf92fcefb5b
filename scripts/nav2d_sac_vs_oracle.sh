#!/usr/bin/env bash
# sac vs oracle on Nav2D at high uncertainty, 3 seeds, 2 runs at a time (one torch thread each).
# Resumable: rerunning it resumes unfinished runs and skips finished ones.
#   usage: scripts/nav2d_sac_vs_oracle.sh [OUT_DIR] [STEPS]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/nav2d_hu}
STEPS=${2:-30000}
NSRL=.venv/bin/nsrl
one() {
  agent=$1 seed=$2 dir="$OUT/$agent-s$seed"
  if [ -f "$dir/config.toml" ]; then
    $NSRL train --resume "$dir"
  else
    $NSRL train --config configs/nav2d_high_uncertainty.toml --agent "$agent" --seed "$seed" \
      --steps "$STEPS" --out "$dir"
  fi > "$OUT/$agent-s$seed.log" 2>&1
}
export -f one; export OUT STEPS NSRL
mkdir -p "$OUT"
printf '%s\n' "sac 0" "oracle 0" "sac 1" "oracle 1" "sac 2" "oracle 2" |
  xargs -P 2 -L 1 bash -c 'one $0 $1'
.venv/bin/nsrl plot "$OUT"/sac-s[0-9] "$OUT"/oracle-s[0-9] --out "$OUT/train.png" \
  --title "Nav2D, high dynamics + high uncertainty (train episodes)"
.venv/bin/nsrl plot "$OUT"/sac-s[0-9] "$OUT"/oracle-s[0-9] --out "$OUT/eval.png" --phase eval \
  --title "Nav2D, high dynamics + high uncertainty (deterministic eval, 10 episodes)"
