#!/usr/bin/env bash
# The cells of the second session of 2026-12-23, as they ran in three lanes on the 2-core
# machine; resumable: rerun it and finished cells are kept (dgmem experiment).
# Run from a checkout: bash deploy/research/queues/queue_2026-12-23_b.sh
set -euo pipefail
PY=${PY:-python}
R=${RESULTS:-results/experiments}
W=${RUNS:-runs/experiments}
ex() { "$PY" -m dgmem.cli experiment "$@" --results "$R" --runs "$W"; }
# lane A: DAgger in two of the houses it had not run in, then the PPO baselines' seeds 1 and 2
# (DAgger took ~1 h a cell with three lanes, so the villa and the manor wait for a session)
ex navigate --presets loft --methods dagger --steps 50000
ex navigate --presets townhouse --methods ppo_dense,ppo_sparse --steps 50000 --seeds 1,2
# lane B
ex navigate --presets cottage --methods dagger --steps 50000
ex navigate --presets apartment --methods ppo_dense,ppo_sparse --steps 50000 --seeds 1,2
# lane C: the studio's exploration row; the manor's DGMem exploration cell again (its row of
# 2026-12-16 ran the recipe before house navigation); the studio's baseline seeds
ex explore --presets studio --methods dgmem,straight,random,rnd,dp --steps 50000
ex explore --presets manor --methods dgmem --steps 50000
ex navigate --presets studio --methods ppo_dense,ppo_sparse --steps 20000 --seeds 1,2
ex navigate --presets studio --methods dagger --steps 20000 --seeds 1,2
# lanes A and B were stopped to give the test run the cores; what they had left, with --jobs:
ex navigate --presets townhouse,apartment --methods ppo_dense,ppo_sparse --steps 50000 --seeds 2 \
  --jobs 2
