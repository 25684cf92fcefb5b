#!/usr/bin/env bash
# sac vs oracle on one env config, 3 seeds, 2 runs at a time by default (one torch thread each), then plots.
# Resumable: rerunning it resumes unfinished runs and skips finished ones. JOBS=N runs N at a time.
#   usage: scripts/sac_vs_oracle.sh CONFIG.toml OUT_DIR [STEPS] [TITLE]
#   e.g.   scripts/sac_vs_oracle.sh configs/minitaur.toml runs/minitaur 30000 "Minitaur, base mass"
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 2 ] || { echo "usage: $0 CONFIG.toml OUT_DIR [STEPS] [TITLE]" >&2; exit 2; }
CONFIG=$1 OUT=$2 STEPS=${3:-30000} TITLE=${4:-$(basename "$CONFIG" .toml)}
[ -f "$CONFIG" ] || { echo "$0: no config file $CONFIG" >&2; exit 2; }
NSRL=.venv/bin/nsrl
one() {
  agent=$1 seed=$2 dir="$OUT/$agent-s$seed"
  if [ -f "$dir/config.toml" ]; then
    $NSRL train --resume "$dir"
  else
    $NSRL train --config "$CONFIG" --agent "$agent" --seed "$seed" --steps "$STEPS" --out "$dir"
  fi > "$OUT/$agent-s$seed.log" 2>&1
}
export -f one; export CONFIG OUT STEPS NSRL
mkdir -p "$OUT"
printf '%s\n' "sac 0" "oracle 0" "sac 1" "oracle 1" "sac 2" "oracle 2" |
  xargs -P "${JOBS:-2}" -L 1 bash -c 'one $0 $1'
for phase in train eval; do
  $NSRL plot "$OUT"/sac-s[0-9] "$OUT"/oracle-s[0-9] --out "$OUT/$phase.png" --phase "$phase" \
    --title "$TITLE ($phase)"
done
