#!/usr/bin/env bash
# The navigation and pose-noise cells of this session, in order; resumable: rerun it and
# finished cells are kept (dgmem experiment). Run from a checkout: bash deploy/research/queues/queue_navigate.sh
set -euo pipefail
PY=${PY:-python}
R=${RESULTS:-results/experiments}
W=${RUNS:-runs/experiments}
ex() { "$PY" -m dgmem.cli experiment "$@" --results "$R" --runs "$W"; }
ex navigate --presets studio --steps 20000
ex noise --presets studio --steps 20000 --models reading
ex navigate --presets apartment --steps 50000
ex noise --presets apartment --steps 50000 --models reading
ex noise --presets studio --steps 20000 --models drift
ex noise --presets apartment --steps 50000 --models drift
