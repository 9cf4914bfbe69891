#!/usr/bin/env bash
# The cells of the session of 2026-12-21 (afternoon), as they ran in four parallel lanes on
# the 2-core machine; resumable: rerun it and finished cells are kept (dgmem experiment).
# Run from a checkout: bash deploy/research/queues/queue_2026-12-21.sh
set -euo pipefail
PY=${PY:-python}
R=${RESULTS:-results/experiments}
W=${RUNS:-runs/experiments}
ex() { "$PY" -m dgmem.cli experiment "$@" --results "$R" --runs "$W"; }
# lane A: navigation, DGMem then the baselines (villa and cottage reuse the exploration runs)
ex navigate --presets villa,cottage,bungalow,manor --steps 50000 --methods dgmem
ex navigate --presets villa,cottage,bungalow,manor --steps 50000 --methods bc,random
# lane B: exploration of the two remaining large houses, then their navigation cells
ex explore --presets townhouse,loft --steps 50000 --methods dgmem,straight,random,dp,rnd
ex navigate --presets townhouse,loft --steps 50000 --methods dgmem,bc,random
# lane C: the dense-PPO sanity check on near goals
ex navigate --presets studio --methods ppo_dense --steps 20000 \
  --set experiment.train_distance_bins=[1.0,2.0]
# lane D: two more seeds of DGMem
ex navigate --presets studio --steps 20000 --seeds 1,2 --methods dgmem
ex navigate --presets apartment --steps 50000 --seeds 1,2 --methods dgmem
