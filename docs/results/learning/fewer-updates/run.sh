#!/bin/sh
# Fewer, larger updates: step 1 of reproduce.sh (advice 0.2 and 0, seeds 0-2, 300 trials, then 50
# held-out episodes; the greedy actor of trials 10, 30, 100 on 20) with one update of 512 rows
# every 16 ticks instead of 128 rows every 4 (the same rows per tick). Usage, from the repository
# root after make test: [ADVICE="0.2 0"] sh docs/results/learning/fewer-updates/run.sh [JOBS]
# FLAGS, OUT and RUNS run the same protocol with other training flags elsewhere (the compiled
# actor's re-run: FLAGS="" OUT=docs/results/learning/compiled-actor RUNS=runs/learning-compiled-actor).
set -eu
JOBS=${1:-2}
ADVICE=${ADVICE:-0.2 0}
CUAS=${CUAS:-.venv/bin/cuas}
FLAGS=${FLAGS---train-every 16 --batch-size 512}
OUT=${OUT:-docs/results/learning/fewer-updates}
RUNS=${RUNS:-runs/learning-fewer-updates}
mkdir -p "$OUT" "$RUNS"
export CUAS OUT RUNS FLAGS
for a in $ADVICE; do for s in 0 1 2; do echo "$a $s"; done; done |
  xargs -P "$JOBS" -L 1 sh -c '
    d="$RUNS/a$0-s$1"; rm -rf "$d"
    $CUAS train --scenario default --advice "$0" --expert heuristic --trials 300 --seed "$1" \
      $FLAGS --link inproc --out "$d" --no-progress --json > "$OUT/train-a$0-s$1.json"
    cp "$d/metrics.csv" "$OUT/train-a$0-s$1.csv"
    $CUAS eval --tactic threat --policy "$d/policy.pt" --scenario default --episodes 50 --seed 1 \
      --no-progress --json > "$OUT/eval-a$0-s$1.json"
    for k in 000010 000030 000100; do
      $CUAS eval --tactic threat --policy "$d/checkpoints/trial_$k.pt" --scenario default --episodes 20 --seed 1 \
        --no-progress --json > "$OUT/eval-a$0-s$1-t$k.json"
    done'
