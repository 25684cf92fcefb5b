#!/usr/bin/env bash
# The full campaign's sittings (issue 26), run from the repository root:
#
#   results/paper/full/campaign.sh start [AGENTS [LANE_A [LANE_B]]]  # two reproduce commands
#   results/paper/full/campaign.sh status    # the two commands' last lines, the finished runs
#   results/paper/full/campaign.sh stage     # git add the runs that have ended, no others
#   results/paper/full/campaign.sh stop      # SIGTERM both (runs resume from checkpoints)
#   results/paper/full/campaign.sh probe     # one pass of the on-policy probes (start runs them)
#
# AGENTS is reproduce's --agents (default sac,oracle: the bounds; "all" for every agent). A lane is
# the figures one command trains, one run at a time, comma-separated (default fig4 and fig8: one
# command per core); LANE_B "none" gives lane a both cores (--workers 2). A lane FIGS@AGENTS trains
# those agents only (say fig8@sac,oracle beside a lane of every agent's Nav2D runs). The runs import nsrl from a clean worktree of main, ../campaign (moved to
# main's head at each start), so edits in this checkout never reach them. DRY=1 start prints the
# two commands and changes nothing (no checkout, no process, no log); PY overrides the nsrl command
# (.venv/bin/nsrl).
#
# Beside the two lanes, start runs lane p: every PROBE_EVERY seconds (60) a pass of
# studies/inference_vs_return.py (issue 26, part 4) probes each tde-ogd run that has ended and
# has no probe yet, while its checkpoints are there (they stay out of git and do not outlive the
# machine); the probes go to PROBES, which stage adds. Lane p ends after one more pass when
# lanes a and b have ended. PYTHON overrides the interpreter (.venv/bin/python).
set -euo pipefail
SELF="$(cd "$(dirname "$0")" && pwd)/$(basename "$0")"  # lane p reruns this script from the top
cd "$(git rev-parse --show-toplevel)"
OUT=results/paper/full
TREE=../campaign
LOGS=runs/campaign
DRY=${DRY:-}
PY=${PY:-.venv/bin/nsrl}
PYTHON=${PYTHON:-.venv/bin/python}
PROBES=results/studies/inference_vs_return/full
PROBE_EVERY=${PROBE_EVERY:-60}

# A run has ended when the last record of its provenance is an "end" (a run resumed towards a
# higher step target has an older "end" before its "resume").
ended() { tail -n 1 "$1/provenance.jsonl" 2>/dev/null | grep -q '"event": "end"'; }

# The lane's process group while any of its processes runs nsrl (the group outlives its leader
# when pool workers are still training; a stale file, or a number reused, says nothing); lane p's
# while its loop (this script) runs.
running() {
  local f="$LOGS/lane-$1.pgid" pg pattern=nsrl
  [ "$1" = p ] && pattern=campaign.sh
  [ -s "$f" ] || return 1
  pg=$(cat "$f")
  pgrep -g "$pg" -f "$pattern" > /dev/null && echo "$pg"
}

# The panels' folders that hold a run (the probe's roots).
probe_roots() {
  for p in nav2d drone minitaur; do
    compgen -G "$OUT/runs/$p/agent-*/metrics.csv" > /dev/null && echo "$OUT/runs/$p"
  done
  true
}

# The panels (run folders) a figure trains: two lanes must not share one.
panels() {
  case "$1" in fig3) echo "nav2d minitaur" ;; fig4 | fig5) echo nav2d ;; fig7 | fig8) echo drone ;;
    *) echo "campaign.sh: unknown figure $1 (fig3, fig4, fig5, fig7, fig8)" >&2; return 1 ;;
  esac
}

