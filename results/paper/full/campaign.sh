#!/usr/bin/env bash
# The full campaign's sittings (issue 26), run from the repository root:
#
#   results/paper/full/campaign.sh start [AGENTS [LANE_A [LANE_B]]]  # two reproduce commands
#   results/paper/full/campaign.sh status    # the two commands' last lines, the finished runs
#   results/paper/full/campaign.sh stage     # git add the runs that have ended, no others
#   results/paper/full/campaign.sh stop      # SIGTERM both (runs resume from checkpoints)
#
# AGENTS is reproduce's --agents (default sac,oracle: the bounds; "all" for every agent). A lane is
# the figures one command trains, one run at a time, comma-separated (default fig4 and fig8: one
# command per core). The runs import nsrl from a clean worktree of main, ../campaign (moved to
# main's head at each start), so edits in this checkout never reach them.
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
OUT=results/paper/full
TREE=../campaign
LOGS=runs/campaign
PY=${PY:-.venv/bin/nsrl}

case "${1:-}" in
start)
  agents=${2:-sac,oracle}
  lanes=("${3:-fig4}" "${4:-fig8}")
  for lane in a b; do
    if [ -s "$LOGS/lane-$lane.pgid" ] && kill -0 -- "-$(cat "$LOGS/lane-$lane.pgid")" 2>/dev/null; then
      echo "campaign.sh: lane $lane is running (process group $(cat "$LOGS/lane-$lane.pgid")); stop first" >&2
      exit 2
    fi
  done
  [ -d "$TREE" ] || git worktree add --detach "$TREE" main
  git -C "$TREE" checkout -q --detach main
  mkdir -p "$LOGS"
  flag=()
  [ "$agents" = all ] || flag=(--agents "$agents")
  for i in 0 1; do
    lane=$([ $i = 0 ] && echo a || echo b)
    IFS=, read -r -a figs <<< "${lanes[$i]}"
    setsid nohup env OMP_NUM_THREADS=1 PYTHONPATH="$TREE/src" "$PY" reproduce "${figs[@]}" --budget full \
      --out "$OUT" "${flag[@]}" --workers 1 >> "$LOGS/lane-$lane.log" 2>&1 < /dev/null &
    echo $! > "$LOGS/lane-$lane.pgid"
    echo "campaign.sh: lane $lane: ${figs[*]} (agents: $agents) at $(git -C "$TREE" rev-parse --short HEAD)"
  done
  ;;
status)
  for lane in a b; do
    [ -f "$LOGS/lane-$lane.log" ] && echo "lane $lane: $(tail -n 1 "$LOGS/lane-$lane.log")"
  done
  echo "finished runs: $(grep -l '"end"' "$OUT"/runs/*/agent-*/provenance.jsonl 2>/dev/null | wc -l)"
  ;;
stage)
  n=0
  for d in "$OUT"/runs/*/agent-*; do
    if grep -q '"end"' "$d/provenance.jsonl" 2>/dev/null && [ -n "$(git status --porcelain -- "$d")" ]; then
      git add -- "$d"
      n=$((n + 1))
    fi
  done
  echo "campaign.sh: staged $n finished runs"
  ;;
stop)
  for lane in a b; do
    [ -s "$LOGS/lane-$lane.pgid" ] && kill -TERM -- "-$(cat "$LOGS/lane-$lane.pgid")" 2>/dev/null || true
  done
  echo "campaign.sh: stopped"
  ;;
*)
  echo "usage: results/paper/full/campaign.sh start [AGENTS [LANE_A [LANE_B]]] | status | stage | stop" >&2
  exit 2
  ;;
esac
