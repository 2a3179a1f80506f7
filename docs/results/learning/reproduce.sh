#!/bin/sh
# Issue 5's results: the runs behind the tables of docs/learning.md ("Results").
# Usage: sh docs/results/learning/reproduce.sh [JOBS]   (from the repository root, after make test
# or make demo has made .venv). Training runs go to runs/learning/, the JSON of every command here.
set -eu
JOBS=${1:-2}
CUAS=${CUAS:-.venv/bin/cuas}
OUT=docs/results/learning
RUNS=runs/learning
mkdir -p "$OUT" "$RUNS"
export CUAS OUT RUNS

# 1. training: 300 trials on default, heuristic expert, advice 0.2 and 0, seeds 0-2 (in-process link)
for a in 0.2 0; do for s in 0 1 2; do echo "$a $s"; done; done |
  xargs -P "$JOBS" -L 1 sh -c '
    d="$RUNS/a$0-s$1"; rm -rf "$d"
    $CUAS train --scenario default --advice "$0" --expert heuristic --trials 300 --seed "$1" \
      --link inproc --out "$d" --no-progress --json > "$OUT/train-a$0-s$1.json"
    $CUAS eval --tactic threat --policy "$d/policy.pt" --scenario default --episodes 50 --seed 1 \
      --no-progress --json > "$OUT/eval-a$0-s$1.json"'

# 2. the expert itself, the shipped checkpoint on default and its transfer to overloaded (50 v 100)
printf '%s\n' \
  "--policy heuristic --scenario default --episodes 200 eval-heuristic-default" \
  "--policy pretrained --scenario default --episodes 200 eval-pretrained-default" \
  "--policy pretrained --scenario overloaded --episodes 20 eval-pretrained-overloaded" |
  xargs -P "$JOBS" -L 1 sh -c '
    $CUAS eval --tactic threat $0 $1 $2 $3 $4 $5 --no-progress --json > "$OUT/$6.json"'

# 3. bad advice: expert "away", advice 0.5, beta 0.2, 40 trials, truth observations; with and without the Q-filter
printf '%s\n' "--no-q-filter qf0" "--q-filter qf1" |
  xargs -P "$JOBS" -L 1 sh -c '
    d="$RUNS/away-$1"; rm -rf "$d"
    $CUAS train --scenario default --expert away --advice 0.5 --beta 0.2 --trials 40 --seed 0 \
      --observation truth --link inproc $0 --out "$d" --no-progress --json > "$OUT/train-away-$1.json"
    $CUAS eval --tactic threat --policy "$d/policy.pt" --scenario default --episodes 20 --seed 1 \
      --observation truth --no-progress --json > "$OUT/eval-away-$1.json"'

# 4. the greedy actor early in training: checkpoints of trials 10, 30 and 100, 20 held-out episodes each
for a in 0.2 0; do for s in 0 1 2; do for k in 000010 000030 000100; do echo "$a $s $k"; done; done; done |
  xargs -P "$JOBS" -L 1 sh -c '
    $CUAS eval --tactic threat --policy "$RUNS/a$0-s$1/checkpoints/trial_$2.pt" --scenario default --episodes 20 \
      --seed 1 --no-progress --json > "$OUT/eval-a$0-s$1-t$2.json"'