# The whole command is one { ...; exit; } block: bash reads it all before running it, so an edit
# of this file while lane p's loop runs cannot feed that loop other lines when it ends.
{
case "${1:-}" in
start)
  agents=${2:-sac,oracle}
  lanes=("${3:-fig4}" "${4:-fig8}")
  workers=1
  if [ "${lanes[1]}" = none ]; then lanes=("${lanes[0]}"); workers=2; fi
  a=${lanes[0]%%@*}
  b=${lanes[1]:-}
  b=${b%%@*}
  a_panels=$(for f in ${a//,/ }; do panels "$f" || exit 1; done) || exit 2
  b_panels=$(for f in ${b//,/ }; do panels "$f" || exit 1; done) || exit 2
  for p in $a_panels; do
    if [[ " $(echo $b_panels) " == *" $p "* ]]; then
      echo "campaign.sh: both lanes would train the $p panel's runs; give each lane other panels" >&2
      exit 2
    fi
  done
  if [ -n "$DRY" ]; then
    for i in "${!lanes[@]}"; do
      spec=${lanes[$i]}
      these=$agents
      [[ "$spec" == *@* ]] && these=${spec#*@}
      flag=""
      [ "$these" = all ] || flag=" --agents $these"
      figs=${spec%%@*}
      echo "lane $([ "$i" = 0 ] && echo a || echo b): OMP_NUM_THREADS=1 PYTHONPATH=$TREE/src $PY reproduce" \
        "${figs//,/ } --budget full --out $OUT$flag --workers $workers"
    done
    echo "lane p: every ${PROBE_EVERY} s, OMP_NUM_THREADS=1 PYTHONPATH=$TREE/src $PYTHON" \
      "$TREE/studies/inference_vs_return.py PANELS --agent tde-ogd --out $PROBES"
    exit 0
  fi
  for lane in a b p; do
    if pg=$(running "$lane"); then
      echo "campaign.sh: lane $lane is running (process group $pg); stop it first" >&2
      exit 2
    fi
  done
  [ -d "$TREE" ] || git worktree add --detach "$TREE" main
  if [ -n "$(git -C "$TREE" status --porcelain)" ]; then
    echo "campaign.sh: $TREE has uncommitted changes; the runs would not be of a commit" >&2
    exit 2
  fi
  git -C "$TREE" checkout -q --detach main
  mkdir -p "$LOGS"
  for i in "${!lanes[@]}"; do
    lane=$([ "$i" = 0 ] && echo a || echo b)
    spec=${lanes[$i]}
    these=$agents
    [[ "$spec" == *@* ]] && these=${spec#*@}
    flag=()
    [ "$these" = all ] || flag=(--agents "$these")
    IFS=, read -r -a figs <<< "${spec%%@*}"
    setsid nohup env OMP_NUM_THREADS=1 PYTHONPATH="$TREE/src" "$PY" reproduce "${figs[@]}" --budget full \
      --out "$OUT" "${flag[@]}" --workers "$workers" >> "$LOGS/lane-$lane.log" 2>&1 < /dev/null &
    echo $! > "$LOGS/lane-$lane.pgid"
    echo "campaign.sh: lane $lane: ${figs[*]} (agents: $these, $workers at a time) at" \
      "$(git -C "$TREE" rev-parse --short HEAD)"
  done
  setsid nohup bash "$SELF" probe-loop >> "$LOGS/lane-p.log" 2>&1 < /dev/null &
  echo $! > "$LOGS/lane-p.pgid"
  echo "campaign.sh: lane p: the on-policy probes of ended tde-ogd runs, every $PROBE_EVERY s"
  ;;
probe)
  mapfile -t roots < <(probe_roots)
  if [ "${#roots[@]}" = 0 ]; then echo "campaign.sh: no runs to probe yet"; exit 0; fi
  # Python only when an ended tde-ogd run with its checkpoints has no probe yet (a pass is cheap)
  todo=0
  for d in $(for r in "${roots[@]}"; do compgen -G "$r/agent-tde-ogd_*" || true; done); do
    if ended "$d" && compgen -G "$d/checkpoints/step_*.pt" > /dev/null &&
      ! grep -qF "\"run\": \"$d\"" "$PROBES/probes.jsonl" 2> /dev/null; then
      todo=$((todo + 1))
    fi
  done
  if [ "$todo" = 0 ]; then echo "campaign.sh: no ended tde-ogd run waits for its probe"; exit 0; fi
  env OMP_NUM_THREADS=1 PYTHONPATH="$TREE/src" "$PYTHON" "$TREE/studies/inference_vs_return.py" \
    "${roots[@]}" --agent tde-ogd --out "$PROBES"
  ;;
probe-loop)  # lane p (start runs it): a pass every PROBE_EVERY s, and a last one once a and b end
  pass() { echo "$(date -u +%FT%TZ) probe pass"; bash "$SELF" probe 2>&1 | tail -n 3 || true; }
  while :; do
    pass
    sleep "$PROBE_EVERY"
    live=0
    for lane in a b; do if running "$lane" > /dev/null; then live=1; fi; done
    [ "$live" = 1 ] || break
  done
  pass
  echo "$(date -u +%FT%TZ) lanes a and b have ended: lane p ends"
  ;;
status)
  for lane in a b p; do
    if [ -f "$LOGS/lane-$lane.log" ]; then
      state=$(running "$lane" > /dev/null && echo running || echo "not running")
      echo "lane $lane ($state): $(tail -n 1 "$LOGS/lane-$lane.log")"
    fi
  done
  n=0
  declare -A per=()  # ended runs per panel and agent: "nav2d sac" -> count
  for d in "$OUT"/runs/*/agent-*; do
    if ended "$d"; then
      n=$((n + 1))
      name=${d##*/agent-}
      key="$(basename "$(dirname "$d")") ${name%%_*}"
      per[$key]=$((${per[$key]:-0} + 1))
    fi
  done
  echo "finished runs: $n"
  if [ "$n" -gt 0 ]; then
    for key in "${!per[@]}"; do echo "$key ${per[$key]}"; done | sort |
      awk '$1 != panel { if (line) print line; panel = $1; line = "  " $1 ":" } { line = line " " $2 " " $3 }
           END { print line }'
  fi
  [ -f "$PROBES/probes.jsonl" ] &&
    echo "probed runs: $(grep -o '"run": "[^"]*"' "$PROBES/probes.jsonl" | sort -u | grep -c .)"
  true
  ;;
stage)
  n=0
  for d in "$OUT"/runs/*/agent-*; do
    if ended "$d" && [ -n "$(git status --porcelain -- "$d")" ]; then
      git add -- "$d"
      n=$((n + 1))
    fi
  done
  echo "campaign.sh: staged $n finished runs"
  if [ -d "$PROBES" ] && [ -n "$(git status --porcelain -- "$PROBES")" ]; then
    git add -- "$PROBES"
    echo "campaign.sh: staged the on-policy probes ($PROBES)"
  fi
  ;;
stop)
  for lane in a b p; do
    if pg=$(running "$lane"); then kill -TERM -- "-$pg"; fi
    rm -f "$LOGS/lane-$lane.pgid"
  done
  echo "campaign.sh: stopped"
  ;;
*)
  echo "usage: results/paper/full/campaign.sh start [AGENTS [LANE_A [LANE_B]]] | status | stage | stop | probe" >&2
  exit 2
  ;;
esac
exit
}
