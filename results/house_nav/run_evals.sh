#!/bin/bash
# The house-navigation table (docs/learning.md, "Navigating by odometry"): 100 held-out episodes
# (seed 1; seed 0 was used while tuning the navigator) per house and navigator variant.
# Resumable: a row whose JSON exists is skipped. Usage: run_evals.sh RUNS_DIR [houses...]
set -u
runs=${1:-/work/runs}; shift || true
houses=${*:-"studio20k_new apartment50k villa50k"}
out=$(dirname "$0")
n=100; seed=1
common="--set eval.sim_margin=0.0"     # these runs recorded the earlier default (0.05)
for run in $houses; do
  for row in default policy_tracked paper oracle_both; do
    f=$out/$run.$row.json
    [ -s "$f" ] && continue
    case $row in
      default) extra="";;
      policy_tracked) extra="--set eval.controller=policy";;
      paper) extra="--set eval.odometry=false --set eval.controller=policy";;
      oracle_both) extra="--set eval.odometry=false --set eval.controller=policy --oracle localize,policy";;
    esac
    echo "$(date +%T) $run $row"
    dgmem eval --run-dir "$runs/$run" --episodes $n --seed $seed --json $common $extra \
      2>"$out/$run.$row.log" | tail -1 > "$f.tmp" && mv "$f.tmp" "$f"
  done
done
