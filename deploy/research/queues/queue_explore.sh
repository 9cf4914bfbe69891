#!/usr/bin/env bash
# The exploration cells, largest houses first; resumable (dgmem experiment keeps finished cells).
set -euo pipefail
PY=${PY:-python}
R=${RESULTS:-results/experiments}
W=${RUNS:-runs/experiments}
"$PY" -m dgmem.cli experiment explore --steps 50000 \
  --presets manor,villa,cottage,townhouse,loft,bungalow,apartment,studio --results "$R" --runs "$W"
