#!/bin/sh
# Fewer, larger updates: the 20 %-advice result of reproduce.sh (step 1) with one update of 512 rows
# every 16 ticks instead of 128 rows every 4 (the same rows per tick). Usage, from the repository
# root after make test: sh docs/results/learning/fewer-updates/run.sh [JOBS]
set -eu
JOBS=${1:-2}
CUAS=${CUAS:-.venv/bin/cuas}
OUT=docs/results/learning/fewer-updates
RUNS=runs/learning-fewer-updates
mkdir -p "$OUT" "$RUNS"
export CUAS OUT RUNS
for s in 0 1 2; do echo "$s"; done |
  xargs -P "$JOBS" -L 1 sh -c '
    d="$RUNS/a0.2-s$0"; rm -rf "$d"
    $CUAS train --scenario default --advice 0.2 --expert heuristic --trials 300 --seed "$0" \
      --train-every 16 --batch-size 512 --link inproc --out "$d" --no-progress --json > "$OUT/train-a0.2-s$0.json"
    cp "$d/metrics.csv" "$OUT/train-a0.2-s$0.csv"
    $CUAS eval --tactic threat --policy "$d/policy.pt" --scenario default --episodes 50 --seed 1 \
      --no-progress --json > "$OUT/eval-a0.2-s$0.json"
    for k in 000010 000030 000100; do
      $CUAS eval --tactic threat --policy "$d/checkpoints/trial_$k.pt" --scenario default --episodes 20 --seed 1 \
        --no-progress --json > "$OUT/eval-a0.2-s$0-t$k.json"
    done'
