#!/usr/bin/env bash
# tde-ogd and tde on Nav2D at high uncertainty, 3 seeds, 2 processes at a time (one torch thread each).
# One TDE is fitted per seed (`nsrl tde fit`, the in-run defaults: 8 tasks x 2000 transitions) and
# shared by that seed's tde-ogd and tde runs, so the two differ only in OGD.
# Resumable: rerunning it keeps fitted TDEs, resumes unfinished runs and skips finished ones.
#   usage: scripts/nav2d_tde_curves.sh [OUT_DIR] [STEPS]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/nav2d_hu}
STEPS=${2:-30000}
NSRL=.venv/bin/nsrl
fit() {
  seed=$1 file="$OUT/tde-fit-s$seed.pt"
  [ -f "$file" ] || $NSRL tde fit --env nsrl/Nav2D-v0 --seed "$seed" --threads 1 --out "$file" \
    --report "$OUT/tde-fit-s$seed.json" > "$OUT/tde-fit-s$seed.log" 2>&1
}
one() {
  agent=$1 seed=$2 dir="$OUT/$agent-s$seed"
  if [ -f "$dir/config.toml" ]; then
    $NSRL train --resume "$dir"
  else
    $NSRL train --config configs/nav2d_high_uncertainty.toml --agent "$agent" --seed "$seed" \
      --steps "$STEPS" --tde "$OUT/tde-fit-s$seed.pt" --out "$dir"
  fi > "$OUT/$agent-s$seed.log" 2>&1
}
export -f fit one; export OUT STEPS NSRL
mkdir -p "$OUT"
printf '%s\n' 0 1 2 | xargs -P 2 -L 1 bash -c 'fit $0'
printf '%s\n' "tde-ogd 0" "tde 0" "tde-ogd 1" "tde 1" "tde-ogd 2" "tde 2" |
  xargs -P 2 -L 1 bash -c 'one $0 $1'
for phase in train eval; do
  $NSRL plot "$OUT"/tde-ogd-s[0-9] "$OUT"/tde-s[0-9] "$OUT"/sac-s[0-9] "$OUT"/oracle-s[0-9] \
    --out "$OUT/all-$phase.png" --phase "$phase" \
    --title "Nav2D, high dynamics + high uncertainty ($phase)"
done
