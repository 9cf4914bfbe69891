#!/usr/bin/env bash
# The cells of the session of 2026-12-21 (evening), as they ran in parallel lanes on the
# 2-core machine; resumable: rerun it and finished cells are kept (dgmem experiment).
# Run from a checkout: bash deploy/research/queues/queue_2026-12-21_evening.sh
set -euo pipefail
PY=${PY:-python}
R=${RESULTS:-results/experiments}
W=${RUNS:-runs/experiments}
ex() { "$PY" -m dgmem.cli experiment "$@" --results "$R" --runs "$W"; }
# lane A: the dense-PPO sanity check on near goals at 100k steps
ex navigate --presets studio --methods ppo_dense --steps 100000 \
  --set experiment.train_distance_bins=[1.0,2.0]
# lane B: dense and sparse PPO in the seven houses besides the studio
ex navigate --presets apartment,bungalow,townhouse,cottage,loft,villa,manor \
  --methods ppo_dense,ppo_sparse --steps 50000
# lane C: DAgger beside the studio's (the bungalow's cell was stopped unfinished: not in time)
ex navigate --presets apartment --methods dagger --steps 50000
# diagnosis (its own results directory at first; both rows were then moved into navigate/cells
# with a `ran_as` note, as experiment.ppo_lr = 1e-3 makes the same run): dense PPO on near
# goals at 10x the paper's learning rate, held constant
"$PY" -m dgmem.cli experiment navigate --presets studio --methods ppo_dense --steps 50000 \
  --set experiment.train_distance_bins=[1.0,2.0] --set learner.lr=1e-3 \
  --set learner.lr_final=1e-3 --results "$R/diagnosis/ppo_lr1e-3" \
  --runs "${W%/*}/diagnosis/ppo_lr1e-3"
# lane D: exploration of two of the small houses (the apartment's DGMem cell reads the
# navigation table's run of its key)
ex explore --presets apartment,bungalow --steps 50000 --methods dgmem,straight,random,dp,rnd
# lane E: the PPO machinery's own sanity check: dense PPO told where the goal is (PointGoal)
ex navigate --presets studio --methods ppo_point --steps 50000 \
  --set experiment.train_distance_bins=[1.0,2.0]
# then: two more seeds of DGMem in a third house, and pose noise in a third house
ex navigate --presets townhouse --steps 50000 --seeds 1,2 --methods dgmem
ex noise --presets townhouse --steps 50000 --models reading --taus 0.3,0.1
# diagnosis: PPO told where the goal is, at 10x the paper's learning rate
"$PY" -m dgmem.cli experiment navigate --presets studio --methods ppo_point --steps 50000 \
  --set experiment.train_distance_bins=[1.0,2.0] --set learner.lr=1e-3 \
  --set learner.lr_final=1e-3 --results "$R/diagnosis/ppo_lr1e-3" \
  --runs "${W%/*}/diagnosis/ppo_lr1e-3"
# After experiment.ppo_lr (1e-3, the rate that passed the sanity check) became the PPO
# baselines' default, the PPO rows run before it were renamed __lr0 and these ran again:
ex navigate --presets studio --steps 20000 --methods ppo_dense,ppo_sparse
ex navigate --presets apartment,bungalow,townhouse,cottage,loft,villa,manor --steps 50000 \
  --methods ppo_dense,ppo_sparse
# (two lanes shared this list, apartment-first and manor-first; they were stopped at the
# session's end after apartment, manor and the bungalow's dense PPO: rerun to go on)
# the exploration lane again (its first try died when its checkout was removed under it)
ex explore --presets apartment,bungalow --steps 50000 --methods dgmem,straight,random,dp,rnd
