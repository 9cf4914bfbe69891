#!/usr/bin/env bash
# The cells of the third session of 2026-12-23: two commands side by side on the 2-core machine
# (three cells at a time); resumable: rerun it and finished cells are kept (dgmem experiment).
# Run from a checkout: bash deploy/research/queues/queue_2026-12-23_c.sh
set -euo pipefail
PY=${PY:-python}
R=${RESULTS:-results/experiments}
W=${RUNS:-runs/experiments}
ex() { "$PY" -m dgmem.cli experiment "$@" --results "$R" --runs "$W"; }
# DAgger in the last two houses, two cells at a time
ex navigate --presets villa,manor --methods dagger --steps 50000 --jobs 2 &
# beside it, one cell at a time: the exploration table's seeds 1 and 2 in the three seeded houses
ex explore --presets townhouse,studio,apartment --steps 50000 --seeds 1,2 &
wait
# after them (DAgger now checkpoints every round, so these resume across sessions): DAgger's
# seed 1 in the apartment and the townhouse
ex navigate --presets apartment,townhouse --methods dagger --steps 50000 --seeds 1 --jobs 2
# and the loft's DP cell again (its row removed first), to record its policy
ex explore --presets loft --methods dp --steps 50000
# and seed 2 (started at the end of the session; it resumes from its last round)
ex navigate --presets apartment,townhouse --methods dagger --steps 50000 --seeds 2 --jobs 2
