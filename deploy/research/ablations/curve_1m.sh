#!/usr/bin/env bash
# The paper's budget in the studio: one `dgmem train` run to 1M env steps with the images-only
# navigator and the learned policy evaluated every 50k steps (run_dir/eval_curve.jsonl), the
# learning rate decaying over the full 1M whatever piece of it one call trains. Resumable:
# re-running trains only what the budget still lacks (kill it at any time).
#
#   deploy/research/ablations/curve_1m.sh VARIANT SEED [--set k=v ...]
set -euo pipefail
ROOT=${DGMEM_ROOT:-$(cd "$(dirname "${BASH_SOURCE[0]}")/../../.." && pwd)}
DGMEM=${DGMEM:-$ROOT/.venv/bin/dgmem}
variant=$1 seed=$2
shift 2
steps=${STEPS:-1000000}
run=${RUNS:-$ROOT/runs/curve}/$variant-s$seed
mkdir -p "$(dirname "$run")"
# --total: --steps is the run's whole length, so a resumed call trains what the checkpoint
# still lacks and its log and evaluations keep counting from the run's start
exec "$DGMEM" train --scene studio --steps "$steps" --total --run-dir "$run" \
  --eval-every 50000 --set train.seed="$seed" --set learner.total_steps="$steps" \
  --set eval.odometry=false --set eval.controller=policy --json "$@"
