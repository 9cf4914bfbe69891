#!/usr/bin/env bash
# The cells of the session of 2026-12-23, as they ran in three lanes on the 2-core machine;
# resumable: rerun it and finished cells are kept (dgmem experiment).
# Run from a checkout: bash deploy/research/queues/queue_2026-12-23.sh
set -euo pipefail
PY=${PY:-python}
R=${RESULTS:-results/experiments}
W=${RUNS:-runs/experiments}
ex() { "$PY" -m dgmem.cli experiment "$@" --results "$R" --runs "$W"; }
# lane A: PPO (experiment.ppo_lr = 1e-3, the default) where it had not run
ex navigate --presets bungalow --methods ppo_sparse --steps 50000
ex navigate --presets townhouse,cottage --methods ppo_dense,ppo_sparse --steps 50000
# lane B
ex navigate --presets loft,villa --methods ppo_dense,ppo_sparse --steps 50000
# lane C: DAgger, next houses in preset order
ex navigate --presets bungalow --methods dagger --steps 50000
ex navigate --presets townhouse --methods dagger --steps 50000
# After RND and DP's PPO took experiment.ppo_lr (their earlier rows renamed __lr0):
ex explore --presets villa,cottage,townhouse,loft,manor,apartment,bungalow --methods dp,rnd \
  --steps 50000
# two more seeds of the baselines that need no env-step budget of their own beyond BC's
ex navigate --presets studio --methods bc,random --steps 20000 --seeds 1,2
ex navigate --presets townhouse,apartment --methods bc,random --steps 50000 --seeds 1,2
# beside the final test run: the townhouse's missing noise level
ex noise --presets townhouse --steps 50000 --models reading --taus 0.2
