#!/bin/bash
# The house-navigation table (docs/learning.md, "Navigating by odometry"): held-out episodes
# (seed 1 = navigation/episodes/<house>.json; seed 0 was used while tuning the navigator) per
# house and navigator variant. Resumable: a row whose JSON exists is skipped.
# Usage: run_evals.sh RUNS_DIR   (then: .venv/bin/python deploy/research/house_nav/table.py)
# Runs: studio20k_new = dgmem train --scene studio --steps 20000, apartment50k = --scene
# apartment --steps 50000, villa50k = --scene villa --steps 50000, villa120k = villa50k
# resumed for 70000 more steps, up20k = dgmem up --steps 20000 (the studio through the stack).
set -u
runs=${1:-/work/runs}
out=${OUT:-results/house_nav}   # run from the checkout's root
common="--seed 1 --json --set eval.sim_margin=0.0"   # these runs recorded the earlier 0.05
row() {   # row RUN NAME EPISODES [flags]
  local run=$1 name=$2 n=$3; shift 3
  local f=$out/$run.$name.json
  [ -s "$f" ] && return
  echo "$(date +%T) $run $name"
  dgmem eval --run-dir "$runs/$run" --episodes "$n" $common "$@" 2>"$out/$run.$name.log" \
    | tail -1 > "$f.tmp" && mv "$f.tmp" "$f"
}
images="--set eval.odometry=false --set eval.controller=policy"
for run in studio20k_new apartment50k villa50k villa120k up20k; do
  row $run default 100
  row $run oracle_both_odometry 100 --oracle localize,policy
done
for run in studio20k_new apartment50k villa50k; do
  row $run oracle_both 100 $images --oracle localize,policy
done
for run in studio20k_new apartment50k villa120k; do     # the decomposition, one oracle each
  row $run oracle_localize_odometry 100 --oracle localize
  row $run oracle_policy_odometry 100 --oracle policy
done
row studio20k_new paper 100 $images
row studio20k_new policy_tracked 100 --set eval.controller=policy
row apartment50k paper 50 $images        # the learned policy walks to the step limit: slow
